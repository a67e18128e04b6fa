# @package _global_
# YOLO11n-seg on the twin's YOLO-seg export (python -m nser.generate writes <root>/dataset.yaml)
task: yolo
experiment_name: yolo_sim
data:
  root: data/twin/${oc.select:generate.name,default}   # nser.generate's at this preset
  extra_runs: []         # more run folders to train on (e.g. teacher flights: the views met in flight)
  extra_stride: 16       # every n-th frame of their train runs
yolo:
  weights: null          # null: build from yolo11n-seg.yaml (offline); or a .pt file to start from
  imgsz: 320             # the size whole frames are seen at (inference, held-out IoU; training without tiles)
  train_tile: null       # int: train on native-resolution tiles of this side instead (yolo_tiles.py)
  tiles_per_frame: 2     #   tiles of each train frame: one around the car, the rest anywhere
  cut_tiles: 0.0         #   share of the around-car tiles a tile side cuts the car in (the car
                         #   cut by the frame's edge, met in flight while turning)
  epochs: 40
  batch: 16
  nbs: 64                # nominal batch (gradients accumulate up to it; ultralytics' 64)
  device: cpu            # cpu | 0 | 0,1 (ultralytics device string)
  workers: 2
  mosaic: 1.0
  close_mosaic: 5
  amp: true              # used on CUDA only
  patience: 50
  lr0: 0.01
  warmup_epochs: 1.0
  resume: true
  eval:
    max_frames: 300      # held-out (val) frames for the car-mask IoU
    conf: 0.75
    mask_refine: {radius: 3, eps: 1.0e-3}   # guided filter on the frame's colours; radius 0: off
