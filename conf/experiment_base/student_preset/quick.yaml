# @package _global_
# What both student experiments take at preset=quick (a 2-core CPU); each experiment's own
# conf/experiment_preset/<experiment>/quick.yaml adds its labels and epochs.
data:
  copies: 1
  frame_stride: 2        # of the quick teacher flights' recorded frames (every 3rd): every 6th frame
  batch_size: 16
model:
  arch: student_fast
trainer:
  precision: 32-true     # student_fast trains fastest in fp32 channels-last (bf16 gains nothing)
