# Accuracy on the demos against convergence away from them (issue 8): every learner, the PA and
# CLF-DM over their convergence-related hyperparameters (the speed bound rho of the correction),
# the other learners at their defaults (they have no such setting). Audit task only: one fit per
# job gives both SEA on the demos (the audit's demo_reproduction row) and the time to the goal
# from 45 starts (5x5 grid + 20 seeded draws) in the 2x box, Euler at dt and dt/2 (the
# step-halving check), 20 demo durations. `paper: true` marks the published setting (starred):
# eq. (57) with gamma = 10 for the PA, rho0 = 1, kappa0 = 0.1 of CLF-DM's own paper.
name: tradeoff
protocol: paper
seeds: [0]
cases: [BendedLine, DoubleBendedLine, JShape_2, Leaf_1, Leaf_2, Snake]
tasks: [audit]
task_params: {factors: [2.0], n_grid: 5, n_random: 20, horizon: 20.0, dt_divisors: [1, 2],
              n_ivp: 0, n_energy_starts: 4, n_energy_sample: 500, field_n: 0}
artefacts: [tradeoff]
rows:
  - {label: "PA gamma=1", method: neum-ds, params: {gamma: 1.0}}
  - {label: "PA gamma=3", method: neum-ds, params: {gamma: 3.0}}
  - {label: "PA gamma=10 (eq. 57)", method: neum-ds, params: {gamma: 10.0}, paper: true}
  - {label: "PA gamma=10, linear decay", method: neum-ds, params: {rho: linear, gamma: 10.0}}
  - {label: "PA v_bar=5 (eq. 59)", method: neum-ds, params: {rho: constant, v_bar: 5.0}}
  - {label: "CLF-DM rho0=0.3", method: clf-dm, params: {rho0: 0.3, kappa0: 0.1}}
  - {label: "CLF-DM rho0=1, kappa0=0.1 (its paper)", method: clf-dm, params: {rho0: 1.0, kappa0: 0.1}, paper: true}
  - {label: "CLF-DM kappa0=0.01", method: clf-dm, params: {rho0: 1.0, kappa0: 0.01}}
  - {label: tau-SEDS, method: tau-seds}
  - {label: CDSP, method: cdsp}
  - {label: SEDS, method: seds}
  - {label: FDM-DS, method: fdm-ds}
  - {label: ICNN-DS, method: icnn-ds}
  - {label: NILC-DS, method: nilc-ds}
  - {label: LPV-DS, method: lpv-ds}
  - {label: SDS-EF, method: sds-ef}
  - {label: SNDS, method: snds}
  - {label: PLYDS, method: plyds}
  - {label: BC (no guarantee), method: bc}
  - {label: linear DS, method: linear}
