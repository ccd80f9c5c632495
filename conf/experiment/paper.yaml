# @package _global_
# experiment=paper: the paper's scale. About 10 hours of simulated dyadic audio
# (corpus=simulated_paper: 5 sessions x 24 dialogs x 5 min), ~1.44 M frames per speaker role,
# ~2.9 M tuples with the role swap;
# batch-DQN, NFQ and offline DQN on all 5 LOSO folds; OPE over 250-step windows (the paper's
# table), pynndescent behaviour index. Budget: ~4 M gradient steps in all (30 epochs x ~9.4 k
# steps x 3 algorithms x 5 folds), a 2.4 M-state pynndescent index per fold (~10 min each),
# ~7 GB of RAM for a fold in memory. Expect several hours on a workstation; on a cluster run the
# folds as parallel jobs (docs/recipes/slurm_sweep.md):
#   dyad run -m experiment=paper folds=[0],[1],[2],[3],[4] hydra/launcher=submitit
# then `dyad report MULTIRUN_DIR`. With the real corpus: experiment=paper corpus=iemocap corpus.root=...
defaults:
  - override /corpus: simulated_paper

name: paper
algorithm:
  epochs: 30
  eval_every_steps: null
  residual_max_samples: 200000
baselines:
  nfq:
    epochs: 30
    iteration_epochs: 3
    residual_max_samples: 200000
  dqn:
    epochs: 30
    residual_max_samples: 200000
eval:
  ope:
    horizon: 250
  bootstrap:
    n_resamples: 1000
  ground_truth:                # simulator rollouts on every fold (ground_truth_folds: null): ~150 k frames per policy and fold
    n_windows: 64
    n_rollouts: 4
