# @package _global_
yolo:
  imgsz: 640             # frames at native scale: masks fine enough for a 2,000-pixel car
  train_tile: 320        # trained on 320×320 native-resolution tiles: the cost of imgsz=320
  tiles_per_frame: 1     #   one around the car a frame (mosaic mixes in the rest of the room)
  nbs: 16                # an optimiser step every batch (240 tiles: 15 steps an epoch, not 4)
  epochs: 30             # 36 epochs measured no better (docs/results.md)
