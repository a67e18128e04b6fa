# @package _global_
yolo:
  imgsz: 640
  epochs: 100
  batch: 32
  device: "0"
  workers: 8
