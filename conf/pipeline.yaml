# python -m nser.pipeline: everything on the embedded twin, stage by stage, cached and resumable
defaults:
  - _self_
  - override hydra/job_logging: nser

pipeline:
  name: default
  preset: quick        # preset of every stage: quick (a 2-core CPU) | default | paper (a GPU machine)
  stages: all          # all, or a list: [generate, train_yolo, ...] (what they need runs too)
  overrides:           # extra overrides per stage, e.g. "pipeline.overrides.train_yolo=['yolo.epochs=40']"
    generate: []
    train_yolo: []
    train_splitter: []
    goal: []
    teacher_flights: []
    label: []
    train_student: []
    dagger: ["dagger.rounds=${pipeline.dagger_rounds}"]
    shifted_flights: ["generate.teacher.runs_per_pose=${pipeline.shifted_runs_per_pose.${pipeline.preset}}"]
    label_shifted: []
    finetune: []
    eval_teacher_oracle: []
    eval_teacher_learned: []
    eval_student: []
    eval_shifted_zero_shot: []
    eval_shifted_finetuned: []
    benchmark: []
    render_heldout: []   # optional (needs bpy): held-out frames by Blender Cycles
    eval_heldout: []
  shifted_runs_per_pose:  # teacher runs a pose in the shifted twin, the stand-in for the few real
    quick: 2             #   flights (paper: 80 real runs beside 240 sim ones, a third); their
    default: 2           #   train runs fly with DART noise, the val runs clean; the student's
    paper: 10            #   fine-tuning splits all of them by run
  dagger_rounds: 2     # DAgger rounds of the student (nser.dagger; docs/student.md); 0: the student as trained
  common: []           # overrides given to every stage, e.g. "pipeline.common=['camera.width=320']"
  report: true         # write report.md / report.html at the end
  keep_going: true     # a failed stage skips what needs it; the rest runs, the report is written, exit 1
  seeds: null          # [0,1,2]: train and evaluate the learned parts once per seed (report_seed<S>.md; seeds.md: mean ± sd)

hydra:
  run:
    dir: outputs/pipeline/${pipeline.name}
  job:
    chdir: false
