# @package _global_
trainer:
  max_epochs: 8
model:
  schedule:
    warmup_epochs: 3
