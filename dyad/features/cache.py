"""Per-channel feature cache keyed by (dialog, speaker, feature-config hash), atomic writes."""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import asdict
from pathlib import Path

import librosa
import numpy as np
import scipy

from dyad.atomic import atomic_write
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


def library_versions(cfg: FeatureConfig | None = None) -> dict[str, str]:
    """Versions of the libraries whose code computes the numbers under ``cfg``.

    numpy and scipy (FFTs, windows, sorting), librosa (mel filterbank, pyin) and, for the
    ``praat`` backend, parselmouth and the Praat it embeds. They are part of the cache key:
    an upgrade can change the numbers, and must not silently reuse stale features.

    Examples:
        >>> sorted(library_versions())
        ['librosa', 'numpy', 'scipy']
    """
    cfg = FeatureConfig.coerce(cfg)
    versions = {"numpy": np.__version__, "scipy": scipy.__version__, "librosa": librosa.__version__}
    if cfg.pitch_backend == "praat":
        import parselmouth

        versions["parselmouth"] = parselmouth.__version__
        versions["praat"] = str(getattr(parselmouth, "PRAAT_VERSION", "unknown"))
    return versions


def cache_key(cfg: FeatureConfig | None = None) -> str:
    """Name of the cache folder of ``cfg``: its :func:`config_hash` and a hash of the
    :func:`library_versions` it runs with."""
    cfg = FeatureConfig.coerce(cfg)
    libs = json.dumps(library_versions(cfg), sort_keys=True).encode()
    return f"{config_hash(cfg)}-{hashlib.sha1(libs).hexdigest()[:8]}"


def cache_path(dialog: Dialog, speaker_index: int, cfg: FeatureConfig, cache_dir: str | os.PathLike) -> Path:
    """Where :func:`cached_features` keeps this channel's features:
    ``cache_dir/features-<cache_key>/<dialog>.<speaker index>.<audio fingerprint>.npy``."""
    name = f"{_UNSAFE.sub('_', dialog.id)}.{speaker_index}.{_audio_fingerprint(dialog, speaker_index)}.npy"
    return Path(cache_dir) / f"features-{cache_key(cfg)}" / name


def _write_metadata(folder: Path, cfg: FeatureConfig) -> None:
    """``meta.json`` of a cache folder: what made its files (for people; the key decides)."""
    meta = folder / "meta.json"
    if meta.exists():
        return
    content = {
        "config": asdict(cfg),
        "config_hash": config_hash(cfg),
        "libraries": library_versions(cfg),
        "feature_names": feature_names(cfg),
    }
    blob = (json.dumps(content, indent=1, sort_keys=True) + "\n").encode()
    atomic_write(meta, lambda fh: fh.write(blob))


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
        _write_metadata(path.parent, cfg)
        atomic_write(path, lambda fh: np.save(fh, feats, allow_pickle=False))
    return feats
