# @package _global_
data:
  root: data/twin/quick
trainer:
  max_epochs: 8
model:
  schedule:
    warmup_epochs: 3
