# @package _global_
# The paper's scale (for a GPU machine): 14693 train + 1123 val twin frames.
generate:
  name: paper
  train_runs: 200
  val_runs: 16
  frames_per_run: 74
  record_every: 2
  teacher:
    runs_per_pose: 30          # the paper: 30 runs a pose, 240 runs (74,307 frames)
    val_runs_per_pose: 3
eval:
  runs_per_pose: 100     # the paper: 100 runs per start pose (800 flights)
label:
  name: paper
benchmark:
  trials: 30
  devices: [cpu, cuda]
