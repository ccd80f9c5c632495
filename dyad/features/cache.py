"""Per-channel feature cache keyed by (dialog, speaker, feature-config hash), atomic writes."""

from __future__ import annotations

import hashlib
import os
import re
import uuid
from pathlib import Path

import numpy as np

from dyad.corpus.model import SAMPLE_RATE, Dialog
from dyad.features.batch import extract_features
from dyad.features.config import FeatureConfig, config_hash
from dyad.features.names import feature_names
from dyad.timebase import n_frames

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def _audio_fingerprint(dialog: Dialog, speaker_index: int) -> str:
    """Cheap identity of the channel: its file (path, size, mtime), else a hash of the samples."""
    speaker = dialog.speakers[speaker_index]
    audio = speaker.audio
    parts = [dialog.id, speaker.id, str(speaker_index), repr(float(dialog.duration))]
    source = getattr(audio, "source", None)
    if source is not None and Path(source).exists():
        st = Path(source).stat()
        parts += [str(Path(source).resolve()), str(audio.channel), str(st.st_size), str(st.st_mtime_ns)]
    else:
        parts.append(hashlib.sha1(np.ascontiguousarray(audio.samples).tobytes()).hexdigest())
    return hashlib.sha1("\x1f".join(parts).encode()).hexdigest()[:12]


def cache_path(dialog: Dialog, speaker_index: int, cfg: FeatureConfig, cache_dir: str | os.PathLike) -> Path:
    """Where :func:`cached_features` keeps this channel's features."""
    name = f"{_UNSAFE.sub('_', dialog.id)}.{speaker_index}.{_audio_fingerprint(dialog, speaker_index)}.npy"
    return Path(cache_dir) / f"features-{config_hash(cfg)}" / name


def channel_samples(dialog: Dialog, speaker_index: int, cfg: FeatureConfig) -> np.ndarray:
    """The speaker's samples cut or zero-padded to the dialog's whole frames.

    The dialog clock rules: a channel shorter than the dialog is silent after its end, so
    every stage gets ``n_frames(dialog.duration)`` rows.
    """
    speaker = dialog.speakers[speaker_index]
    if speaker.audio is None:
        raise ValueError(f"dialog {dialog.id}: speaker {speaker.id} (index {speaker_index}) has no audio channel")
    x = speaker.audio.samples
    want = n_frames(dialog.duration, cfg.hop_s) * cfg.hop_samples
    if len(x) >= want:
        return x[:want]
    return np.concatenate([x, np.zeros(want - len(x), dtype=x.dtype)])


def cached_features(
    dialog: Dialog,
    speaker_index: int,
    cfg: FeatureConfig | None = None,
    cache_dir: str | os.PathLike | None = None,
) -> np.ndarray:
    """Batch features of one speaker's channel, read from / written to the cache.

    Args:
        dialog: the dialog.
        speaker_index: 0 or 1, the position in ``dialog.speakers``.
        cfg: feature config (its hash names the cache folder).
        cache_dir: cache root; ``None`` computes without caching.

    Returns:
        float32 ``(n_frames(dialog.duration), n_features)``.

    Examples:
        >>> feats = cached_features(dialog, 0, FeatureConfig(), "cache/")  # doctest: +SKIP
    """
    cfg = FeatureConfig.coerce(cfg)
    speaker = dialog.speakers[speaker_index]
    if speaker.audio is None:
        raise ValueError(f"dialog {dialog.id}: speaker {speaker.id} (index {speaker_index}) has no audio channel")
    if cfg.sample_rate != SAMPLE_RATE:
        raise ValueError(f"features.sample_rate={cfg.sample_rate}, but corpus audio is at {SAMPLE_RATE} Hz")
    shape = (n_frames(dialog.duration, cfg.hop_s), len(feature_names(cfg)))
    path = None
    if cache_dir is not None:
        path = cache_path(dialog, speaker_index, cfg, cache_dir)
        if path.exists():
            try:
                cached = np.load(path, allow_pickle=False)
                if cached.shape == shape and cached.dtype == np.float32:
                    return cached
            except (OSError, ValueError):
                pass  # unreadable: recompute and overwrite below
    audio = speaker.audio
    was_loaded = audio is not None and audio.loaded
    where = f"{getattr(audio, 'source', None) or 'in-memory audio'} (dialog {dialog.id}, speaker {speaker.id})"
    feats = extract_features(channel_samples(dialog, speaker_index, cfg), cfg, where=where)
    if audio is not None and not was_loaded:
        audio.release()  # featurising a corpus must not keep every channel in memory
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex}.tmp")
        try:
            with open(tmp, "wb") as fh:
                np.save(fh, feats, allow_pickle=False)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
    return feats
