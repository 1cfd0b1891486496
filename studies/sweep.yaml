# Every available learner on every LASA shape and synthetic set (methods: all learners).
name: sweep
protocol: paper
seeds: [0]
cases: all
artefacts: [summary, ranking]
rows: all-learners
