# The paper's teacher front end: YOLO11n-seg → mask splitter → oriented box keypoints.
name: learned
yolo_weights: null          # .pt from `python -m nser.train experiment=yolo_sim` (summary.json: weights)
splitter_checkpoint: null   # .ckpt from `python -m nser.train experiment=splitter_sim` (best_checkpoint)
splitter_mode: null         # null = the checkpoint's (full | roi)
imgsz: 320                  # YOLO inference size (as trained)
conf: 0.75                  # confidence gate
mask_refine: {radius: 3, eps: 1.0e-3}   # YOLO mask boundary: guided filter (radius 0: ultralytics' mask)
device: cpu
min_car_pixels: 60
