# Twin rendering speed: frames/s per render quality, with RGB and with ground truth only.
mode: render
qualities: [low, high]
frames: 60
warmup: 5
