# @package _global_
# The student on teacher labels from twin flights (nser.generate controller=teacher → nser.label)
defaults:
  - /experiment_base/student
  - _self_
experiment_name: student_pretrain_sim
init_checkpoint: null      # start from this student checkpoint (fine-tuning: student_finetune_real)
