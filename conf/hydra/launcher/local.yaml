# hydra/launcher=local: dyad's preset over Hydra's joblib launcher (pip install "dyad[launchers]"):
# sweep jobs in parallel processes on this machine, 2 at a time. Each job trains with
# torch_threads threads (default 1), so n_jobs = number of cores keeps the machine busy without
# oversubscribing it. hydra/launcher=joblib is Hydra's own preset (n_jobs=-1: one job per core).
defaults:
  - joblib
  - _self_

n_jobs: 2
