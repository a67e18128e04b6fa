# @package _global_
# The mask splitter on the twin's part maps (and annotated real frames in the same run format)
task: splitter
experiment_name: splitter_sim
data:
  root: data/twin/${oc.select:generate.name,default}   # nser.generate's at this preset (train/val runs by meta split)
  extra_train: []             # more run folders / roots, e.g. annotated real runs
  batch_size: 8
  num_workers: 2
  augment: true
model:
  lr: 1.0e-3
  weight_decay: 0.0
  dropout: 0.1
  input_mode: roi             # roi (crop around the car mask, ≈ 10× cheaper) | full (the paper's)
  roi_size: 128
  roi_margin: 0.15
  roi_align: box              # box (frame axes) | principal (turned so the car lies lengthwise)
  context: none               # none (the paper's U-Net) | global (a whole-car code, a front-direction head and prior)
                              # | told (told the car's nose on screen from the yaw, gimbal and car heading)
  full_size: [180, 320]       # full mode: frames resized to [H, W] for training and inference
  schedule:                   # per-part BCE first, the constraints ramped in over warmup_epochs
    bce: 1.0
    partition: [0.0, 1.0]
    overlap: [0.0, 0.5]
    coverage: [0.0, 0.5]
    direction: 1.0            # 1 - cos of the predicted front direction (model.context=global only)
    warmup_epochs: 5
trainer:
  max_epochs: 15
monitor: val/iou_parts
eval:
  max_frames: 300
