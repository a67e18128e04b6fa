# python -m nser.benchmark [benchmark=latency|render]: timing jobs (writes benchmark.json)
defaults:
  - sim: twin
  - camera: anafi
  - drone: anafi
  - controller: teacher
  - backend: twin          # the throughput rows fly the twin
  - perception: oracle
  - flight: default
  - benchmark: latency
  - _self_
  - preset: default
  - override hydra/job_logging: nser

hydra:
  run:
    dir: outputs/benchmark/${benchmark.mode}/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
