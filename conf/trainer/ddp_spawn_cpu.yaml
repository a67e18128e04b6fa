# DDP simulated on the CPU with 2 spawned processes (gloo): tests and smoke runs of the
# distributed code path without a GPU. Use data.num_workers=0 (spawned processes pickle the data
# module; worker processes on top of them only slow a 2-core machine down).
defaults:
  - cpu
  - _self_
accelerator: cpu
devices: 2
num_nodes: 1
strategy: ddp_spawn
sync_batchnorm: false
precision: 32-true
