# Whatever accelerator is present (CUDA GPU when there is one), mixed precision on GPUs
defaults:
  - cpu
  - _self_
accelerator: auto
devices: auto
precision: auto       # 16-mixed on CUDA; on a CPU as trainer=cpu
