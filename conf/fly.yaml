# python -m nser.fly: one closed-loop flight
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

fly:
  pose: up_left      # one of the 8 start poses (conf/sim/twin.yaml) or goal
  seed: 0            # jitter of the start pose
  video: false       # write an annotated flight.mp4
  capture_only: false  # only capture the goal features (goal.json, goal.png in the twin); no flight
ckpt: null           # controller=student: the student checkpoint
goal:
  file: null         # goal keypoints JSON; null = capture from the twin's goal pose
  heading_deg: null  # controller.keypoint_order=heading on a real drone: the compass heading of the
                     #   car's nose (deg, clockwise from north, as the drone's yaw reads it)

hydra:
  run:
    dir: outputs/fly/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
