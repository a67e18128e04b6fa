# @package _global_
# Lightning's simple profiler over one epoch of a few batches: where the time of a step goes
# (data loading, forward, backward, optimiser), written to <run dir>/fit-profile.txt.
#   nser-train experiment=student_pretrain_sim preset=quick debug=profiler
#   ... trainer.profiler._target_=lightning.pytorch.profilers.AdvancedProfiler   (cProfile)
trainer:
  profiler:
    _target_: lightning.pytorch.profilers.SimpleProfiler
    dirpath: ${hydra:runtime.output_dir}
    filename: profile
  max_epochs: 1
  limit_train_batches: 20
  limit_val_batches: 5
  resume: false
hydra:
  run:
    dir: outputs/debug/${experiment_name}/profiler_${now:%Y-%m-%d_%H-%M-%S}
