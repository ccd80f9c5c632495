"""Ground truth on the simulated partner: the true value of a policy on the OPE windows.

On a simulated corpus the environment is available, so the value that OPE *estimates* can be
*measured*. For each sampled OPE window (dialog, agent i, start frame f):

1. ``partner.restore(f - warmup)`` puts the simulator exactly in the recording's state, and
   the behaviour policy is replayed (``-1`` for both speakers) through frame f while a
   :class:`dyad.features.StreamingExtractor` on the partner's channel rebuilds the state
   ``s_f``. The extractor's history is finite (analysis window + 1 s functionals), so a
   warm-up of ``warmup_s`` reproduces the dataset rows exactly (checked in the tests).
2. For k = 0..T-1 the agent picks ``a_{f+k}`` from ``s_{f+k}`` with the policy, and the
   simulator steps the next frame with it (the partner speaker follows its behaviour). As
   in ``DyadParallelEnv``'s simulated mode, a decision made on the row stamped at the end of
   frame t is executed during frame t + 1 (a robot cannot act inside the frame it is still
   hearing).
3. After ``tail_s`` more behaviour frames, the rewards are the reward stage's
   ``agent_rewards`` on ``partner.dialog_so_far(include_open=True)``; the return of the
   window is ``sum_k gamma^k r_{f+k}`` with ``r_t`` = the agent's reward at frame t + 1,
   exactly the ``("next","reward")`` alignment of the tuples. Pace counts connection events
   at their completion, so events still open after the tail cannot touch in-window frames.

The simulator's exogenous noise uses common random numbers, so replaying the behaviour policy
reproduces the recording exactly (reported as ``behaviour_replay_max_abs_error``) and a
deterministic (greedy) policy needs one rollout per window; the 0.9-greedy evaluation policy
is stochastic and gets ``n_rollouts`` Monte-Carlo rollouts per window, each with its own
seeded action draws.

The warm-up is done once per window (the extractor is then deep-copied and the simulator
restored after frame f for each rollout), and the evaluation policy's action draws use
uniforms keyed by (seed, window, rollout, step) only, so every policy evaluated on the window
sample shares them (common random numbers).

The rollouts of all sampled windows (each window's greedy rollout and its ``n_rollouts``)
run ``batch_rollouts`` at a time in lockstep: each step gathers the partner channels of all
running rollouts into one :class:`dyad.features.streaming.MultiStreamExtractor` push (the
streams forked from each window's warm-up) and their rows into one Q-function call, then
steps each rollout's own ``InteractivePartner``. A rollout's numbers do not depend on which
others run beside it, so the values are those of the one-by-one path (``batch_rollouts =
1``, kept as the reference; tested bit for bit) for any Q-function that treats its rows
independently; a torch network's batched matrix products may round its Q-values
differently in the last bits than one row at a time, which changes an action only at an
exact near-tie (docs/evaluation.md).

Two truths are reported. ``value`` is the value *on the sampled window set* (estimators are
recomputed on exactly those windows), so its error is Monte Carlo only: ``value_se`` from the
within-window spread of the ``n_rollouts`` rollouts. ``value_full`` is the value over *all*
of the fold's OPE windows (what the reported full-fold estimates target), by control variate:
the recorded return is the behaviour policy's exact truth on every window, so
``value_full = mean_all G + mean_sample (V_w - G_w)`` (:func:`control_variate_value`), with
``value_full_se`` from the between-window spread of that difference plus Monte Carlo. The
sample is stratified by (dialog, agent) with equal inclusion probabilities
(:func:`sample_windows`).
"""

from __future__ import annotations

import copy
import math
import time
import warnings
from typing import Any, Callable, Mapping

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from dyad.mdp import schema
from evaluation.config import GroundTruthConfig
from evaluation.ope import Windows, _discounts

__all__ = [
    "sample_windows", "window_returns", "rollout_reward_config", "control_variate_value", "rollout_rewards", "ground_truth_value", "estimator_errors", "OwnActionState",
    "evaluation_policy_draws",
]

FOLLOW_BEHAVIOUR = -1
_ID_KEYS = (schema.AGENT, schema.SPEAKER, schema.ROLE, schema.DIALOG, schema.SESSION, schema.EPISODE)


def sample_windows(windows: Windows, n: int | None, seed: int, strata: np.ndarray | None = None) -> np.ndarray:
    """Sorted positions (into ``windows.starts``) of a sample of ``n`` windows without
    replacement, stratified by ``strata`` (all windows if ``n`` is None or >= their number).

    Every window has the same inclusion probability ``n / N``, so the plain mean over the
    sample is an unbiased estimate of the mean over all N windows. Stratum h (e.g. one
    (dialog, agent) pair) gets ``n_h`` = floor or ceil of its proportional share ``n N_h / N``
    (randomised rounding with a fixed total: one uniform offset, ``n`` equally spaced points
    over the strata's cumulative shares, so ``E[n_h] = n N_h / N`` exactly), and its
    ``n_h`` windows are drawn uniformly without replacement. With fewer windows than strata
    this spreads the sample over distinct strata instead of letting a few dialogs dominate.

    Args:
        windows: the OPE windows.
        n: sample size (None = all).
        seed: generator seed.
        strata: ``[n_windows]`` stratum label of every window; None = one stratum (a uniform
            sample).

    Examples:
        >>> from evaluation.ope import make_windows
        >>> w = make_windows(torch.zeros(30, dtype=torch.long), torch.arange(30), 5)
        >>> sample_windows(w, 4, 0, strata=np.repeat([0, 1], 13)).size
        4
    """
    nw = windows.n_windows
    if n is None or n >= nw:
        return np.arange(nw)
    rng = np.random.default_rng(seed)
    if strata is None:
        return np.sort(rng.choice(nw, size=n, replace=False))
    strata = np.asarray(strata).reshape(-1)
    if strata.size != nw:
        raise ValueError(f"sample_windows: {strata.size} stratum labels for {nw} windows")
    labels, inverse = np.unique(strata, return_inverse=True)
    sizes = np.bincount(inverse, minlength=labels.size)
    edges = np.concatenate([[0.0], np.cumsum(sizes) * (n / nw)])
    points = rng.random() + np.arange(n)
    alloc = np.histogram(points, bins=edges)[0] if labels.size > 1 else np.array([n])
    alloc = np.minimum(alloc, sizes)  # n_h <= ceil(n N_h / N) <= N_h already; a guard against rounding
    picked = []
    for h in range(labels.size):
        if alloc[h]:
            members = np.flatnonzero(inverse == h)
            picked.append(rng.choice(members, size=int(alloc[h]), replace=False))
    return np.sort(np.concatenate(picked)) if picked else np.zeros(0, dtype=np.int64)


def window_returns(rewards_sorted: torch.Tensor, windows: Windows, gamma: float, *, chunk: int = 4096) -> np.ndarray:
    """``[n_windows]`` discounted return ``sum_t gamma^t r_t`` of every window (float64),
    from rewards already in ``windows.order``, in chunks of windows (never ``[N, T]`` at once)."""
    T = windows.horizon
    r = torch.as_tensor(rewards_sorted).reshape(-1).double()
    disc = _discounts(T, gamma)
    view = r.unfold(0, T, 1) if r.numel() >= T else r.new_zeros((0, T))
    out = torch.empty(windows.n_windows, dtype=torch.float64)
    for i in range(0, windows.n_windows, chunk):
        out[i : i + chunk] = view[windows.starts[i : i + chunk]] @ disc
    return out.numpy()


def control_variate_value(
    sample_values: np.ndarray,
    sample_recorded: np.ndarray,
    recorded_all_mean: float,
    n_total: int,
    mc_var: float = 0.0,
) -> tuple[float, float]:
    """The mean over **all** ``n_total`` windows of a policy's true value, from its truth on a
    sample, with the recorded (behaviour) return as a control variate.

    The recorded return ``G_w`` is known exactly on every window, so
    ``V(all) = mean_all G + mean_all (V_w - G_w)``, and only the difference ``d_w = V_w - G_w``
    has to be estimated from the sample (an equal-probability sample, :func:`sample_windows`):
    ``V_hat = mean_all G + mean_sample d``. Its variance is that of ``mean_sample d``: with
    ``f = n / N``, ``s_d^2`` the sample variance of the (Monte-Carlo) ``d_w`` and ``mc_var`` the
    mean Monte-Carlo variance of one ``d_w`` (``mean_j s_j^2 / R``; 0 for an exact truth),
    ``SE^2 = (1 - f) s_d^2 / n + f mc_var / n`` (between-window part with the finite-population
    correction, plus the Monte-Carlo part the correction does not remove; at ``n = N`` only
    the Monte-Carlo SE is left). When ``V_w`` and ``G_w`` move together across windows (they
    do: both follow the partner's engagement), ``s_d`` is far smaller than the spread of
    ``V_w`` itself, which is the point of the control variate.

    Args:
        sample_values: ``[n]`` the policy's (Monte-Carlo mean) true value per sampled window.
        sample_recorded: ``[n]`` the recorded discounted returns of the same windows.
        recorded_all_mean: mean recorded return over all ``n_total`` windows.
        n_total: N, the number of windows the sample was drawn from.
        mc_var: Monte-Carlo variance of one sampled ``V_w`` (averaged over the sample).

    Returns:
        ``(value, se)``; ``se`` is NaN with a single sampled window out of several.

    Examples:
        >>> control_variate_value(np.array([3.0, 5.0]), np.array([1.0, 2.0]), 1.5, 2)
        (4.0, 0.0)
    """
    d = np.asarray(sample_values, dtype=np.float64) - np.asarray(sample_recorded, dtype=np.float64)
    n = d.size
    if n == 0:
        raise ValueError("control_variate_value: empty sample")
    f = n / float(n_total)
    value = float(recorded_all_mean + d.mean())
    if n == 1 and n_total > 1:
        return value, float("nan")
    s2 = float(d.var(ddof=1)) if n > 1 else 0.0
    return value, math.sqrt(max(0.0, (1.0 - f) * s2 / n + f * float(mc_var) / n))


def rollout_reward_config(partner: Any, reward_cfg: Any) -> Any:
    """The reward config a rollout on ``partner`` is scored with: ``reward_cfg`` with
    ``gaze_sides="auto"`` resolved on the partner's *recorded* dialog
    (:func:`dyad.rewards.resolve_gaze_sides`), the rule the dataset's rewards were computed with.

    ``"auto"`` on the rollout's dialog so far would decide the rule from a prefix: a speaker's
    first gaze may come after the window, or a policy's laugh may draw a look from a partner who
    never looks in the recording, and the rollout would be scored one-sided where the recording
    is two-sided or the other way round (measured on the built-in dialog: the oracle's truth
    moved by -0.9 per window for that reason alone). Partners without a recording (test fakes)
    keep ``reward_cfg``. Cached on the partner.
    """
    if getattr(reward_cfg, "gaze_sides", None) != "auto":
        return reward_cfg
    cached = getattr(partner, "_rollout_reward_cfg", None)
    if cached is not None and cached[0] is reward_cfg:
        return cached[1]
    recorded = getattr(partner, "dialog", None)
    if recorded is None and hasattr(type(partner), "recording"):
        recorded = partner.recording.to_dialog()
    if recorded is None:
        return reward_cfg
    from dyad.rewards import resolve_gaze_sides

    resolved = resolve_gaze_sides(recorded, reward_cfg)
    partner._rollout_reward_cfg = (reward_cfg, resolved)
    return resolved


def _window_rewards(partner: Any, agent: int, start: int, horizon: int, reward_cfg: Any, hop_s: float) -> np.ndarray:
    """The agent's rewards at frames ``start + 1 .. start + horizon`` of the rollout so far
    (open events included), scored with :func:`rollout_reward_config`."""
    from dyad.rewards import agent_rewards

    dialog = partner.dialog_so_far(include_open=True)
    r = np.asarray(agent_rewards(dialog, rollout_reward_config(partner, reward_cfg), hop_s=hop_s), dtype=np.float64)[agent]
    if r.shape[0] < start + horizon + 1:
        raise RuntimeError(f"rewards cover {r.shape[0]} frames, the window needs {start + horizon + 1}")
    return r[start + 1 : start + horizon + 1]


def rollout_rewards(
    partner: Any,
    agent: int,
    start: int,
    horizon: int,
    choose: Callable[[np.ndarray, int], int] | None,
    *,
    extractor: Any = None,
    warmup_frames: int,
    tail_frames: int,
    reward_cfg: Any,
    hop_s: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One rollout of ``horizon`` decisions from the recording's state at ``start``.

    Args:
        partner: an ``InteractivePartner`` (``restore``, ``step``, ``dialog_so_far``).
        agent: the acting speaker i; the other speaker follows its behaviour.
        start: window start frame f.
        horizon: T.
        choose: ``(state_row, frame) -> action`` of the policy; ``None`` = the behaviour
            policy (``-1``: replays the recording; no features are computed).
        extractor: a ``StreamingExtractor`` for the partner's channel (needed with ``choose``).
        warmup_frames: frames of behaviour replay before ``start`` that rebuild the state.
        tail_frames: behaviour frames after the window before the rewards are computed.
        reward_cfg: ``dyad.rewards.RewardConfig``.
        hop_s: frame hop.

    Returns:
        ``(rewards (T,), actions (T,), rows (T, F) or empty)``: ``rewards[k]`` is the agent's
        reward at frame ``start + k + 1``; ``actions[k]`` the action decided on
        ``rows[k]`` = ``s_{start+k}``.
    """

    other = 1 - agent
    f0 = max(0, start - warmup_frames) if choose is not None else start
    partner.restore(f0)
    acts = [FOLLOW_BEHAVIOUR, FOLLOW_BEHAVIOUR]
    actions = np.full(horizon, FOLLOW_BEHAVIOUR, dtype=np.int64)
    rows: list[np.ndarray] = []
    if choose is None:
        for _ in range(start, start + horizon + 1 + tail_frames):
            partner.step(acts)
    else:
        if extractor is None:
            raise ValueError("rollout_rewards: a policy rollout needs a streaming extractor for the state")
        extractor.reset()
        row = None
        for _ in range(f0, start + 1):  # behaviour through frame `start`: gives s_start
            out = extractor.push(np.asarray(partner.step(acts).audio)[other])
            row = out[-1] if len(out) else row
        for k in range(horizon):
            if row is None:
                raise RuntimeError(f"no state row at frame {start + k}: the extractor emitted nothing")
            rows.append(row)
            a = int(choose(row, start + k))
            actions[k] = a
            step_acts = [FOLLOW_BEHAVIOUR, FOLLOW_BEHAVIOUR]
            step_acts[agent] = a
            out = extractor.push(np.asarray(partner.step(step_acts).audio)[other])
            row = out[-1] if len(out) else None
        for _ in range(tail_frames):
            partner.step(acts)
    r = _window_rewards(partner, agent, start, horizon, reward_cfg, hop_s)
    return r, actions, (np.stack(rows) if rows else np.zeros((0, 0)))


class OwnActionState:
    """The own-action columns of the observation, tracked through a rollout.

    Exactly ``dyad.mdp.tuples.own_action_features``: the row at frame t is a one-hot of the
    agent's action at t - 1 followed by ``min(run_s, max_run_s) / max_run_s``, the length in
    seconds of the non-"none" run that action ends (0 after "none"). It starts from the
    dataset's own-action columns at the window start (the warm-up replays the recording, so
    they are the rollout's too) and is advanced with each action the rollout takes.

    Args:
        initial: ``[A + 1]`` own-action columns of the window's first row.
        hop_s: frame hop.
        max_run_s: ``mdp.own_action_max_run_s`` the dataset was built with.

    Examples:
        >>> s = OwnActionState(np.array([1.0, 0.0, 0.0]), hop_s=0.5, max_run_s=1.0)
        >>> [s.push(a) for a in (1, 1, 1)] and s.state().tolist()  # run of 3 frames = 1.5 s, capped at 1 s
        [0.0, 1.0, 1.0]
    """

    def __init__(self, initial: np.ndarray, *, hop_s: float, max_run_s: float) -> None:
        initial = np.asarray(initial, dtype=np.float64).reshape(-1)
        self.n_actions = initial.size - 1
        if self.n_actions < 2:
            raise ValueError(f"own-action columns must be [A + 1] with A >= 2, got {initial.size} values")
        self.hop_s, self.max_run_s = float(hop_s), float(max_run_s)
        self.last = int(np.argmax(initial[: self.n_actions]))
        # the run feature is exact below the cap; once capped it stays capped while the run lasts,
        # so decoding a capped value as exactly the cap reproduces every later row too
        self.run = 0 if self.last == 0 else int(round(float(initial[-1]) * self.max_run_s / self.hop_s))

    def state(self) -> np.ndarray:
        out = np.zeros(self.n_actions + 1, dtype=np.float32)
        out[min(max(self.last, 0), self.n_actions - 1)] = 1.0
        out[self.n_actions] = np.float32(min(self.run * self.hop_s, self.max_run_s) / self.max_run_s)
        return out

    def push(self, action: int) -> None:
        """Advance by one frame in which the agent took ``action``."""
        action = int(action)
        self.run = 0 if action == 0 else (self.run + 1 if action == self.last else 1)
        self.last = action


class _WindowStart:
    """The simulator and streaming-feature state at one window start, rebuilt once and reused.

    The warm-up (restore at ``start - warmup`` and a behaviour replay through frame ``start``)
    is the same for every rollout of a window, so it is done once: the extractor is then
    deep-copied per rollout and the simulator is put back with ``partner.restore(start + 1)``
    (the recording's state after frame ``start``, which is where the replay left it).
    """

    def __init__(self, partner: Any, agent: int, start: int, extractor: Any, warmup_frames: int) -> None:
        self.partner, self.agent, self.start = partner, agent, start
        other = 1 - agent
        f0 = max(0, start - warmup_frames)
        partner.restore(f0)
        extractor.reset()
        # behaviour through frame `start` gives s_start; the warm-up's audio is pushed in one
        # chunk (one vectorised block instead of ~60 single-frame pushes: the rows do not
        # depend on the chunking, tests/features/test_streaming_multi.py)
        audio = [np.asarray(partner.step([FOLLOW_BEHAVIOUR, FOLLOW_BEHAVIOUR]).audio)[other] for _ in range(f0, start + 1)]
        out = extractor.push(np.concatenate(audio))
        if not len(out):
            raise RuntimeError(f"no state row at frame {start}: the warm-up emitted nothing (warmup_s too short?)")
        self.row = out[-1]
        self.extractor = copy.deepcopy(extractor)

    def rollout(self, horizon: int, choose: Callable[[np.ndarray, int], int], *, tail_frames: int,
                reward_cfg: Any, hop_s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(rewards (T,), actions (T,))`` of one policy rollout from this window start."""
        partner, agent, start = self.partner, self.agent, self.start
        other = 1 - agent
        partner.restore(start + 1)
        ex = copy.deepcopy(self.extractor)
        row = self.row
        actions = np.empty(horizon, dtype=np.int64)
        step_acts = [FOLLOW_BEHAVIOUR, FOLLOW_BEHAVIOUR]
        for k in range(horizon):
            if row is None:
                raise RuntimeError(f"no state row at frame {start + k}: the extractor emitted nothing")
            a = int(choose(row, start + k))
            actions[k] = a
            step_acts[agent] = a
            out = ex.push(np.asarray(partner.step(step_acts).audio)[other])
            row = out[-1] if len(out) else None
        for _ in range(tail_frames):
            partner.step([FOLLOW_BEHAVIOUR, FOLLOW_BEHAVIOUR])
        return _window_rewards(partner, agent, start, horizon, reward_cfg, hop_s), actions


def evaluation_policy_draws(uniforms: np.ndarray, greedy: int, n_actions: int, greedy_prob: float) -> int:
    """The evaluation policy's action from two uniforms, the same whatever the Q-function.

    ``uniforms[0] < greedy_prob`` keeps the greedy action, otherwise ``uniforms[1]`` picks one
    of the other ``A - 1`` actions evenly: exactly the paper's 0.9 / (0.1 spread) policy. The
    uniforms are drawn per (window, rollout, step) from the seed only, so two policies
    evaluated on the same windows share their random numbers (common random numbers: their
    paired difference has no action-draw noise where their greedy actions agree).

    Examples:
        >>> evaluation_policy_draws(np.array([0.5, 0.0]), 1, 2, 0.9), evaluation_policy_draws(np.array([0.95, 0.0]), 1, 2, 0.9)
        (1, 0)
    """
    if uniforms[0] < greedy_prob:
        return int(greedy)
    k = min(int(uniforms[1] * (n_actions - 1)), n_actions - 2)
    return k if k < greedy else k + 1


def ground_truth_value(
    q_fn: Callable[[TensorDictBase], torch.Tensor],
    test_td: TensorDictBase,
    windows: Windows,
    make_partner: Callable[[int], Any],
    cfg: GroundTruthConfig | None = None,
    *,
    gamma: float,
    greedy_prob: float,
    reward_cfg: Any = None,
    feature_cfg: Any = None,
    observation_transform: Callable[[torch.Tensor], torch.Tensor] | None = None,
    hop_s: float,
    mdp_cfg: Any = None,
) -> dict[str, Any]:
    """True values, by simulator rollouts, of the evaluation policy, the greedy policy and the
    behaviour policy on a sample of the OPE windows stratified by (dialog, agent) (the same
    sample for every policy), and by control variate over all of them.

    The truth is defined on the sampled window set: ``value`` is the mean over those windows
    of each window's expected discounted return under the evaluation policy, and ``value_se``
    its Monte-Carlo standard error (from ``n_rollouts`` rollouts per window). Compare an
    estimator with it on exactly the same windows (:func:`evaluation.evaluate.
    compare_with_truth`): window sampling then cancels and what is left is the estimator's
    error (plus ``value_se``). ``value_se_windows`` is the between-window SE, the extra
    uncertainty when the sample stands for all of the fold's windows.

    Args:
        q_fn: the Q-function (per-frame; recurrent Q-functions are not supported here).
        test_td: the test fold the windows were built on (reads ids, ``frame``, reward).
        windows: the OPE windows (:func:`evaluation.ope.make_windows`).
        make_partner: ``dialog index (the dataset's dialog id of test_td) -> InteractivePartner``
            with audio and the action space's ``action_names``. Called once per dialog
            with ``batch_rollouts = 1``, else up to ``batch_rollouts`` times per dialog (each
            rollout running at the same time needs its own simulator state): each call must
            return an independent partner.
        cfg: sample size, rollouts, seed, warm-up, tail, SE criterion, and how many
            rollouts run in lockstep (``batch_rollouts``).
        gamma: discount factor.
        greedy_prob: the evaluation policy's greedy probability.
        reward_cfg: ``RewardConfig`` the dataset was built with.
        feature_cfg: ``FeatureConfig`` the dataset was built with.
        observation_transform: what turns raw features into the Q-function's input (e.g. the
            fold's ``normalizer.transform``); ``None`` = identity.
        hop_s: frame hop in seconds (required: warm-up, tail and rewards are in frames of it).
        mdp_cfg: the ``MdpConfig`` the dataset was built with; needed (for
            ``own_action_max_run_s``) when the observation carries own-action columns
            (``mdp.own_action_state``): they are then rebuilt from the rollout's own actions
            (:class:`OwnActionState`) and appended to the streamed partner features.

    Returns:
        Scalars: ``value_full`` and ``value_full_se`` (the evaluation policy's value over all
        of the fold's windows by control variate, :func:`control_variate_value`; likewise
        ``greedy_value_full``/``_se``; ``behaviour_value_full`` = the mean recorded return of
        all windows), ``value``, ``value_se`` (Monte-Carlo SE; ``se`` and ``se_mc`` are the same
        number under their older names), ``value_se_windows``, ``relative_se``, ``se_ok``
        (1.0 if ``value_se <= cfg.max_relative_se * |value|``), ``greedy_value``,
        ``behaviour_value`` (recorded returns of the same windows), ``gain`` = greedy minus
        behaviour, paired per window (``greedy_gain`` the same), its ``gain_se`` (between
        windows; the greedy rollout is deterministic under common random numbers, so it has
        no Monte-Carlo error), ``eval_gain`` = value minus behaviour and its ``eval_gain_se``
        (Monte Carlo), ``behaviour_replay_max_abs_error``, counts and wall time. Lists:
        ``window_positions`` (into ``windows.starts``), ``window_values`` (per-window mean over
        rollouts), ``window_greedy``, ``window_behaviour``.

    Warns:
        RuntimeWarning: when the SE criterion is not met (or cannot be checked with one rollout).
    """
    from dyad.features import FeatureConfig, StreamingExtractor
    from dyad.rewards import RewardConfig

    cfg = cfg or GroundTruthConfig()
    if getattr(getattr(q_fn, "__self__", q_fn), "recurrent", False):
        raise ValueError("ground_truth_value: recurrent Q-functions need a sequence state; not supported")
    if cfg.n_rollouts < 1:
        raise ValueError(f"ground_truth.n_rollouts must be >= 1, got {cfg.n_rollouts}")
    reward_cfg = reward_cfg if reward_cfg is not None else RewardConfig()
    feature_cfg = feature_cfg if feature_cfg is not None else FeatureConfig()
    T = windows.horizon
    disc = _discounts(T, gamma).numpy()
    warm = int(round(cfg.warmup_s / hop_s))
    tail = int(round(cfg.tail_s / hop_s))
    order = windows.order
    rew_sorted_t = torch.as_tensor(test_td.get(schema.REWARD)).reshape(-1).double()[order]
    rew_sorted = rew_sorted_t.numpy()
    ids_all = {k: torch.as_tensor(test_td.get(k)).reshape(-1) for k in _ID_KEYS if k in test_td.keys()}
    pick = sample_windows(windows, cfg.n_windows, cfg.seed, strata=_window_strata(ids_all, windows))
    # the behaviour policy's truth on *every* window is its recorded return: the control variate
    recorded_all = window_returns(rew_sorted_t, windows, gamma)
    frames = torch.as_tensor(test_td.get(schema.FRAME)).reshape(-1)
    pool = _PartnerPool(make_partner)
    extractor = StreamingExtractor(feature_cfg)
    own_cols = _own_action_columns(test_td, int(extractor.n_features), mdp_cfg)
    t0 = time.perf_counter()
    n = len(pick)
    behaviour_rec = np.zeros(n)
    replay_err = 0.0
    n_checked = n if cfg.replay_check_windows is None else min(n, int(cfg.replay_check_windows))
    rk = dict(tail_frames=tail, reward_cfg=reward_cfg, hop_s=hop_s)
    if not 0.0 <= greedy_prob <= 1.0:
        raise ValueError(f"greedy_prob must be in [0, 1], got {greedy_prob}")
    if cfg.batch_rollouts < 1:
        raise ValueError(f"ground_truth.batch_rollouts must be >= 1, got {cfg.batch_rollouts}")
    if cfg.n_jobs == 0 or cfg.n_jobs < -1:
        raise ValueError(f"ground_truth.n_jobs must be >= 1 or -1 (all cores), got {cfg.n_jobs}")
    starts: list[_Window] = []
    for j, w in enumerate(pick):
        pos = int(windows.starts[w])
        row = int(order[pos])
        dialog, agent, start = int(ids_all[schema.DIALOG][row]), int(ids_all[schema.AGENT][row]), int(frames[row])
        ids = {k: v[row] for k, v in ids_all.items()}
        own0 = None if own_cols is None else own_cols[row]
        starts.append(_Window(j, dialog, agent, start, ids, own0))
        recorded = rew_sorted[pos : pos + T]
        behaviour_rec[j] = float(disc @ recorded)
        if j < n_checked:  # restore + behaviour replay reproduces the recorded rewards (common random numbers)
            replay, _, _ = rollout_rewards(pool.get(dialog), agent, start, T, None, warmup_frames=warm, **rk)
            replay_err = max(replay_err, float(np.abs(replay - recorded).max()))
    policy = _RolloutPolicy(q_fn, observation_transform, greedy_prob, cfg.seed, T,
                            None if own_cols is None else mdp_cfg.own_action_max_run_s, hop_s)
    run = _sequential_values if cfg.batch_rollouts == 1 else _lockstep_values
    n_jobs = _n_processes(cfg.n_jobs, n)
    if n_jobs == 1:
        greedy, ev = run(starts, pool, extractor, policy, cfg, warm, T, disc, rk)
    else:
        greedy, ev = _forked_values(n_jobs, starts, run, make_partner, lambda: StreamingExtractor(feature_cfg), policy, cfg,
                                    warm, T, disc, rk)
    seconds = time.perf_counter() - t0
    all_windows = n == windows.n_windows
    means = ev.mean(1)
    value = float(means.mean())
    R = cfg.n_rollouts
    # Monte-Carlo SE of the mean over this window set: within-window variances, pooled
    se_mc = math.sqrt(float(ev.var(1, ddof=1).mean()) / (R * n)) if R > 1 else float("nan")
    eval_gain = means - behaviour_rec  # the recorded return is exact: only the rollouts carry MC noise
    gain = greedy - behaviour_rec

    def between(x: np.ndarray) -> float:
        if all_windows:
            return 0.0
        return float(x.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan")

    mc_var = float(ev.var(1, ddof=1).mean()) / R if R > 1 else 0.0
    behaviour_full = float(recorded_all.mean())
    value_full, value_full_se = control_variate_value(means, behaviour_rec, behaviour_full, windows.n_windows, mc_var)
    greedy_full, greedy_full_se = control_variate_value(greedy, behaviour_rec, behaviour_full, windows.n_windows, 0.0)
    rel = se_mc / abs(value) if value != 0 and math.isfinite(se_mc) else float("nan")
    se_ok = bool(math.isfinite(rel) and rel <= cfg.max_relative_se)
    if not se_ok:
        warnings.warn(
            f"ground truth: Monte-Carlo SE {se_mc:.4g} of the value {value:.4g} is "
            + (f"{rel:.1%} of it, above ground_truth.max_relative_se={cfg.max_relative_se:.1%}" if math.isfinite(rel)
               else "unknown (n_rollouts must be >= 2 to estimate it)")
            + f" ({n} windows x {R} rollouts): raise ground_truth.n_rollouts or n_windows",
            RuntimeWarning,
            stacklevel=2,
        )
    return {
        "value": value,
        "value_se": se_mc,
        "se": se_mc,
        "se_mc": se_mc,
        "value_se_windows": between(means),
        "relative_se": rel,
        "max_relative_se": float(cfg.max_relative_se),
        "se_ok": float(se_ok),
        "value_full": value_full,
        "value_full_se": value_full_se,
        "behaviour_value_full": behaviour_full,
        "greedy_value_full": greedy_full,
        "greedy_value_full_se": greedy_full_se,
        "greedy_value": float(greedy.mean()),
        "greedy_se": between(greedy),
        "behaviour_value": float(behaviour_rec.mean()),
        "behaviour_replay_max_abs_error": replay_err,
        "behaviour_replay_windows": int(n_checked),
        "gain": float(gain.mean()),
        "gain_se": between(gain),
        "greedy_gain": float(gain.mean()),
        "greedy_gain_se": between(gain),
        "eval_gain": float(eval_gain.mean()),
        "eval_gain_se": se_mc,
        "n_windows": int(n),
        "n_windows_total": int(windows.n_windows),
        "n_rollouts": int(R),
        "seconds": seconds,
        "seconds_per_window": seconds / max(n, 1),
        "window_positions": pick.tolist(),
        "window_values": means.tolist(),
        "window_greedy": greedy.tolist(),
        "window_behaviour": behaviour_rec.tolist(),
    }



# --- the rollouts of all sampled windows: sequential (reference) and lockstep --------------------
class _Window:
    """One sampled window start: its position j in the sample, where it is, its ids."""

    def __init__(self, j: int, dialog: int, agent: int, start: int, ids: dict[str, torch.Tensor], own0: np.ndarray | None) -> None:
        self.j, self.dialog, self.agent, self.start, self.ids, self.own0 = j, dialog, agent, start, ids, own0


class _PartnerPool:
    """Simulated partners per dialog, built by ``make_partner`` once and reused: ``get(d)`` is the
    dialog's first partner (warm-ups, behaviour replays, the sequential rollouts); ``take(d, i)``
    the i-th of the partners of one lockstep group (each rollout running at the same time needs
    its own simulator state, so a dialog gets up to ``batch_rollouts`` partners)."""

    def __init__(self, make_partner: Callable[[int], Any]) -> None:
        self.make = make_partner
        self.partners: dict[int, list[Any]] = {}

    def get(self, dialog: int) -> Any:
        return self.take(dialog, 0)

    def take(self, dialog: int, i: int) -> Any:
        have = self.partners.setdefault(dialog, [])
        while len(have) <= i:
            have.append(self.make(dialog))
        return have[i]

    def drop(self, dialog: int) -> None:
        self.partners.pop(dialog, None)


class _RolloutPolicy:
    """The greedy and the evaluation policy of the rollouts, on one row or a batch of rows.

    The evaluation policy's action at step k of rollout m of window j comes from the uniforms
    ``default_rng([seed, j, m]).random((T, 2))[k]`` (common random numbers), whatever the path."""

    def __init__(self, q_fn: Callable, transform: Callable | None, greedy_prob: float, seed: int, horizon: int,
                 own_max_run_s: float | None, hop_s: float) -> None:
        self.q_fn, self.transform, self.greedy_prob = q_fn, transform, greedy_prob
        self.seed, self.horizon, self.own_max_run_s, self.hop_s = seed, horizon, own_max_run_s, hop_s

    def uniforms(self, j: int, m: int) -> np.ndarray:
        return np.random.default_rng([self.seed, j, m]).random((self.horizon, 2))

    def own_state(self, win: _Window) -> OwnActionState | None:
        if win.own0 is None:
            return None
        return OwnActionState(win.own0, hop_s=self.hop_s, max_run_s=self.own_max_run_s)

    def q_values(self, ids: Mapping[str, torch.Tensor], obs: np.ndarray, frames: np.ndarray) -> torch.Tensor:
        """``[B, A]`` Q-values of ``obs`` ``[B, F]`` (ids stacked ``[B]``), checked."""
        x = torch.as_tensor(obs, dtype=torch.float32)
        if self.transform is not None:
            x = torch.as_tensor(self.transform(x), dtype=torch.float32)
        td = TensorDict({schema.OBSERVATION: x}, batch_size=[x.shape[0]])
        for k, v in ids.items():
            td.set(k, v.reshape(x.shape[0]))
        td.set(schema.FRAME, torch.as_tensor(frames, dtype=torch.long).reshape(x.shape[0]))
        q = self.q_fn(td).detach()
        if x.shape[0] > 1 and (q.ndim != 2 or q.shape[0] != x.shape[0]):
            raise ValueError(f"q_fn returned Q-values of shape {tuple(q.shape)} for a batch of {x.shape[0]} rows; "
                             f"expected ({x.shape[0]}, n_actions)")
        q = q.reshape(x.shape[0], -1)  # one row: any shape of A values, as before
        if q.shape[1] < 2:
            raise ValueError(f"q_fn returns {q.shape[1]} action values; the evaluation policy needs >= 2")
        if not bool(torch.isfinite(q).all()):
            bad = int(frames[int(torch.nonzero(~torch.isfinite(q).all(1))[0, 0])])
            raise ValueError(f"non-finite Q-values at frame {bad} of a ground-truth rollout (diverged network?)")
        return q

    def act(self, q: torch.Tensor, uniforms: list[np.ndarray | None], k: int) -> np.ndarray:
        """Actions of a batch: greedy where ``uniforms[b]`` is None, else the evaluation policy's draw."""
        g = q.argmax(1).numpy()
        width = int(q.shape[1])
        return np.array([int(g[b]) if u is None else evaluation_policy_draws(u[k], int(g[b]), width, self.greedy_prob)
                         for b, u in enumerate(uniforms)], dtype=np.int64)


def _obs(row: np.ndarray, own: OwnActionState | None) -> np.ndarray:
    return row if own is None else np.concatenate([np.asarray(row, dtype=np.float32), own.state()])


def _sequential_values(starts: list[_Window], pool: _PartnerPool, extractor: Any, policy: _RolloutPolicy,
                       cfg: GroundTruthConfig, warm: int, T: int, disc: np.ndarray, rk: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(greedy [n], evaluation [n, R])`` returns, one rollout after the other (the reference
    path, ``batch_rollouts = 1``): per window one warm-up, the greedy rollout, R rollouts."""
    n, R = _n_slots(starts), cfg.n_rollouts
    greedy, ev = np.zeros(n), np.zeros((n, R))
    for win in starts:
        ws = _WindowStart(pool.get(win.dialog), win.agent, win.start, extractor, warm)
        ids1 = {k: v.reshape(1) for k, v in win.ids.items()}

        def choose_with(u: np.ndarray | None) -> Callable[[np.ndarray, int], int]:
            own = policy.own_state(win)
            step = iter(range(T))

            def choose(row: np.ndarray, frame: int) -> int:
                q = policy.q_values(ids1, _obs(row, own)[None], np.array([frame]))
                a = int(policy.act(q, [u], next(step))[0])
                if own is not None:
                    own.push(a)
                return a

            return choose

        g_r, _ = ws.rollout(T, choose_with(None), **rk)
        greedy[win.j] = float(disc @ g_r)
        for m in range(R):
            e_r, _ = ws.rollout(T, choose_with(policy.uniforms(win.j, m)), **rk)
            ev[win.j, m] = float(disc @ e_r)
    return greedy, ev


class _StreamList:
    """``MultiStreamExtractor``'s push over extractors that are not ``StreamingExtractor``s
    (a custom or test extractor): one push per stream."""

    def __init__(self, extractors: list[Any]) -> None:
        self.streams = [copy.deepcopy(e) for e in extractors]

    def push(self, chunks: np.ndarray) -> np.ndarray:
        outs = [s.push(c) for s, c in zip(self.streams, chunks)]
        k = min(len(o) for o in outs)
        return np.stack([np.asarray(o)[len(o) - k :] for o in outs]) if k else np.zeros((len(outs), 0, 0))


def _fork_streams(extractors: list[Any]) -> Any:
    from dyad.features.streaming import MultiStreamExtractor, StreamingExtractor

    if all(type(e) is StreamingExtractor for e in extractors):
        return MultiStreamExtractor.from_extractors(extractors)
    return _StreamList(extractors)


def _lockstep_values(starts: list[_Window], pool: _PartnerPool, extractor: Any, policy: _RolloutPolicy,
                     cfg: GroundTruthConfig, warm: int, T: int, disc: np.ndarray, rk: dict) -> tuple[np.ndarray, np.ndarray]:
    """The returns of :func:`_sequential_values`, with up to ``cfg.batch_rollouts`` rollouts
    (of any windows) advanced together: each step one push of all their partner channels
    through a :class:`dyad.features.streaming.MultiStreamExtractor`, one Q-function call on
    all their rows, then one ``step`` of each rollout's own simulated partner."""
    n, R, B = _n_slots(starts), cfg.n_rollouts, int(cfg.batch_rollouts)
    greedy, ev = np.zeros(n), np.zeros((n, R))
    # window-major: (window, -1 = greedy), (window, 0..R-1); a window's warm-up is reused by all
    jobs = [(win, m) for win in starts for m in range(-1, R)]
    last_use = {win.dialog: i for i, (win, _) in enumerate(jobs)}
    snapshots: dict[int, _WindowStart] = {}
    left = {win.j: R + 1 for win in starts}
    for lo in range(0, len(jobs), B):
        group = jobs[lo : lo + B]
        for win, _ in group:
            if win.j not in snapshots:
                snapshots[win.j] = _WindowStart(pool.get(win.dialog), win.agent, win.start, extractor, warm)
        used: dict[int, int] = {}
        partners, forks, rows, owns, us = [], [], [], [], []
        for win, m in group:
            i = used[win.dialog] = used.get(win.dialog, -1) + 1
            p = pool.take(win.dialog, i)
            p.restore(win.start + 1)  # the recording's state after frame `start`, where the warm-up ends
            ws = snapshots[win.j]
            partners.append(p)
            forks.append(ws.extractor)
            rows.append(ws.row)
            owns.append(policy.own_state(win))
            us.append(None if m < 0 else policy.uniforms(win.j, m))
            left[win.j] -= 1
            if not left[win.j]:
                del snapshots[win.j]
        streams = _fork_streams(forks)
        ids = {k: torch.stack([win.ids[k] for win, _ in group]) for k in group[0][0].ids}
        first = np.array([win.start for win, _ in group])
        agents = [win.agent for win, _ in group]
        row = np.stack(rows)
        for k in range(T):
            obs = np.stack([_obs(r, o) for r, o in zip(row, owns)]) if owns[0] is not None else row
            a = policy.act(policy.q_values(ids, obs, first + k), us, k)
            chunks = []
            for b, p in enumerate(partners):
                if owns[b] is not None:
                    owns[b].push(int(a[b]))
                acts = [FOLLOW_BEHAVIOUR, FOLLOW_BEHAVIOUR]
                acts[agents[b]] = int(a[b])
                chunks.append(np.asarray(p.step(acts).audio)[1 - agents[b]])
            out = streams.push(np.stack(chunks))
            if k + 1 < T and out.shape[1] == 0:
                raise RuntimeError(f"no state row at frame {int(first[0]) + k + 1}: the extractor emitted nothing")
            if out.shape[1]:
                row = out[:, -1]
        for b, ((win, m), p) in enumerate(zip(group, partners)):
            for _ in range(rk["tail_frames"]):
                p.step([FOLLOW_BEHAVIOUR, FOLLOW_BEHAVIOUR])
            ret = float(disc @ _window_rewards(p, win.agent, win.start, T, rk["reward_cfg"], rk["hop_s"]))
            if m < 0:
                greedy[win.j] = ret
            else:
                ev[win.j, m] = ret
        for d in {win.dialog for win, _ in group}:
            if last_use[d] < lo + B:  # no later job needs this dialog: free its simulators
                pool.drop(d)
    return greedy, ev



def _n_slots(starts: list[_Window]) -> int:
    """Length of the result arrays: indexed by the window's position j in the whole sample."""
    return max((w.j for w in starts), default=-1) + 1


def _n_processes(n_jobs: int, n_windows: int) -> int:
    import os

    want = (os.cpu_count() or 1) if n_jobs == -1 else int(n_jobs)
    return max(1, min(want, n_windows))


#: What the forked workers of :func:`_forked_values` read (set before the fork, cleared after).
_FORKED: dict[str, Any] = {}


def _forked_shard(i: int) -> tuple[list[int], np.ndarray, np.ndarray]:
    st = _FORKED
    torch.set_num_threads(st["threads"])
    starts = st["shards"][i]
    greedy, ev = st["run"](starts, _PartnerPool(st["make_partner"]), st["new_extractor"](), *st["args"])
    js = [w.j for w in starts]
    return js, greedy[js], ev[js]


def _forked_values(n_jobs: int, starts: list[_Window], run: Callable, make_partner: Callable[[int], Any],
                   new_extractor: Callable[[], Any], policy: _RolloutPolicy, cfg: GroundTruthConfig, warm: int, T: int,
                   disc: np.ndarray, rk: dict) -> tuple[np.ndarray, np.ndarray]:
    """``run`` on ``n_jobs`` contiguous shards of the windows in forked processes (each with its
    own partners and extractor). A window's values depend only on the window (its uniforms
    are keyed by its position j in the whole sample), so the numbers are those of one process.

    The workers are forked, so ``q_fn`` and ``make_partner`` (closures, often) need no
    pickling; only the returns travel back. POSIX only (the ``fork`` start method)."""
    import multiprocessing

    try:
        ctx = multiprocessing.get_context("fork")
    except ValueError:
        raise ValueError("ground_truth.n_jobs > 1 needs the 'fork' start method (POSIX); use n_jobs=1") from None
    shards = [list(part) for part in np.array_split(np.arange(len(starts)), n_jobs) if len(part)]
    _FORKED.update(shards=[[starts[i] for i in part] for part in shards], run=run, make_partner=make_partner,
                   new_extractor=new_extractor, args=(policy, cfg, warm, T, disc, rk), threads=torch.get_num_threads())
    try:
        with ctx.Pool(len(shards)) as workers:
            results = workers.map(_forked_shard, range(len(shards)))
    finally:
        _FORKED.clear()
    n = _n_slots(starts)
    greedy, ev = np.zeros(n), np.zeros((n, cfg.n_rollouts))
    for js, g, e in results:
        greedy[js], ev[js] = g, e
    return greedy, ev

def _window_strata(ids_all: Mapping[str, torch.Tensor], windows: Windows) -> np.ndarray | None:
    """Stratum of every window for the truth's sample: its (dialog, agent) pair (else its
    episode, which is one (dialog, agent) trajectory; None without either)."""
    first = windows.order[windows.starts]
    if schema.DIALOG in ids_all and schema.AGENT in ids_all:
        d = ids_all[schema.DIALOG][first].long().numpy()
        a = ids_all[schema.AGENT][first].long().numpy()
        return d * (int(a.max()) + 1 if a.size else 1) + a
    if schema.EPISODE in ids_all:
        return ids_all[schema.EPISODE][first].long().numpy()
    return None


def _own_action_columns(test_td: TensorDictBase, n_features: int, mdp_cfg: Any) -> np.ndarray | None:
    """The dataset's own-action columns ``[N, A + 1]`` if the observation carries them, else None."""
    width = int(test_td.get(schema.OBSERVATION).shape[-1])
    if width == n_features:
        return None
    if schema.OWN_ACTION_STATE not in test_td.keys():
        raise ValueError(
            f"ground_truth_value: observations have {width} columns but the streaming extractor gives "
            f"{n_features} partner features, and test_td has no {schema.OWN_ACTION_STATE!r} key to explain "
            "the extra columns (is feature_cfg the one the dataset was built with?)"
        )
    own = torch.as_tensor(test_td.get(schema.OWN_ACTION_STATE)).reshape(len(test_td), -1).double().numpy()
    if width != n_features + own.shape[1]:
        raise ValueError(
            f"ground_truth_value: observations have {width} columns, expected {n_features} partner features "
            f"+ {own.shape[1]} own-action columns = {n_features + own.shape[1]}"
        )
    if mdp_cfg is None or getattr(mdp_cfg, "own_action_max_run_s", None) is None:
        raise ValueError(
            "ground_truth_value: the observations carry own-action columns (mdp.own_action_state); "
            "pass mdp_cfg= the MdpConfig the dataset was built with (its own_action_max_run_s)"
        )
    return own


def estimator_errors(ope: Mapping[str, Mapping[str, Any]], truth: float, replicates: Mapping[str, torch.Tensor] | None = None) -> dict[str, dict[str, float]]:
    """Error of every estimator against the true value.

    Args:
        ope: ``{estimator: {"value": ...}}``.
        truth: the true value (:func:`ground_truth_value` ``["value"]``).
        replicates: optional bootstrap replicates per estimator (default: the
            ``"replicates"`` entry of each ``ope`` block, which :func:`evaluation.evaluate.
            evaluate_policy` keeps); then ``rmse = sqrt(mean_b (V_b - truth)^2)`` (bias and
            bootstrap spread together).

    Returns:
        ``{estimator: {"bias": V - truth, "rmse": ...}}`` (``rmse = |bias|`` without replicates).
    """
    out: dict[str, dict[str, float]] = {}
    for name, res in ope.items():
        bias = float(res["value"]) - truth
        rmse = abs(bias)
        reps = replicates.get(name) if replicates is not None else res.get("replicates")
        if reps is not None:
            r = torch.as_tensor(reps).double()
            r = r[torch.isfinite(r)]
            if r.numel():
                rmse = float(torch.sqrt(((r - truth) ** 2).mean()))
        out[name] = {"bias": bias, "rmse": rmse}
    return out
