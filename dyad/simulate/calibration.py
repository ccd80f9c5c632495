"""Reference policies and ground-truth returns on the simulator (restore + rollout).

The simulator's response model is known, so the true value of a policy can be measured:
restore a recorded dialog at a window start, let the agent speaker follow the policy while
its partner follows the behaviour policy, and sum the discounted rewards of the rollout with
the platform's reward definition (``dyad.rewards.agent_rewards``: the partner's pace).

Reference policies: :class:`OraclePolicy` (laughs at each of the partner's laughable cues, with
natural durations; ``duration_frames=1``: for one frame only, the ``one_frame`` reference),
:class:`TurnEndPolicy` (cue-blind: laughs the same way at the end of every
partner turn, laughable or not), :class:`ConstantPolicy` (always / never laugh) and
:data:`BEHAVIOUR` (the recorded behaviour policy; its rollout reproduces the recording).
Besides the return, each rollout reports the partner's mean latent engagement over the
window (:func:`rollout`), so the platform reward can be checked against the latent truth.

Examples:
    >>> from dyad.simulate.partner import InteractivePartner
    >>> p = InteractivePartner(seed=0, dialog_index=0, duration_s=60.0, audio=False)
    >>> v = policy_values(p, 0, OraclePolicy(p.cfg), [0, 800], horizon=250, reward_fn=my_rewards)  # doctest: +SKIP
"""

from __future__ import annotations

import math
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from dyad.corpus.model import Dialog
from dyad.simulate.behaviour import LaughDurations
from dyad.simulate.config import SimConfig
from dyad.simulate.rng import FrameStream, Stream

__all__ = [
    "Policy", "OraclePolicy", "TurnEndPolicy", "ConstantPolicy", "BEHAVIOUR", "rollout", "rollout_return",
    "policy_values", "policy_rollouts", "default_reward_fn", "REFERENCE_POLICIES",
    "PAPER_FIGURES", "with_overrides", "window_starts", "laugh_durations", "listening_laugh_share", "switch_gaps", "corpus_figures", "policy_margins",
]

RewardFn = Callable[[Dialog], np.ndarray]


class Policy(Protocol):
    """``policy(partner, agent) -> action index`` for the frame ``partner.frame``; ``reset()`` between rollouts."""

    def __call__(self, partner: Any, agent: int) -> int: ...

    def reset(self) -> None: ...


class _Behaviour:
    """The recorded behaviour policy (action ``-1``)."""

    def __call__(self, partner: Any, agent: int) -> int:
        return -1

    def reset(self) -> None:
        pass


#: The behaviour policy of the recording.
BEHAVIOUR = _Behaviour()


class ConstantPolicy:
    """Always the same action (``ConstantPolicy(1)``: always laugh; ``ConstantPolicy(0)``: never)."""

    def __init__(self, action: int) -> None:
        self.action = int(action)

    def __call__(self, partner: Any, agent: int) -> int:
        return self.action

    def reset(self) -> None:
        pass


class _LaughInWindow:
    """Laughs, with a natural (behaviour-distributed) duration, at the first frame of each
    window that :meth:`_window` names; never otherwise. Subclasses say which windows.

    The duration's quantile is the frame-keyed uniform of the oracle's stream, so two such
    policies that laugh at the same frame laugh for the same time (common random numbers).
    """

    def __init__(self, cfg: SimConfig, laugh_action: int = 1, seed: int = 0, duration_frames: int | None = None) -> None:
        self.durations = LaughDurations(cfg.laugh)
        if duration_frames is not None and duration_frames < 1:
            raise ValueError(f"duration_frames must be >= 1 (or None: natural durations), got {duration_frames}")
        #: a fixed laugh length in frames instead of the natural durations (None: natural)
        self.duration_frames = duration_frames
        self.hop = cfg.hop_s
        self.pre = int(round(cfg.engagement.cue_pre_s / cfg.hop_s))
        self.post = int(round(cfg.engagement.cue_post_s / cfg.hop_s))
        self.laugh_action = int(laugh_action)
        self.seed = int(seed)
        self.reset()

    def reset(self) -> None:
        self._end = -1
        self._key: int | None = None

    def _window(self, partner: Any, agent: int) -> tuple[int, int, int] | None:
        """``(first, last, key)`` frames of the current window (``key`` identifies it), or None."""
        raise NotImplementedError

    def __call__(self, partner: Any, agent: int) -> int:
        t = partner.frame
        if t < self._end:
            return self.laugh_action
        window = self._window(partner, agent)
        if window is not None and window[0] <= t <= window[1] and self._key != window[2]:
            u = FrameStream(self.seed, partner.dialog_index, agent, Stream.ORACLE, 4).block(t, 1)[0, 0]
            n = self.duration_frames or max(1, int(round(self.durations.seconds(float(u)) / self.hop)))
            self._end = t + n
            self._key = window[2]
            return self.laugh_action
        return 0


class OraclePolicy(_LaughInWindow):
    """Laughs at each laughable cue of the partner, with a natural (behaviour-distributed) duration.

    It reads the latent cue window (``partner.cue_window``), starts a laugh at the first frame
    of the window (``engagement.cue_pre_s`` before the end of the partner's laughable turn),
    and never laughs otherwise.

    Args:
        cfg: simulator config (laugh durations).
        laugh_action: the action index of ``"laugh"``.
        seed: seed of the oracle's own duration draws (counter-based, keyed by frame).
        duration_frames: a fixed laugh length instead of the natural durations
            (``duration_frames=1``: the one-frame-at-cue reference, which exploits a timed
            credit given at the laugh's onset; ``engagement.min_timed_laugh_s`` denies it).
    """

    def _window(self, partner: Any, agent: int) -> tuple[int, int, int] | None:
        first, last, used = partner.cue_window(1 - agent)
        return None if used else (first, last, first)


class TurnEndPolicy(_LaughInWindow):
    """Cue-blind reference: laughs at the end of *every* partner turn, laughable or not.

    It laughs exactly as :class:`OraclePolicy` would if every turn were laughable: at the first
    frame of the window ``[end - cue_pre_s, end + cue_post_s]`` around the (planned) end of
    each of the partner's turns (``partner.turn_end``), with a natural duration drawn from the
    same frame-keyed stream as the oracle's (at a laughable cue both laugh at the same frame
    for the same time). The only thing it does not know is whether the turn ended with the
    laughable cue, so the oracle's margin over it is the value of reading the cue.

    Args:
        cfg: simulator config (laugh durations, cue window).
        laugh_action: the action index of ``"laugh"``.
        seed: seed of the duration draws (the oracle's stream).

    Examples:
        >>> from dyad.simulate.partner import InteractivePartner
        >>> p = InteractivePartner(seed=0, dialog_index=0, duration_s=30.0, audio=False)
        >>> pol = TurnEndPolicy(p.cfg)
        >>> acts = []
        >>> for _ in range(400):
        ...     acts.append(pol(p, 0))
        ...     _ = p.step([acts[-1], -1])
        >>> sum(acts) > 0
        True
    """

    def _window(self, partner: Any, agent: int) -> tuple[int, int, int] | None:
        end = partner.turn_end(1 - agent)
        return None if end < 0 else (end - self.pre, end + self.post, end)


def default_reward_fn() -> RewardFn:
    """``dyad.rewards.agent_rewards`` with its default config, mutual gaze always two-sided.

    Both simulated speakers' gaze is observed, but a rollout's dialog is cut short: with
    ``gaze_sides="auto"`` a speaker who has not completed a gaze yet would make the other's
    mutual gaze one-sided in the rollout and not in the full recording. ``"two"`` gives the
    full recording's rewards on every prefix.
    """
    from dyad.rewards import RewardConfig, agent_rewards

    cfg = RewardConfig(gaze_sides="two")
    return lambda dialog: agent_rewards(dialog, cfg)


def rollout(
    partner: Any,
    agent: int,
    policy: Policy,
    start: int,
    horizon: int = 250,
    gamma: float = 0.99,
    reward_fn: RewardFn | None = None,
    max_lookahead: int = 800,
) -> tuple[float, float]:
    """Ground-truth discounted return of ``policy`` for ``agent`` from frame ``start``, and the
    partner's mean latent engagement over the window.

    The return is ``sum_{k < horizon} gamma**k * r[agent, start + k]`` where ``r`` is
    ``reward_fn`` on the rolled-out dialog (the recording before ``start``, the rollout after
    it); the engagement is the mean of the partner's ``e`` after each of the ``horizon``
    frames (what the reward is a noisy, delayed measurement of).

    Args:
        partner: an :class:`~dyad.simulate.partner.InteractivePartner`.
        agent: the speaker the policy controls; the other follows the behaviour policy.
        policy: the policy.
        start: window start frame.
        horizon: window length in frames.
        gamma: discount.
        reward_fn: ``dialog -> (2, T)`` rewards; default :func:`default_reward_fn`.
        max_lookahead: at most this many frames are simulated past the window so that turns
            and gaze open at its end complete (their CEs may date from inside the window).

    Returns:
        ``(return, mean partner engagement)``.
    """
    reward_fn = reward_fn or default_reward_fn()
    partner.restore(start)
    policy.reset()
    actions = [-1, -1]
    end = start + horizon
    e_sum = 0.0
    for _ in range(horizon):
        actions[agent] = policy(partner, agent)
        e_sum += float(partner.step(actions).engagement[1 - agent])
    # Turns and gaze still open at the window end can complete CEs dated inside the window
    # (an adjacency pair dates from the response onset): run on until they are complete,
    # including those starting in frame ``end``, whose onset time is the window's last stamp.
    # At least one frame: a backchannel whose last frame is the window's last is closed (and
    # its CE, dated at the window end, known) only in the next step.
    for k in range(max_lookahead):
        if k > 0 and not partner.open_before(end + 1):
            break
        actions[agent] = policy(partner, agent)
        partner.step(actions)
    r = np.asarray(reward_fn(partner.dialog_so_far()))[agent, start:end]
    return float(np.sum(r * gamma ** np.arange(len(r)))), e_sum / horizon


def rollout_return(
    partner: Any,
    agent: int,
    policy: Policy,
    start: int,
    horizon: int = 250,
    gamma: float = 0.99,
    reward_fn: RewardFn | None = None,
    max_lookahead: int = 800,
) -> float:
    """The ground-truth discounted return of :func:`rollout` alone (same arguments)."""
    return rollout(partner, agent, policy, start, horizon, gamma, reward_fn, max_lookahead)[0]


def policy_rollouts(
    partner: Any,
    agent: int,
    policy: Policy,
    starts: Sequence[int],
    horizon: int = 250,
    gamma: float = 0.99,
    reward_fn: RewardFn | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rollout` for each window start: ``(returns, partner mean engagements)``, float64 (len(starts),) each."""
    reward_fn = reward_fn or default_reward_fn()
    got = np.array([rollout(partner, agent, policy, s, horizon, gamma, reward_fn) for s in starts]).reshape(-1, 2)
    return got[:, 0].copy(), got[:, 1].copy()


def policy_values(
    partner: Any,
    agent: int,
    policy: Policy,
    starts: Sequence[int],
    horizon: int = 250,
    gamma: float = 0.99,
    reward_fn: RewardFn | None = None,
) -> np.ndarray:
    """:func:`rollout_return` for each window start, float64 (len(starts),)."""
    return policy_rollouts(partner, agent, policy, starts, horizon, gamma, reward_fn)[0]


# ------------------------------------------------------------------ calibration figures
#: The paper's figures the defaults are calibrated to (docs/simulator.md, "Calibration").
PAPER_FIGURES: dict[str, float] = {
    "laugh_mean_s": 0.95, "laugh_std_s": 0.89, "laugh_max_s": 9.17, "behaviour_value": 23.15,
    "pace_min": 0.2, "pace_max": 0.35, "oracle_margin_min": 0.10,
}


def window_starts(n_frames: int, horizon: int = 250, first_frame: int = 1250, every: int = 1) -> np.ndarray:
    """Start frames of the calibration windows of a dialog: back-to-back windows of ``horizon``
    frames from ``first_frame`` on (after a full 15 s pace window, so every window's reward
    history is complete), every ``every``-th one.

    Examples:
        >>> window_starts(2400, 250, 1250).tolist()
        [1250, 1500, 1750, 2000]
    """
    return np.arange(first_frame, n_frames - horizon, horizon)[::every]


def _discounted(r: np.ndarray, starts: np.ndarray, horizon: int, gamma: float) -> np.ndarray:
    g = gamma ** np.arange(horizon)
    return np.array([float(np.sum(r[s : s + horizon] * g)) for s in starts])


def laugh_durations(recordings: Sequence[Any]) -> np.ndarray:
    """Durations (s) of all laughs of the recordings, float64."""
    from dyad.simulate.recording import EVENT_TYPES

    code = EVENT_TYPES.index("laugh")
    out = [(r.events[r.events[:, 1] == code][:, 3] - r.events[r.events[:, 1] == code][:, 2]) * r.hop for r in recordings]
    return np.concatenate(out) if out else np.zeros(0)


def listening_laugh_share(recordings: Sequence[Any]) -> float:
    """The fraction of all laughs that start while the laugher does not hold the floor
    (outside its own turns): backchannel laughs, as opposed to speech-laughs."""
    from dyad.simulate.recording import EVENT_TYPES

    code = EVENT_TYPES.index("laugh")
    n = listening = 0
    for r in recordings:
        for i in (0, 1):
            own = r.turns[r.turns[:, 0] == i]
            onsets = r.events[(r.events[:, 0] == i) & (r.events[:, 1] == code)][:, 2]
            speaking = ((onsets[:, None] >= own[None, :, 1]) & (onsets[:, None] < own[None, :, 2])).any(axis=1)
            n += len(onsets)
            listening += int((~speaking).sum())
    return listening / n if n else float("nan")


def switch_gaps(recordings: Sequence[Any]) -> np.ndarray:
    """Gaps (s) between a turn's end and the other speaker's next turn onset (negative: overlap)."""
    gaps = []
    for r in recordings:
        turns = r.turns[np.argsort(r.turns[:, 1], kind="stable")]
        for a, b in zip(turns[:-1], turns[1:]):
            if a[0] != b[0]:
                gaps.append((b[1] - a[2]) * r.hop)
    return np.asarray(gaps, dtype=np.float64)


def corpus_figures(
    recordings: Sequence[Any],
    reward_fn: RewardFn | None = None,
    horizon: int = 250,
    gamma: float = 0.99,
    first_frame: int = 1250,
) -> dict[str, float]:
    """The calibration figures of a (latent-only) corpus that need no rollout.

    Args:
        recordings: the corpus's recordings (:func:`dyad.simulate.writer.record_corpus`).
        reward_fn: ``dialog -> (2, T)`` rewards; default :func:`default_reward_fn`.
        horizon, gamma: the value's window and discount (the paper: 250 steps, 0.99).
        first_frame: first window start (see :func:`window_starts`).

    Returns:
        ``gap_median_s``, ``gap_overlap``, ``gap_under_0_5s``, ``gap_over_1s`` (fractions of
        speaker switches), ``n_laughs``, ``laugh_mean_s``, ``laugh_std_s``, ``laugh_max_s``,
        ``listening_laugh_share`` (:func:`listening_laugh_share`), ``quick_switch_share`` (the
        fraction of speaker switches with a quick gap, ``<= turns.quick_gap_max_s``),
        ``engagement_mean`` (the latent engagement over all frames and speakers),
        ``pace_mean`` (CE/s, both speakers' pace over all frames) and ``behaviour_value`` (the
        mean logged discounted return over all windows, both speakers as agent: the
        paper's WIS-style value of the behaviour policy).
    """
    reward_fn = reward_fn or default_reward_fn()
    g = switch_gaps(recordings)
    dur = laugh_durations(recordings)
    rewards = [np.asarray(reward_fn(r.to_dialog())) for r in recordings]
    values = np.concatenate([
        _discounted(rw[a], window_starts(r.n_frames, horizon, first_frame), horizon, gamma)
        for r, rw in zip(recordings, rewards) for a in (0, 1)
    ])
    return {
        "gap_median_s": float(np.median(g)), "gap_overlap": float(np.mean(g < 0)),
        "gap_under_0_5s": float(np.mean(g < 0.5)), "gap_over_1s": float(np.mean(g > 1.0)),
        "n_laughs": int(len(dur)), "laugh_mean_s": float(dur.mean()), "laugh_std_s": float(dur.std()),
        "quick_switch_share": float(np.mean(g <= recordings[0].cfg.turns.quick_gap_max_s)),
        "engagement_mean": float(np.mean([r.engagement.mean() for r in recordings])),
        "laugh_max_s": float(dur.max()), "listening_laugh_share": listening_laugh_share(recordings),
        "pace_mean": float(np.mean([rw.mean() for rw in rewards])),
        "behaviour_value": float(values.mean()),
    }


#: The reference policies :func:`policy_margins` rolls out besides the behaviour policy, in
#: table order: ``name -> factory(cfg, oracle_seed)``.
REFERENCE_POLICIES: dict[str, Callable[[SimConfig, int], Policy]] = {
    "oracle": lambda cfg, seed: OraclePolicy(cfg, seed=seed),
    "turn_end": lambda cfg, seed: TurnEndPolicy(cfg, seed=seed),
    "one_frame": lambda cfg, seed: OraclePolicy(cfg, seed=seed, duration_frames=1),
    "always": lambda cfg, seed: ConstantPolicy(1),
    "never": lambda cfg, seed: ConstantPolicy(0),
}


def policy_margins(
    recordings: Sequence[Any],
    reward_fn: RewardFn | None = None,
    every: int = 3,
    horizon: int = 250,
    gamma: float = 0.99,
    first_frame: int = 1250,
    check_behaviour: bool = False,
    oracle_seed: int = 0,
    policies: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Ground-truth returns and latent engagement of the reference policies against the behaviour policy.

    On every ``every``-th window of every dialog, with each speaker as the agent, the
    reference policies (:data:`REFERENCE_POLICIES`: oracle, turn-end, one-frame-at-cue,
    always-laugh, never-laugh) are rolled out (:func:`rollout`, latent-only) with common random numbers:
    all differences are the policies'. The behaviour policy's figures are the recording's
    (logged return, recorded engagement).

    Args:
        recordings: the corpus's recordings (their config is used).
        reward_fn: default :func:`default_reward_fn`.
        every: use every ``every``-th window (3: 360 windows on the default 1 h corpus).
        horizon, gamma, first_frame: as in :func:`corpus_figures`.
        check_behaviour: also roll out the behaviour policy and report the largest relative
            difference from the logged return and engagement (``behaviour_rollout_error``; 0
            up to float32 rounding: the rollout reproduces the recording).
        oracle_seed: seed of the oracle's (and the turn-end policy's) duration draws.
        policies: names of :data:`REFERENCE_POLICIES` to roll out (default all).

    Returns:
        For ``behaviour`` and each policy ``k``: the mean return ``k``, the partner's mean
        latent engagement over the window ``k_engagement``, and (policies only) the relative
        margins ``k_margin = k / behaviour - 1`` and ``k_engagement_margin``; ``n_windows``;
        ``order_by_return`` and ``order_by_engagement`` (the names, best first) and
        ``orders_agree``.
    """
    from dyad.simulate.partner import InteractivePartner

    reward_fn = reward_fn or default_reward_fn()
    names = list(REFERENCE_POLICIES if policies is None else policies)
    unknown = [n for n in names if n not in REFERENCE_POLICIES]
    if unknown:
        raise ValueError(f"policy_margins: unknown policies {unknown}; known: {list(REFERENCE_POLICIES)}")
    ret: dict[str, list[np.ndarray]] = {k: [] for k in ["behaviour", *names]}
    eng: dict[str, list[np.ndarray]] = {k: [] for k in ["behaviour", *names]}
    err = 0.0
    for rec in recordings:
        cfg = rec.cfg
        p = InteractivePartner(cfg, rec.seed, rec.dialog_index, rec.n_frames * cfg.hop_s,
                               session_index=rec.session_index, audio=False, recording=rec)
        rw = np.asarray(reward_fn(rec.to_dialog()))
        starts = window_starts(rec.n_frames, horizon, first_frame, every)
        for a in (0, 1):
            logged = _discounted(rw[a], starts, horizon, gamma)
            logged_e = np.array([float(np.mean(rec.engagement[s : s + horizon, 1 - a], dtype=np.float64)) for s in starts])
            ret["behaviour"].append(logged)
            eng["behaviour"].append(logged_e)
            for name in names:
                r, e = policy_rollouts(p, a, REFERENCE_POLICIES[name](cfg, oracle_seed), starts, horizon, gamma, reward_fn)
                ret[name].append(r)
                eng[name].append(e)
            if check_behaviour:
                rolled, rolled_e = policy_rollouts(p, a, BEHAVIOUR, starts, horizon, gamma, reward_fn)
                rel = np.abs(rolled - logged) / np.maximum(np.abs(logged), 1e-12)
                rel_e = np.abs(rolled_e - logged_e) / np.maximum(np.abs(logged_e), 1e-12)
                err = max(err, float(np.max(rel, initial=0.0)), float(np.max(rel_e, initial=0.0)))
    out: dict[str, Any] = {}
    for k in ret:
        out[k] = float(np.concatenate(ret[k]).mean())
        out[f"{k}_engagement"] = float(np.concatenate(eng[k]).mean())
    for k in names:
        out[f"{k}_margin"] = out[k] / out["behaviour"] - 1.0
        out[f"{k}_engagement_margin"] = out[f"{k}_engagement"] / out["behaviour_engagement"] - 1.0
    everyone = ["behaviour", *names]
    out["order_by_return"] = sorted(everyone, key=lambda k: -out[k])
    out["order_by_engagement"] = sorted(everyone, key=lambda k: -out[f"{k}_engagement"])
    out["orders_agree"] = out["order_by_return"] == out["order_by_engagement"]
    out["n_windows"] = int(sum(len(x) for x in ret["behaviour"]))
    if check_behaviour:
        out["behaviour_rollout_error"] = err
    return out


def with_overrides(cfg: SimConfig, overrides: Sequence[str]) -> SimConfig:
    """``cfg`` with ``GROUP.FIELD=VALUE`` (or top-level ``FIELD=VALUE``) overrides applied.

    Values are parsed as the field's current type (bool accepts true/false). Raises
    ``ValueError`` naming the override when the field does not exist or the value does not parse.

    Example:
        >>> with_overrides(SimConfig(), ["engagement.good_laugh_gain=0.6"]).engagement.good_laugh_gain
        0.6
    """
    import dataclasses

    for item in overrides:
        key, sep, raw = item.partition("=")
        path = key.strip().split(".")
        if not sep or len(path) not in (1, 2):
            raise ValueError(f"override {item!r}: expected GROUP.FIELD=VALUE or FIELD=VALUE")
        owner = getattr(cfg, path[0]) if len(path) == 2 else cfg
        name = path[-1]
        if not dataclasses.is_dataclass(owner) or name not in {f.name for f in dataclasses.fields(owner)}:
            raise ValueError(f"override {item!r}: {key} is not a simulator config field")
        old = getattr(owner, name)
        if dataclasses.is_dataclass(old) or isinstance(old, (list, dict, tuple)):
            raise ValueError(f"override {item!r}: {key} is a {type(old).__name__}; only scalar fields can be set")
        if len(path) == 1 and name == "seed":
            raise ValueError(f"override {item!r}: set the seed with --seeds")
        try:
            if isinstance(old, bool):
                if raw.strip().lower() not in ("true", "false"):
                    raise ValueError(raw)
                value: Any = raw.strip().lower() == "true"
            else:
                value = type(old)(raw)
        except (TypeError, ValueError):
            raise ValueError(f"override {item!r}: {raw!r} is not a {type(old).__name__}") from None
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"override {item!r}: {raw!r} is not a finite number")
        new_owner = dataclasses.replace(owner, **{name: value})
        cfg = new_owner if len(path) == 1 else dataclasses.replace(cfg, **{path[0]: new_owner})
    return cfg


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m dyad.simulate.calibration [--seeds 0 1 2 3 4] [--every 3] [--paper-scale]``.

    Prints the calibration table of ``docs/simulator.md`` for the default config (the 1 h
    corpus; with ``--paper-scale`` also the laugh figures of the 10 h corpus), one column
    per seed, latent-only.
    """
    import argparse
    import dataclasses

    from dyad.simulate.writer import record_corpus

    ap = argparse.ArgumentParser(description="calibration figures of the simulated dyad")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--every", type=int, default=3, help="policy comparison on every n-th window")
    ap.add_argument("--no-policies", action="store_true", help="skip the rollouts (corpus figures only)")
    ap.add_argument("--paper-scale", action="store_true", help="also the laugh figures of the 10 h corpus")
    ap.add_argument("--horizon", type=int, default=250, help="window length in frames (the paper: 250; 100 is its shorter horizon)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="GROUP.FIELD=VALUE",
                    help="override a simulator default, e.g. --set engagement.good_laugh_gain=0.6 (repeatable)")
    args = ap.parse_args(argv)
    rows: dict[str, list[str]] = {}
    try:
        base = with_overrides(SimConfig(), args.overrides)
    except ValueError as err:  # an unknown field, a value that does not parse or fails validation
        ap.error(str(err))
    for seed in args.seeds:
        cfg = dataclasses.replace(base, seed=seed)
        recs = record_corpus(cfg)
        fig = corpus_figures(recs, horizon=args.horizon)
        cells = {
            "switch gaps: median / overlaps / < 0.5 s / > 1 s": f"{fig['gap_median_s']:.2f} s / {fig['gap_overlap']:.0%} / "
            f"{fig['gap_under_0_5s']:.0%} / {fig['gap_over_1s']:.0%}",
            "laughs, 1 h: mean / std / max (n)": f"{fig['laugh_mean_s']:.2f} / {fig['laugh_std_s']:.2f} / "
            f"{fig['laugh_max_s']:.2f} s ({fig['n_laughs']})",
            "laughs starting outside the laugher's own turns (listening)": f"{fig['listening_laugh_share']:.0%}",
            "quick switches (gap <= quick_gap_max_s) / mean latent engagement": f"{fig['quick_switch_share']:.0%} / {fig['engagement_mean']:.3f}",
            "mean pace (CE/s)": f"{fig['pace_mean']:.3f}",
            f"behaviour value, {args.horizon} steps, gamma 0.99": f"{fig['behaviour_value']:.1f}",
        }
        if args.paper_scale:
            big = record_corpus(dataclasses.replace(cfg, dialogs_per_session=24, minutes=5.0))
            d = laugh_durations(big)
            cells["laughs, 10 h: mean / std / max (n)"] = f"{d.mean():.2f} / {d.std():.2f} / {d.max():.2f} s ({len(d)})"
        if not args.no_policies:
            m = policy_margins(recs, every=args.every, horizon=args.horizon)
            cells["behaviour: return / partner engagement (compared windows)"] = (
                f"{m['behaviour']:.1f} / {m['behaviour_engagement']:.3f}")
            for k, label in (("oracle", "oracle"), ("turn_end", "turn-end (cue-blind)"),
                             ("one_frame", "one frame at each cue"), ("always", "always laugh"),
                             ("never", "never laugh")):
                cells[f"{label}: margin on return / on partner engagement"] = (
                    f"{m[k + '_margin']:+.1%} / {m[k + '_engagement_margin']:+.1%}")
            cells["turn-end margin / oracle margin"] = f"{m['turn_end_margin'] / m['oracle_margin']:.2f}"
            cells["order by return (= by engagement?)"] = (
                " > ".join(m["order_by_return"]) + (" (same)" if m["orders_agree"] else
                                                   f" (engagement: {' > '.join(m['order_by_engagement'])})"))
        for k, c in cells.items():
            rows.setdefault(k, []).append(c)
        print(f"seed {seed} done", flush=True)
    if args.overrides:  # a sweep's output names its configuration
        print("overrides: " + " ".join(args.overrides))
    print("| figure | " + " | ".join(f"seed {s}" for s in args.seeds) + " |")
    print("|---|" + "---|" * len(args.seeds))
    for k, cells_ in rows.items():
        print(f"| {k} | " + " | ".join(cells_) + " |")


if __name__ == "__main__":
    main()
