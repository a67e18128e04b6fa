# @package _global_
data:
  labels: [data/labels/quick_shifted/labels.csv]   # the twin's stand-in for real flights
  copies: 1
  frame_stride: 3
  batch_size: 16
model:
  arch: student_fast
trainer:
  max_epochs: 4
