# @package _global_
defaults:
  - /experiment_base/student_preset/paper
  - _self_
data:
  batch_size: 64
  num_workers: 8
trainer:
  accelerator: auto
  devices: auto
  precision: 16-mixed
  max_epochs: 30
