# @package _global_
# A small configuration of every job that runs on a 2-core CPU in minutes (tests, smoke runs).
generate:
  name: quick
  train_runs: 8
  val_runs: 2
  frames_per_run: 30
  teacher:
    runs_per_pose: 3
    val_runs_per_pose: 1
    record_every: 3    # the student takes every 6th frame (data.frame_stride=2): render only what is kept
    disturbance:       # DART on the train runs: the student then sees where its own errors lead
      std: [6, 3, 8]   #   (8 poses × 2 runs: 16/16 student landings vs 38–100 % without; README)
eval:
  runs_per_pose: 2
label:
  name: quick
render_heldout:     # the second renderer's held-out frames (when bpy is installed)
  frames: 12
  paths: 4
benchmark:
  trials: 3
  warmup: 1
  frames: 3
  # the paper's Table 4 rows, the bf16 pair of the report's speed-up and the fastest form of each
  # fast path on a 2-core CPU; `python -m nser.benchmark` times every one (conf/benchmark/latency.yaml)
  evaluators: [teacher_full, teacher_roi, teacher_oracle, student, student_fast,
               teacher_full_bf16, student_bf16,
               teacher_roi_window, teacher_roi_window_openvino_bf16, student_openvino_int8,
               student_fast_openvino]
  throughput:
    flights: 1
    timeout_s: 15
