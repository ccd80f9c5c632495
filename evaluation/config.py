"""Configuration of the evaluation stage (``conf/eval/default.yaml`` mirrors these fields).

Every threshold, window and default the evaluators use lives here, so a run is fully
described by its config. The experiments engineer binds :class:`EvalConfig` into Hydra's
ConfigStore; the YAML keys are exactly the dataclass fields.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional


@dataclass
class BehaviourConfig:
    """Nearest-neighbour behaviour policy pi_b (paper Sec. IV-B, after Raghu et al. 2018).

    Attributes:
        k: number of nearest training-fold states whose logged actions are counted.
        smoothing: additive (Laplace) pseudo-count per action: pi_b(a|s) =
            (count_a + smoothing) / (k + smoothing * n_actions). Must be > 0 unless
            ``min_prob`` > 0, so pi_b is never 0 on a logged action (IS needs that).
        min_prob: floor applied after smoothing (then renormalised); a second guard.
        standardise: z-score features with the training fold's mean/std before indexing.
        std_floor: lower bound on a feature's std when standardising (constant features).
        train_stride: temporal subsampling of the training fold: keep every ``train_stride``-th
            row (rows are time-ordered within each episode; 1 = keep all). At 40 Hz
            consecutive states are nearly identical, so the k neighbours of a query are mostly
            consecutive frames of a few training passes; a stride s spreads them over s times
            as long a stretch of those passes (pi_b then averages over about k * s frames'
            worth of context). Changes pi_b itself, so it is part of the cache key and applies
            to the exact backend too.
        exact_threshold: below this many (strided) training states the index is exact
            brute-force search (torch), behind the same interface; at or above it,
            pynndescent.
        projection_dims: pynndescent indexes the standardised states projected on their top
            ``projection_dims`` principal components (fitted on the training fold); None, or
            a value >= the number of features, indexes the full space. Neighbours are still
            those of the full standardised space when ``rerank_candidates`` re-ranks them;
            recall is always measured against exact search in the full space.
        rerank_candidates: number of candidates the index returns per query, re-ranked by
            their exact distance in the full standardised space, of which the k nearest are
            kept; 0 = no re-ranking (the index's own k nearest). Must be 0 or >= k.
        n_neighbors: pynndescent graph degree (index build parameter).
        query_epsilon: pynndescent search epsilon (higher = better recall, slower).
        n_trees: pynndescent RP-trees for initialisation (None = its default).
        n_iters: maximum NN-descent iterations (None = pynndescent's size-based default).
        max_candidates: NN-descent candidates per point and iteration (None = its default).
        diversify_prob: pynndescent's edge pruning of the search graph (0 keeps every edge,
            1 prunes all it can).
        low_memory: pynndescent ``low_memory`` build mode.
        n_jobs: pynndescent build threads (-1 = all of numba's threads).
        parallel_batch_queries: run pynndescent's search in parallel over the queries of a
            batch (numba threads). Off by default: the parallel search is not deterministic
            (the same index and queries gave different neighbours, hence different pi_b, in
            four processes out of four; serial: three of three identical), which breaks "same
            config and seed, same numbers"; on, queries are about 1.6x faster in wall time.
        query_batch_size: query rows per search call (bounds the re-ranking buffers:
            ``query_batch_size * rerank_candidates * n_features`` floats).
        seed: random state of the index build, the projection's sign convention and the
            recall sample.
        recall_sample: number of query states checked against exact search for recall@k.
        exact_batch_size: query rows per block in exact search; with ``exact_train_chunk`` it
            bounds one block of distances to ``exact_batch_size * exact_train_chunk`` floats.
        exact_train_chunk: training rows per distance block in exact search (see
            ``exact_batch_size``); the distance budget of a block is their product.
        cache_dir: where fitted indices are cached (keyed by a hash of the training states,
            their actions and every field that changes the index); None disables caching.
        calibration_bins: equal-width probability bins of the calibration table.
        max_ece: a test-fold expected calibration error of pi_b above this (for any action)
            emits a warning: the importance weights divide by a miscalibrated probability.
    """

    k: int = 20
    smoothing: float = 0.5
    min_prob: float = 1e-3
    standardise: bool = True
    std_floor: float = 1e-6
    train_stride: int = 1
    exact_threshold: int = 50_000
    projection_dims: Optional[int] = None
    rerank_candidates: int = 0
    n_neighbors: int = 30
    query_epsilon: float = 0.25
    n_trees: Optional[int] = None
    n_iters: Optional[int] = None
    max_candidates: Optional[int] = None
    diversify_prob: float = 1.0
    low_memory: bool = True
    n_jobs: int = -1
    parallel_batch_queries: bool = False
    query_batch_size: int = 8192
    seed: int = 0
    recall_sample: int = 1000
    exact_batch_size: int = 2048
    exact_train_chunk: int = 8192
    cache_dir: Optional[str] = None
    calibration_bins: int = 10
    max_ece: float = 0.1


@dataclass
class OPEConfig:
    """Off-policy evaluation (paper eq. 3 and the estimators around it).

    Attributes:
        gamma: discount factor (the paper uses 0.99 everywhere).
        horizon: window length T. The paper defines T = 100 and reports its table with 250.
        greedy_prob: probability the evaluation policy puts on the greedy action; the rest,
            1 - greedy_prob, is spread evenly over the other N - 1 actions (paper: 0.9).
        weight_quantiles: quantiles reported for the final-step importance weights.
        q_batch_size: rows per forward pass of the Q-network.
        block_elems: window-steps per chunk of the windowed statistics (memory bound).
        num_threads: torch threads while computing the windowed statistics (None = leave
            torch's setting). Default 1: the kernels are many small matrix-vector products
            and OpenMP oversubscription on a shared machine made 2 threads 15x slower in
            our measurements (see docs/evaluation.md).
        min_ess_fraction: an estimate whose final-step effective sample size is below this
            fraction of the fold's windows is flagged unreliable (``ope.step_wis.low_ess``,
            a warning, and a mark next to it in the report). Windows shifted by one frame
            overlap, so even on-policy data give ESS / n_windows near 1 only because the
            weights agree; a value far below 1 / T means a few windows carry the estimate.
        ess_curve_fractions: steps, as fractions of the horizon, at which the per-step ESS
            curve is also filed as flat metrics ``ope.step_wis.ess.step_<t>`` (the whole
            curve is in the result's ``diagnostics["ess"]``).
        error_flag_z: on simulated corpora, an estimate's error against the full-fold truth
            flags it (``ope.<est>.error_exceeds_gain``) only when ``|error| - z * SE`` exceeds
            the smaller of the claimed and the true gain over the behaviour policy, SE being
            the truth's Monte-Carlo SE (``evaluation.diagnostics.error_exceeds_gain``); with
            ``z * SE >= |true gain|`` and no flag the test is undetermined (NaN). 2 keeps a
            perfect estimator from being flagged by the truth's own noise (at z = 0 it was
            flagged in at least one of 5 folds 82-99 % of the time at default precision).
    """

    gamma: float = 0.99
    horizon: int = 250
    greedy_prob: float = 0.9
    weight_quantiles: list[float] = field(
        default_factory=lambda: [0.0, 0.01, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99, 1.0]
    )
    q_batch_size: int = 65536
    block_elems: int = 524288
    num_threads: Optional[int] = 1
    min_ess_fraction: float = 0.001
    ess_curve_fractions: list[float] = field(
        default_factory=lambda: [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
    )
    error_flag_z: float = 2.0


@dataclass
class BootstrapConfig:
    """Bootstrap confidence intervals that resample whole dialogs (windows stay together).

    Attributes:
        n_resamples: bootstrap replicates.
        level: two-sided confidence level of the percentile interval.
        seed: generator seed of the resampling.
        min_dialogs: below this many dialogs with windows, a dialog bootstrap is not a 95 %
            interval (2 dialogs give 3 distinct replicates; a 5-fold leave-one-session-out
            test fold can hold as few as 2): ``few_dialogs`` says what to do instead.
        few_dialogs: what a fold with fewer than ``min_dialogs`` dialogs gets:
            "block" = a block bootstrap of the windows within each dialog (blocks of
            ``block_frames`` frames of window starts of the dialog, both agents' windows
            of the span in one block, since their rewards correlate; resampled with
            replacement within their dialog, so the dialogs themselves stay fixed: the
            interval covers the within-dialog sampling noise, conditional on the test
            dialogs); "nan" = no interval (NaN, with the reason in the result);
            "dialog" = the dialog bootstrap anyway, with a warning.
        block_frames: block length, in frames of window start, of the "block" bootstrap.
            Must be >= the OPE horizon T (two windows in different blocks then share at
            most T - 1 frames); the default, 1000 frames = 25 s at 40 Hz, also spans the
            reward's 15 s pace window, which correlates rewards beyond T.
        min_blocks: fewer blocks than this in a fold (all dialogs together) and the block
            bootstrap gives NaN too (with the reason).
    """

    n_resamples: int = 1000
    level: float = 0.95
    seed: int = 0
    min_dialogs: int = 5
    few_dialogs: str = "block"
    block_frames: int = 1000
    min_blocks: int = 10


@dataclass
class NaturalnessConfig:
    """Backchannel naturalness (paper Table III) per backchannel type of the action space.

    Attributes:
        bin_width_s: width of the duration histogram bins in seconds, starting at 0.
        max_duration_s: upper edge of the last regular bin; longer segments go to one
            overflow bin, so the two histograms always share the same support.
        smoothing: pseudo-count added to every bin of both histograms before normalising,
            so KL is finite when one side has an empty bin.
        symmetric: "sum" = KL(p||q) + KL(q||p) (Jeffreys divergence); "mean" = half of it.
    """

    bin_width_s: float = 0.25
    max_duration_s: float = 10.0
    smoothing: float = 0.5
    symmetric: str = "sum"


@dataclass
class GroundTruthConfig:
    """True value of the evaluation policy on the simulated partner (beyond the paper).

    The truth is computed on a sample of the OPE windows stratified by (dialog, agent) with
    equal inclusion probabilities; from it, by control variate with the recorded returns, the
    value over all of the fold's windows (``value_full``, what the reported estimates target).
    Every estimator is also computed on exactly that sample (same-window bias and RMSE).

    Attributes:
        n_windows: number of OPE window starts to roll out (sampled without replacement,
            stratified by (dialog, agent), every window with probability n / N); None = every
            window.
        n_rollouts: Monte-Carlo rollouts per window start of the 0.9-greedy evaluation policy
            (the greedy policy needs one: the simulator's noise is common-random-number keyed).
            At least 2 for the Monte-Carlo SE to be estimated.
        seed: seed of the window sample and of the evaluation policy's action uniforms.
        warmup_s: behaviour replay before a window start that rebuilds the streaming
            feature state (must cover the extractor's history: 40 ms window + 1 s
            functionals by default).
        tail_s: behaviour frames simulated after a window before its rewards are computed
            (so turns and events that start inside the window are known).
        max_relative_se: the Monte-Carlo SE of the true value must be at most this fraction
            of |value|; otherwise a warning is emitted and ``ground_truth.se_ok`` is 0.
        replay_check_windows: the first this many sampled windows are also replayed with the
            behaviour policy and compared with the recorded rewards (the restore check,
            ``behaviour_replay_max_abs_error``); None = every window.
        batch_rollouts: how many rollouts (of any sampled windows: the greedy one and the
            ``n_rollouts`` of each) run in lockstep, their partner channels pushed through
            one multi-stream feature extractor and their rows through one Q-function call per
            step. Bounds the memory: each running rollout holds its own simulated partner
            (``make_partner`` is called up to this many times per dialog). 1 = one rollout
            after the other (the reference path). Same numbers whatever the value for a
            Q-function that treats rows independently (docs/evaluation.md).
        n_jobs: processes the sampled windows are split over (contiguous shards, each
            with its own partners and lockstep groups; forked, so POSIX only); -1 = one per
            core. The same numbers whatever the value. 1 = in this process.
    """

    n_windows: Optional[int] = 64
    n_rollouts: int = 4
    seed: int = 0
    warmup_s: float = 1.5
    tail_s: float = 2.0
    max_relative_se: float = 0.02
    replay_check_windows: Optional[int] = 2
    batch_rollouts: int = 32
    n_jobs: int = 1


@dataclass
class EvalConfig:
    """The evaluation stage: Bellman residual, behaviour policy, OPE, naturalness, truth.

    Attributes:
        behaviour: nearest-neighbour behaviour policy.
        ope: off-policy evaluation windows and estimators.
        bootstrap: confidence intervals.
        naturalness: backchannel duration statistics.
        ground_truth: simulator rollouts.
    """

    behaviour: BehaviourConfig = field(default_factory=BehaviourConfig)
    ope: OPEConfig = field(default_factory=OPEConfig)
    bootstrap: BootstrapConfig = field(default_factory=BootstrapConfig)
    naturalness: NaturalnessConfig = field(default_factory=NaturalnessConfig)
    ground_truth: GroundTruthConfig = field(default_factory=GroundTruthConfig)
