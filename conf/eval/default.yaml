# Evaluation config (evaluation.config.EvalConfig); keys are exactly its fields.
# Formulas, defaults and choices: docs/evaluation.md.
behaviour:                 # nearest-neighbour behaviour policy pi_b (paper Sec. IV-B)
  k: 20                    # nearest training-fold states counted
  smoothing: 0.5           # additive pseudo-count per action: (count + 0.5) / (k + 0.5 A)
  min_prob: 0.001          # floor after smoothing, then renormalised (pi_b is never 0)
  standardise: true        # z-score with the training fold's mean/std before indexing
  std_floor: 1.0e-06
  train_stride: 1          # keep every s-th training row (temporal subsampling; changes pi_b)
  exact_threshold: 50000   # fewer training states: exact torch search (no numba compile)
  projection_dims: null    # pynndescent indexes the top-m PCA components (null: full space)
  rerank_candidates: 0     # candidates re-ranked by exact full-space distance (0: none; else >= k)
  n_neighbors: 30          # pynndescent graph degree
  query_epsilon: 0.25      # pynndescent search epsilon
  n_trees: null            # pynndescent build parameters (null: its defaults)
  n_iters: null
  max_candidates: null
  diversify_prob: 1.0
  low_memory: true
  n_jobs: -1               # build threads (-1: all numba threads)
  parallel_batch_queries: false # numba-parallel search: 1.6x faster queries, but not deterministic
  query_batch_size: 8192   # query rows per search call (bounds the re-ranking buffers)
  seed: 0
  recall_sample: 1000      # queries checked against exact search for recall@k
  exact_batch_size: 2048     # exact search: query rows per distance block
  exact_train_chunk: 8192    # exact search: training rows per distance block (block = product)
  cache_dir: null          # fitted pynndescent indices are cached here (null: no cache)
  calibration_bins: 10
  max_ece: 0.1             # pi_b's test-fold ECE above this (any action) -> warning
ope:                       # off-policy evaluation (paper eq. 3)
  gamma: 0.99
  horizon: 250             # window length T (paper: defined with 100, table with 250)
  greedy_prob: 0.9         # evaluation policy: 0.9 greedy, 0.1 spread over the others
  weight_quantiles: [0.0, 0.01, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99, 1.0]
  q_batch_size: 65536
  block_elems: 524288      # window-steps per chunk of the windowed statistics
  num_threads: 1           # torch threads for the OPE kernels (null: leave torch's setting)
  min_ess_fraction: 0.001  # final-step ESS / windows below this: the estimate is flagged unreliable
  ess_curve_fractions: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]  # ESS curve steps filed as metrics
  error_flag_z: 2.0        # error vs the simulator's truth flags an estimate only beyond z * the truth's SE
bootstrap:                 # CIs resampling whole dialogs
  n_resamples: 1000
  level: 0.95
  seed: 0
  min_dialogs: 5           # fewer dialogs with windows: a dialog bootstrap is no 95 % CI -> few_dialogs
  few_dialogs: block       # block = block bootstrap of windows within dialogs; nan = no CI; dialog = warn only
  block_frames: 1000       # block length (frames of window start), >= ope.horizon
  min_blocks: 10           # fewer blocks in the fold: NaN CI (with the reason)
naturalness:               # backchannel durations (paper Table III)
  bin_width_s: 0.25
  max_duration_s: 10.0     # last regular bin edge; longer segments go to one overflow bin
  smoothing: 0.5           # pseudo-count per bin before normalising (finite KL)
  symmetric: sum           # sum = KL(p||q) + KL(q||p); mean = half of it
ground_truth:              # simulator rollouts (simulated corpora only); docs/evaluation.md
  n_windows: 64            # OPE windows rolled out (sample stratified by (dialog, agent), equal inclusion probabilities; null = all); estimators are compared on the same ones
  n_rollouts: 4            # Monte-Carlo rollouts per window of the 0.9-greedy policy (>= 2 for an SE)
  seed: 0
  warmup_s: 1.5            # behaviour replay before a window rebuilds the streaming state
  tail_s: 2.0              # behaviour frames after a window before rewards are computed
  max_relative_se: 0.02    # warn (and se_ok = 0) when the Monte-Carlo SE exceeds 2 % of |value|
  replay_check_windows: 2  # first sampled windows also replayed with the behaviour policy (restore check); null = all
  batch_rollouts: 32       # rollouts run in lockstep (one feature push and one Q call per step); 1 = one by one
  n_jobs: 1                # processes over the windows (forked; POSIX); -1 = one per core; same numbers
