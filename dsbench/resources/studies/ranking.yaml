# Rankings you can trust: every learner on every case, scored in-sample (paper protocol, 5 seeds)
# and held out (every leave-one-demo-out fold of each case, one seed per fold: fold K under seed
# K - 1). Per metric and setting: Friedman / Nemenyi ranking tables and CD diagrams, the two
# settings side by side, and bootstrap intervals per (learner, case). docs/ranking.md.
name: ranking
protocols: [paper, lodo]
seeds: [0, 1, 2, 3, 4]
fold_seeds: first
cases: [lasa, synthetic]  # the 35 cases of the sweep; the robot sets have docs/robot.md
rows: all-learners
artefacts: [rank_tests, intervals, stage_times]
