# @package _global_
defaults:
  - /experiment_base/student_preset/quick
  - _self_
trainer:
  max_epochs: 2
