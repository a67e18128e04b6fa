# @package _global_
# What the student experiments share (experiment=student_pretrain_sim | student_finetune_real).
# Not an experiment itself: a key an experiment must set (init_checkpoint: ??? for fine-tuning)
# can only stay required where no config before it gives it a value.
task: student
data:
  labels: ['data/labels/${oc.select:label.name,default}/labels.csv']   # nser.label's at this preset
  val_labels: null         # null: split the runs of `labels` (val_fraction); or separate tables
  bounds: computed         # computed (min/max of the labels, as the paper derived Table 1) | sim | real
  frame_stride: 1          # keep every n-th frame of each run
  val_fraction: 0.15       # by run: frames of one run never on both sides
  batch_size: 32
  num_workers: 2
  copies: 4                # ×5 augmentation: 4 augmented copies + the original, redrawn every epoch
  hflip: 0.5               # probability of a left-right mirrored item, its command mirrored (not
                           #   the paper's: preset=paper sets 0); README "Teacher-labelling and the student"
  image_size: 224
model:
  arch: student            # student (the paper's, 1,715,843 params) | student_fast
  lr: 1.0e-3
  weight_decay: 0.0
  lr_schedule: cosine      # cosine (to 5 % over trainer.max_epochs) | constant (the paper's, preset=paper)
  heading_input: false     # true: the student is also told the drone's yaw relative to the car's nose
                           #   (not the paper's; docs/student.md "A student told the heading")
callbacks:                 # added to the callbacks group's (conf/callbacks)
  early_stopping:
    _target_: lightning.pytorch.callbacks.EarlyStopping
    monitor: null          # null: the experiment's monitor and its direction
    mode: null
    patience: 3
    min_delta: 1.0e-4
trainer:
  max_epochs: 30
monitor: val/loss
