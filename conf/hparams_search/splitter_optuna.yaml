# @package _global_
# Optuna (TPE) search over the mask splitter; maximises its held-out part IoU (mean of front and
# back IoU on val frames, the `objective` in summary.json).
#   python -m nser.train experiment=splitter_sim hparams_search=splitter_optuna
#   ... hydra.sweeper.n_trials=40 hydra.sweeper.n_jobs=2 hydra/launcher=joblib
# The study lives in <sweep dir>/optuna.db (sqlite): the same command again resumes it; trial N
# trains in <sweep dir>/trial_N. Values on the command line fix parameters or replace ranges.
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

optuna_trial: null     # set per trial by the sweeper: names the trial's folder

hydra:
  mode: MULTIRUN
  sweep:
    dir: outputs/sweeps/${experiment_name}/${hydra.sweeper.study_name}
    subdir: trial_${optuna_trial}
  sweeper:
    study_name: splitter_optuna
    storage: sqlite:///${nser.mkdir:${hydra.sweep.dir}}/optuna.db
    direction: maximize          # held-out iou_parts
    n_trials: 20
    n_jobs: 1
    max_failure_rate: 0.0
    custom_search_space: nser.training.tracking.optuna_trial_number
    sampler:
      seed: null                 # null: fresh random start-up trials, also when a study resumes (a fixed seed would repeat them)
      n_startup_trials: 5
    params:
      model.lr: tag(log, interval(1e-4, 3e-3))
      model.dropout: interval(0.0, 0.3)
      data.batch_size: choice(4, 8, 16)
      model.schedule.warmup_epochs: choice(2, 5, 8)
