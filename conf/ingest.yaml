# python -m nser.ingest ingest.source=VIDEO_OR_FOLDER [ingest.calibration=FILE]: outside frames → a run
#   written to data/<ingest.dataset>/runs/<name> (label.source=data/<dataset> labels them all)
defaults:
  - camera: anafi          # the project's resolution (camera.width × camera.height) and field of view
  - _self_
  - override hydra/job_logging: nser

ingest:
  source: null             # a video file (mp4, mov, avi, ...) or a folder of images
  name: null               # the run's folder name (null: the source's file or folder name)
  dataset: outside         # output root data/<dataset> (or hydra.run.dir=DIR)
  calibration: null        # calibration file (text 3x3 K [+ k1 k2 p1 p2 k3], YAML, JSON); null: assume hfov_deg
  calibration_size: null   # [W, H] the calibration was made at, where the file does not state it
  hfov_deg: ${camera.hfov_deg}   # without a calibration: the source's horizontal field of view
  fit: crop                # crop: cover the project's frame, cut the excess centrally | letterbox: fit inside, pad grey
  stride: 1                # keep every n-th source frame
  start: 0                 # first source frame kept
  max_frames: null         # at most this many frames (null: all)
  fps: null                # frame rate for frames.csv's t (null: the video's own; image folders: t = index)
  labels: null             # image folders: ground truth (YOLO txt folder, COCO .json, box .csv) → masks/, labels/ or boxes.csv
  labels_format: auto      # auto | yolo | coco | boxes
  yolo_weights: null       # masks/ predicted by this YOLO .pt (a start for nser.annotate; not ground truth)
  yolo_imgsz: 640
  image_format: jpg        # jpg | png
  jpeg_quality: 95
  gimbal_deg: ${camera.gimbal_deg}   # the camera's tilt below the horizon (nser.label's goal view)
  altitude: null           # flight altitude in m (null: nser.label uses the drone config's)
  split: train

hydra:
  run:
    dir: data/${ingest.dataset}
  job:
    chdir: false
