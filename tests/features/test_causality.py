"""Strict causality: audio after time t never changes a row stamped at or before t."""

import librosa
import numpy as np
import pytest

from dyad.features import FeatureConfig, extract_features
from dyad.timebase import frame_end_times


@pytest.mark.parametrize("backend", ["yin", "praat"])
@pytest.mark.parametrize("cut_s, loud_s", [(1.0, 3.0), (1.2371, 0.5), (2.9, 7.3)])
def test_appending_loud_audio_leaves_past_rows_unchanged(signals, backend, cut_s, loud_s):
    cfg = FeatureConfig(pitch_backend=backend)
    x = signals.speechlike(4.0, seed=3)
    cut = int(cut_s * signals.SR)
    loud = np.clip(np.random.default_rng(0).standard_normal(int(loud_s * signals.SR)) * 3.0, -1, 1).astype(np.float32)
    y = np.concatenate([x[:cut], loud])  # the past, then loud clipped noise of another length
    a, b = extract_features(x, cfg), extract_features(y, cfg)
    n = min(len(a), len(b))
    a, b = a[:n], b[:n]
    past = frame_end_times(len(a), cfg.hop_s) <= cut / signals.SR + 1e-12
    assert past.sum() == int(cut_s / cfg.hop_s + 1e-9)
    np.testing.assert_allclose(b[past], a[past], rtol=0, atol=1e-6)
    # The test can fail: the loud audio does change the rows after the cut.
    assert np.abs(b[~past] - a[~past]).max() > 1.0


def test_the_librosa_trap_the_test_guards_against(signals):
    """``librosa.feature.mfcc(y=...)`` (top_db=80 over the whole file) fails the same check."""
    x = signals.speechlike(3.0, seed=4) * 0.01
    cut = 16000
    y = np.concatenate([x[:cut], np.ones(len(x) - cut, np.float32) * 0.9])

    def naive(z):
        return librosa.feature.mfcc(y=z.astype(float), sr=16000, n_mfcc=13, n_fft=640, hop_length=400, center=False).T

    frames = (cut - 640) // 400 + 1
    assert np.abs(naive(x)[:frames] - naive(y)[:frames]).max() > 1e-3
