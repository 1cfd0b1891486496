# Table I of the NEUM paper: SEA and DTWD of the four learners on the six hardest LASA shapes.
# Per-case hyperparameters come from configs/*.yaml; `params` here override them for every case.
# Each row says what it is (`variant`) and which paper row its paper columns show (`paper_row`,
# its own label by default; null: a learner the paper does not report, no paper value, no ratio).
# Rows: the paper's four as this harness reads the paper, then the labelled variants that run
# as the NEUM authors' public code does (docs/table1.md), then the extended rows.
name: table1
protocol: paper
seeds: [0]
cases: [BendedLine, DoubleBendedLine, JShape_2, Leaf_1, Leaf_2, Snake]
artefacts: [table1, reproductions, conventions]
rows:
  - {label: PA, method: neum-ds,
     variant: "this harness's reading of the paper: rho of eq. (57) with gamma = 10"}
  - {label: CLF-DM, method: clf-dm,
     variant: "this harness's reading: WSAQF (beta = 10) by L-BFGS-B from 5 starts in coordinates scaled by x_max; CLF-DM's own rho (rho0 = 1, kappa0 = 0.1)"}
  - {label: tau-SEDS, method: tau-seds,
     variant: "this harness's reading (no public code; docs/learners.md)"}
  - {label: CDSP, method: cdsp,
     variant: "this harness's reading (docs/learners.md)"}
  - label: PA (authors' rho)
    method: neum-ds
    paper_row: PA
    params: {rho: authors-lasa}
    variant: "as the authors' LASA script: the constant speed bound rho = 0.101 |grad V| (Snake; derived from the demo speeds, docs/neum.md) in place of eq. (57)"
  - label: CLF-DM (authors' port)
    method: clf-dm
    paper_row: CLF-DM
    params: {rho: authors-lasa, energy__solver: trust-constr, energy__scaling: none,
             energy__n_starts: 1, energy__init: uniform, energy__init_scale: 0.5, energy__bias: 0.0,
             energy__diag_floor: 1.0e-8, energy__chol_bound: null, energy__mu_bound: null,
             energy__l2: 2.0e-6, energy__max_iter: 500}
    variant: "as the authors' code: their WSAQF port (trust-constr, raw mm, P = LL^T with diag(L) >= 1e-8, L2 = 1e-6, one start from U(-0.5, 0.5), 500 iterations; beta = 10) and the authors' constant rho"
  - {label: lpv-ds, method: lpv-ds, paper_row: null,
     variant: "extended row, not in the paper (Figueroa & Billard 2018; docs/learners.md)"}
  - {label: sds-ef, method: sds-ef, paper_row: null,
     variant: "extended row, not in the paper (Rana et al. 2020; docs/learners.md)"}
  - {label: snds, method: snds, paper_row: null,
     variant: "extended row, not in the paper (Abyaneh et al. 2024; docs/learners.md)"}
  - {label: plyds, method: plyds, paper_row: null,
     variant: "extended row, not in the paper (Abyaneh & Lin 2023; docs/learners.md)"}
  - {label: bc, method: bc, paper_row: null,
     variant: "extended row, not in the paper: an unconstrained network, no stability guarantee"}
