# python -m nser.merge merge.parts=[DIR1,DIR2,...] | merge.sweep=DIR: one metrics.json, table.md
# and plots from the parts of an 8-pose suite that ran as separate nser.evaluate jobs
defaults:
  - _self_
  - override hydra/job_logging: nser

merge:
  parts: []        # evaluation folders (each with metrics.json, flights/ and its saved config)
  sweep: null      # or a `nser.evaluate -m` sweep folder: every sub-folder with a metrics.json

hydra:
  run:
    dir: outputs/evaluate/merged/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
