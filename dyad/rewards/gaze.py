"""Gaze at the partner from head pose: the one-sided proxy for corpora that track one head.

IEMOCAP tracks the head of one actor per session and annotates no gaze. The proxy estimates
where the partner sits as the median head direction of the tracked actor *while the partner
speaks* (listeners look at speakers most of the time, so the median is dominated by looking at
them), then calls the actor "facing the partner" while the head stays within ``enter_deg`` of
that direction, with hysteresis up to ``exit_deg``, for at least ``hold_s``. It observes one
side only: whether the partner looks back is not measured, which is why connection events
derived from it are marked ``one_sided``.

Example:
    >>> import numpy as np
    >>> from dyad.corpus.model import HeadMotion, Turn
    >>> t = np.arange(0, 20, 1 / 120)
    >>> yaw = np.where((t >= 12) & (t < 15), 30.0, 0.0)   # looks away 12-15 s
    >>> head = HeadMotion(t, np.c_[0 * t, 0 * t, yaw])
    >>> [(round(e.start, 2), round(e.end, 2)) for e in facing_partner(head, [Turn(0, 20)])]
    [(0.0, 12.0), (15.0, 20.0)]
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from dyad.corpus.model import Event, HeadMotion, Turn
from dyad.rewards.config import GazeProxyConfig, RewardConfig


def _proxy_config(cfg: GazeProxyConfig | RewardConfig | None) -> GazeProxyConfig:
    if cfg is None:
        return GazeProxyConfig()
    return cfg.gaze_proxy if hasattr(cfg, "gaze_proxy") else cfg  # type: ignore[return-value]


def in_intervals(times: np.ndarray, intervals: Sequence[tuple[float, float]]) -> np.ndarray:
    """Boolean mask of ``times`` inside any half-open ``[start, end)`` of ``intervals``."""
    iv = np.asarray(list(intervals), dtype=np.float64).reshape(-1, 2)
    if iv.size == 0:
        return np.zeros(np.shape(times), dtype=bool)
    # +1 at each start, -1 at each end; a time is inside when the running sum is positive
    bounds = np.r_[iv[:, 0], iv[:, 1]]
    steps = np.r_[np.ones(len(iv)), -np.ones(len(iv))]
    order = np.lexsort((steps, bounds))  # at equal times the end (-1) comes first
    level = np.cumsum(steps[order])
    pos = np.searchsorted(bounds[order], times, side="right")
    return np.where(pos > 0, level[np.maximum(pos - 1, 0)] > 0, False)


def _angles(head: HeadMotion, cfg: GazeProxyConfig) -> np.ndarray:
    missing = [a for a in cfg.axes if a not in head.names]
    if missing:
        raise ValueError(f"{head.source}: head motion has no {missing} column(s) for the gaze proxy (columns {head.names})")
    return np.column_stack([head.column(a) for a in cfg.axes])


def _wrap(deg: np.ndarray) -> np.ndarray:
    return (deg + 180.0) % 360.0 - 180.0


def partner_direction(head: HeadMotion, partner_turns: Sequence[Turn], cfg: GazeProxyConfig | RewardConfig | None = None) -> np.ndarray | None:
    """Median head direction (one value per ``cfg.axes``) while the partner speaks.

    Args:
        head: head rotation of the tracked speaker.
        partner_turns: the partner's turns.
        cfg: :class:`GazeProxyConfig` or a :class:`RewardConfig` (its ``gaze_proxy``).

    Returns:
        degrees, shape ``(len(cfg.axes),)``; ``None`` when the partner speaks for less than
        ``min_reference_s`` with valid head samples (no reliable reference, so no proxy).

    Example:
        >>> import numpy as np
        >>> t = np.arange(0, 10, 1 / 120)
        >>> head = HeadMotion(t, np.c_[np.full_like(t, -2.0), 0 * t, np.full_like(t, 20.0)])
        >>> partner_direction(head, [Turn(0, 8)]).tolist()
        [-2.0, 20.0]
    """
    c = _proxy_config(cfg)
    x = _angles(head, c)
    valid = np.all(np.isfinite(x), axis=1) & in_intervals(head.times, [(t.start, t.end) for t in partner_turns])
    if valid.sum() < c.min_reference_s * head.rate:
        return None
    ref = x[valid]
    # median of the wrapped offsets around a first guess, so a reference near +-180 deg is fine
    guess = ref[0]
    return _wrap(guess + np.median(_wrap(ref - guess), axis=0))


def facing_partner(
    head: HeadMotion | None,
    partner_turns: Sequence[Turn],
    cfg: GazeProxyConfig | RewardConfig | None = None,
) -> list[Event]:
    """Intervals in which the tracked head faces the partner (proxy ``gaze_at_partner`` events).

    Args:
        head: head rotation of the tracked speaker (``None``: no events).
        partner_turns: the partner's turns, used to estimate where the partner is.
        cfg: :class:`GazeProxyConfig` or a :class:`RewardConfig` (its ``gaze_proxy``).

    Returns:
        ``Event("gaze_at_partner", start, end, source=cfg.source)`` per facing interval of at
        least ``hold_s``; dropouts end an interval.
    """
    if head is None or head.times.size == 0:
        return []
    c = _proxy_config(cfg)
    ref = partner_direction(head, partner_turns, c)
    if ref is None:
        return []
    x = _angles(head, c)
    dist = np.sqrt(np.sum(_wrap(x - ref) ** 2, axis=1))
    valid = np.isfinite(dist)
    enter = valid & (dist <= c.enter_deg)
    leave = ~valid | (dist > c.exit_deg)
    # hysteresis, vectorised: the state is set by the last sample that decided it
    decisive = enter | leave
    last = np.maximum.accumulate(np.where(decisive, np.arange(dist.size), -1))
    facing = np.where(last >= 0, enter[np.maximum(last, 0)], False)
    t = head.times
    dt = 1.0 / head.rate
    edges = np.flatnonzero(np.diff(np.r_[0, facing.astype(np.int8), 0]))
    out: list[Event] = []
    for a, b in zip(edges[::2], edges[1::2]):
        start, end = float(t[a]), float(t[b - 1] + dt)
        if end - start >= c.hold_s - 1e-9:
            out.append(Event("gaze_at_partner", start, end, c.source, dt))
    return out
