# @package _global_
# Optuna (TPE) search over the student's optimiser and data settings; minimises the best
# validation loss that `nser.train` returns (its summary.json `objective`).
#   python -m nser.train experiment=student_pretrain_sim hparams_search=student_optuna
#   ... hydra.sweeper.n_trials=40 hydra.sweeper.n_jobs=2 hydra/launcher=joblib   # 2 at a time
# The study lives in <sweep dir>/optuna.db (sqlite): the same command again resumes it (n_trials
# more trials); trial N trains in <sweep dir>/trial_N. A value on the command line (e.g.
# data.batch_size=32) fixes that parameter; `key=choice(...)`/`interval(...)` replaces its range.
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

optuna_trial: null     # set per trial by the sweeper: names the trial's folder

hydra:
  mode: MULTIRUN       # no -m needed
  sweep:
    dir: outputs/sweeps/${experiment_name}/${hydra.sweeper.study_name}
    subdir: trial_${optuna_trial}
  sweeper:
    study_name: student_optuna
    storage: sqlite:///${nser.mkdir:${hydra.sweep.dir}}/optuna.db
    direction: minimize          # val/loss
    n_trials: 20                 # trials of this invocation (a resumed study adds as many)
    n_jobs: 1                    # trials launched at once (parallel only with hydra/launcher=joblib|submitit_*)
    max_failure_rate: 0.0
    custom_search_space: nser.training.tracking.optuna_trial_number
    sampler:
      seed: null                 # null: fresh random start-up trials, also when a study resumes (a fixed seed would repeat them)
      n_startup_trials: 5
    params:
      model.lr: tag(log, interval(1e-4, 3e-3))
      model.weight_decay: choice(0.0, 1e-5, 1e-4)
      data.batch_size: choice(16, 32, 64)
      data.copies: choice(1, 2, 4)
