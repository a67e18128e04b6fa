# @package _global_
# Fine-tune a sim-pretrained student on real flights (or on the twin's honest stand-in for them)
defaults:
  - /experiment_base/student
  - _self_
experiment_name: student_finetune_real
data:
  labels: [data/real/labels/labels.csv]      # python -m nser.label on recorded real flights
  bounds: checkpoint       # the pretrained student's bounds (or real: paper Table 1, computed)
init_checkpoint: ???       # the best checkpoint of experiment=student_pretrain_sim (its summary.json)
model:
  lr: 3.0e-4
trainer:
  max_epochs: 20
real_data_hint: true       # a missing label table explains how to record or stand in for real data
