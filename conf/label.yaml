# python -m nser.label label.source=DIR [perception=oracle|learned]: teacher labels for the student
defaults:
  - sim: twin
  - camera: anafi
  - drone: anafi
  - controller: teacher
  - perception: oracle
  - flight: default
  - _self_
  - preset: default
  - override hydra/job_logging: nser

label:
  source: null     # dataset root (with runs/) or run folder(s); e.g. data/twin/quick_teacher
  progress: true
goal:
  file: null       # goal keypoints JSON (real frames); null = capture from the twin's goal pose

hydra:
  run:
    dir: data/labels/${perception.name}_${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
