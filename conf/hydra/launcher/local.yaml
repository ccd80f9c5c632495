# hydra/launcher=local: dyad's preset over Hydra's joblib launcher (pip install "dyad[launchers]"):
# sweep jobs in parallel processes on this machine. Each job trains with torch_threads threads
# (default 1), so n_jobs = number of cores keeps the machine busy without oversubscribing it.
defaults:
  - joblib
  - _self_

n_jobs: 2
