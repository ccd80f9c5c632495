# hydra/launcher=submitit: sweep jobs on a SLURM cluster, one SLURM job per sweep job
# (dyad's preset over Hydra's submitit SLURM launcher; install the optional extra:
# pip install "dyad[slurm]"). Override any field on the command line, e.g.
#   hydra.launcher.partition=cpu hydra.launcher.timeout_min=600
# See docs/recipes/slurm_sweep.md. Hydra's own submitit_slurm / submitit_local work too
# (submitit_local: SLURM's interface run locally, a dry run of a cluster sweep).
defaults:
  - submitit_slurm
  - _self_

timeout_min: 240
nodes: 1
tasks_per_node: 1
cpus_per_task: 4
mem_gb: 16
# submitit's logs and pickles, next to the sweep's job directories
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
