# python -m nser.annotate annotate.source=RUN_DIR [annotate.front_point=[x,y]]
defaults:
  - _self_
  - override hydra/job_logging: nser
annotate:
  source: null          # run folder with images/ and masks/
  front_point: null     # [x, y]: split every frame with this front point (non-interactive)
  points_file: null     # CSV with image,x,y rows (non-interactive, per frame)
  overwrite: false      # re-annotate frames that already have parts/
  host: 127.0.0.1
  port: 8765
hydra:
  run:
    dir: outputs/annotate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
