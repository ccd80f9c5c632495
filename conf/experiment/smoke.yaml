# @package _global_
# experiment=smoke: the whole chain end to end in under a minute on 2 cores (tests, CI, a first
# check of a new install). Tiny simulated corpus (5 sessions x 1 dialog x 45 s = 3.75 min of
# dyadic audio, ~18 k tuples), 2 epochs per algorithm, short OPE windows, few bootstrap draws.
# The numbers are not meaningful: use the default run (or experiment=quick) for results.
# Its corpus size is in conf/experiment_corpus/smoke_simulated.yaml (conf/run.yaml loads
# experiment_corpus/<experiment>_<corpus> when it exists): with corpus=iemocap|generic the
# settings below apply to your corpus, read whole.
name: smoke
algorithm:
  epochs: 2
  iteration_epochs: 1          # NFQ: one epoch per iteration (also used when algorithm=nfq)
  checkpoint_every_steps: 100000
  eval_every_steps: null
  progress: false
baselines:
  nfq:
    epochs: 2
    iteration_epochs: 1
    checkpoint_every_steps: 100000
    progress: false
  dqn:
    epochs: 2
    checkpoint_every_steps: 100000
    progress: false
eval:
  ope:
    horizon: 100
  bootstrap:
    n_resamples: 100
  behaviour:
    recall_sample: 100
  ground_truth:
    n_windows: 2                 # two simulator rollout windows per policy, fold 0 only
    n_rollouts: 2                # the least that gives a Monte-Carlo SE
ground_truth_folds: [0]        # the smoke run rolls out fold 0 only (seconds, not minutes)
timeline_seconds: 30.0
