"""The application layer: what the jobs (``nser/<job>.py``) share and nothing below may import.

- :mod:`nser.app.job` — the job runner: Hydra entry, config validation, ``summary.json``,
  one-paragraph errors, multirun failures, worker pools;
- :mod:`nser.app.schema` — the validation table of every job's configuration;
- :mod:`nser.app.stages` — the pipeline's stages and their cache;
- :mod:`nser.app.perf` — the latency protocol of the benchmark (paper Table 4).
"""
