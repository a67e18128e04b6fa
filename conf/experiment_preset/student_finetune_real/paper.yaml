# @package _global_
defaults:
  - /experiment_base/student_preset/paper
