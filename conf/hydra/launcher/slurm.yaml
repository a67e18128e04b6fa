# A SLURM cluster through Hydra's submitit launcher: every job of a multirun / sweep becomes a
# SLURM job (an array), its output in the same sweep folder as locally:
#   python -m nser.train -m experiment=student_pretrain_sim model.lr=1e-3,3e-4 \
#     hydra/launcher=slurm hydra.launcher.partition=gpu
#   multi-GPU DDP per job: trainer=ddp trainer.devices=4 hydra.launcher.gpus_per_node=4 \
#     hydra.launcher.tasks_per_node=4 (Lightning takes the ranks from SLURM: one task a GPU)
#   multi-node: add trainer.num_nodes=2 hydra.launcher.nodes=2
# The built-in `hydra/launcher=submitit_slurm` (all keys null) works too; `submitit_local` runs
# the same way on this machine (a dry run of the SLURM path).
defaults:
  - submitit_slurm
partition: null          # the cluster's GPU partition (see `sinfo`); null: the cluster default
account: null            # billing account, where the cluster needs one
qos: null
timeout_min: 240         # wall-clock limit of one job (minutes)
nodes: 1                 # = trainer.num_nodes
tasks_per_node: 1        # = trainer.devices with trainer=ddp (one task a GPU), else 1
gpus_per_node: 1         # = trainer.devices (0 for CPU-only jobs such as nser.evaluate)
cpus_per_task: 8         # data.num_workers + 1 (or eval.workers for evaluation jobs)
mem_gb: 32
constraint: null         # e.g. a GPU type, as the cluster names it
signal_delay_s: 120      # SIGUSR1 this long before the limit
max_num_timeout: 0       # requeues after a timeout; a requeued training resumes from checkpoints/last.ckpt
array_parallelism: 32    # jobs of one array running at once
setup: []                # shell lines before each job, e.g. ["source ~/venvs/nser/bin/activate"]
additional_parameters: {}  # any other sbatch option, e.g. {mail-type: END}
