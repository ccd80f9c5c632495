"""The 19 frame-level descriptors: 13 MFCCs, intensity, pitch, pitch confidence and the
backward differences of the last three.

Strictly causal: a frame uses only the window ending at its stamp plus the one sample before
it (pre-emphasis). The mel spectrum is computed here and converted with
``librosa.power_to_db(top_db=None)``: ``librosa.feature.mfcc(y=...)`` would clip at 80 dB
below the *whole signal's* maximum, so later audio would change earlier frames.
"""

from __future__ import annotations

import numpy as np
import scipy.fft as sfft
import scipy.signal
import scipy.sparse
import librosa

from dyad.features.config import FeatureConfig
from dyad.features.pitch import frame_view, get_pitch_backend

#: Column layout of the base descriptors (before deltas).
N_PROSODY = 3  # intensity, pitch, confidence


class FrameDescriptors:
    """Computes the base descriptors ``[mfcc..., intensity_db, pitch, pitch_conf]`` of frames.

    Args:
        cfg: the feature config.

    Examples:
        >>> cfg = FeatureConfig()
        >>> seg = np.zeros(cfg.win_samples + 1 + 3 * cfg.hop_samples)
        >>> FrameDescriptors(cfg).base(seg, 4).shape
        (4, 16)
    """

    def __init__(self, cfg: FeatureConfig) -> None:
        self.cfg = cfg
        # The signal path runs in float32 (the audio's own precision; half the memory
        # traffic); statistics over frames run in float64.
        self.window = scipy.signal.get_window("hamming", cfg.win_samples, fftbins=True).astype(np.float32)
        self.window_power = float(np.sum(self.window.astype(np.float64) ** 2))
        basis = librosa.filters.mel(
            sr=cfg.sample_rate, n_fft=cfg.n_fft, n_mels=cfg.n_mels, fmin=cfg.mel_fmin, fmax=cfg.mel_fmax
        ).astype(np.float32)
        self.mel_basis = scipy.sparse.csr_matrix(basis)
        self.amin = 10.0 ** (cfg.power_floor_db / 10.0)
        self.first_coef = 0 if cfg.include_c0 else 1
        self.pitch_fn, self.causal = get_pitch_backend(cfg.pitch_backend)
        self.n_base = cfg.n_mfcc + N_PROSODY

    def base(
        self, segment: np.ndarray, n: int, pitch: tuple[np.ndarray, np.ndarray] | None = None
    ) -> np.ndarray:
        """Base descriptors of ``n`` frames, float64 ``(n, n_mfcc + 3)``; pitch NaN when unvoiced.

        Args:
            segment: samples; frame ``k`` uses ``segment[k * hop : k * hop + win + 1]`` (the
                first of those samples only feeds the pre-emphasis).
            n: number of frames.
            pitch: precomputed ``(f0_hz, confidence)`` for these frames (used for the
                non-causal pyin backend, which must see the whole signal); computed here if
                ``None``.
        """
        cfg = self.cfg
        win, hop = cfg.win_samples, cfg.hop_samples
        out = np.empty((n, self.n_base), dtype=np.float64)
        if n == 0:
            return out
        segment = np.asarray(segment, dtype=np.float32)
        ext = frame_view(segment, n, win + 1, hop)
        if cfg.remove_dc:
            ext = ext - ext[:, 1:].mean(axis=1, keepdims=True, dtype=np.float64).astype(np.float32)
        frames = ext[:, 1:]

        windowed = frames * self.window
        power = np.einsum("ij,ij->i", windowed, windowed, dtype=np.float64) / self.window_power
        intensity = librosa.power_to_db(power, ref=1.0, amin=self.amin, top_db=None)

        if cfg.preemphasis:
            emph = frames - np.float32(cfg.preemphasis) * ext[:, :-1]
            emph *= self.window
        else:
            emph = windowed
        spec = sfft.rfft(emph, n=cfg.n_fft, axis=1)
        spec_power = np.abs(spec)
        spec_power *= spec_power
        # Mel bands as a sparse product (a fixed accumulation order per output) rather than
        # a dense matmul: BLAS gemm rounds differently with the number of rows, and a row
        # must not depend on its block (batch, streaming and block sizes agree exactly).
        mel = np.ascontiguousarray((self.mel_basis @ spec_power.T).T)
        np.maximum(mel, np.float32(self.amin), out=mel)
        log_mel = np.log10(mel)
        log_mel *= np.float32(10.0)  # = librosa.power_to_db(mel, amin, top_db=None)
        mfcc = sfft.dct(log_mel, type=2, norm="ortho", axis=1)
        out[:, : cfg.n_mfcc] = mfcc[:, self.first_coef : self.first_coef + cfg.n_mfcc]

        f0, conf = pitch if pitch is not None else self.pitch_fn(segment[1:], n, cfg)
        quiet = intensity < cfg.silence_db
        conf = np.where(quiet, 0.0, conf)
        f0 = np.where(quiet, np.nan, f0)
        out[:, cfg.n_mfcc] = intensity
        out[:, cfg.n_mfcc + 1] = pitch_to_scale(f0, cfg)
        out[:, cfg.n_mfcc + 2] = conf
        return out


def pitch_to_scale(f0_hz: np.ndarray, cfg: FeatureConfig) -> np.ndarray:
    """Convert Hz (NaN = unvoiced) to the configured pitch scale (NaN stays NaN)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        if cfg.pitch_scale == "semitone":
            return 12.0 * np.log2(f0_hz / cfg.pitch_ref_hz)
        if cfg.pitch_scale == "log":
            return np.log(f0_hz)
    return np.asarray(f0_hz, dtype=np.float64)


def with_backward_deltas(base: np.ndarray, previous: np.ndarray | None, n_mfcc: int) -> np.ndarray:
    """Append first backward differences ``v[t] - v[t-1]`` of the 3 prosody columns.

    Args:
        base: ``(n, n_mfcc + 3)`` base descriptors.
        previous: the base row of the frame before ``base[0]``, or ``None`` at the start of a
            dialog (the first frame's delta is then 0 for intensity and confidence, and
            invalid (NaN) for pitch).
        n_mfcc: number of MFCC columns.

    Returns:
        ``(n, n_mfcc + 6)``; a pitch delta is NaN unless both frames are voiced.
    """
    prosody = base[:, n_mfcc:]
    if previous is None:
        first = prosody[:1].copy()
        first[:, 1] = np.nan  # no previous pitch: the first pitch delta is invalid
    else:
        first = previous[None, n_mfcc:]
    delta = np.diff(np.concatenate([first, prosody], axis=0), axis=0)
    return np.concatenate([base, delta], axis=1)
