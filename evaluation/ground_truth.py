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

Standard errors: with every OPE window rolled out the only noise is Monte Carlo
(``se_mc``); with a uniform sample of windows ``se`` = std of per-window means / sqrt(n),
which covers both window sampling and Monte Carlo.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase

from dyad.mdp import schema
from evaluation.config import GroundTruthConfig
from evaluation.ope import Windows, _discounts, evaluation_policy_probs

__all__ = ["sample_windows", "rollout_rewards", "ground_truth_value", "estimator_errors", "OwnActionState"]

FOLLOW_BEHAVIOUR = -1
_ID_KEYS = (schema.AGENT, schema.SPEAKER, schema.ROLE, schema.DIALOG, schema.SESSION, schema.EPISODE)


def sample_windows(windows: Windows, n: int | None, seed: int) -> np.ndarray:
    """Sorted positions (into ``windows.starts``) of a uniform sample of ``n`` windows
    without replacement (all windows if ``n`` is None or >= their number)."""
    nw = windows.n_windows
    if n is None or n >= nw:
        return np.arange(nw)
    return np.sort(np.random.default_rng(seed).choice(nw, size=n, replace=False))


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
    from dyad.rewards import agent_rewards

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
    dialog = partner.dialog_so_far(include_open=True)
    r = np.asarray(agent_rewards(dialog, reward_cfg, hop_s=hop_s), dtype=np.float64)[agent]
    if r.shape[0] < start + horizon + 1:
        raise RuntimeError(f"rewards cover {r.shape[0]} frames, the window needs {start + horizon + 1}")
    return r[start + 1 : start + horizon + 1], actions, (np.stack(rows) if rows else np.zeros((0, 0)))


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


def _with_own_action(choose: Callable[[np.ndarray, int], int], own: OwnActionState) -> Callable[[np.ndarray, int], int]:
    """``choose`` on ``[partner features, own-action columns]``, advancing the own-action state."""

    def wrapped(row: np.ndarray, frame: int) -> int:
        a = int(choose(np.concatenate([np.asarray(row, dtype=np.float32), own.state()]), frame))
        own.push(a)
        return a

    return wrapped


def _row_td(ids: Mapping[str, torch.Tensor], obs: np.ndarray, frame: int, transform: Callable | None) -> TensorDict:
    x = torch.as_tensor(obs, dtype=torch.float32)[None]
    if transform is not None:
        x = torch.as_tensor(transform(x), dtype=torch.float32)
    td = TensorDict({schema.OBSERVATION: x}, batch_size=[1])
    for k, v in ids.items():
        td.set(k, v.reshape(1))
    td.set(schema.FRAME, torch.tensor([frame], dtype=torch.long))
    return td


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
    hop_s: float = 0.025,
    mdp_cfg: Any = None,
) -> dict[str, Any]:
    """True values, by simulator rollouts, of the evaluation policy, the greedy policy and the
    behaviour policy on a sample of the OPE windows.

    Args:
        q_fn: the Q-function (per-frame; recurrent Q-functions are not supported here).
        test_td: the test fold the windows were built on (reads ids, ``frame``, reward).
        windows: the OPE windows (:func:`evaluation.ope.make_windows`).
        make_partner: ``dialog index (the dataset's dialog id of test_td) -> InteractivePartner``
            with audio and the action space's ``action_names``.
        cfg: sample size, rollouts, seed, warm-up and tail.
        gamma: discount factor.
        greedy_prob: the evaluation policy's greedy probability.
        reward_cfg: ``RewardConfig`` the dataset was built with.
        feature_cfg: ``FeatureConfig`` the dataset was built with.
        observation_transform: what turns raw features into the Q-function's input (e.g. the
            fold's ``normalizer.transform``); ``None`` = identity.
        hop_s: frame hop.
        mdp_cfg: the ``MdpConfig`` the dataset was built with; needed (for
            ``own_action_max_run_s``) when the observation carries own-action columns
            (``mdp.own_action_state``): they are then rebuilt from the rollout's own actions
            (:class:`OwnActionState`) and appended to the streamed partner features.

    Returns:
        ``value``/``se``/``se_mc`` (evaluation policy), ``greedy_value``/``greedy_se``,
        ``behaviour_value`` (recorded returns of the same windows),
        ``behaviour_replay_max_abs_error`` (replay vs dataset rewards, the restore check),
        ``greedy_gain``/``greedy_gain_se`` (greedy minus behaviour, paired per window),
        counts and wall time.
    """
    from dyad.features import FeatureConfig, StreamingExtractor
    from dyad.rewards import RewardConfig

    cfg = cfg or GroundTruthConfig()
    if getattr(getattr(q_fn, "__self__", q_fn), "recurrent", False):
        raise ValueError("ground_truth_value: recurrent Q-functions need a sequence state; not supported")
    reward_cfg = reward_cfg if reward_cfg is not None else RewardConfig()
    feature_cfg = feature_cfg if feature_cfg is not None else FeatureConfig()
    T = windows.horizon
    disc = _discounts(T, gamma).numpy()
    warm = int(round(cfg.warmup_s / hop_s))
    tail = int(round(cfg.tail_s / hop_s))
    pick = sample_windows(windows, cfg.n_windows, cfg.seed)
    order = windows.order
    rew_sorted = torch.as_tensor(test_td.get(schema.REWARD)).reshape(-1).double()[order].numpy()
    ids_all = {k: torch.as_tensor(test_td.get(k)).reshape(-1) for k in _ID_KEYS if k in test_td.keys()}
    frames = torch.as_tensor(test_td.get(schema.FRAME)).reshape(-1)
    rng = np.random.default_rng(cfg.seed + 1)
    partners: dict[int, Any] = {}
    extractor = StreamingExtractor(feature_cfg)
    own_cols = _own_action_columns(test_td, int(extractor.n_features), mdp_cfg)
    t0 = time.perf_counter()
    ev = np.zeros((len(pick), cfg.n_rollouts))
    greedy = np.zeros(len(pick))
    behaviour_rec = np.zeros(len(pick))
    replay_err = 0.0
    for j, w in enumerate(pick):
        pos = int(windows.starts[w])
        row = int(order[pos])
        dialog, agent, start = int(ids_all[schema.DIALOG][row]), int(ids_all[schema.AGENT][row]), int(frames[row])
        ids = {k: v[row] for k, v in ids_all.items()}
        if dialog not in partners:
            partners[dialog] = make_partner(dialog)
        partner = partners[dialog]
        recorded = rew_sorted[pos : pos + T]
        behaviour_rec[j] = float(disc @ recorded)
        kw = dict(warmup_frames=warm, tail_frames=tail, reward_cfg=reward_cfg, hop_s=hop_s)
        replay, _, _ = rollout_rewards(partner, agent, start, T, None, **kw)
        replay_err = max(replay_err, float(np.abs(replay - recorded).max()))

        def q_row(obs: np.ndarray, frame: int) -> torch.Tensor:
            return q_fn(_row_td(ids, obs, frame, observation_transform)).detach().reshape(1, -1)

        def with_own(choose: Callable[[np.ndarray, int], int]) -> Callable[[np.ndarray, int], int]:
            if own_cols is None:
                return choose
            return _with_own_action(choose, OwnActionState(own_cols[row], hop_s=hop_s, max_run_s=mdp_cfg.own_action_max_run_s))

        g_r, _, _ = rollout_rewards(
            partner, agent, start, T, with_own(lambda o, f: int(q_row(o, f).argmax())), extractor=extractor, **kw
        )
        greedy[j] = float(disc @ g_r)
        for m in range(cfg.n_rollouts):
            draw = np.random.default_rng([cfg.seed, j, m])  # reproducible per (window, rollout)

            def sample(o: np.ndarray, f: int) -> int:
                p = evaluation_policy_probs(q_row(o, f), greedy_prob)[0].numpy()
                return int(draw.choice(p.size, p=p / p.sum()))

            e_r, _, _ = rollout_rewards(partner, agent, start, T, with_own(sample), extractor=extractor, **kw)
            ev[j, m] = float(disc @ e_r)
    del rng
    n = len(pick)
    all_windows = n == windows.n_windows
    means = ev.mean(1)
    se_mc = math.sqrt(float(ev.var(1, ddof=1).mean()) / (cfg.n_rollouts * n)) if cfg.n_rollouts > 1 else float("nan")
    se_between = float(means.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan")
    gain = greedy - behaviour_rec
    return {
        "value": float(means.mean()),
        "se": se_mc if all_windows else se_between,
        "se_mc": se_mc,
        "greedy_value": float(greedy.mean()),
        "greedy_se": 0.0 if all_windows else (float(greedy.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan")),
        "behaviour_value": float(behaviour_rec.mean()),
        "behaviour_replay_max_abs_error": replay_err,
        "greedy_gain": float(gain.mean()),
        "greedy_gain_se": 0.0 if all_windows else (float(gain.std(ddof=1) / math.sqrt(n)) if n > 1 else float("nan")),
        "n_windows": int(n),
        "n_windows_total": int(windows.n_windows),
        "n_rollouts": int(cfg.n_rollouts),
        "seconds": time.perf_counter() - t0,
    }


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
