# @package _global_
# One train and one val batch, no checkpoints, no loggers: does the experiment run end to end?
#   nser-train experiment=student_pretrain_sim debug=fast_dev_run
trainer:
  fast_dev_run: true
  resume: false
hydra:
  run:
    dir: outputs/debug/${experiment_name}/fast_dev_run_${now:%Y-%m-%d_%H-%M-%S}
