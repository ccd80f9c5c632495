"""Streaming extraction: push audio chunks of any size, get each state row as soon as its
window is complete. Same rows as :func:`dyad.features.extract_features` (same pipeline)."""

from __future__ import annotations

import numpy as np

from dyad.features.config import FeatureConfig
from dyad.features.names import feature_names
from dyad.features.pipeline import FramePipeline, prepare_samples


class StreamingExtractor:
    """Stateful causal extractor for the interactive simulator and live listeners.

    Args:
        cfg: feature config; the pitch backend must be causal (``yin`` or ``praat``).

    Examples:
        >>> ex = StreamingExtractor()
        >>> ex.push(np.zeros(300, np.float32)).shape  # no frame complete yet
        (0, 209)
        >>> ex.push(np.zeros(500, np.float32)).shape  # 800 samples = 2 frames of 25 ms
        (2, 209)
    """

    def __init__(self, cfg: FeatureConfig | None = None) -> None:
        self.cfg = FeatureConfig.coerce(cfg)
        self._pipe = FramePipeline(self.cfg)
        if not self._pipe.descriptors.causal:
            raise ValueError(
                f"pitch backend {self.cfg.pitch_backend!r} looks ahead (Viterbi smoothing) and cannot stream; "
                "use 'yin' or 'praat'"
            )
        self.n_features = len(feature_names(self.cfg))
        self.reset()

    def reset(self) -> None:
        """Start a new dialog at time 0."""
        cfg = self.cfg
        self._pipe.reset()
        self._buffer = np.zeros(cfg.win_samples - cfg.hop_samples + 1, dtype=np.float32)
        self.frames_emitted = 0
        self.samples_pushed = 0

    @property
    def time_s(self) -> float:
        """Stamp of the last emitted row (0 before the first)."""
        return self.frames_emitted * self.cfg.hop_s

    def push(self, chunk: np.ndarray) -> np.ndarray:
        """Append samples; return the float32 ``(k, n_features)`` rows completed by them.

        Samples are counted from the last :meth:`reset` (``samples_pushed``); a warning or
        error about bad samples gives their position in that stream.
        """
        cfg = self.cfg
        # Warnings and errors name positions in the stream since the last reset, not in the chunk.
        x = prepare_samples(chunk, cfg, where="StreamingExtractor.push", offset=self.samples_pushed)
        self.samples_pushed += len(x)
        self._buffer = np.concatenate([self._buffer, x])
        ext, hop = cfg.win_samples + 1, cfg.hop_samples
        if len(self._buffer) < ext:
            return np.zeros((0, self.n_features), dtype=np.float32)
        k = (len(self._buffer) - ext) // hop + 1
        out = np.empty((k, self.n_features), dtype=np.float32)
        for start in range(0, k, cfg.block_frames):
            stop = min(k, start + cfg.block_frames)
            out[start:stop] = self._pipe.process(self._buffer[start * hop : (stop - 1) * hop + ext], stop - start)
        self._buffer = self._buffer[k * hop :].copy()
        self.frames_emitted += k
        return out
