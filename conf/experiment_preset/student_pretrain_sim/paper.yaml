# @package _global_
data:
  labels: [data/labels/paper/labels.csv]
  hflip: 0.0             # the paper's augmentation only
  batch_size: 64
  num_workers: 8
model:
  lr_schedule: constant  # the paper's Adam at 1e-3
trainer:
  accelerator: auto
  devices: auto
  precision: 16-mixed
  max_epochs: 100
