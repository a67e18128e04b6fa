# @package _global_
defaults:
  - /experiment_base/student_preset/quick
  - _self_
data:
  labels: [data/labels/quick_shifted/labels.csv]   # the twin's stand-in for real flights
trainer:
  max_epochs: 2          # the pipeline rehearses the sim labels too: 2 epochs ≈ 4 on the shifted alone
