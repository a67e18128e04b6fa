# @package _global_
data:
  labels: [data/labels/quick_shifted/labels.csv]   # the twin's stand-in for real flights
  copies: 1
  frame_stride: 6        # the DART teacher flights of preset=quick hold ≈ 2× the frames
  batch_size: 16
model:
  arch: student_fast
trainer:
  precision: 32-true     # student_fast trains fastest in fp32 channels-last (bf16 gains nothing)
  max_epochs: 4
