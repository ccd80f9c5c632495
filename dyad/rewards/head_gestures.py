"""Nod and head-shake detection from a head rotation series.

A nod is an up/down oscillation of the head pitch, a shake a left/right oscillation of the yaw.
The detector (after the recipe in ``shared/reference/engagement.md``):

1. put the angles on a uniform grid at ``HeadMotion.rate``; interpolate marker dropouts up
   to ``max_gap_interp_s``, split the series at longer ones;
2. low-pass each angle (Butterworth, ``lowpass_hz``; zero-phase offline or causal online);
3. subtract a moving median of ``median_window_s`` (posture and drift; a trailing one of
   ``causal_median_window_s`` in causal mode);
4. find the extrema of the detrended angle that stand out by ``min_prominence_deg`` within
   ``2 * max_interval_s``;
5. chain consecutive extrema that alternate, lie ``min_interval_s``..``max_interval_s`` apart
   and swing by at least ``min_swing_deg``; split chains at irregular intervals
   (``max_interval_ratio``) and at ``max_duration_s``; trim weak end extrema
   (``min_relative_prominence``); a chain of ``min_extrema`` or more extrema is a gesture when
   its axis oscillates at the chain's rhythm with ``dominance_ratio`` times the amplitude of
   the other axis (:func:`oscillation_amplitudes`).

A gesture becomes an :class:`~dyad.corpus.model.Event` from its first to its last extremum
(the connection event it yields completes at the last one; for the minimal two-extremum
gesture that is the second extremum). Sign conventions of the mocap angles are unknown, so
only absolute swings are used.

Example:
    >>> import numpy as np
    >>> from dyad.corpus.model import HeadMotion
    >>> t = np.arange(0, 10, 1 / 120)
    >>> pitch = np.where((t > 4) & (t < 4.8), 6 * np.sin(2 * np.pi * 2.5 * (t - 4)), 0.0)
    >>> head = HeadMotion(t, np.c_[pitch, 0 * t, 0 * t])
    >>> [(e.type, round(e.start, 1)) for e in detect_head_gestures(head)]
    [('nod', 4.1)]
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, signal

from dyad.corpus.model import Event, HeadMotion, Speaker
from dyad.rewards.config import HeadGestureConfig, RewardConfig

GESTURE_TYPES: tuple[str, ...] = ("nod", "shake")


def _detector_config(cfg: HeadGestureConfig | RewardConfig | None) -> HeadGestureConfig:
    if cfg is None:
        return HeadGestureConfig()
    return cfg.detector if hasattr(cfg, "detector") else cfg  # type: ignore[return-value]


def uniform_segments(head: HeadMotion, columns: tuple[str, ...], max_gap_s: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Resample ``columns`` of ``head`` on a uniform grid at ``head.rate``, split at long dropouts.

    Args:
        head: the head rotation series (NaN = dropout).
        columns: angle names to return, in this order.
        max_gap_s: gaps between valid samples up to this length are linearly interpolated.

    Returns:
        list of ``(times (m,), angles (m, len(columns)))`` per contiguous valid segment.
    """
    times = head.times
    where = str(head.source) if head.source is not None else "head motion"
    if times.size == 0:
        return []
    if not np.all(np.isfinite(times)):
        raise ValueError(f"{where}: head motion times contain NaN/inf")
    if times.size > 1 and np.any(np.diff(times) <= 0):
        bad = int(np.argmax(np.diff(times) <= 0)) + 1
        raise ValueError(f"{where}: head motion times must increase strictly (sample {bad}: {times[bad - 1]} -> {times[bad]})")
    if not head.rate > 0:
        raise ValueError(f"{where}: head motion rate must be positive, got {head.rate}")
    values = np.column_stack([head.column(c) for c in columns])
    valid = np.all(np.isfinite(values), axis=1)
    tv, xv = times[valid], values[valid]
    if tv.size < 2:
        return []
    dt = 1.0 / head.rate
    grid = tv[0] + np.arange(int(np.floor((tv[-1] - tv[0]) / dt + 1e-9)) + 1) * dt
    right = np.clip(np.searchsorted(tv, grid, side="left"), 1, tv.size - 1)
    # a grid point is usable when the valid samples around it are close enough to bridge
    gap = tv[right] - tv[right - 1]
    exact = np.isclose(tv[right - 1], grid) | np.isclose(tv[right], grid)
    usable = exact | (gap <= max_gap_s + 0.5 * dt)
    out: list[tuple[np.ndarray, np.ndarray]] = []
    edges = np.flatnonzero(np.diff(np.r_[0, usable.astype(np.int8), 0]))
    for a, b in zip(edges[::2], edges[1::2]):
        g = grid[a:b]
        out.append((g, np.column_stack([np.interp(g, tv, xv[:, k]) for k in range(len(columns))])))
    return out


def detrended_angles(x: np.ndarray, rate: float, cfg: HeadGestureConfig) -> np.ndarray:
    """Low-pass and median-detrend the columns of ``x`` (m, k) sampled at ``rate`` Hz.

    Returns an array of the same shape; with ``cfg.causal`` row ``i`` depends only on rows
    ``<= i``.
    """
    x = np.asarray(x, dtype=np.float64)
    if cfg.lowpass_hz < rate / 2:
        sos = signal.butter(cfg.filter_order, cfg.lowpass_hz, btype="low", fs=rate, output="sos")
        if cfg.causal:
            zi = signal.sosfilt_zi(sos)[:, :, None] * x[0][None, None, :]
            x, _ = signal.sosfilt(sos, x, axis=0, zi=zi)
        else:
            padlen = min(3 * (2 * len(sos) + 1), x.shape[0] - 1)
            x = signal.sosfiltfilt(sos, x, axis=0, padlen=padlen)
    # The median is a slow baseline: computing it on every `step`-th sample (at about
    # median_rate_hz) gives the same baseline at a fraction of the cost.
    step = max(1, int(rate // cfg.median_rate_hz)) if cfg.median_rate_hz > 0 else 1
    sub = x[::step]
    window_s = cfg.causal_median_window_s if cfg.causal else cfg.median_window_s
    w = max(1, int(round(window_s * rate / step)))
    if cfg.causal:
        # trailing window [i - w + 1, i]: scipy's origin shifts the footprint to the past
        med = ndimage.median_filter(sub, size=(w, 1), origin=((w - 1) // 2, 0), mode="nearest")
        # hold the last baseline computed at or before each sample (never look ahead)
        med = np.repeat(med, step, axis=0)[: x.shape[0]]
    else:
        w += 1 - w % 2  # odd, so the window is centred
        med = ndimage.median_filter(sub, size=(w, 1), mode="nearest")
        grid = np.arange(x.shape[0])
        med = np.column_stack([np.interp(grid, grid[::step], med[:, k]) for k in range(x.shape[1])])
    return x - med


def _prominent_extrema(d: np.ndarray, prominence: float, wlen: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices, signs (+1 max, -1 min) and prominences of the prominent extrema of ``d``, by time."""
    kw = {"prominence": prominence, "wlen": max(3, wlen)}
    with warnings.catch_warnings():
        # flat stretches give zero-prominence peaks; the prominence threshold drops them anyway
        warnings.filterwarnings("ignore", message="some peaks have a prominence of 0")
        hi, phi = signal.find_peaks(d, **kw)
        lo, plo = signal.find_peaks(-d, **kw)
    idx = np.r_[hi, lo]
    sgn = np.r_[np.ones(hi.size, np.int8), -np.ones(lo.size, np.int8)]
    prom = np.r_[phi["prominences"], plo["prominences"]]
    order = np.argsort(idx, kind="stable")
    return idx[order], sgn[order], prom[order]


def oscillation_amplitudes(d: np.ndarray, rate: float, first: int, last: int, n_extrema: int) -> np.ndarray:
    """Amplitude of each column's oscillation at a gesture's frequency (a local lock-in).

    The gesture's extrema ``first..last`` (sample indices, ``n_extrema`` of them) give its
    frequency ``f = (n_extrema - 1) / (2 * (last - first) / rate)``. Over the gesture plus half
    an interval on each side (one full period for a two-extremum gesture), every column is fit
    by a quadratic trend plus ``A sin + B cos`` at ``f``; the amplitude is ``hypot(A, B)``. The
    trend absorbs one-way movements (a head turn or posture shift during a nod), so only an
    oscillation at the gesture's own rhythm counts against its dominance.
    """
    half = max(1, int(round((last - first) / max(1, n_extrema - 1) / 2)))
    a, b = max(0, first - half), min(d.shape[0], last + half + 1)
    if b - a < 6:
        return np.std(d[a:b], axis=0) * np.sqrt(2.0)
    t = (np.arange(a, b) - a) / rate
    freq = (n_extrema - 1) / (2.0 * (last - first) / rate)
    u = np.linspace(-1.0, 1.0, b - a)
    design = np.column_stack([np.ones_like(u), u, u * u, np.sin(2 * np.pi * freq * t), np.cos(2 * np.pi * freq * t)])
    coef, *_ = np.linalg.lstsq(design, d[a:b], rcond=None)
    return np.hypot(coef[3], coef[4])


def _gesture_chains(t: np.ndarray, v: np.ndarray, sgn: np.ndarray, prom: np.ndarray, cfg: HeadGestureConfig) -> list[tuple[int, int]]:
    """``(first, last)`` indices of each gesture among extrema at times ``t``, values ``v``.

    Consecutive extrema are linked when they alternate in sign, lie ``min_interval_s`` ..
    ``max_interval_s`` apart and swing by ``min_swing_deg``. A chain's end extrema must stand
    out by ``min_relative_prominence`` of the chain's median swing, which trims a slow posture
    wiggle that happens to sit next to a real gesture. Chains are split where an interval
    exceeds ``max_interval_ratio`` times the chain's median interval, and where they get longer
    than ``max_duration_s``.
    """
    if t.size < cfg.min_extrema:
        return []
    dt = np.diff(t)
    swing = np.abs(np.diff(v))
    link = (sgn[1:] != sgn[:-1]) & (dt >= cfg.min_interval_s) & (dt <= cfg.max_interval_s) & (swing >= cfg.min_swing_deg)
    edges = np.flatnonzero(np.diff(np.r_[0, link.astype(np.int8), 0]))
    runs: list[tuple[int, int]] = []
    for a, b in zip(edges[::2], edges[1::2]):  # links a..b-1 join extrema a..b
        # a gesture has a regular rhythm: cut where an interval is far longer than the run's
        # typical one (two nods in a row, or a nod chained to a slower head movement)
        cut = np.flatnonzero(dt[a:b] > cfg.max_interval_ratio * float(np.median(dt[a:b]))) + a
        starts, ends = np.r_[a, cut + 1], np.r_[cut, b]
        runs += [(int(s), int(e)) for s, e in zip(starts, ends) if e - s + 1 >= cfg.min_extrema]
    chains: list[tuple[int, int]] = []
    for a, b in runs:
        typical = float(np.median(swing[a:b]))
        while b - a + 1 > cfg.min_extrema and prom[a] < cfg.min_relative_prominence * typical:
            a += 1
        while b - a + 1 > cfg.min_extrema and prom[b] < cfg.min_relative_prominence * typical:
            b -= 1
        if min(prom[a], prom[b]) < cfg.min_relative_prominence * float(np.median(swing[a:b])):
            continue
        first = a
        while b - first + 1 >= cfg.min_extrema:
            # the longest piece from `first` that fits in max_duration_s
            last = first + int(np.searchsorted(t[first : b + 1], t[first] + cfg.max_duration_s + 1e-9, side="right")) - 1
            if last - first + 1 >= cfg.min_extrema:
                chains.append((first, last))
            first = max(last + 1, first + 1)
    return chains


@dataclass(frozen=True)
class DetectedGesture:
    """A detected nod or shake and when the detector knew of it.

    Attributes:
        event: the gesture, from its first to its last extremum.
        confirmed_at: when it is known: the last extremum with the zero-phase (offline)
            detector; with ``causal=True`` the time of the last head sample the decision used.
    """

    event: Event
    confirmed_at: float


def detect_gestures(head: HeadMotion | None, cfg: HeadGestureConfig | RewardConfig | None = None) -> list[DetectedGesture]:
    """Detect nods and shakes with the time each is known (see :class:`DetectedGesture`)."""
    return [DetectedGesture(e, e.end) for e in detect_head_gestures(head, cfg)]


def detect_head_gestures(head: HeadMotion | None, cfg: HeadGestureConfig | RewardConfig | None = None) -> list[Event]:
    """Detect nods and head shakes in a head rotation series.

    Args:
        head: the speaker's head motion (``None`` gives no events).
        cfg: a :class:`HeadGestureConfig`, or a :class:`RewardConfig` (its ``detector``).

    Returns:
        ``Event``\\ s of type ``"nod"`` and ``"shake"``, sorted by start, from the first to the
        last extremum of each gesture, ``source = cfg.source``.

    Example:
        >>> detect_head_gestures(None)
        []
    """
    if head is None:
        return []
    c = _detector_config(cfg)
    axes = (c.nod_axis, c.shake_axis)
    for a in axes:
        if a not in head.names:
            raise ValueError(f"{head.source}: head motion has no {a!r} column (columns {head.names})")
    rate = float(head.rate)
    wlen = int(round(2 * c.max_interval_s * rate)) + 1
    events: list[Event] = []
    min_len = max(8, int(round(c.min_interval_s * rate)))
    for g, x in uniform_segments(head, axes, c.max_gap_interp_s):
        if g.size < min_len:
            continue
        d = detrended_angles(x, rate, c)
        for k, kind in enumerate(GESTURE_TYPES):
            idx, sgn, prom = _prominent_extrema(d[:, k], c.min_prominence_deg, wlen)
            for first, last in _gesture_chains(g[idx], d[idx, k], sgn, prom, c):
                amp = oscillation_amplitudes(d, rate, int(idx[first]), int(idx[last]), last - first + 1)
                if amp[k] < c.dominance_ratio * amp[1 - k]:
                    continue
                events.append(Event(kind, float(g[idx[first]]), float(g[idx[last]]), c.source, 1.0 / rate))
    events.sort(key=lambda e: (e.start, e.type))
    return events


def speaker_gestures(
    speaker: Speaker,
    mode: str = "auto",
    cfg: HeadGestureConfig | RewardConfig | None = None,
    types: tuple[str, ...] = GESTURE_TYPES,
) -> tuple[list[Event], dict[str, str]]:
    """The nod/shake events of a speaker, from annotations or from the detector.

    This is the one place that decides between annotated and detected gestures, so the
    connection events and the action labels always agree.

    Args:
        speaker: the speaker.
        mode: ``"auto"``: per gesture type, the annotated events when the speaker has any of
            that type, else the detector's when the speaker has head motion;
            ``"annotations"``: annotated only; ``"detector"``: detected only.
        cfg: detector settings (:class:`HeadGestureConfig` or a :class:`RewardConfig`).
        types: the gesture types wanted (a subset of ``("nod", "shake")``).

    Returns:
        ``(events, sources)``: the events sorted by start, and per type where they came from
        (``"annotations"``, ``"detector"`` or ``"none"``).

    Example:
        >>> from dyad.corpus.model import Speaker
        >>> speaker_gestures(Speaker("a", "F", events=[Event("nod", 1.0, 1.4)]))[1]
        {'nod': 'annotations', 'shake': 'none'}
    """
    pairs, sources = _speaker_gestures(speaker, mode, cfg, types)
    return [e for e, _ in pairs], sources


def speaker_gesture_times(
    speaker: Speaker,
    mode: str = "auto",
    cfg: HeadGestureConfig | RewardConfig | None = None,
    types: tuple[str, ...] = GESTURE_TYPES,
) -> list[tuple[Event, float]]:
    """As :func:`speaker_gestures`, each event with the time it is known: ``(event, completion)``.

    An annotated gesture completes at its end; a detected one at its ``confirmed_at``
    (:func:`detect_gestures`). The connection events count a nod/shake at this time.

    Example:
        >>> from dyad.corpus.model import Speaker
        >>> speaker_gesture_times(Speaker("a", "F", events=[Event("nod", 1.0, 1.4)]))
        [(Event(type='nod', start=1.0, end=1.4, source='unknown', precision=0.0), 1.4)]
    """
    return _speaker_gestures(speaker, mode, cfg, types)[0]


def _speaker_gestures(
    speaker: Speaker, mode: str, cfg: HeadGestureConfig | RewardConfig | None, types: tuple[str, ...]
) -> tuple[list[tuple[Event, float]], dict[str, str]]:
    if mode not in ("auto", "annotations", "detector"):
        raise ValueError(f"head_gestures={mode!r}: expected 'auto', 'annotations' or 'detector'")
    detected: list[DetectedGesture] | None = None
    out: list[tuple[Event, float]] = []
    sources: dict[str, str] = {}
    for kind in types:
        annotated = speaker.events_of(kind)
        if mode != "detector" and (annotated or mode == "annotations"):
            out += [(e, float(e.end)) for e in annotated]
            sources[kind] = "annotations" if annotated else "none"
        elif speaker.head is not None:
            if detected is None:
                detected = detect_gestures(speaker.head, cfg)
            out += [(g.event, g.confirmed_at) for g in detected if g.event.type == kind]
            sources[kind] = "detector"
        else:
            sources[kind] = "none"
    out.sort(key=lambda ec: (ec[0].start, ec[0].type))
    return out, sources
