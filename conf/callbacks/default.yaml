# Lightning callbacks of nser.train's Lightning experiments (splitter, student), each built with
# hydra.utils.instantiate from its `_target_`. Add one: +callbacks.NAME._target_=pkg.Class and
# +callbacks.NAME.ARG=value; drop one: ~callbacks.NAME. Left null, `monitor`/`mode` are the
# experiment's (val/loss min, val/iou_parts max) and a checkpoint's `dirpath` is
# <run dir>/checkpoints (best.ckpt for the summary, last.ckpt to resume).
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: null
  filename: best
  monitor: null
  mode: null
  save_last: true
  save_top_k: 1
lr_monitor:              # only with a logger (logger=none leaves it out)
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
progress_bar:            # left out with trainer.enable_progress_bar=false
  _target_: lightning.pytorch.callbacks.RichProgressBar
  leave: true            # one finished bar an epoch stays on the screen
