# Figs. 10 and 11: E1 and E2 of the five energies on the six cases.
# Each energy's paper-comparable row comes first (as the NEUM authors' code ran it where it
# differs from this harness's reading), then the ablations: the fair objective (Remark 3) where
# the authors did not use it, and each method's own objective. `variant` says what each row is.
name: fig10
protocol: paper
seeds: [0]
cases: [BendedLine, DoubleBendedLine, JShape_2, Leaf_1, Leaf_2, Snake]
artefacts: [energy_table, energy_bars, energy_contours]
rows:
  - {label: NEUM, method: neum-energy, params: {objective: fair},
     variant: "the paper's objective (eq. 30-32), settings of the authors' code"}
  - label: WSAQF (authors' port)
    method: wsaqf
    params: {objective: fair, solver: trust-constr, scaling: none, n_starts: 1, init: uniform,
             init_scale: 0.5, bias: 0.0, diag_floor: 1.0e-8, chol_bound: null, mu_bound: null,
             l2: 2.0e-6, max_iter: 500}
    variant: "paper-comparable: the authors' WSAQF port (trust-constr, raw mm, P = LL^T with diag(L) >= 1e-8, L2 = 1e-6, one start from U(-0.5, 0.5), 500 iterations) on the fair objective, beta = 1"
  - {label: NILC (authors' objective), method: nilc-energy, params: {objective: own},
     variant: "paper-comparable: as the authors ran it, on NILC's own objective |grad L + xdot|^2 (their cosine version is commented out)"}
  - {label: FDM, method: fdm-energy, params: {objective: own},
     variant: "FDM's own construction (its only setting, as the paper's)"}
  - {label: ICNN, method: icnn-energy, params: {objective: fair},
     variant: "this harness's ICNN on the fair objective (softplus, skip connections, scaled, L-BFGS); the authors' settings (ICNN_AUTHORS_PORT) are not run here: one fit takes about 10 min (docs/energies.md)"}
  - {label: "WSAQF (fair, harness)", method: wsaqf, params: {objective: fair},
     variant: "ablation: this harness's WSAQF (L-BFGS-B, 5 starts, scaled coordinates) on the fair objective"}
  - {label: NILC (fair), method: nilc-energy, params: {objective: fair},
     variant: "ablation: NILC on the fair objective of Remark 3 (the paper's stated setting, not the authors' code)"}
  - {label: NEUM (own), method: neum-energy, params: {objective: own},
     variant: "ablation: each method's own objective (NEUM's is the fair one, so this repeats NEUM)"}
  - {label: WSAQF (own), method: wsaqf, params: {objective: own},
     variant: "ablation: Khansari-Zadeh & Billard's own cost, this harness's WSAQF"}
  - {label: ICNN (own), method: icnn-energy, params: {objective: own},
     variant: "ablation: Manek & Kolter's joint training (own objective)"}
