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
from numpy.lib.stride_tricks import sliding_window_view

from dyad.features.config import FeatureConfig
from dyad.features.pitch import FRAME_BACKENDS, frame_view, get_pitch_backend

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
        if n == 0:
            return np.empty((0, self.n_base), dtype=np.float64)
        segment = np.asarray(segment, dtype=np.float32)
        cfg = self.cfg
        ext = frame_view(segment, n, cfg.win_samples + 1, cfg.hop_samples)
        f0, conf = pitch if pitch is not None else self.pitch_fn(segment[1:], n, cfg)
        return self._from_frames(ext, f0, conf)

    def base_batch(self, segments: np.ndarray, n: int) -> np.ndarray:
        """Base descriptors of ``n`` frames of each of ``B`` independent streams at once.

        Every step is row-wise (one frame per row), so stream ``b``'s rows are exactly
        ``base(segments[b], n)``: the frames of all streams go through one vectorised pass
        (the point: one call instead of ``B``).

        Args:
            segments: ``(B, S)`` samples; frame ``k`` of stream ``b`` uses
                ``segments[b, k * hop : k * hop + win + 1]``.
            n: frames per stream.

        Returns:
            float64 ``(B, n, n_mfcc + 3)``.

        Raises:
            ValueError: a non-causal pitch backend (``pyin`` must see a whole channel).
        """
        if not self.causal:
            raise ValueError(f"pitch backend {self.cfg.pitch_backend!r} looks ahead and cannot run on stream blocks")
        segments = np.asarray(segments, dtype=np.float32)
        n_streams = segments.shape[0]
        if n == 0 or n_streams == 0:
            return np.empty((n_streams, n, self.n_base), dtype=np.float64)
        cfg = self.cfg
        win, hop = cfg.win_samples, cfg.hop_samples
        need = (n - 1) * hop + win + 1
        if segments.shape[1] < need:
            raise ValueError(f"segments of {segments.shape[1]} samples are too short for {n} frames (needs {need})")
        ext = sliding_window_view(segments[:, :need], win + 1, axis=1)[:, ::hop].reshape(n_streams * n, win + 1)
        frames_fn = FRAME_BACKENDS.get(cfg.pitch_backend)
        if frames_fn is not None:  # a frame-wise backend (YIN): all streams' frames in one call
            f0, conf = frames_fn(ext[:, 1:], cfg)
        else:  # a backend that analyses a contiguous signal (Praat): one call per stream
            parts = [self.pitch_fn(segments[b, 1:], n, cfg) for b in range(n_streams)]
            f0 = np.concatenate([p[0] for p in parts])
            conf = np.concatenate([p[1] for p in parts])
        return self._from_frames(ext, f0, conf).reshape(n_streams, n, self.n_base)

    def _from_frames(self, ext: np.ndarray, f0: np.ndarray, conf: np.ndarray) -> np.ndarray:
        """Base descriptors of ``(n, win + 1)`` extended frames (pre-emphasis sample first)
        and their pitch; every operation is row-wise, so a row never depends on its block."""
        cfg = self.cfg
        n = ext.shape[0]
        out = np.empty((n, self.n_base), dtype=np.float64)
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


def with_backward_deltas_batch(
    base: np.ndarray, previous: np.ndarray, has_previous: np.ndarray, n_mfcc: int
) -> np.ndarray:
    """:func:`with_backward_deltas` of ``B`` streams at once (same numbers, stream by stream).

    Args:
        base: ``(B, n, n_mfcc + 3)`` base descriptors.
        previous: ``(B, n_mfcc + 3)`` the base row before ``base[b, 0]`` (ignored where
            ``has_previous[b]`` is false).
        has_previous: ``(B,)`` bool; false = stream ``b`` starts a dialog with this block.
        n_mfcc: number of MFCC columns.

    Returns:
        ``(B, n, n_mfcc + 6)``.
    """
    prosody = base[:, :, n_mfcc:]
    has_previous = np.asarray(has_previous, dtype=bool)
    first = np.where(has_previous[:, None], previous[:, n_mfcc:], prosody[:, 0])
    first[~has_previous, 1] = np.nan  # no previous pitch: the first pitch delta is invalid
    delta = np.diff(np.concatenate([first[:, None], prosody], axis=1), axis=1)
    return np.concatenate([base, delta], axis=2)
