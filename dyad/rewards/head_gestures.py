"""Nod and head-shake detection from a head rotation series.

A nod is an up/down oscillation of the head pitch, a shake a left/right oscillation of the yaw.
The detector (after the recipe in ``shared/reference/engagement.md``):

1. put the angles on a uniform grid at ``HeadMotion.rate``; interpolate marker dropouts up
   to ``max_gap_interp_s``, split the series at longer ones;
2. low-pass each angle (Butterworth, ``lowpass_hz``; zero-phase offline or causal online);
3. subtract a moving median of ``median_window_s`` (posture and drift; a trailing one of
   ``causal_median_window_s`` in causal mode);
4. find the extrema of the detrended angle that stand out by ``min_prominence_deg`` within
   ``2 * max_interval_s``; each is known once the angle has moved back by that much;
5. walk forward through the extrema (:func:`_gesture_pieces`): consecutive extrema that
   alternate, lie ``min_interval_s``..``max_interval_s`` apart and swing by at least
   ``min_swing_deg`` form a candidate; it is confirmed as a gesture once ``min_extrema`` of
   them pass the left-prominence check (``min_relative_prominence``) and the axis dominates
   the other at the candidate's rhythm (``dominance_ratio``, :func:`oscillation_amplitudes`);
   it then grows through further links, also weaker ones that keep its rhythm
   (``weak_swing_ratio``, ``weak_rhythm_tolerance``: gestures that build up and die down),
   until a link fails, its rhythm breaks (``max_interval_ratio``) or it would exceed
   ``max_duration_s``; when it closes, weak end extrema are trimmed and tapered ones taken.

A gesture becomes an :class:`~dyad.corpus.model.Event` from its first to its last extremum.
Whether and when it is known (:class:`DetectedGesture`) is decided in the forward pass from
the extrema so far only; with ``causal=True`` that time is where its connection event is
counted (the offline detector counts it at the last extremum). Sign conventions of the mocap
angles are unknown, so only absolute swings are used.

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

import statistics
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


def _prominent_extrema(d: np.ndarray, prominence: float, wlen: int) -> dict[str, np.ndarray]:
    """The extrema of ``d`` that stand out by ``prominence`` within ``wlen`` samples, by time.

    Returns arrays ``idx`` (sample), ``sign`` (+1 max, -1 min), ``prom`` (prominence),
    ``left`` (how far ``d`` falls from it on the left side: its prominence from the past
    alone) and ``known`` (the first sample after it where ``d`` has moved ``prominence`` back:
    the reversal that makes it an extremum, so it is known from samples ``<= known`` only).
    """
    kw = {"prominence": prominence, "wlen": max(3, wlen)}
    idx, sgn, prom, left = [], [], [], []
    with warnings.catch_warnings():
        # flat stretches give zero-prominence peaks; the prominence threshold drops them anyway
        warnings.filterwarnings("ignore", message="some peaks have a prominence of 0")
        for sign in (1, -1):
            pk, props = signal.find_peaks(sign * d, **kw)
            idx.append(pk)
            sgn.append(np.full(pk.size, sign, np.int8))
            prom.append(props["prominences"])
            left.append(sign * (d[pk] - d[props["left_bases"]]))
    idx_a, sgn_a, prom_a, left_a = (np.concatenate(x) for x in (idx, sgn, prom, left))
    order = np.argsort(idx_a, kind="stable")
    idx_a, sgn_a, prom_a, left_a = idx_a[order], sgn_a[order], prom_a[order], left_a[order]
    # first sample after each extremum that lies `prominence` back on the other side; it exists
    # within half the window because the prominence was measured there
    half = max(1, wlen // 2)
    padded = np.r_[d, np.full(half, np.nan)]
    ahead = np.lib.stride_tricks.sliding_window_view(padded[1:], half)[idx_a]  # samples i+1 .. i+half
    back = sgn_a[:, None] * (d[idx_a][:, None] - ahead) >= prominence - 1e-12
    known = idx_a + 1 + np.argmax(back, axis=1)
    known = np.where(back.any(axis=1), known, np.minimum(idx_a + half, d.size - 1))
    return {"idx": idx_a, "sign": sgn_a, "prom": prom_a, "left": left_a, "known": known}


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


def _gesture_pieces(d: np.ndarray, k: int, ext: dict[str, np.ndarray], rate: float, cfg: HeadGestureConfig) -> list[tuple[int, int, int, int]]:
    """Gestures on axis ``k`` of ``d`` among its extrema ``ext``, in one pass forward in time.

    Consecutive extrema are linked when they alternate in sign, lie ``min_interval_s`` ..
    ``max_interval_s`` apart and swing by ``min_swing_deg``. A piece of linked extrema becomes a
    gesture once ``min_extrema`` of them pass two checks: its first extremum stands out on
    its left by ``min_relative_prominence`` of the piece's median swing (trims a posture
    wiggle chained to the start), and the axis oscillates at the piece's rhythm with
    ``dominance_ratio`` times the amplitude of the other axis (:func:`oscillation_amplitudes`);
    while the checks fail, the piece's first extremum is dropped. A confirmed gesture then grows
    by each further link (or a weak one, see ``weak_swing_ratio``) until a link fails, an
    interval exceeds ``max_interval_ratio`` times the gesture's median interval (two nods in a
    row) or the gesture would get longer than ``max_duration_s`` (then a new piece starts).
    When it closes, its extent is settled from the whole gesture: a slow leading interval and
    weak end extrema are trimmed, and weak-swing extrema that keep its rhythm on its own side
    of its centre line are added at both ends (the smaller swings of a tapered gesture).

    Every decision uses the extrema so far and, for the checks, the signal up to the
    confirming extremum plus half an interval, so a gesture is known at a sample computable
    online (``confirm``: the latest of the reversals of all extrema so far and the end of
    the dominance window).

    Returns:
        ``(first, confirming, last, confirm_sample)`` per gesture; the first three index ``ext``.
    """
    # plain Python lists and statistics: the per-extremum work is on a handful of numbers, where
    # numpy's call overhead would dominate
    t = (ext["idx"] / rate).tolist()
    v = d[ext["idx"], k].tolist()
    sgn, prom = ext["sign"].tolist(), ext["prom"].tolist()
    left = ext["left"].tolist()
    known_so_far = np.maximum.accumulate(ext["known"]) if len(t) else ext["known"]
    out: list[tuple[int, int, int, int]] = []
    rel = cfg.min_relative_prominence

    def swings(first: int, last: int) -> list[float]:
        return [abs(v[j + 1] - v[j]) for j in range(first, last)]

    def intervals(first: int, last: int) -> list[float]:
        return [t[j + 1] - t[j] for j in range(first, last)]

    def shape(first: int, last: int) -> tuple[float, float, float]:
        """Median swing, median interval and centre line of the extrema first..last."""
        hi = [v[j] for j in range(first, last + 1) if sgn[j] > 0]
        lo = [v[j] for j in range(first, last + 1) if sgn[j] < 0]
        centre = 0.5 * (statistics.fmean(hi) + statistics.fmean(lo)) if hi and lo else statistics.fmean(hi or lo)
        return statistics.median(swings(first, last)), statistics.median(intervals(first, last)), centre

    def weak_link(j: int, i: int, first: int, last: int) -> bool:
        """Whether j continues the gesture first..last (j next to i, one of its ends) with a weak swing.

        The swing may be as small as ``weak_swing_ratio`` of the gesture's, but the rhythm must
        hold and the extremum must lie on its own side of the gesture's centre line (by
        ``min_relative_prominence`` of half a swing): a tapered gesture's small first or last
        extremum does, a wiggle of the resting head next to the gesture does not.
        """
        if sgn[i] == sgn[j]:
            return False
        typical, rhythm, centre = shape(first, last)
        dt = abs(t[i] - t[j])
        tol = cfg.weak_rhythm_tolerance
        return bool(cfg.min_interval_s <= dt <= cfg.max_interval_s and (1 - tol) * rhythm <= dt <= (1 + tol) * rhythm
                    and abs(v[i] - v[j]) >= cfg.weak_swing_ratio * typical and sgn[j] * (v[j] - centre) >= rel * typical / 2)

    def close(first: int, last: int, ceiling: int) -> int:
        """Record the gesture first..last (trimmed and extended; the extent uses the whole
        gesture, offline information that never changes whether or when it is known) and
        return its last extremum; it may take the extremum ``ceiling`` (where the chain broke)."""
        n_min = cfg.min_extrema
        # a leading interval far slower than the rhythm, and weak end extrema, are not the gesture
        while last - first + 1 > n_min and t[first + 1] - t[first] > cfg.max_interval_ratio * shape(first, last)[1]:
            first += 1

        def weak_end(j: int, lo: int, hi: int) -> bool:
            # against the rest of the gesture: too little prominence, or not on its own side
            typical, _, centre = shape(lo, hi)
            return bool(prom[j] < rel * typical or sgn[j] * (v[j] - centre) < rel * typical / 2)

        while last - first + 1 > n_min and weak_end(first, first + 1, last):
            first += 1
        while last - first + 1 > n_min and weak_end(last, first, last - 1):
            last -= 1
        # ... but a tapered gesture's smaller first and last swings are
        floor = out[-1][2] + 1 if out else 0
        while first - 1 >= floor and weak_link(first - 1, first, first, last):
            first -= 1
        while last + 1 <= ceiling and weak_link(last + 1, last, first, last):
            last += 1
        out.append((first, conf, last, conf_at))
        return last

    a, conf, conf_at = 0, -1, -1
    i = 1
    n_ext = len(t)
    while i < n_ext:
        dt = t[i] - t[i - 1]
        link = sgn[i] != sgn[i - 1] and cfg.min_interval_s <= dt <= cfg.max_interval_s and abs(v[i] - v[i - 1]) >= cfg.min_swing_deg
        if not link and conf >= 0 and weak_link(i, i - 1, a, i - 1):
            link = True  # hysteresis: a confirmed gesture goes on through a weaker swing
        if link and i - 1 > a:
            # a gesture has a regular rhythm: a far longer interval ends it
            link = dt <= cfg.max_interval_ratio * statistics.median(intervals(a, i - 1))
        if link and t[i] - t[a] > cfg.max_duration_s + 1e-9:
            link = False
        if not link:
            nxt = i
            if conf >= 0:
                nxt = max(i, close(a, i - 1, i) + 1)
            a, conf = nxt, -1
            i = nxt + 1
            continue
        while conf < 0 and i - a + 1 >= cfg.min_extrema:
            if left[a] < rel * statistics.median(swings(a, i)):
                a += 1  # known from the past alone
                continue
            first, last = int(ext["idx"][a]), int(ext["idx"][i])
            half = max(1, int(round((last - first) / max(1, i - a) / 2)))
            needed = max(int(known_so_far[i]), last + half)
            if cfg.causal and needed > d.shape[0] - 1:
                break  # the dominance window is not complete yet: undecided, not rejected
            amp = oscillation_amplitudes(d, rate, first, last, i - a + 1)
            if amp[k] >= cfg.dominance_ratio * amp[1 - k]:
                conf, conf_at = i, min(d.shape[0] - 1, needed)
            else:
                a += 1
        i += 1
    if conf >= 0:
        close(a, n_ext - 1, n_ext - 1)
    return out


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
    """Detect nods and head shakes, each with the time the detector knew of it.

    Args:
        head: the speaker's head motion (``None`` gives no gestures).
        cfg: a :class:`HeadGestureConfig`, or a :class:`RewardConfig` (its ``detector``).

    Returns:
        :class:`DetectedGesture`\\ s sorted by start. ``confirmed_at`` is the event's end (its
        last extremum) with the zero-phase detector (offline); with ``causal=True`` it is the
        time of the last head sample the decision used (the reversal after the confirming
        extremum, or the end of the dominance window), so that detecting on the head motion
        cut at any ``now >= confirmed_at`` finds the same gesture with the same time.

    Example:
        >>> import numpy as np
        >>> t = np.arange(0, 10, 1 / 120)
        >>> pitch = np.where((t > 4) & (t < 4.8), 6 * np.sin(2 * np.pi * 2.5 * (t - 4)), 0.0)
        >>> g = detect_gestures(HeadMotion(t, np.c_[pitch, 0 * t, 0 * t]), HeadGestureConfig(causal=True))
        >>> [(x.event.type, round(x.event.start, 2), round(x.event.end, 2), round(x.confirmed_at, 2)) for x in g]
        [('nod', 4.13, 4.72, 4.42)]

        Two cycles: extrema near 4.1, 4.3, 4.5, 4.7 s (a little later through the causal
        filter); known at 4.42 s, after the second extremum and half an interval of reversal.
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
    out: list[DetectedGesture] = []
    min_len = max(8, int(round(c.min_interval_s * rate)))
    valid_times = head.times[np.all(np.isfinite(np.column_stack([head.column(a) for a in axes])), axis=1)] if head.times.size else head.times
    for g, x in uniform_segments(head, axes, c.max_gap_interp_s):
        if g.size < min_len:
            continue
        d = detrended_angles(x, rate, c)
        for k, kind in enumerate(GESTURE_TYPES):
            ext = _prominent_extrema(d[:, k], c.min_prominence_deg, wlen)
            for first, _, last, conf in _gesture_pieces(d, k, ext, rate, c):
                ev = Event(kind, float(g[ext["idx"][first]]), float(g[ext["idx"][last]]), c.source, 1.0 / rate)
                if c.causal:
                    # the grid sample may be interpolated across a dropout: known once the
                    # next recorded sample is in
                    j = min(int(np.searchsorted(valid_times, g[conf] - 1e-9)), valid_times.size - 1)
                    known = float(max(valid_times[j], g[conf]))
                else:
                    known = ev.end
                out.append(DetectedGesture(ev, known))
    out.sort(key=lambda x: (x.event.start, x.event.type))
    return out


def detect_head_gestures(head: HeadMotion | None, cfg: HeadGestureConfig | RewardConfig | None = None) -> list[Event]:
    """Detect nods and head shakes in a head rotation series.

    Args:
        head: the speaker's head motion (``None`` gives no events).
        cfg: a :class:`HeadGestureConfig`, or a :class:`RewardConfig` (its ``detector``).

    Returns:
        ``Event``\\ s of type ``"nod"`` and ``"shake"``, sorted by start, from the first to the
        last extremum of each gesture, ``source = cfg.source``. :func:`detect_gestures` also
        gives the time each is known.

    Example:
        >>> detect_head_gestures(None)
        []
    """
    return [x.event for x in detect_gestures(head, cfg)]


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
