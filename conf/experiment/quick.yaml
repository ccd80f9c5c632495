# @package _global_
# experiment=quick: a few minutes on 2 cores; numbers with the right shape but wide CIs.
# 5 sessions x 1 dialog x 3 min = 15 min of dyadic audio (~72 k tuples), 5 epochs.
# The corpus size is in conf/experiment_corpus/quick_simulated.yaml (loaded for corpus=simulated
# only): with corpus=iemocap|generic the settings below apply to your corpus, read whole.
name: quick
algorithm:
  epochs: 5
baselines:
  nfq:
    epochs: 5                  # iteration_epochs: NFQ's default (4), as in the default run
  dqn:
    epochs: 5
eval:
  bootstrap:
    n_resamples: 300
  ground_truth:
    n_windows: 16
    n_rollouts: 4
