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
  name: default    # output data/labels/<name> (where the student experiments look)
  source: data/twin/${label.name}_teacher   # dataset root (with runs/) or run folder(s)
  progress: true
goal:
  file: null       # goal keypoints JSON (real frames); null = capture from the twin's goal pose
  heading_deg: null  # controller.keypoint_order=heading on a real drone: the compass heading of the
                     #   car's nose (deg, clockwise from north, as the drone's yaw reads it)

hydra:
  run:
    dir: data/labels/${label.name}
  job:
    chdir: false
