# hydra/launcher=slurm: an alias of hydra/launcher=submitit (dyad's SLURM preset), kept for
# command lines written before the preset was renamed.
defaults:
  - submitit
  - _self_
