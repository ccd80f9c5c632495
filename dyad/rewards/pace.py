"""Pace (engagement) and MTBCE at 40 Hz, and the agents' rewards.

pace(t) = (weighted number of connection events in the window of frame t) / window length, in
CE/s; MTBCE = 1 / pace (mean time between connection events, ``inf`` with none). Frame ``t``
is stamped at ``tau = (t + 1) * hop`` (``dyad.timebase``); its window is half-open on the left:

- ``past`` (default, causal, computable online): ``(tau - W, tau]``;
- ``centred``: ``(tau - W/2, tau + W/2]``;
- ``future``: ``(tau, tau + W]``.

A CE exactly at a frame's stamp belongs to that frame's past window; a CE exactly at
``tau - W`` has just left it. The implementation turns every CE into the integer range of
frames whose window holds it and accumulates the ranges with a difference array: O(#CE + T)
per speaker, no loop over frames. CE times within 1e-9 frames of a stamp are snapped to it,
so the boundary cases are exact despite binary floating point.

The reward of agent ``i`` at frame ``t`` is the pace of its partner ``1 - i``
(:func:`agent_rewards`).

Example:
    >>> p = pace_from_events([0.5, 1.0], None, n_frames=80, hop_s=0.025, window_s=1.0)
    >>> [float(p[t]) for t in (18, 19, 39, 58, 59)]   # stamps 0.475, 0.5, 1.0, 1.475, 1.5
    [0.0, 1.0, 2.0, 2.0, 1.0]
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from dyad.corpus.model import Dialog
from dyad.rewards.config import ALIGNMENTS, EDGE_MODES, RewardConfig
from dyad.rewards.connection_events import ConnectionEvent, as_reward_config, connection_events
from dyad.timebase import DEFAULT_HOP_S, n_frames as count_frames

#: CE types that are joint events of the interaction (party filter ``joint_parties``).
JOINT_TYPES: tuple[str, ...] = ("adjacency_pair", "mutual_gaze", "directed_gaze")

# A CE time within this many frames of a stamp is on the stamp. Division round-off is below
# 1e-9 frames even for 10-hour dialogs, so real times are never moved by more than 25 ps.
_SNAP = 1e-9  # frames
_WHOLE = 1e-6  # tolerance of "window_s is a whole number of frames"


def window_frames(window_s: float, hop_s: float = DEFAULT_HOP_S) -> int:
    """The window length in whole frames; raise ``ValueError`` if it is not a whole number.

    Example:
        >>> window_frames(15.0, 0.025)
        600
    """
    w = window_s / hop_s
    if not (w >= 1 and abs(w - round(w)) < _WHOLE):
        raise ValueError(f"window_s={window_s} must be a positive whole number of frames of {hop_s} s")
    return int(round(w))


def _future_frames(alignment: str, w: int) -> int:
    if alignment not in ALIGNMENTS:
        raise ValueError(f"alignment={alignment!r}: expected one of {list(ALIGNMENTS)}")
    return {"past": 0, "centred": w // 2, "future": w}[alignment]


def ce_frame(times: np.ndarray, hop_s: float = DEFAULT_HOP_S) -> np.ndarray:
    """Index of the first frame whose stamp ``(t + 1) * hop`` is at or after each time (int64).

    A time exactly on a stamp (within 1e-9 frames) maps to that frame.
    """
    u = np.asarray(times, dtype=np.float64) / hop_s
    r = np.round(u)
    u = np.where(np.abs(u - r) < _SNAP, r, u)
    return np.ceil(u - 1.0).astype(np.int64)


def windowed_sum(
    ce_times: Sequence[float] | np.ndarray,
    ce_weights: Sequence[float] | np.ndarray | None,
    n_frames: int,
    hop_s: float = DEFAULT_HOP_S,
    window_s: float = 15.0,
    alignment: str = "past",
) -> np.ndarray:
    """Weighted number of CEs in each frame's window, float64 (n_frames,)."""
    times = np.asarray(ce_times, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(times)):
        raise ValueError("ce_times contain NaN or inf")
    weights = np.ones_like(times) if ce_weights is None else np.asarray(ce_weights, dtype=np.float64).reshape(-1)
    if weights.shape != times.shape:
        raise ValueError(f"ce_weights has shape {weights.shape}, ce_times {times.shape}")
    w = window_frames(window_s, hop_s)
    f = _future_frames(alignment, w)
    if n_frames <= 0:
        return np.zeros(0, dtype=np.float64)
    # CE at frame k is in the window of frames t with k in (t - w + f, t + f]
    lo = np.clip(ce_frame(times, hop_s) - f, 0, n_frames)
    hi = np.clip(ce_frame(times, hop_s) - f + w, 0, n_frames)
    diff = np.bincount(lo, weights, minlength=n_frames + 1) - np.bincount(hi, weights, minlength=n_frames + 1)
    out = np.cumsum(diff[:n_frames])
    out[np.abs(out) < 1e-9] = 0.0  # exact zeros despite +w/-w round-off
    return out


def covered_seconds(n_frames: int, hop_s: float, window_s: float, alignment: str) -> np.ndarray:
    """Length (s) of each frame's window that lies inside the dialog ``[0, n_frames * hop]``."""
    w = window_frames(window_s, hop_s)
    f = _future_frames(alignment, w)
    t = np.arange(n_frames, dtype=np.int64)
    lo = np.maximum(0, t + 1 - w + f)
    hi = np.minimum(n_frames, t + 1 + f)
    return (hi - lo) * hop_s


def pace_from_events(
    ce_times: Sequence[float] | np.ndarray,
    ce_weights: Sequence[float] | np.ndarray | None,
    n_frames: int,
    hop_s: float = DEFAULT_HOP_S,
    window_s: float = 15.0,
    alignment: str = "past",
    *,
    edge: str = "full_window",
) -> np.ndarray:
    """Pace (CE/s) at every frame from CE times: the vectorised core.

    Args:
        ce_times: completion times (s) of the CEs that count.
        ce_weights: one weight per CE (``None`` = all 1).
        n_frames: number of frames T of the dialog.
        hop_s: frame hop (s).
        window_s: window length W (s), a whole number of frames.
        alignment: ``"past"`` | ``"centred"`` | ``"future"`` (module docstring).
        edge: ``"full_window"`` divides by W; ``"covered"`` by the part of the window inside
            the dialog (no warm-up dip at the start, noisier there; 0 where nothing of the
            window is inside).

    Returns:
        float32 (T,).

    Example:
        >>> pace_from_events([1.0], None, 8, hop_s=0.25, window_s=1.0).tolist()
        [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0]
    """
    if edge not in EDGE_MODES:
        raise ValueError(f"edge={edge!r}: expected one of {list(EDGE_MODES)}")
    counts = windowed_sum(ce_times, ce_weights, n_frames, hop_s, window_s, alignment)
    if edge == "full_window":
        return (counts / window_s).astype(np.float32)
    covered = covered_seconds(n_frames, hop_s, window_s, alignment)
    # a window entirely outside the dialog (the last future frame) holds nothing: pace 0
    return np.divide(counts, covered, out=np.zeros_like(counts), where=covered > 0).astype(np.float32)


def mtbce_from_events(
    ce_times: Sequence[float] | np.ndarray,
    ce_weights: Sequence[float] | np.ndarray | None,
    n_frames: int,
    hop_s: float = DEFAULT_HOP_S,
    window_s: float = 15.0,
    alignment: str = "past",
    *,
    edge: str = "full_window",
) -> np.ndarray:
    """Mean time between CEs (s) at every frame: ``1 / pace``, ``inf`` where the window is empty.

    Arguments as :func:`pace_from_events`; returns float32 (T,).

    Example:
        >>> mtbce_from_events([1.0, 2.0], None, 4, hop_s=1.0, window_s=2.0).tolist()   # stamps 1, 2, 3, 4
        [2.0, 1.0, 2.0, inf]
    """
    if edge not in EDGE_MODES:
        raise ValueError(f"edge={edge!r}: expected one of {list(EDGE_MODES)}")
    counts = windowed_sum(ce_times, ce_weights, n_frames, hop_s, window_s, alignment)
    span = np.full(n_frames, window_s) if edge == "full_window" else covered_seconds(n_frames, hop_s, window_s, alignment)
    # span / count in float64 (not 1 / float32 pace), so 15 s / 1 CE is exactly 15
    out = np.full(n_frames, math.inf)
    np.divide(span, counts, out=out, where=counts > 0)
    return out.astype(np.float32)


def ce_weight(ce: ConnectionEvent, cfg: RewardConfig) -> float:
    """The weight of one CE: ``weights[type]``, times ``backchannel_types[kind]`` for backchannels."""
    w = float(cfg.weights.get(ce.type, 1.0))
    if ce.type == "backchannel":
        w *= float(cfg.backchannel_types.get(ce.kind, 0.0))
    return w


def counted_events(ces: Sequence[ConnectionEvent], speaker_index: int, cfg: RewardConfig) -> tuple[np.ndarray, np.ndarray]:
    """Times and weights of the CEs that count toward the engagement (pace) of ``speaker_index``.

    The pace of speaker B is the reward of its partner A. ``backchannel_parties="partner"``
    keeps only B's own backchannels (never A's, which A produces by acting);
    ``joint_parties="partner"`` keeps only the joint CEs B completed. Failed CEs never count.

    Args:
        ces: connection events of one dialog.
        speaker_index: 0 or 1, whose engagement.
        cfg: the reward config (party filters and weights).

    Returns:
        ``(times, weights)``, float64 arrays.

    Example:
        >>> ces = [ConnectionEvent("backchannel", 1.0, 0, "x", "laugh"), ConnectionEvent("backchannel", 2.0, 1, "x", "laugh")]
        >>> counted_events(ces, 1, RewardConfig())[0].tolist()
        [2.0]
        >>> counted_events(ces, 1, RewardConfig(backchannel_parties="both"))[0].tolist()
        [1.0, 2.0]
    """
    if speaker_index not in (0, 1):
        raise ValueError(f"speaker_index must be 0 or 1, got {speaker_index}")
    keep_t, keep_w = [], []
    for ce in ces:
        if not ce.success:
            continue
        rule = cfg.joint_parties if ce.type in JOINT_TYPES else cfg.backchannel_parties
        if rule == "partner" and ce.party != speaker_index:
            continue
        w = ce_weight(ce, cfg)
        if w != 0.0:
            keep_t.append(ce.time)
            keep_w.append(w)
    return np.asarray(keep_t, dtype=np.float64), np.asarray(keep_w, dtype=np.float64)


def pace(
    dialog: Dialog,
    speaker_index: int,
    cfg: RewardConfig | Any = None,
    hop_s: float = DEFAULT_HOP_S,
    *,
    ces: Sequence[ConnectionEvent] | None = None,
) -> np.ndarray:
    """Engagement of one speaker at every frame of a dialog (CE/s).

    Args:
        dialog: the dialog.
        speaker_index: 0 or 1, the speaker whose engagement is measured.
        cfg: reward config (``None`` = defaults).
        hop_s: frame hop (s).
        ces: precomputed ``connection_events(dialog, cfg)`` (saves recomputing them).

    Returns:
        float32 (T,), T = ``dyad.timebase.n_frames(dialog.duration, hop_s)``.

    Example:
        >>> from dyad.corpus.model import Dialog, Speaker, Turn
        >>> d = Dialog("d", "s", (Speaker("a", "F", turns=[Turn(0, 2)]), Speaker("b", "M", turns=[Turn(2.2, 3)])), 20.0)
        >>> p = pace(d, 1)
        >>> p.shape, round(float(p[86]), 4), round(float(p[87]), 4)   # the pair completes at 2.2 s = stamp of frame 87
        ((800,), 0.0, 0.0667)
    """
    c = as_reward_config(cfg)
    if ces is None:
        ces = connection_events(dialog, c)
    t, w = counted_events(ces, speaker_index, c)
    return pace_from_events(t, w, count_frames(dialog.duration, hop_s), hop_s, c.window_s, c.alignment, edge=c.edge)


def mtbce(
    dialog: Dialog,
    speaker_index: int,
    cfg: RewardConfig | Any = None,
    hop_s: float = DEFAULT_HOP_S,
    *,
    ces: Sequence[ConnectionEvent] | None = None,
) -> np.ndarray:
    """Mean time between connection events of one speaker (s), float32 (T,); ``inf`` = none in the window.

    Arguments as :func:`pace`.

    Example:
        >>> from dyad.corpus.model import Dialog, Speaker, Turn
        >>> d = Dialog("d", "s", (Speaker("a", "F", turns=[Turn(0, 2)]), Speaker("b", "M", turns=[Turn(2.2, 3)])), 20.0)
        >>> float(mtbce(d, 1)[100])   # one CE in the 15 s window
        15.0
    """
    c = as_reward_config(cfg)
    if ces is None:
        ces = connection_events(dialog, c)
    t, w = counted_events(ces, speaker_index, c)
    return mtbce_from_events(t, w, count_frames(dialog.duration, hop_s), hop_s, c.window_s, c.alignment, edge=c.edge)


def agent_rewards(
    dialog: Dialog,
    cfg: RewardConfig | Any = None,
    hop_s: float = DEFAULT_HOP_S,
    *,
    ces: Sequence[ConnectionEvent] | None = None,
) -> np.ndarray:
    """Rewards of both agents: row ``i`` is the pace of the partner ``1 - i``.

    Args:
        dialog: the dialog.
        cfg: reward config (``None`` = defaults).
        hop_s: frame hop (s).
        ces: precomputed connection events.

    Returns:
        float32 (2, T).

    Example:
        >>> from dyad.corpus.model import Dialog, Speaker, Turn
        >>> d = Dialog("d", "s", (Speaker("a", "F", turns=[Turn(0, 2)]), Speaker("b", "M", turns=[Turn(2.2, 3)])), 20.0)
        >>> agent_rewards(d).shape
        (2, 800)
    """
    c = as_reward_config(cfg)
    if ces is None:
        ces = connection_events(dialog, c)
    return np.stack([pace(dialog, 1 - i, c, hop_s, ces=ces) for i in (0, 1)])


def pace_components(
    dialog: Dialog,
    speaker_index: int,
    cfg: RewardConfig | Any = None,
    hop_s: float = DEFAULT_HOP_S,
    *,
    ces: Sequence[ConnectionEvent] | None = None,
) -> dict[str, np.ndarray]:
    """The pace of one speaker split by what produced it; the components sum to :func:`pace`.

    Keys are the joint CE types (``adjacency_pair``, ``mutual_gaze``, ``directed_gaze``) and
    ``backchannel:<kind>`` per backchannel event type (``backchannel:laugh``, ...), each a
    float32 (T,) array. Useful to see what drives a reward (e.g. whether laughs dominate it).

    Example:
        >>> from dyad.corpus.model import Dialog, Event, Speaker, Turn
        >>> a = Speaker("a", "F", turns=[Turn(0, 2)])
        >>> b = Speaker("b", "M", turns=[Turn(2.2, 3)], events=[Event("laugh", 1.0, 1.5)])
        >>> parts = pace_components(Dialog("d", "s", (a, b), 20.0), 1)
        >>> sorted(parts)[:3], round(float(parts["backchannel:laugh"][100]), 4)
        (['adjacency_pair', 'backchannel:laugh', 'backchannel:nod'], 0.0667)
    """
    c = as_reward_config(cfg)
    if ces is None:
        ces = connection_events(dialog, c)
    T = count_frames(dialog.duration, hop_s)
    groups: dict[str, list[ConnectionEvent]] = {t: [] for t in JOINT_TYPES}
    for kind in c.backchannel_types:
        groups[f"backchannel:{kind}"] = []
    for ce in ces:
        key = f"backchannel:{ce.kind}" if ce.type == "backchannel" else ce.type
        groups.setdefault(key, []).append(ce)
    out = {}
    for key, members in groups.items():
        t, w = counted_events(members, speaker_index, c)
        out[key] = pace_from_events(t, w, T, hop_s, c.window_s, c.alignment, edge=c.edge)
    return out
