# Paper Table 4: per-frame latency, frame in → PCMD out, over the same twin frames.
mode: latency
# evaluators: <base>[_window|_winograd][_onnx|_openvino][_bf16|_int8] (nser.app.perf.SPECS): _window = YOLO on
# the tracking window; _winograd = a student in torch fp32, its 3×3 convolutions by Winograd F(4×4, 3×3);
# _onnx = onnxruntime, _openvino = OpenVINO (the `openvino` extra); _bf16 = torch autocast or OpenVINO's bf16
# hint; _int8 = the student statically quantised, calibrated on twin frames
evaluators: [teacher_full, teacher_roi, teacher_oracle, student, student_fast, student_onnx, student_fast_onnx,
             student_winograd,
             teacher_full_bf16, teacher_roi_bf16, student_bf16, student_fast_bf16,
             teacher_full_openvino, teacher_full_openvino_bf16,
             teacher_roi_onnx, teacher_roi_openvino, teacher_roi_openvino_bf16,
             teacher_roi_window, teacher_roi_window_bf16, teacher_roi_window_onnx,
             teacher_roi_window_openvino, teacher_roi_window_openvino_bf16,
             student_onnx_int8, student_openvino, student_openvino_bf16, student_openvino_int8,
             student_fast_onnx_int8, student_fast_openvino, student_fast_openvino_bf16, student_fast_openvino_int8]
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
  window_imgsz: null     # *_window: YOLO's input on the tracking window (null: yolo_imgsz / 2)
  splitter: null
  student: null
  student_fast: null
calibration_frames: 64   # *_int8: twin frames at jittered start poses that calibrate the quantisation
# Closed-loop evaluation throughput (after the latency rows): twin flights per wall-clock minute and simulated
# seconds per wall second, each controller in its own process. Untrained networks where no file is given:
# the cost per frame is the same, but such flights do not converge (they end at timeout_s or lost).
throughput:
  controllers: [oracle, learned, student]   # [] (or flights: 0) skips the section
  flights: 3               # the start poses in turn
  timeout_s: 30            # simulated seconds at most per flight (flight.termination.timeout_s)
  threads: null            # torch threads in the flights (null: all cores)
  perception: null         # on top of conf/perception/learned.yaml, e.g. {runtime: openvino, window: {enabled: true}}
  student: null            # on top of conf/controller/student.yaml, e.g. {runtime: openvino, precision: bf16}
  weights:
    yolo: ${benchmark.weights.yolo}
    splitter: ${benchmark.weights.splitter}
    student: ${benchmark.weights.student}
