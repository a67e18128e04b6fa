# @package _global_
data:
  labels: [data/labels/paper/labels.csv]
  batch_size: 64
  num_workers: 8
trainer:
  accelerator: auto
  devices: auto
  precision: 16-mixed
  max_epochs: 100
