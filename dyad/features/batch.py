"""Batch extraction: a whole channel in, the (T, 209) float32 state out."""

from __future__ import annotations

import numpy as np

from dyad.features.config import FeatureConfig
from dyad.features.names import feature_names
from dyad.features.pipeline import FramePipeline, prepare_samples
from dyad.timebase import n_frames


def extract_features(samples: np.ndarray, cfg: FeatureConfig | None = None, *, where: str = "audio") -> np.ndarray:
    """The causal speech state of one channel.

    Row ``t`` summarises the frames ending at ``(t + 1) * hop`` and before, and depends on
    audio before that instant only (the signal is zero before time 0).
    ``T = n_frames(len(samples) / sample_rate, hop)``; a trailing partial frame is dropped, so
    a channel shorter than one hop gives a ``(0, 209)`` array.

    Args:
        samples: mono float samples at ``cfg.sample_rate`` (float32 by contract).
        cfg: feature config (defaults: the paper's 209 dims, YIN pitch). A non-causal pitch
            backend (``pyin``) needs ``allow_noncausal=True``.
        where: name of the source for error messages (a file path, a dialog id).

    Returns:
        float32 ``(T, len(feature_names(cfg)))``, finite everywhere.

    Examples:
        >>> x = np.random.default_rng(0).standard_normal(16000).astype(np.float32) * 0.1
        >>> extract_features(x).shape
        (40, 209)
    """
    cfg = FeatureConfig.coerce(cfg)
    x = prepare_samples(samples, cfg, where=where)
    hop, win = cfg.hop_samples, cfg.win_samples
    total = n_frames(len(x) / cfg.sample_rate, cfg.hop_s)
    out = np.empty((total, len(feature_names(cfg))), dtype=np.float32)
    if total == 0:
        return out
    # Causal padding: zeros before time 0, plus one sample for the pre-emphasis of frame 0.
    padded = np.concatenate([np.zeros(win - hop + 1, dtype=np.float32), x[: total * hop]])
    pipe = FramePipeline(cfg)
    pitch = None
    if not pipe.descriptors.causal:
        # Only reachable with cfg.allow_noncausal (FeatureConfig refuses it otherwise). A
        # look-ahead backend (pyin) must see the whole channel at once, or its output would
        # depend on the block size.
        pitch = pipe.descriptors.pitch_fn(padded[1:], total, cfg)
    for start in range(0, total, cfg.block_frames):  # blocks of frames, each vectorised
        stop = min(total, start + cfg.block_frames)
        seg = padded[start * hop : (stop - 1) * hop + win + 1]
        block_pitch = None if pitch is None else (pitch[0][start:stop], pitch[1][start:stop])
        out[start:stop] = pipe.process(seg, stop - start, block_pitch)
    return out
