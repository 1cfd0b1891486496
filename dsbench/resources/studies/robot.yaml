# The paper's Sec. VI in simulation (docs/robot.md): every learner closing the loop on the simulated
# iiwa at 5 ms, on the task-space assembly set and the joint-space scan set. Each (learner, case)
# is one score job (its fit, and the open-loop scores) and one closed-loop job per scenario
# (reproduction, new_starts, moved_goal, push; cylinder: a learner that takes the position
# constraint refitted with the paper's P = diag(1, 1, 0), r_thres = 0.1 m, eta = 0.1), which
# reuse the score job's fit. The first four rows are the comparison of docs/robot.md's results.
name: robot
protocol: paper
seeds: [0]
cases: robot
tasks: [score, robot]
artefacts: [robot]
rows:
  - {label: linear, method: linear}
  - {label: seds, method: seds}
  - {label: clf-dm, method: clf-dm}
  - {label: neum, method: neum, paper: true}
  - {label: bc, method: bc}
  - {label: cdsp, method: cdsp}
  - {label: fdm, method: fdm-ds}
  - {label: icnn, method: icnn-ds}
  - {label: lpv-ds, method: lpv-ds}
  - {label: nilc, method: nilc-ds}
  - {label: plyds, method: plyds}
  - {label: sds-ef, method: sds-ef}
  - {label: snds, method: snds}
  - {label: tau-seds, method: tau-seds}
