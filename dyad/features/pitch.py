"""Pitch backends: per-frame f0 with a 0-1 confidence, one analysis window per frame.

Every backend takes a contiguous ``segment`` whose window ``k`` is
``segment[k * hop : k * hop + win]`` (the ``win`` samples ending at frame ``k``'s stamp) and
returns ``(f0_hz, confidence)``, both float64 ``(n,)``; ``f0_hz`` is NaN on unvoiced frames.

- ``yin`` (default): de Cheveigne & Kawahara's YIN, vectorised over frames with one FFT
  cross-correlation per frame; confidence ``= 1 - d'(tau*)``, the depth of the trough of the
  cumulative-mean-normalised difference at the chosen lag. Causal by construction: each
  frame sees only its own window.
- ``praat``: Praat's autocorrelation pitch (parselmouth). Causal because the path finder's
  transition costs and the global silence threshold are switched off, so each frame picks its
  own best candidate (with Praat's octave cost); confidence = the candidate's strength.
- ``pyin``: ``librosa.pyin`` on the same frames; confidence = voiced probability. Its Viterbi
  decoding of f0 uses future frames, so this backend is marked non-causal.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import scipy.fft as sfft
from numpy.lib.stride_tricks import sliding_window_view

from dyad.features.config import FeatureConfig

#: A frame whose accumulated difference is below this fraction of its energy is (numerically)
#: silent or constant: its normalised difference stays 1 (no periodicity, confidence 0).
_SILENT_RTOL = 1e-6

PitchFn = Callable[[np.ndarray, int, FeatureConfig], tuple[np.ndarray, np.ndarray]]


def frame_view(segment: np.ndarray, n: int, win: int, hop: int) -> np.ndarray:
    """Read-only ``(n, win)`` view of the windows of ``segment`` (no copy)."""
    need = (n - 1) * hop + win if n > 0 else 0
    if len(segment) < need:
        raise ValueError(f"segment of {len(segment)} samples is too short for {n} windows (needs {need})")
    if n == 0:
        return np.zeros((0, win), dtype=segment.dtype)
    return sliding_window_view(segment[:need], win)[::hop]


def yin_lags(cfg: FeatureConfig) -> tuple[int, int]:
    """The lag search range ``[tau_min, tau_max]`` in samples."""
    tau_min = max(2, int(math.floor(cfg.sample_rate / cfg.f0_max_hz)))
    tau_max = int(math.ceil(cfg.sample_rate / cfg.f0_min_hz))
    return tau_min, tau_max


def yin_frames(frames: np.ndarray, cfg: FeatureConfig) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised YIN on ``(n, win)`` frames: ``(f0_hz with NaN unvoiced, confidence)``.

    The difference function of lag ``tau`` compares the first ``W = win - tau_max - 1``
    samples with the same span ``tau`` later, so every lag uses only the frame's own samples.

    Examples:
        >>> cfg = FeatureConfig()
        >>> t = np.arange(640) / 16000
        >>> f0, conf = yin_frames(np.sin(2 * np.pi * 200 * t)[None], cfg)
        >>> round(float(f0[0])), bool(conf[0] > 0.9)
        (200, True)
    """
    n, size = frames.shape
    tau_min, tau_max = yin_lags(cfg)
    width = size - tau_max - 1
    if n == 0:
        return np.zeros(0), np.zeros(0)
    # float32 halves the memory traffic; the difference function keeps ~1e-5 relative
    # precision, far below any voicing or pitch decision.
    x = np.asarray(frames, dtype=np.float32)
    # The difference function is DC-invariant in exact arithmetic, but E0 + E_tau - 2 r
    # cancels catastrophically under an offset: remove each frame's own mean first.
    x = x - x.mean(axis=1, keepdims=True, dtype=np.float64).astype(np.float32)
    with np.errstate(over="ignore"):
        energy = np.cumsum(x * x, axis=1)
    overflow = ~np.isfinite(energy[:, -1])
    if overflow.any():  # YIN is scale-invariant: rescale frames whose squares overflow
        x[overflow] /= np.max(np.abs(x[overflow]), axis=1, keepdims=True)
        energy[overflow] = np.cumsum(x[overflow] ** 2, axis=1)
    # Circular cross-correlation of x[:W] with x: no wrap-around for tau <= tau_max + 1
    # because W - 1 + tau_max + 1 < size.
    spec_a = sfft.rfft(x[:, :width], n=size, axis=1)
    spec_b = sfft.rfft(x, n=size, axis=1)
    r = sfft.irfft(np.conj(spec_a) * spec_b, n=size, axis=1)[:, : tau_max + 2]
    n_lags = tau_max + 2
    lags = np.arange(n_lags)
    # energy[:, k] = sum of x^2 over samples 0..k; E_tau = sum over tau..tau+W-1.
    before = np.concatenate([np.zeros((n, 1), dtype=x.dtype), energy[:, : n_lags - 1]], axis=1)
    energy_tau = energy[:, width - 1 : width - 1 + n_lags] - before
    diff = np.maximum(energy[:, width - 1 : width] + energy_tau - 2.0 * r, 0.0)
    diff[:, 0] = 0.0
    running = np.cumsum(diff[:, 1:], axis=1)
    cmnd = np.ones_like(diff)
    # A frame of (near) digital silence has running == 0: its normalised difference stays 1.
    ok = running > energy[:, -1:] * _SILENT_RTOL
    np.divide(diff[:, 1:] * lags[1:].astype(x.dtype), running, out=cmnd[:, 1:], where=ok)

    span = cmnd[:, tau_min : tau_max + 1]
    left = cmnd[:, tau_min - 1 : tau_max]
    right = cmnd[:, tau_min + 1 : tau_max + 2]
    trough = (span < cfg.yin_trough_threshold) & (span <= left) & (span <= right)
    has_trough = trough.any(axis=1)
    best = np.where(has_trough, np.argmax(trough, axis=1), np.argmin(span, axis=1)) + tau_min

    rows = np.arange(n)
    y0, y1, y2 = (cmnd[rows, best + k].astype(np.float64) for k in (-1, 0, 1))
    curv = y0 - 2.0 * y1 + y2
    shift = np.zeros(n)
    np.divide(0.5 * (y0 - y2), curv, out=shift, where=curv > 1e-12)
    shift = np.clip(shift, -0.5, 0.5)
    f0 = cfg.sample_rate / (best + shift)
    confidence = np.clip(1.0 - y1, 0.0, 1.0)
    voiced = (confidence >= cfg.yin_voicing_threshold) & (f0 >= cfg.f0_min_hz * 0.97) & (f0 <= cfg.f0_max_hz * 1.03)
    return np.where(voiced, f0, np.nan), confidence


def yin(segment: np.ndarray, n: int, cfg: FeatureConfig) -> tuple[np.ndarray, np.ndarray]:
    """YIN backend on a segment (see the module docstring)."""
    return yin_frames(frame_view(segment, n, cfg.win_samples, cfg.hop_samples), cfg)


def praat(segment: np.ndarray, n: int, cfg: FeatureConfig) -> tuple[np.ndarray, np.ndarray]:
    """Praat autocorrelation backend (needs ``praat-parselmouth``).

    Praat's window is 3 periods of its pitch floor, so the floor is set to ``3 / win_s``
    (75 Hz for 40 ms) and candidates below ``f0_min_hz`` are dropped. Frames are placed by
    padding the segment with ``hop / 4`` zeros at both ends, which makes Praat centre its
    ``n`` frames exactly on our windows.
    """
    try:
        import parselmouth
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("features.pitch_backend='praat' needs praat-parselmouth (pip install praat-parselmouth)") from exc
    if n == 0:
        return np.zeros(0), np.zeros(0)
    floor = 3.0 / cfg.win_s
    if cfg.f0_min_hz < floor - 1e-9:
        raise ValueError(f"the praat backend needs f0_min_hz >= 3 / win_s = {floor:g} Hz, got {cfg.f0_min_hz}")
    hop, win, sr = cfg.hop_samples, cfg.win_samples, cfg.sample_rate
    pad = hop // 4
    body = np.asarray(segment[: (n - 1) * hop + win], dtype=np.float64)
    sound = parselmouth.Sound(np.concatenate([np.zeros(pad), body, np.zeros(pad)]), sampling_frequency=sr)
    pitch = sound.to_pitch_ac(
        time_step=cfg.hop_s,
        pitch_floor=floor,
        max_number_of_candidates=15,
        very_accurate=False,
        silence_threshold=0.0,
        voicing_threshold=cfg.praat_voicing_threshold,
        octave_cost=cfg.praat_octave_cost,
        octave_jump_cost=0.0,
        voiced_unvoiced_cost=0.0,
        pitch_ceiling=cfg.f0_max_hz,
    )
    first_centre = pitch.t1 - pad / sr
    if pitch.n_frames != n or abs(first_centre - win / (2 * sr)) > 0.5 / sr:
        raise RuntimeError(
            f"praat placed {pitch.n_frames} frames from {first_centre:.5f} s; expected {n} from {win / (2 * sr):.5f} s"
        )
    cand = pitch.to_array()  # (candidates, n) structured: frequency, strength
    freq = np.asarray(cand["frequency"], dtype=np.float64)
    strength = np.asarray(cand["strength"], dtype=np.float64)
    usable = (freq >= cfg.f0_min_hz) & (freq <= cfg.f0_max_hz)
    score = np.where(usable, strength + cfg.praat_octave_cost * np.log2(np.maximum(freq, 1e-9) / floor), -np.inf)
    best = np.argmax(score, axis=0)
    cols = np.arange(n)
    any_usable = usable.any(axis=0)
    confidence = np.where(any_usable, np.clip(strength[best, cols], 0.0, 1.0), 0.0)
    f0 = freq[best, cols]
    voiced = any_usable & (confidence >= cfg.praat_voicing_threshold)
    return np.where(voiced, f0, np.nan), confidence


def pyin(segment: np.ndarray, n: int, cfg: FeatureConfig) -> tuple[np.ndarray, np.ndarray]:
    """``librosa.pyin`` backend: f0 from its Viterbi path (non-causal), confidence = voiced probability."""
    import librosa

    if n == 0:
        return np.zeros(0), np.zeros(0)
    hop, win = cfg.hop_samples, cfg.win_samples
    body = np.asarray(segment[: (n - 1) * hop + win], dtype=np.float64)
    f0, flag, prob = librosa.pyin(
        body,
        fmin=cfg.f0_min_hz,
        fmax=cfg.f0_max_hz,
        sr=cfg.sample_rate,
        frame_length=win,
        hop_length=hop,
        center=False,
        fill_na=None,
    )
    f0, prob = np.asarray(f0[:n], dtype=np.float64), np.nan_to_num(np.asarray(prob[:n], dtype=np.float64))
    # pyin's voiced probability is low on 40 ms frames (few periods per frame): its own
    # Viterbi voicing decides, the threshold only rejects near-zero probabilities.
    voiced = flag[:n] & (prob >= cfg.pyin_voicing_threshold) & np.isfinite(f0)
    return np.where(voiced, f0, np.nan), np.clip(prob, 0.0, 1.0)


#: Backend name -> (function, causal).
BACKENDS: dict[str, tuple[PitchFn, bool]] = {"yin": (yin, True), "praat": (praat, True), "pyin": (pyin, False)}

#: Backends whose output for a frame depends on that frame's window alone, with their
#: ``(frames (n, win), cfg) -> (f0_hz, confidence)`` form: the streaming extractor of many
#: streams (:class:`dyad.features.streaming.MultiStreamExtractor`) runs them on the frames of all its
#: streams in one call. Praat analyses a contiguous signal, so it runs once per stream.
FRAME_BACKENDS: dict[str, Callable[[np.ndarray, FeatureConfig], tuple[np.ndarray, np.ndarray]]] = {"yin": yin_frames}


def get_pitch_backend(name: str) -> tuple[PitchFn, bool]:
    """``(function, is_causal)`` of a backend name."""
    try:
        return BACKENDS[name]
    except KeyError:
        raise ValueError(f"unknown pitch backend {name!r}; known: {sorted(BACKENDS)}") from None
