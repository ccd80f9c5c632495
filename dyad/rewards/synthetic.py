"""Synthetic head rotation with known nods and shakes, plus noise, drift, wander and posture shifts.

For checking the nod/shake detector (the tests, ``benchmarks/head_gestures.py``) and for
tuning its settings on motion like yours. Ground truth per gesture: type and the times of its
first and last extremum (a sine burst of ``cycles`` cycles at ``f`` Hz has extrema at
``(k + 0.5) / (2 f)``).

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
            ang[m, own] += amp * np.sin(phase)
            ang[m, other] += 0.2 * amp * np.sin(phase + 1.0)  # cross-talk between the axes
            extrema = onset + (np.arange(int(round(2 * cycles))) + 0.5) / (2 * f)
            truth.append((kind, float(extrema[0]), float(extrema[-1])))
            onset += cycles / f + rng.uniform(2.0, 6.0)
    return HeadMotion(t, ang, rate=rate), truth


def match(events: list, truth: list[tuple[str, float, float]], tol_s: float) -> tuple[int, int, np.ndarray, np.ndarray]:
    """Greedy one-to-one match of detected events to the truth by type and first-extremum time.

    Returns ``(n_found, n_false, start_errors, end_errors)``.
    """
    used: set[int] = set()
    starts, ends = [], []
    for kind, first, last in truth:
        cands = [i for i, e in enumerate(events) if i not in used and e.type == kind and abs(e.start - first) <= tol_s]
        if cands:
            i = min(cands, key=lambda i: abs(events[i].start - first))
            used.add(i)
            starts.append(events[i].start - first)
            ends.append(events[i].end - last)
    return len(used), len(events) - len(used), np.asarray(starts), np.asarray(ends)
