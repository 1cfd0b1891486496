# Per-case hyperparameters of the baseline learners (format: dsbench/api/configs.py).
# Evidence for every value: docs/learners.md (commands and numbers).

seds:
  default: {n_components: 5, objective: mse, solver: trust-constr, max_iter: 300, margin: 1.0e-3}
  Joint7D: {n_components: 3}
  IiwaScan7D: {n_components: 3}
  _why: >-
    SEDS's own defaults (Khansari-Zadeh's library: MSE objective) with K = 5 Gaussians; trust-constr
    as the NEUM paper ran its baselines; 300 iterations keep a LASA fit at 2-5 s on one core.
    Joint7D and IiwaScan7D: K = 3 (7-D, ~1,150 points; more components add ~50 parameters each).

cdsp:
  default: {n_components: 5, objective: mse, solver: trust-constr, max_iter: 300, margin: 0.001}
  Joint7D: {n_components: 3}
  IiwaScan7D: {n_components: 3}
  _why: >-
    Same core and settings as seds plus the learned metric M. A larger contraction margin was tried
    on Leaf_2 and rejected: by inner leave-one-demo-out folds of demos 2..7 (the record below,
    docs/selection.md; the first trial, by in-sample SEA, gave the same order), so the small margin
    of the default stays for every case.
  _selected:
    margin:
      runs:
      - criterion: inner-lodo-sea
        protocol: paper
        candidates: [0.001, 0.3, 1.0]
        seeds: [0]
        command: >-
          python -m dsbench select cdsp --param margin=1e-3,0.3,1.0 --cases Leaf_2 --criterion inner-lodo-sea
          -j 1 --write --out results/select-cdsp-margin.csv
        commit: afdbd5d48c2e+dirty
        date: '2026-12-15'
      cases:
        Leaf_2: {chosen: 0.001, scores: [639.583, 752.256, 886.297], demos: [1, 2, 3, 4, 5, 6], run: 0}

tau-seds:
  default:
    n_components: 5
    objective: mse
    solver: trust-constr
    max_iter: 300
    energy: wsaqf
    energy__beta: 10.0
    energy__l2: 0.001
  Leaf_1: {energy__l2: 0.01}
  Leaf_2: {energy__l2: 0.01}
  BendedLine: {energy__l2: 0.01}
  DoubleBendedLine: {energy__l2: 0.01}
  _why: >-
    Candidate: WSAQF with beta = 10 (the NEUM paper's CLF-DM setting) plus weight decay l2 on its
    parameters. Without l2 the fair (cosine-only) objective lets the asymmetric terms grow to their
    bounds: L falls by ~3 orders of magnitude in the first 10 % of each demo, the transformed demos
    collapse onto the origin and SEDS cannot fit them (Leaf_2 SEA 1,430, JShape_2 422). l2 per case
    from {1e-4, 1e-3, 1e-2} by the mean SEA over the inner leave-one-demo-out folds of demos 2..7
    (fit on five, score the sixth; never the in-sample SEA that Table I reports): the record below,
    docs/selection.md. Cases without a record take the default 1e-3 unselected.
  _selected:
    energy__l2:
      runs:
      - criterion: inner-lodo-sea
        protocol: paper
        candidates: [0.0001, 0.001, 0.01]
        seeds: [0]
        command: >-
          python -m dsbench select tau-seds --param energy__l2=1e-4,1e-3,1e-2 --cases Snake,Leaf_1,JShape_2,Leaf_2,BendedLine,DoubleBendedLine
          --criterion inner-lodo-sea -j 1 --write --out results/select-tau-seds-l2.csv
        commit: afdbd5d48c2e
        date: '2026-12-15'
      cases:
        Snake: {chosen: 0.001, scores: [611.454, 572.281, 583.598], demos: [1, 2, 3, 4, 5, 6], run: 0}
        Leaf_1: {chosen: 0.01, scores: [3734.68, 1557.4, 1063.83], demos: [1, 2, 3, 4, 5, 6], run: 0}
        JShape_2: {chosen: 0.001, scores: [525.602, 227.723, 276.624], demos: [1, 2, 3, 4, 5, 6], run: 0}
        Leaf_2: {chosen: 0.01, scores: [739.108, 531.012, 519.766], demos: [1, 2, 3, 4, 5, 6], run: 0}
        BendedLine: {chosen: 0.01, scores: [null, 5519.79, 1160.21], demos: [1, 2, 3, 4, 5, 6], run: 0}
        DoubleBendedLine: {chosen: 0.01, scores: [1325.95, 695.404, 476.083], demos: [1, 2, 3, 4, 5, 6],
          run: 0}

clf-dm:
  default: {original: gpr, energy: wsaqf, energy__beta: 10.0, energy__objective: fair, rho0: 1.0,
            kappa0: 0.1, n_components: 5}
  Joint7D: {rho0: 0.3, kappa0: 10.0}
  IiwaScan7D: {rho0: 0.3, kappa0: 10.0, gpr_max_points: 500}
  _why: >-
    The NEUM paper's Table I setting: the PA's GPR original DS (noise 0.5 x RMS velocity, every
    DS point) stabilised by WSAQF learned with beta = 10 (Sec. V), CLF-DM's own rho with
    rho0 = 1, kappa0 = 0.1 (mm units). Joint7D is in radians with |x| <= 2: kappa0 = 10 saturates
    rho at ~0.3 rad as 0.1 mm^-2 does at ~3 mm, and rho0 = 0.3 rad/s keeps starts far from the
    demos (where the GPR vanishes) converging within the horizon. IiwaScan7D (radians, |x| <= 1.8) takes
    Joint7D's values, its GPR on a seeded subsample of 500 DS points (as neum, docs/robot.md).
