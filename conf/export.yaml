# python -m nser.export ckpt=PATH: the student as ONNX (onnxruntime runs it; nser.benchmark times it)
defaults:
  - _self_
  - override hydra/job_logging: nser

ckpt: null                 # a student checkpoint (best.ckpt of experiment=student_pretrain_sim)
export:
  format: onnx
  output: null             # null: <checkpoint folder>/<checkpoint name>.onnx
  opset: 18
  check: true              # compare onnxruntime with torch on random inputs (max abs error)
  tolerance: 1.0e-4

hydra:
  run:
    dir: outputs/export/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
