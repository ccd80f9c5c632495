"""One definition of the state for batch and streaming: frames -> descriptors -> functionals.

:class:`FramePipeline` turns consecutive blocks of frames into state rows and carries the only
state that crosses a block boundary: the previous frame's descriptors (for the backward
deltas) and the last ``L - 1`` descriptor rows (for the 1-s window). Batch extraction feeds it
big blocks, the streaming extractor whatever is complete; both give the same rows.
:class:`MultiFramePipeline` is the same state for ``B`` independent streams, advanced
together (one vectorised pass over all their frames); stream ``b``'s rows are exactly those
of a :class:`FramePipeline` fed ``b``'s segments.
"""

from __future__ import annotations

import warnings

import numpy as np

from dyad.features.config import FeatureConfig
from dyad.features.descriptors import FrameDescriptors, with_backward_deltas, with_backward_deltas_batch
from dyad.features.functionals import N_FUNCTIONALS, causal_functionals


def prepare_samples(samples: np.ndarray, cfg: FeatureConfig, *, where: str = "audio", offset: int = 0) -> np.ndarray:
    """Validate mono float audio, apply the non-finite policy and the amplitude limit.

    Args:
        samples: mono float samples (any float dtype; float32 by contract).
        cfg: the feature config (``nonfinite``, ``max_abs_amplitude``).
        where: name of the source for messages (a file, a dialog, the streaming extractor).
        offset: index of ``samples[0]`` in the whole signal, so that a chunk of a stream
            reports stream positions.

    Returns:
        float32 ``(n,)``; the caller's array is never modified (a copy when anything changes).

    Raises:
        ValueError: not 1-D, not floating point, or non-finite samples with
            ``nonfinite="error"``.

    Examples:
        >>> prepare_samples(np.array([0.5, -0.25]), FeatureConfig())
        array([ 0.5 , -0.25], dtype=float32)
    """
    x = np.asarray(samples)
    if x.ndim != 1:
        raise ValueError(f"{where}: expected mono samples of shape (n,), got shape {x.shape}")
    if not np.issubdtype(x.dtype, np.floating):
        raise ValueError(
            f"{where}: expected float samples in [-1, 1], got dtype {x.dtype} "
            "(scale integer PCM first, e.g. int16 / 32768)"
        )
    # Everything below runs in the input's own precision and only then casts to float32:
    # a float64 sample beyond the float32 range must be clipped like any loud sample, not
    # become inf on the cast and then be zeroed as non-finite.
    if not np.isfinite(x).all():
        bad = ~np.isfinite(x)
        count = int(bad.sum())
        first = offset + int(np.argmax(bad))
        if cfg.nonfinite == "error":
            raise ValueError(f"{where}: {count} non-finite (NaN/inf) samples, first at sample {first}")
        warnings.warn(f"{where}: {count} non-finite (NaN/inf) samples replaced by 0, first at sample {first}", RuntimeWarning, stacklevel=3)
        x = np.where(bad, x.dtype.type(0), x)  # a new array: never modify the caller's
    limit = cfg.max_abs_amplitude
    if x.size:
        beyond = np.abs(x) > limit
        if beyond.any():
            count = int(beyond.sum())
            first = offset + int(np.argmax(beyond))
            warnings.warn(
                f"{where}: {count} samples beyond +-{limit:g} clipped, first at sample {first} "
                "(float audio should be in [-1, 1])",
                RuntimeWarning,
                stacklevel=3,
            )
            x = np.clip(x, -limit, limit)
    return x.astype(np.float32, copy=False)  # a copy only if it was not float32 already


class FramePipeline:
    """Stateful block processor: ``process(segment, n)`` -> ``(n, 209)`` float64 rows.

    Args:
        cfg: the feature config.

    Examples:
        >>> cfg = FeatureConfig()
        >>> pipe = FramePipeline(cfg)
        >>> seg = np.zeros(cfg.win_samples + 1 + 9 * cfg.hop_samples)
        >>> pipe.process(seg, 10).shape
        (10, 209)
    """

    def __init__(self, cfg: FeatureConfig) -> None:
        self.cfg = cfg
        self.descriptors = FrameDescriptors(cfg)
        self.length = cfg.summary_frames
        self.reset()

    def reset(self) -> None:
        self._previous: np.ndarray | None = None
        self._history = np.zeros((0, self.descriptors.n_base + 3), dtype=np.float64)

    def process(
        self, segment: np.ndarray, n: int, pitch: tuple[np.ndarray, np.ndarray] | None = None
    ) -> np.ndarray:
        """State rows of the next ``n`` frames.

        Args:
            segment: samples, frame ``k`` of the block uses ``segment[k*hop : k*hop+win+1]``.
            n: frames in the block.
            pitch: optional precomputed ``(f0_hz, confidence)`` of these frames.
        """
        cfg = self.cfg
        base = self.descriptors.base(segment, n, pitch)
        desc = with_backward_deltas(base, self._previous, cfg.n_mfcc)
        rows = np.concatenate([self._history, desc], axis=0)
        out = causal_functionals(
            rows, n, self.length, min_valid=cfg.min_valid_frames, empty_value=cfg.empty_value
        )
        if n:
            self._previous = base[-1].copy()
            self._history = rows[-(self.length - 1) :].copy() if self.length > 1 else rows[:0]
        return out


class MultiFramePipeline:
    """:class:`FramePipeline` for ``B`` independent streams advanced in lockstep.

    ``process(segments, n)`` takes the next ``n`` frames of every stream and returns their
    ``(B, n, 209)`` rows. The streams may be in different states (one just started, one a
    minute in): each carries its own previous base row and descriptor history. The
    history is kept NaN-padded to ``L - 1`` rows (NaN = invalid, what
    :func:`causal_functionals` pads a short history with), so the functionals of all streams
    are one call, the streams side by side as columns.

    Args:
        cfg: the feature config (a causal pitch backend).
        n_streams: number of fresh streams (at dialog start).

    Examples:
        >>> cfg = FeatureConfig()
        >>> pipes = MultiFramePipeline(cfg, 3)
        >>> seg = np.zeros((3, cfg.win_samples + 1 + 4 * cfg.hop_samples))
        >>> pipes.process(seg, 5).shape
        (3, 5, 209)
    """

    def __init__(self, cfg: FeatureConfig, n_streams: int = 0) -> None:
        self.cfg = cfg
        self.descriptors = FrameDescriptors(cfg)
        self.length = cfg.summary_frames
        self.n_desc = self.descriptors.n_base + 3
        self.n_streams = int(n_streams)
        B, nb, keep = self.n_streams, self.descriptors.n_base, max(self.length - 1, 0)
        self._previous = np.zeros((B, nb), dtype=np.float64)
        self._has_previous = np.zeros(B, dtype=bool)
        self._history = np.full((B, keep, self.n_desc), np.nan, dtype=np.float64)
        self._history_len = np.zeros(B, dtype=np.int64)

    @classmethod
    def from_pipelines(cls, pipelines: "list[FramePipeline]", cfg: FeatureConfig) -> "MultiFramePipeline":
        """The streams of existing single-stream pipelines (their states are copied)."""
        out = cls(cfg, len(pipelines))
        for b, p in enumerate(pipelines):
            out.set_state(b, p)
        return out

    def set_state(self, b: int, pipe: FramePipeline) -> None:
        """Stream ``b`` takes the state of ``pipe`` (copied)."""
        keep = self._history.shape[1]
        self._has_previous[b] = pipe._previous is not None
        self._previous[b] = pipe._previous if pipe._previous is not None else 0.0
        hist = pipe._history[-keep:] if keep else pipe._history[:0]
        self._history[b] = np.nan
        if len(hist):
            self._history[b, keep - len(hist) :] = hist
        self._history_len[b] = len(hist)

    def export(self, b: int) -> FramePipeline:
        """A single-stream :class:`FramePipeline` in stream ``b``'s state."""
        pipe = FramePipeline(self.cfg)
        if self._has_previous[b]:
            pipe._previous = self._previous[b].copy()
        m = int(self._history_len[b])
        if m:
            pipe._history = self._history[b, self._history.shape[1] - m :].copy()
        return pipe

    def select(self, index: np.ndarray) -> None:
        """Keep only the streams ``index`` (in that order)."""
        index = np.asarray(index, dtype=np.int64)
        self._previous = self._previous[index]
        self._has_previous = self._has_previous[index]
        self._history = self._history[index]
        self._history_len = self._history_len[index]
        self.n_streams = int(index.size)

    def process(self, segments: np.ndarray, n: int) -> np.ndarray:
        """State rows ``(B, n, 209)`` float64 of the next ``n`` frames of every stream.

        Args:
            segments: ``(B, S)`` samples; frame ``k`` of stream ``b`` uses
                ``segments[b, k*hop : k*hop+win+1]``.
            n: frames per stream in the block.
        """
        cfg, B, L = self.cfg, self.n_streams, self.length
        D = self.n_desc
        if n == 0 or B == 0:
            return np.zeros((B, n, D * N_FUNCTIONALS))
        base = self.descriptors.base_batch(segments, n)
        desc = with_backward_deltas_batch(base, self._previous, self._has_previous, cfg.n_mfcc)
        rows = np.concatenate([self._history, desc], axis=1)  # (B, L - 1 + n, D)
        # streams as columns: causal_functionals treats every column on its own
        cols = rows.transpose(1, 0, 2).reshape(rows.shape[1], B * D)
        out = causal_functionals(cols, n, L, min_valid=cfg.min_valid_frames, empty_value=cfg.empty_value)
        out = out.reshape(n, B, D * N_FUNCTIONALS).transpose(1, 0, 2)
        self._previous = base[:, -1].copy()
        self._has_previous[:] = True
        keep = self._history.shape[1]
        self._history = rows[:, rows.shape[1] - keep :].copy() if keep else rows[:, :0].copy()
        self._history_len = np.minimum(self._history_len + n, keep)
        return out
