"""Per-channel cache: keyed by (dialog, speaker, config hash), atomic, read on the second run."""

import json
import os
import stat

import librosa
import numpy as np
import pytest

import dyad.features.cache as cache_mod
from dyad.corpus.model import AudioChannel, Dialog, Speaker
from dyad.features import FeatureConfig, cached_features, extract_features
from dyad.features import config_hash
from dyad.features.cache import cache_key, cache_path, library_versions
from dyad.timebase import n_frames


def make_dialog(signals, duration=3.0, audio_s=(3.0, 2.5), dialog_id="Ses01F_impro01"):
    speakers = tuple(
        Speaker(id=f"spk{i}", role="A" if i == 0 else "B", audio=AudioChannel.from_array(signals.speechlike(s, seed=20 + i)))
        for i, s in enumerate(audio_s)
    )
    return Dialog(id=dialog_id, session="Ses01", speakers=speakers, duration=duration)


def test_second_run_reads_the_cache(signals, tmp_path, monkeypatch):
    dialog, cfg = make_dialog(signals), FeatureConfig()
    first = cached_features(dialog, 0, cfg, tmp_path)
    path = cache_path(dialog, 0, cfg, tmp_path)
    assert path.exists() and not list(path.parent.glob("*.tmp"))

    def boom(*a, **k):
        raise AssertionError("recomputed instead of reading the cache")

    monkeypatch.setattr(cache_mod, "extract_features", boom)
    np.testing.assert_array_equal(cached_features(dialog, 0, cfg, tmp_path), first)


def test_key_separates_speakers_configs_and_dialogs(signals, tmp_path):
    dialog = make_dialog(signals)
    cfg_b = FeatureConfig(pitch_scale="log")
    paths = {
        cache_path(dialog, 0, FeatureConfig(), tmp_path),
        cache_path(dialog, 1, FeatureConfig(), tmp_path),
        cache_path(dialog, 0, cfg_b, tmp_path),
        cache_path(make_dialog(signals, dialog_id="Ses01F_impro02"), 0, FeatureConfig(), tmp_path),
    }
    assert len(paths) == 4
    assert cache_path(dialog, 0, FeatureConfig(block_frames=3), tmp_path) == cache_path(dialog, 0, FeatureConfig(), tmp_path)


def test_rows_follow_the_dialog_duration(signals, tmp_path):
    dialog = make_dialog(signals, duration=3.0, audio_s=(3.2, 2.5))
    a = cached_features(dialog, 0, None, tmp_path)
    b = cached_features(dialog, 1, None, tmp_path)
    assert a.shape == b.shape == (n_frames(3.0), 209)
    # The longer channel is cut at the dialog end; the shorter one is silent after its end.
    np.testing.assert_allclose(a, extract_features(dialog.speakers[0].audio.samples[:48000]), atol=1e-6)
    padded = np.concatenate([dialog.speakers[1].audio.samples, np.zeros(8000, np.float32)])
    np.testing.assert_allclose(b, extract_features(padded), atol=1e-6)
    assert np.allclose(b[-5:, 13 * 11 + 5], -100.0)  # intensity min: the padded silence


def test_failed_write_leaves_no_partial_file(signals, tmp_path, monkeypatch):
    dialog = make_dialog(signals)

    def broken_save(fh, arr, allow_pickle=False):
        fh.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(cache_mod.np, "save", broken_save)
    with pytest.raises(OSError, match="disk full"):
        cached_features(dialog, 0, None, tmp_path)
    folder = cache_path(dialog, 0, FeatureConfig(), tmp_path).parent
    assert [p.name for p in folder.iterdir()] == ["meta.json"]  # written before; no partial features


def test_corrupt_cache_is_recomputed(signals, tmp_path):
    dialog = make_dialog(signals)
    good = cached_features(dialog, 0, None, tmp_path)
    path = cache_path(dialog, 0, FeatureConfig(), tmp_path)
    path.write_bytes(b"garbage")
    np.testing.assert_array_equal(cached_features(dialog, 0, None, tmp_path), good)


def test_missing_audio_is_a_clear_error(signals, tmp_path):
    dialog = make_dialog(signals)
    dialog.speakers[1].audio = None
    with pytest.raises(ValueError, match="spk1 .index 1. has no audio"):
        cached_features(dialog, 1, None, tmp_path)


def test_a_library_upgrade_does_not_reuse_stale_features(signals, tmp_path, monkeypatch):
    dialog, cfg = make_dialog(signals), FeatureConfig()
    first = cached_features(dialog, 0, cfg, tmp_path)
    old = cache_path(dialog, 0, cfg, tmp_path)
    meta = json.loads((old.parent / "meta.json").read_text())
    assert meta["libraries"]["librosa"] == librosa.__version__ and meta["config_hash"] == config_hash(cfg)
    assert len(meta["feature_names"]) == 209

    monkeypatch.setattr(librosa, "__version__", "99.0.0")
    new = cache_path(dialog, 0, cfg, tmp_path)
    assert new != old and config_hash(cfg) in new.parent.name
    calls = []
    real = cache_mod.extract_features
    monkeypatch.setattr(cache_mod, "extract_features", lambda *a, **k: calls.append(1) or real(*a, **k))
    np.testing.assert_array_equal(cached_features(dialog, 0, cfg, tmp_path), first)
    assert calls == [1], "features cached under the old librosa were reused"
    assert new.exists() and old.exists()


def test_praat_features_are_keyed_by_the_parselmouth_version(monkeypatch):
    import parselmouth

    praat = FeatureConfig(pitch_backend="praat")
    assert library_versions(praat)["parselmouth"] == parselmouth.__version__
    assert "parselmouth" not in library_versions(FeatureConfig())
    before = cache_key(praat)
    monkeypatch.setattr(parselmouth, "__version__", "0.0.1")
    assert cache_key(praat) != before
    assert cache_key(FeatureConfig()) == cache_key(FeatureConfig())


def test_the_rename_is_made_durable_by_fsyncing_the_folder(signals, tmp_path, monkeypatch):
    synced = []
    real = os.fsync

    def spy(fd):
        synced.append(stat.S_ISDIR(os.fstat(fd).st_mode))
        real(fd)

    monkeypatch.setattr(cache_mod.os, "fsync", spy)
    cached_features(make_dialog(signals), 0, None, tmp_path)
    # The metadata and the features: each file, then its folder after the rename.
    assert synced == [False, True, False, True]
