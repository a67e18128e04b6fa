# python -m nser.dagger dagger.student=CKPT dagger.labels=[LABELS.csv]: DAgger rounds of the student
#   each round: the student flies, mixed with the teacher (nser.generate, its frames keep the
#   teacher's command) → nser.label → nser.train experiment=student_dagger on every table so far.
#   Any other override given here (preset=quick, ++camera.width=320, ...) goes to those jobs.
defaults:
  - _self_
  - preset: default
  - override hydra/job_logging: nser

dagger:
  student: ???            # the round-0 student (.ckpt): the best_checkpoint of experiment=student_pretrain_sim
  labels: ???             # [labels.csv, ...] it was trained on: rehearsed in every round
  goal_file: null         # goal keypoints JSON for labelling (null: captured from the twin's goal pose)
  sim: null               # the sim config the flights fly in and their labels use (e.g. twin_random,
                          #   each flight a new scene); null: generate's and label's default twin
  rounds: 1
  runs_per_pose: 4        # DAgger flights a start pose and round (the last val_runs_per_pose: val split)
  val_runs_per_pose: 1
  gimbals: [45]           # the gimbal angles the DAgger flights fly at: the student's (flight.gimbal_deg)
  beta: 0.3               # probability that a block of hold_steps control steps is flown by the teacher
  hold_steps: 5
  seed: 1                 # start jitter of round r's flights: generate.seed = seed + r - 1 (the
                          #   teacher flights use 0: DAgger flies from starts they did not)
seed: 0                   # the training seed of every round (pipeline.seeds sets it)

hydra:
  run:
    dir: outputs/dagger/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
