# @package _global_
# The mask refiner (not the paper's): a small U-Net that redraws a segmenter's car mask on the
# frame's pixels, trained on the twin's true masks degraded the way YOLO-seg draws them
# (nser.data.refiner_data). Use it with perception.mask_refine.checkpoint=<best_checkpoint>.
task: refiner
experiment_name: refiner_sim
data:
  root: data/twin/${oc.select:generate.name,default}   # nser.generate's at this preset (train/val runs by meta split)
  extra_train: []             # more run folders / roots with car masks and part maps
  batch_size: 16
  num_workers: 2
  augment: true
model:
  lr: 1.0e-3
  weight_decay: 0.0
  roi_size: 96                # the square crop round the segmenter's mask, resized to this side
  roi_margin: 0.15
  degrade:                    # how the true mask is made to look like a segmenter's (frame pixels)
    stride: 4.0               # coarse grid cell (YOLO's prototypes: 4 at imgsz 640 on 640-wide frames), ×/÷ 1.5
    close_px: 8               # floor between the wheels bridged: a close of radius ≤ 8 ...
    p_close: 0.8              # ... on this share of the samples
    open_px: 2                # thin parts lost: an open of radius ≤ 2 ...
    p_open: 0.3
    shadow_px: 6              # the darkest floor within ≤ 6 px of the car taken in (its shadow) ...
    p_shadow: 0.5
    grow_px: 2.5              # the outline grown or shrunk by up to this much
    shift_px: 1.5             # the grid's offset
    sharpness: [6.0, 16.0]    # slope of the final sigmoid
trainer:
  max_epochs: 30
monitor: val/iou
eval:
  max_frames: 300
