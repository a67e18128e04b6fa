# Lightning Trainer on the CPU (our 2-core machines)
accelerator: cpu
devices: 1
strategy: auto
num_nodes: 1
precision: auto       # auto: bf16-mixed on CPUs with native bf16 (AMX/AVX512-BF16), else 32-true; 16-mixed on CUDA
max_epochs: 10
log_every_n_steps: 10
progress_bar: true
resume: true
