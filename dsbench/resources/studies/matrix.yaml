# The full benchmark matrix: every learner on every LASA shape and synthetic set, scored in-sample
# (paper protocol, 5 seeds) and held out (every leave-one-demo-out fold, fold K under seed K - 1),
# and the full-size off-demo and stability audit (7 x 7 grid + 30 draws per box, horizon 20 demo
# durations) of seed 0 in-sample. The score jobs are the ranking study's (same jobs, same cache
# entries: `make ranking` after `make matrix` is served from the cache) and so are its ranking
# artefacts; the stages run one after another and their times go to tables/matrix_stages.csv
# (docs/performance.md, "The full matrix").
name: matrix
protocols: [paper, lodo]
seeds: [0, 1, 2, 3, 4]
fold_seeds: first
cases: [lasa, synthetic]
rows: all-learners
tasks: [score, audit]
audit_on: {protocol: paper, seeds: [0]}
# the audit's demo-reproduction row repeats the seed-0 score job's SEA and DTWD on the same fit
# (up to 43 % of an audit's time, docs/performance.md); everything else at the audit's defaults
task_params: {demo_reproduction: false}
by_stage: true
artefacts: [rank_tests, intervals, offdemo, stage_times]
