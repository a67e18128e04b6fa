# @package _global_
data:
  labels: [data/labels/quick_shifted/labels.csv]   # the twin's stand-in for real flights
  copies: 1
  frame_stride: 2        # of the quick teacher flights' recorded frames (every 3rd): every 6th frame
  batch_size: 16
model:
  arch: student_fast
trainer:
  precision: 32-true     # student_fast trains fastest in fp32 channels-last (bf16 gains nothing)
  max_epochs: 2          # the pipeline rehearses the sim labels too: 2 epochs ≈ 4 on the shifted alone
