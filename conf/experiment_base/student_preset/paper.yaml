# @package _global_
# The paper's recipe for both student experiments (pretraining and fine-tuning): its ×5
# augmentation only and a constant rate (Adam at model.lr).
data:
  hflip: 0.0
model:
  lr_schedule: constant
