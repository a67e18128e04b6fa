# @package _global_
# The paper's recipe for fine-tuning too: its ×5 augmentation only and a constant rate
data:
  hflip: 0.0
model:
  lr_schedule: constant
