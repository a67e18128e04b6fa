# The closed loop (docs/design.md): rates and the paper's termination rules.
gimbal_deg: 45
frame_period_s: 0.06666666666666667   # 30 fps stream processed every other frame
command_duration_s: 0.15               # each command lasts 0.15 s
wall_timeout_s: 900                    # a twin flight ends (status error) after this wall-clock time: a last resort
# The twin's monitor measures each flight's image error (metrics, termination) against:
#   controller (the controller's goal features) | truth (the oracle's goal features: arrival, whatever
#   front/back order the learned perception gives the keypoints)
monitor_goal: controller
# Command latency in the twin's simulated time (the previous command acts meanwhile; docs/dynamics.md):
#   none | measured (the controller's wall-clock time each frame; not reproducible to the byte)
#   | fixed (ms, or ms_range: [lo, hi] drawn once per run from the run's seed)
latency:
  mode: none
  ms: 0
  ms_range: null
termination:
  timeout_s: 75
  window: 5              # last 5 processed frames
  soft_px: 80            # at 640 px width (scaled with the image width)
  hard_px: 40
  hold_s: 3
  student_cmd_abs: 1
  lost_timeout_s: 10
