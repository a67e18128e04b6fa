# @package _global_
data:
  batch_size: 16
  num_workers: 8
model:
  input_mode: full
  full_size: [360, 640]
trainer:                # GPU when present (same as trainer=auto)
  accelerator: auto
  devices: auto
  precision: 16-mixed
  max_epochs: 60
