# python -m nser.generate: perception flights in the twin → runs with ground truth + YOLO-seg export
#   controller=teacher: teacher flights from the 8 start poses instead (frames + the teacher's
#   commands, for the student); written to data/twin/<name>_teacher
defaults:
  - sim: twin
  - camera: anafi
  - drone: anafi
  - controller: null
  - perception: oracle
  - flight: default
  - _self_
  - preset: default        # after _self_: a preset overrides this file; the command line overrides both
  - override hydra/job_logging: nser

generate:
  name: default            # output folder data/twin/<name> (resumable); or hydra.run.dir=DIR
  seed: 0
  train_runs: 12
  val_runs: 3
  frames_per_run: 40
  record_every: 2          # control steps (1/15 s) between saved frames
  gimbals: [30, 45, 60, 75, 90]   # train runs cycle through these; val runs use val_gimbal
  val_gimbal: 45
  qualities: [low, high]
  trajectory: mixed        # random | orbit | mixed (orbit or random) | envelope (orbit, random or an approach from a flight start pose to the goal)
  randomize_carpet: false  # domain randomisation of the carpet per run
  distractors: 0
  image_format: jpg        # jpg | png
  jpeg_quality: 95
  table_format: csv        # csv | parquet
  workers: 2
  progress: true
  teacher:                 # used with controller=teacher
    runs_per_pose: 6
    val_runs_per_pose: 1
    poses: [up_left, up_right, front_left, front_right, left, right, down_left, down_right]
    gimbals: [45, 45, 45, 30, 60, 45]   # mostly the flight angle, others for diversity
    qualities: [low, high]
    record_every: 1        # record every n-th processed frame (the flights are the same; colour is rendered for those only)
    disturbance:           # DART: train runs fly the teacher's command + noise, frames keep its
      std: [0, 0, 0]       #   clean label (PCMD % per axis roll, pitch, yaw; 0 = off)
      hold_steps: 5        #   a new draw every n control steps (0.33 s): the drone really drifts
    dagger:                # DAgger: a student flies, mixed with the teacher; frames keep the teacher's label
      student: null        #   student checkpoint (.ckpt) that flies; null = teacher flights
      beta: 0.3            #   probability that a block is flown by the teacher
      hold_steps: 5        #   control steps a block lasts

hydra:
  run:
    dir: data/twin/${generate.name}${nser.suffix:${oc.select:controller.name,''}}
  job:
    chdir: false
