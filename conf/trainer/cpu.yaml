# Lightning Trainer on the CPU (our 2-core machines)
accelerator: cpu
devices: 1
strategy: auto
num_nodes: 1
precision: 32-true
max_epochs: 10
log_every_n_steps: 10
progress_bar: true
resume: true
