"""Streaming extraction: push audio chunks of any size, get each state row as soon as its
window is complete. Same rows as :func:`dyad.features.extract_features` (same pipeline).

:class:`StreamingExtractor` is one stream (a live listener, one simulator rollout);
:class:`MultiStreamExtractor` advances many independent streams together (the rollouts of
the ground truth), with exactly the rows of one ``StreamingExtractor`` per stream."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from dyad.features.config import FeatureConfig
from dyad.features.names import feature_names
from dyad.features.pipeline import FramePipeline, MultiFramePipeline, prepare_samples


def _require_causal(descriptors, cfg: FeatureConfig) -> None:  # noqa: ANN001 - FrameDescriptors
    if not descriptors.causal:
        raise ValueError(
            f"pitch backend {cfg.pitch_backend!r} looks ahead (Viterbi smoothing) and cannot stream; "
            "use 'yin' or 'praat'"
        )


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
        _require_causal(self._pipe.descriptors, self.cfg)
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


class MultiStreamExtractor:
    """``B`` independent causal streams advanced together: one vectorised pass per push.

    Each stream is exactly a :class:`StreamingExtractor` (same rows, bit for bit; tested),
    but ``push`` takes a ``(B, n)`` array, one chunk per stream, and runs the frame pipeline
    once over the frames of all streams: descriptors, pitch (YIN over all frames at once;
    Praat once per stream), deltas and the causal functionals are vectorised over the stream
    axis. Built fresh (every stream at time 0) or from existing extractors
    (:meth:`from_extractors`), e.g. one warmed-up extractor per rollout of a simulator, so a
    window's warm-up is done once and its rollouts fork from it.

    All streams must be at the same phase of the frame grid (``samples_pushed`` equal modulo
    the hop), so that a push completes the same number of rows ``k`` in each; streams that
    pushed whole frames (any number of them) always are.

    Args:
        n_streams: number of fresh streams.
        cfg: feature config; the pitch backend must be causal (``yin`` or ``praat``).

    Examples:
        >>> ms = MultiStreamExtractor(3)
        >>> ms.push(np.zeros((3, 800), np.float32)).shape  # 800 samples = 2 frames of 25 ms
        (3, 2, 209)
        >>> one = StreamingExtractor()
        >>> _ = one.push(np.zeros(1200, np.float32))
        >>> forks = MultiStreamExtractor.from_extractors([one, one])  # two copies of `one`
        >>> forks.frames_emitted.tolist()
        [3, 3]
    """

    def __init__(self, n_streams: int, cfg: FeatureConfig | None = None) -> None:
        self.cfg = FeatureConfig.coerce(cfg)
        if n_streams < 0:
            raise ValueError(f"MultiStreamExtractor: n_streams must be >= 0, got {n_streams}")
        self._pipes = MultiFramePipeline(self.cfg, n_streams)
        _require_causal(self._pipes.descriptors, self.cfg)
        self.n_features = len(feature_names(self.cfg))
        self.reset()

    @classmethod
    def from_extractors(cls, extractors: Sequence[StreamingExtractor]) -> "MultiStreamExtractor":
        """Streams in the states of ``extractors`` (copied: the extractors are not changed
        and the streams do not change them; the same extractor may be passed several times).

        Raises:
            ValueError: no extractors, extractors of different configs, or at different
                phases of the frame grid.
        """
        extractors = list(extractors)
        if not extractors:
            raise ValueError("MultiStreamExtractor.from_extractors: no extractors")
        cfg = extractors[0].cfg
        for i, ex in enumerate(extractors):
            if not isinstance(ex, StreamingExtractor):
                raise TypeError(f"MultiStreamExtractor.from_extractors: item {i} is a {type(ex).__name__}, not a StreamingExtractor")
            if ex.cfg != cfg:
                raise ValueError(f"MultiStreamExtractor.from_extractors: extractor {i} has another FeatureConfig than extractor 0")
        out = cls(0, cfg)
        out._pipes = MultiFramePipeline.from_pipelines([ex._pipe for ex in extractors], cfg)
        out._check_phase([len(ex._buffer) for ex in extractors])
        out._buffer = np.stack([ex._buffer for ex in extractors]).astype(np.float32, copy=True)
        out.frames_emitted = np.array([ex.frames_emitted for ex in extractors], dtype=np.int64)
        out.samples_pushed = np.array([ex.samples_pushed for ex in extractors], dtype=np.int64)
        return out

    @staticmethod
    def _check_phase(buffer_lengths: Sequence[int]) -> None:
        if len(set(buffer_lengths)) > 1:
            raise ValueError(
                "MultiStreamExtractor: the streams are at different phases of the frame grid (samples "
                f"pushed modulo the hop give buffers of {sorted(set(buffer_lengths))} samples); a push must "
                "complete the same number of rows in every stream"
            )

    @property
    def n_streams(self) -> int:
        return self._pipes.n_streams

    def reset(self) -> None:
        """Every stream starts a new dialog at time 0."""
        cfg, B = self.cfg, self.n_streams
        self._pipes = MultiFramePipeline(self.cfg, B)
        self._buffer = np.zeros((B, cfg.win_samples - cfg.hop_samples + 1), dtype=np.float32)
        self.frames_emitted = np.zeros(B, dtype=np.int64)
        self.samples_pushed = np.zeros(B, dtype=np.int64)

    def extractor(self, b: int) -> StreamingExtractor:
        """A :class:`StreamingExtractor` in stream ``b``'s state (a copy: it continues
        stream ``b`` on its own)."""
        ex = StreamingExtractor(self.cfg)
        ex._pipe = self._pipes.export(b)
        ex._buffer = self._buffer[b].copy()
        ex.frames_emitted = int(self.frames_emitted[b])
        ex.samples_pushed = int(self.samples_pushed[b])
        return ex

    def select(self, index: Sequence[int] | np.ndarray) -> None:
        """Keep only the streams ``index``, in that order (e.g. drop finished rollouts)."""
        index = np.asarray(index, dtype=np.int64).reshape(-1)
        self._pipes.select(index)
        self._buffer = self._buffer[index]
        self.frames_emitted = self.frames_emitted[index]
        self.samples_pushed = self.samples_pushed[index]

    def push(self, chunks: np.ndarray) -> np.ndarray:
        """Append ``chunks[b]`` to stream ``b``; return the float32 ``(B, k, n_features)`` rows
        completed (the same ``k`` for every stream).

        Warnings and errors about bad samples name the stream and the position in it since
        its last reset.
        """
        cfg, B = self.cfg, self.n_streams
        chunks = np.asarray(chunks)
        if chunks.ndim != 2 or chunks.shape[0] != B:
            raise ValueError(f"MultiStreamExtractor.push: expected chunks of shape ({B}, n), got {chunks.shape}")
        if np.issubdtype(chunks.dtype, np.floating) and np.isfinite(chunks).all() and (
            chunks.size == 0 or np.abs(chunks).max() <= cfg.max_abs_amplitude
        ):
            x = chunks.astype(np.float32, copy=False)  # the common case: nothing to check per stream
        else:
            x = np.stack([
                prepare_samples(chunks[b], cfg, where=f"MultiStreamExtractor.push (stream {b})", offset=int(self.samples_pushed[b]))
                for b in range(B)
            ]) if B else chunks.astype(np.float32)
        self.samples_pushed += x.shape[1]
        buf = np.concatenate([self._buffer, x], axis=1)
        ext, hop = cfg.win_samples + 1, cfg.hop_samples
        if buf.shape[1] < ext:
            self._buffer = buf
            return np.zeros((B, 0, self.n_features), dtype=np.float32)
        k = (buf.shape[1] - ext) // hop + 1
        out = np.empty((B, k, self.n_features), dtype=np.float32)
        for start in range(0, k, cfg.block_frames):
            stop = min(k, start + cfg.block_frames)
            out[:, start:stop] = self._pipes.process(buf[:, start * hop : (stop - 1) * hop + ext], stop - start)
        self._buffer = buf[:, k * hop :].copy()
        self.frames_emitted += k
        return out
