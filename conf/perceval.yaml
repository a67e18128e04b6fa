# python -m nser.perceval perceval.source=DIR [perceval.labels=PATH] perception.yolo_weights=best.pt
#   perception on any labelled frames: detection rate, box/mask IoU, keypoint error, worst frames
defaults:
  - perception: learned
  - _self_
  - preset: default        # the pipeline passes preset=... to every stage
  - override hydra/job_logging: nser

perceval:
  source: null          # run folder, dataset root (runs/) or a folder of images
  labels: null          # null: the run's own ground truth; else a YOLO txt folder, COCO .json or box .csv/.txt folder
  format: auto          # auto | run | yolo | coco | boxes
  coco_category: null   # COCO: the category name or id of the car (null: every category)
  front_points: null    # CSV image,x,y (pixels; annotate's points file): true parts where no parts/ exist
  max_frames: null      # evaluate at most this many frames, evenly spread (null: all)
  min_gt_pixels: 60     # at 640 px width: a smaller true car is ignored (not a target)
  keypoint_threshold_px: 10   # at 640 px width: keypoint_within_rate counts frames within it
  keypoint_order: perception  # perception (the splitter's parts) | heading: the predicted box
                              #   ordered as controller.keypoint_order=heading flies it, anchored
                              #   at the true front's heading (runs that recorded the drone's yaw)
  worst: 12             # frames on the worst-frame sheet
  progress: true

hydra:
  run:
    dir: outputs/perceval/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
