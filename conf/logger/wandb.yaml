# @package logger.wandb
# Weights & Biases: one run per Hydra job, its files in <run dir>/wandb. Offline (no network)
# unless credentials are configured (WANDB_API_KEY, or `wandb login`); `wandb sync <run dir>/wandb/
# offline-run-*` uploads an offline run later. Combine with others: logger=[csv,wandb].
kind: wandb
mode: auto          # auto (WANDB_MODE if set, else online with credentials, offline without) | online | offline | disabled
project: nser
entity: null        # your wandb team/user (null: the default entity of the credentials)
name: null          # null: <experiment_name>/<run folder> (a multirun adds its sweep folder)
group: null         # null: the sweep (multirun) folder, so the trials of one sweep group together
id: null            # null: derived from the run folder, so a resumed run continues its wandb run
tags: []
notes: null
job_type: null
log_model: false    # true: upload the checkpoints as artifacts at the end (online only)
