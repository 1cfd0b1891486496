# The full matrix's audit stage alone: the full-size off-demo and stability audit (7 x 7 grid +
# 30 draws per box, horizon 20 demo durations, no demo-reproduction row) of every learner's
# seed-0 in-sample fit on every LASA shape and synthetic set; study matrix's audit jobs, job for
# job (same cache entries), for running that stage on its own (another machine, a cluster) while
# the score stages come from the ranking's archive. Each job fits its own model (in the matrix
# the score stage's fit is reused); its rows say so (fit_source) and count the fit apart
# (fit_time). Tables: tables/matrix_audit_offdemo*.csv and _stages.csv (docs/performance.md).
name: matrix_audit
protocols: [paper]
seeds: [0]
cases: [lasa, synthetic]
rows: all-learners
tasks: [audit]
task_params: {demo_reproduction: false}
by_stage: true
artefacts: [offdemo, stage_times]
