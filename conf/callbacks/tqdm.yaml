# As callbacks=default with Lightning's plain tqdm bar (terminals without rich, logs in files)
defaults:
  - default
  - _self_
progress_bar:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 1
  leave: true
