# @package _global_
# A DAgger round of the student (docs/student.md): the student of a previous round, trained
# further on its teacher labels plus the teacher's labels of flights the student flew
# (python -m nser.generate controller=teacher generate.teacher.dagger.student=<its ckpt> → nser.label)
defaults:
  - /experiment_base/student
  - _self_
experiment_name: student_dagger
data:
  labels: ???              # [<the teacher flights' labels.csv>, <the DAgger flights' labels.csv>]
  bounds: checkpoint       # the previous round's bounds (its outputs keep their meaning)
init_checkpoint: ???       # the previous round's best checkpoint (its summary.json)
model:
  lr: 3.0e-4
trainer:
  max_epochs: 10
