# python -m nser.evaluate: the 8-pose suite (metrics.json, Table 3 layout, plots)
#   ckpt=PATH (alone): a student checkpoint with the sim/camera of the run that trained it
#   fan-out: -m eval.poses=[up_left,up_right],[front_left,front_right],... (or eval.run_offset
#   parts of one pose), then python -m nser.merge merge.sweep=<sweep dir> → one metrics.json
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
  run_offset: 0      # index of the first run of each pose: parts of a suite as separate jobs
  from_checkpoint_run: true   # ckpt=...: take sim/camera from the checkpoint's own run config
ckpt: null           # a student checkpoint: selects controller=student (see the header)
goal:
  file: null
  heading_deg: null  # controller.keypoint_order=heading on a real drone: the compass heading of the
                     #   car's nose (deg, clockwise from north, as the drone's yaw reads it)

hydra:
  run:
    dir: outputs/evaluate/${nser.ifset:${ckpt},student,${controller.name}}_${perception.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/evaluate/${nser.ifset:${ckpt},student,${controller.name}}_${perception.name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:job.num}
  job:
    chdir: false
