# python -m nser.evaluate: the 8-pose suite (metrics.json, Table 3 layout, plots)
defaults:
  - sim: twin
  - camera: anafi
  - drone: anafi
  - backend: twin
  - controller: teacher
  - perception: oracle
  - flight: default
  - _self_
  - preset: default
  - override hydra/job_logging: nser

eval:
  runs_per_pose: 10
  poses: [up_left, up_right, front_left, front_right, left, right, down_left, down_right]
  seed: 0
  workers: 2
  video: false
  progress: true
ckpt: null           # controller=student: the student checkpoint
goal:
  file: null

hydra:
  run:
    dir: outputs/evaluate/${controller.name}_${perception.name}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
