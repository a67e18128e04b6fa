# @package _global_
# Train and validate on the same few batches until the loss falls: a model or loss that cannot
# overfit two batches has a bug. No early stopping; the validation batches are the train ones.
#   nser-train experiment=splitter_sim debug=overfit trainer.overfit_batches=4
trainer:
  overfit_batches: 2
  max_epochs: 30
  resume: false
callbacks:
  early_stopping: null
hydra:
  run:
    dir: outputs/debug/${experiment_name}/overfit_${now:%Y-%m-%d_%H-%M-%S}
