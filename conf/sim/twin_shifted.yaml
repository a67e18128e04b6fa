# A stand-in for the real domain (NOT real data): the same room with another carpet, warmer and
# dimmer lighting, sensor noise, blur, a colour cast and barrel lens distortion. Used to exercise
# and measure fine-tuning (experiment=student_finetune_real) where no real flights exist.
defaults:
  - twin
  - _self_
name: twin_shifted
carpet:
  style: shag
  seed: 7
qualities:
  low:
    lighting: {shadow: 0, ambient: 0.55, diffuse: 0.3, specular: 0.0, direction: [-0.4, 0.5, 1.0], position: [-0.8, 0.6, 2.6], tint: [1.08, 0.97, 0.85]}
  high:
    lighting: {shadow: 1, ambient: 0.4, diffuse: 0.55, specular: 0.1, direction: [-0.4, 0.5, 1.0], position: [-0.8, 0.6, 2.6], tint: [1.08, 0.97, 0.85]}
appearance:
  noise_std: 6.0
  blur_sigma: 0.8
  color_cast: [1.05, 1.0, 0.9]
  distortion_k1: -0.06
