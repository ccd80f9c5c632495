"""Synthetic test signals with known f0 contours (shared by the feature tests)."""

from __future__ import annotations

import numpy as np
import pytest

SR = 16_000


def harmonic(f0: np.ndarray, *, amp: float = 0.3, n_harmonics: int = 8, noise_db: float | None = -30.0, seed: int = 0) -> np.ndarray:
    """A voiced-like harmonic complex following the per-sample contour ``f0`` (Hz).

    Harmonic k has amplitude 1/k; ``noise_db`` adds white noise that many dB below the
    signal's RMS (``None`` = clean). float32.
    """
    phase = 2 * np.pi * np.cumsum(f0) / SR
    x = np.zeros_like(phase)
    for k in range(1, n_harmonics + 1):
        # Drop harmonics above Nyquist so no aliasing corrupts the ground truth.
        x += np.where(k * f0 < SR / 2 - 200, np.sin(k * phase) / k, 0.0)
    x *= amp / np.sqrt(np.mean(x**2))
    if noise_db is not None:
        rng = np.random.default_rng(seed)
        x += rng.standard_normal(len(x)) * amp * 10 ** (noise_db / 20)
    return x.astype(np.float32)


def contour(kind: str, seconds: float) -> np.ndarray:
    """Per-sample f0 contours: a glide, a vibrato, a low voice, a rise-fall."""
    t = np.arange(int(seconds * SR)) / SR
    if kind == "glide":
        return 100 + 200 * t / seconds
    if kind == "vibrato":
        return 180 + 40 * np.sin(2 * np.pi * 3 * t)
    if kind == "low":
        return 85 + 30 * t / seconds
    if kind == "risefall":
        return 220 + 120 * np.sin(np.pi * t / seconds)
    raise ValueError(kind)


def speechlike(seconds: float, seed: int = 0) -> np.ndarray:
    """Alternating voiced stretches (varying f0 and level), noise bursts and pauses."""
    rng = np.random.default_rng(seed)
    out = []
    total = int(seconds * SR)
    while sum(len(o) for o in out) < total:
        dur = int(rng.uniform(0.15, 0.6) * SR)
        kind = rng.choice(["voiced", "voiced", "noise", "pause"])
        if kind == "voiced":
            t = np.arange(dur) / SR
            f0 = rng.uniform(90, 260) * (1 + 0.2 * np.sin(2 * np.pi * rng.uniform(1, 4) * t))
            seg = harmonic(f0, amp=rng.uniform(0.02, 0.4), seed=int(rng.integers(1 << 30)))
        elif kind == "noise":
            seg = (rng.standard_normal(dur) * rng.uniform(0.01, 0.1)).astype(np.float32)
        else:
            seg = (rng.standard_normal(dur) * 1e-4).astype(np.float32)
        out.append(seg)
    return np.concatenate(out)[:total].astype(np.float32)


class Signals:
    SR = SR
    harmonic = staticmethod(harmonic)
    contour = staticmethod(contour)
    speechlike = staticmethod(speechlike)


@pytest.fixture
def signals() -> type[Signals]:
    return Signals
