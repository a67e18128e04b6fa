# python -m nser.train experiment=<yolo_sim|splitter_sim|refiner_sim|student_pretrain_sim|student_finetune_real>
#   logger=csv|tensorboard|wandb|[csv,wandb]|none   trainer=cpu|auto|ddp|ddp_spawn_cpu
#   callbacks=default|tqdm   debug=fast_dev_run|overfit|profiler   (docs/cli.md)
#   hparams_search=student_optuna|splitter_optuna   -m (grid multirun) hydra/launcher=local_parallel|slurm
defaults:
  - trainer: cpu
  - callbacks: default
  - logger: csv
  - experiment: ???
  - _self_
  - preset: default
  - optional experiment_preset@_global_: ${experiment}/${preset}
  - hparams_search: null     # student_optuna | splitter_optuna (conf/hparams_search)
  - debug: null              # fast_dev_run | overfit | profiler (conf/debug)
  - override hydra/job_logging: nser

seed: 0

hydra:
  run:
    dir: outputs/train/${experiment_name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/${experiment_name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:job.num}
  job:
    chdir: false
