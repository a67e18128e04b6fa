# @package _global_
data:
  batch_size: 32
  num_workers: 8
trainer:                # GPU when present (same as trainer=auto)
  accelerator: auto
  devices: auto
  max_epochs: 60
