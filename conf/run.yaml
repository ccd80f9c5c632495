# `dyad run`: the main job. On a fresh install with no data it runs the whole chain:
#   simulated corpus (generated once, cached) -> features -> rewards -> dataset
#   -> batch-DQN and its baselines NFQ and offline DQN on every leave-one-session-out fold
#   -> every evaluator -> report.md in the run directory (outputs/<date>/<time>/).
# Every key is checked against dyad.config.RunConfig (unknown keys and wrong types fail at once).
# Experiments (conf/experiment/): smoke (< 1 min, tests), quick, paper (~10 h of audio, 3 M tuples).
defaults:
  - run_schema
  - corpus: simulated
  - features: default
  - reward: default
  - action_space: laugh
  - mdp: default
  - algorithm: batch_dqn
  - algorithm@baselines.nfq: nfq
  - algorithm@baselines.dqn: dqn
  - policy: symmetric
  - eval: default
  - _self_
  - experiment: null
  # the experiment's settings that only make sense for one corpus (the simulated corpus's size):
  # conf/experiment_corpus/<experiment>_<corpus>.yaml, skipped when no such file exists
  - optional experiment_corpus: ${experiment}_${corpus}

name: default
seed: 0
# null: train the baselines unless algorithm=... is given on the command line.
train_baselines: null
folds: null
cache_dir: ${oc.env:DYAD_CACHE_DIR,'~/.cache/dyad'}
overwrite: false
progress: true
# small Q-networks train fastest on one thread; raise it for big batches or networks
torch_threads: 1
timeline_fold: 0
timeline_seconds: 60.0
# simulator rollouts for the ground truth, on every fold (null = all of `folds`), so the
# estimators' error against the truth is averaged over five folds (a bias with an SE) rather
# than one fold's single error. ~0.5 s of CPU per window at 16 x 2 (lockstep rollouts,
# docs/evaluation.md "Cost and defaults"): about 2 min of CPU for the three policies and five
# folds. A list (e.g. [0]) restricts it; [] switches it off.
ground_truth_folds: null

# The main job's budget (about 15 minutes on 2 cores for the 1-hour simulated corpus).
# experiment=... and the command line override it (e.g. algorithm.epochs=30).
# NFQ keeps its own iteration_epochs (4): an NFQ epoch costs what a DQN epoch costs whatever
# the split into iterations, so the budget does not force a lower value; with 5 epochs NFQ
# runs 2 iterations (4 + 1 epochs). docs/quickstart.md, "The default's budget".
algorithm:
  epochs: 5
baselines:
  nfq:
    epochs: 5
  dqn:
    epochs: 5
eval:
  ground_truth:
    n_windows: 16              # x 2 rollouts: Monte-Carlo SE 1.1 % of the value (criterion 2 %), 8.4 s CPU per policy (fold 0, 2026-12-13)
    n_rollouts: 2
# true: build the corpus, features, dataset and behaviour indexes into cache_dir, then stop
# (PREPARED.json lists them; no training, no results): pre-builds the cache of a sweep
prepare_only: false
plugins: []

hydra:
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    # one sub-directory per job, numbered; its overrides are in <job>/.hydra/overrides.yaml
    # and `dyad report` groups the jobs by them
    subdir: ${hydra.job.num}
