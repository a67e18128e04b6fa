# Twin rendering speed: frames/s per render quality, with RGB and with ground truth only.
mode: render
qualities: [low, high]
renderers: [tiny]      # add egl to compare pybullet's EGL plugin (needs Mesa EGL)
frames: 60
warmup: 5
