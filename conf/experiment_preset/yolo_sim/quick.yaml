# @package _global_
data:
  root: data/twin/quick
yolo:
  epochs: 30
