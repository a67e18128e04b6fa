# python -m nser.export ckpt=PATH: the student as ONNX (onnxruntime runs it; nser.benchmark times it)
defaults:
  - sim: twin              # the twin renders the int8 calibration frames
  - camera: anafi
  - drone: anafi
  - _self_
  - override hydra/job_logging: nser

ckpt: null                 # a student checkpoint (best.ckpt of experiment=student_pretrain_sim)
export:
  format: onnx
  output: null             # null: <checkpoint folder>/<checkpoint name>.onnx
  opset: 18
  check: true              # compare onnxruntime with torch on random inputs (max abs error)
  tolerance: 1.0e-4         # fp32: max |onnxruntime − torch| of the network's outputs
  precision: fp32           # fp32 | int8 (static quantisation, QDQ, calibrated on twin frames)
  calibration_frames: 64    # int8: twin frames at jittered start poses (nser.app.perf.calibration_frames)
  calibration_quality: low  # their render quality
  gimbal_deg: 45
  int8_tolerance: 0.05      # int8: max |int8 − torch| of the outputs (tanh units) on twin frames

hydra:
  run:
    dir: outputs/export/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
