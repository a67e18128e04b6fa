# Lightning Trainer on the CPU (our 2-core machines), built with hydra.utils.instantiate: every
# key is an argument of lightning.pytorch.Trainer, and any other one reaches it too
# (+trainer.FLAG=value). null: Lightning's own default. Not Trainer arguments: `resume` (nser's:
# continue from <run dir>/checkpoints/last.ckpt) and precision=auto (resolved before the Trainer).
# The callbacks come from the callbacks group, the loggers from the logger group.
_target_: lightning.pytorch.Trainer
accelerator: cpu
devices: 1
strategy: auto
num_nodes: 1
sync_batchnorm: false
precision: auto       # auto: bf16-mixed on CPUs with native bf16 (AMX/AVX512-BF16), else 32-true; 16-mixed on CUDA
max_epochs: 10
min_epochs: null
max_time: null              # e.g. "00:02:00:00" (DD:HH:MM:SS)
accumulate_grad_batches: 1
gradient_clip_val: null
check_val_every_n_epoch: 1
val_check_interval: null
limit_train_batches: null   # a fraction of the batches (0.25) or a count (10)
limit_val_batches: null
log_every_n_steps: 10
num_sanity_val_steps: 0
enable_progress_bar: true
deterministic: false
benchmark: null
fast_dev_run: false         # debug=fast_dev_run
overfit_batches: 0.0        # debug=overfit
profiler: null              # debug=profiler (simple | advanced | pytorch)
detect_anomaly: false
resume: true
