# Local parallel jobs (Hydra's joblib launcher, one process a job):
#   python -m nser.train -m experiment=splitter_sim model.lr=1e-3,3e-4 hydra/launcher=local_parallel
#   python -m nser.evaluate -m eval.poses=[up_left,up_right],[left,right] eval.workers=1 hydra/launcher=local_parallel
# The built-in `hydra/launcher=joblib` works too (n_jobs=-1: one job a core). Each job has its
# own threads and worker pools: on a small machine keep n_jobs × (eval.workers or data loader
# workers) near the core count.
defaults:
  - joblib
n_jobs: 2
prefer: processes
