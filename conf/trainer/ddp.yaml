# Distributed data parallel on GPUs, one process a GPU, on one or several nodes:
#   python -m nser.train experiment=student_pretrain_sim trainer=ddp                 # all GPUs here
#   ... trainer=ddp trainer.devices=4 trainer.num_nodes=2   # 2 nodes × 4 GPUs (e.g. under SLURM:
#       hydra/launcher=submitit_slurm hydra.launcher.nodes=2 hydra.launcher.tasks_per_node=4)
# Ranks > 0 re-run only this job (its own overrides, in its output folder), never the whole
# command line, so a Hydra multirun or sweep keeps one folder a job (nser/training/tracking.py).
# data.batch_size is per process: the effective batch is batch_size × devices × num_nodes.
defaults:
  - cpu
  - _self_
accelerator: gpu
devices: auto          # all visible GPUs of a node; or a count (4) or a list ([0, 1])
num_nodes: 1
strategy: ddp
sync_batchnorm: true   # batch-norm statistics over the global batch (both networks use BN)
precision: 16-mixed
