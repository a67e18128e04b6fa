# Paper Table 4: per-frame latency, frame in → PCMD out, over the same twin frames.
mode: latency
evaluators: [teacher_full, teacher_roi, teacher_oracle, student, student_fast, student_onnx, student_fast_onnx,
             teacher_full_bf16, teacher_roi_bf16, student_bf16, student_fast_bf16]   # *_bf16: bf16 autocast
devices: [cpu, cuda]     # cuda runs where torch sees a GPU (recorded as skipped otherwise)
trials: 30               # timed passes over the frames (the paper: 30 trials)
warmup: 3                # untimed passes first
frames: null             # null: the 8 start poses + the goal view (9 frames); or the first N
quality: low             # twin render quality of the frames
gimbal_deg: 45
isolate: true            # each evaluator in a fresh process (its own peak memory, no shared caches)
threads: null            # torch / onnxruntime threads (null: their defaults = all cores)
weights:                 # trained files (null: an untrained network of the same architecture,
  yolo: null             #   timing only; an untrained YOLO finds nothing, and its teacher
  yolo_imgsz: 640        #   then splits the true mask so the rest of the path still runs)
  splitter: null
  student: null
  student_fast: null
