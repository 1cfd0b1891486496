# Every available learner on every LASA shape and synthetic set: scores on the demos, and the
# off-demo audit (starts in 1x/2x/3x boxes; reached / stalled / diverged shares, time to the goal).
# Ranked over the 35 cases by Friedman / Nemenyi tests with CD diagrams, with 95 % bootstrap
# intervals over the demos per (learner, case): one seed, in-sample (the ranking study has five
# seeds and the held-out folds).
name: sweep
protocol: paper
seeds: [0]
cases: [lasa, synthetic]  # the 35 cases of the committed sweep; the robot sets have docs/robot.md
tasks: [score, audit]
# the audit's size; no demo-reproduction row: it repeats the score job's SEA and DTWD on the same
# fit and no sweep artefact reads it (up to a quarter of an audit's time, docs/performance.md)
task_params: {n_grid: 5, n_random: 10, horizon: 10.0, demo_reproduction: false}
artefacts: [summary, ranking, offdemo, rank_tests, intervals, conventions]
rows: all-learners
