# hydra/launcher=slurm: dyad's preset over Hydra's submitit SLURM launcher
# (pip install "dyad[slurm]"). One SLURM job per sweep job; override any field on the command
# line, e.g. hydra.launcher.partition=cpu hydra.launcher.timeout_min=600. See docs/recipes/slurm_sweep.md.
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
