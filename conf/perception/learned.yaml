# The paper's teacher front end: YOLO11n-seg → mask splitter → oriented box keypoints.
name: learned
yolo_weights: null          # .pt from `python -m nser.train experiment=yolo_sim` (summary.json: weights)
splitter_checkpoint: null   # .ckpt from `python -m nser.train experiment=splitter_sim` (best_checkpoint)
splitter_mode: null         # null = the checkpoint's (full | roi)
mask_source: yolo           # yolo | truth (the twin's car mask, no YOLO: a flight that measures the splitter alone)
imgsz: 320                  # YOLO inference size (as trained)
conf: 0.75                  # confidence gate
mask_refine:                # YOLO's mask boundary
  radius: 3                 # guided filter on the frame's colours (0: ultralytics' mask as it comes)
  eps: 1.0e-3
  checkpoint: null          # .ckpt from `python -m nser.train experiment=refiner_sim`: a learned
                            #   refiner redraws the mask instead of the filter (not the paper's)
device: cpu
runtime: torch              # torch | onnx (onnxruntime) | openvino: YOLO and the splitter; the CPU
                            #   runtimes export each network once to the cache (pip install -e ".[openvino]")
precision: fp32             # fp32 | bf16 (torch autocast / OpenVINO's hint: native-bf16 CPUs only)
window:                     # YOLO on a tracking window round the last detection (nser.perception.window)
  enabled: false
  imgsz: null               # the window's YOLO input (null: imgsz / 2); its side in frame pixels keeps
                            #   the full frame's scale: imgsz_window × max(H, W) / imgsz
  margin: 0.25              # room round the last box, a fraction of its long side, each side
  edge_px: 2                # a mask this close to an inner window side → full-frame search
footprint:                  # the car's size prior of a full-frame search with no last box (first frame,
                            #   after a loss, perceval's single frames): confidence weighed against each
                            #   instance's area on the ground, cast with the gimbal and the drone's height
  area_m2: null             # the car's seen area on the ground (m², the goal capture logs it); null: off
  sigma: 0.693              # log-ratio spread: ln 2 (nser.geometry.footprint.FOOTPRINT_SIGMA)
min_car_pixels: 60
