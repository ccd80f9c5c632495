"""Synthetic head rotation with known nods and shakes, plus noise, drift, wander and posture shifts.

For checking the nod/shake detector (the tests, ``benchmarks/head_gestures.py``) and for
tuning its settings on motion like yours. A gesture is a sine burst of ``cycles`` cycles at
``f`` Hz under an envelope: ``"rect"`` (constant amplitude: extrema at ``(k + 0.5) / (2 f)``),
``"sqrt_sine"`` (``sqrt(sin(pi u))`` over the burst: a nod that builds up and dies down) or
``"hann"`` (``sin(pi u)**2``: strongly tapered). Ground truth per gesture: type and the times
of its first and last *significant* extremum, i.e. the extrema of the clean gesture whose
magnitude is at least ``significant`` (30 %) of its peak; the detector marks an event from its
first to its last extremum, so these are the times it should find. ``wobble_deg`` adds
speech-related head motion: band-passed noise (0.5-4 Hz, the band of nods) on every axis.

Example:
    >>> from dyad.rewards import detect_head_gestures
    >>> head, truth = synthetic_head(0, minutes=2.0)
    >>> found, false, _, _ = match(detect_head_gestures(head), truth, tol_s=0.15)
    >>> found >= 0.95 * len(truth), false <= 2
    (True, True)
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from dyad.corpus.model import HeadMotion


def synthetic_head(
    seed: int,
    *,
    minutes: float = 10.0,
    gestures: bool = True,
    rate: float = 120.0,
    noise_deg: float = 0.3,
    drift_deg_per_min: float = 3.0,
    wander_deg: float = 1.0,
    posture_shifts_per_min: float = 1.0,
    amplitude_deg: tuple[float, float] = (3.0, 10.0),
    frequency_hz: tuple[float, float] = (1.5, 4.0),
    envelope: str = "rect",
    wobble_deg: float = 0.0,
    wobble_band_hz: tuple[float, float] = (0.5, 4.0),
    significant: float = 0.3,
) -> tuple[HeadMotion, list[tuple[str, float, float]]]:
    """Head motion with known gestures.

    Args:
        seed: random seed (same seed, same motion).
        minutes: length.
        gestures: place nods and shakes (2-6 s apart); ``False`` = gesture-free motion.
        rate: sample rate (Hz).
        noise_deg: white measurement noise (std).
        drift_deg_per_min: each axis drifts linearly by up to this much per minute.
        wander_deg: std of slow head wander (noise low-passed at 0.3 Hz).
        posture_shifts_per_min: sigmoid posture changes of up to 8 deg per axis.
        amplitude_deg: range of the gesture amplitude (sine peak).
        frequency_hz: range of the gesture frequency.
        envelope: ``"rect"``, ``"sqrt_sine"`` or ``"hann"`` (module docstring).
        wobble_deg: std of the speech-band head wobble added to every axis (0 = none).
        wobble_band_hz: its band (Butterworth band-pass, zero-phase).
        significant: truth extrema are those of at least this fraction of the gesture's peak.

    Returns:
        ``(head, truth)``; ``truth`` = ``[(type, first_extremum_s, last_extremum_s), ...]``.
    """
    rng = np.random.default_rng(seed)
    duration = minutes * 60.0
    t = np.arange(0.0, duration, 1.0 / rate)
    n = t.size
    ang = np.zeros((n, 3))
    ang += rng.uniform(-drift_deg_per_min, drift_deg_per_min, 3)[None, :] * (t[:, None] / 60.0)
    sos = signal.butter(2, 0.3, fs=rate, output="sos")
    wander = signal.sosfiltfilt(sos, rng.normal(0.0, 1.0, (n, 3)), axis=0)
    ang += wander_deg * wander / wander.std(axis=0)
    for _ in range(int(round(minutes * posture_shifts_per_min))):
        centre, width = rng.uniform(0, duration), rng.uniform(0.4, 1.0)
        z = np.clip((t - centre) / (width / 6.0), -50, 50)
        ang += rng.uniform(-8, 8, 3)[None, :] / (1.0 + np.exp(-z))[:, None]
    ang += rng.normal(0.0, noise_deg, (n, 3))
    if wobble_deg > 0:
        # its own generator, so the same seed gives the same gestures with or without it
        wob_rng = np.random.default_rng([seed, 1])
        band = signal.butter(2, list(wobble_band_hz), btype="band", fs=rate, output="sos")
        wobble = signal.sosfiltfilt(band, wob_rng.normal(0.0, 1.0, (n, 3)), axis=0)
        ang += wobble_deg * wobble / wobble.std(axis=0)
    if envelope not in ("rect", "sqrt_sine", "hann"):
        raise ValueError(f"envelope={envelope!r}: expected 'rect', 'sqrt_sine' or 'hann'")
    truth: list[tuple[str, float, float]] = []
    if gestures:
        onset = 3.0
        while onset < duration - 5.0:
            kind = str(rng.choice(["nod", "shake"]))
            f = rng.uniform(*frequency_hz)
            cycles = float(rng.choice([1.0, 1.5, 2.0, 3.0]))
            amp = rng.uniform(*amplitude_deg) * rng.choice([-1.0, 1.0])
            m = (t >= onset) & (t < onset + cycles / f)
            own, other = (0, 2) if kind == "nod" else (2, 0)
            phase = 2 * np.pi * f * (t[m] - onset)
            u = (t[m] - onset) * f / cycles
            env = {"rect": np.ones_like(u), "sqrt_sine": np.sqrt(np.sin(np.pi * u)), "hann": np.sin(np.pi * u) ** 2}[envelope]
            clean = amp * env * np.sin(phase)
            ang[m, own] += clean
            ang[m, other] += 0.2 * amp * env * np.sin(phase + 1.0)  # cross-talk between the axes
            if envelope == "rect":
                extrema = onset + (np.arange(int(round(2 * cycles))) + 0.5) / (2 * f)
            else:
                peaks, _ = signal.find_peaks(np.abs(clean))
                extrema = t[m][peaks[np.abs(clean[peaks]) >= significant * abs(amp)]]
            truth.append((kind, float(extrema[0]), float(extrema[-1])))
            onset += cycles / f + rng.uniform(2.0, 6.0)
    return HeadMotion(t, ang, rate=rate), truth


def match(events: list, truth: list[tuple[str, float, float]], tol_s: float, on: str = "end") -> tuple[int, int, np.ndarray, np.ndarray]:
    """Greedy one-to-one match of detected events to the truth, by type and time.

    Args:
        events: detected ``Event``\\ s.
        truth: ``(type, first_extremum_s, last_extremum_s)`` per gesture.
        tol_s: a gesture is found when an unused event of its type is within ``tol_s`` of it.
        on: which time must be within ``tol_s``: ``"end"`` (default: the event's end against
            the last extremum, where the connection event is marked), ``"start"`` (start
            against the first extremum) or ``"both"``.

    Returns:
        ``(n_found, n_false, start_errors, end_errors)``: errors (event minus truth, s) of the
        found gestures; ``n_false`` = events matched to no gesture.
    """
    if on not in ("start", "end", "both"):
        raise ValueError(f"on={on!r}: expected 'start', 'end' or 'both'")
    used: set[int] = set()
    starts, ends = [], []
    for kind, first, last in truth:
        def err(e) -> float:
            ds, de = abs(e.start - first), abs(e.end - last)
            return {"start": ds, "end": de, "both": max(ds, de)}[on]
        cands = [i for i, e in enumerate(events) if i not in used and e.type == kind and err(e) <= tol_s]
        if cands:
            i = min(cands, key=lambda i: err(events[i]))
            used.add(i)
            starts.append(events[i].start - first)
            ends.append(events[i].end - last)
    return len(used), len(events) - len(used), np.asarray(starts), np.asarray(ends)
