"""Frame descriptors against librosa (used the causal way) and basic physics."""

import librosa
import numpy as np

from dyad.features import FeatureConfig
from dyad.features.descriptors import FrameDescriptors, with_backward_deltas


def test_mfcc_equals_librosa_with_an_explicit_causal_mel(signals):
    cfg = FeatureConfig(preemphasis=0.0, remove_dc=False, include_c0=True)
    x = signals.speechlike(2.0, seed=40).astype(np.float64)
    n = (len(x) - cfg.win_samples) // cfg.hop_samples + 1
    mel = librosa.feature.melspectrogram(
        y=x, sr=16000, n_fft=640, hop_length=400, win_length=640, window="hamming", center=False,
        power=2.0, n_mels=40, fmin=20.0, fmax=8000.0,
    )
    ref = librosa.feature.mfcc(S=librosa.power_to_db(mel, ref=1.0, amin=1e-10, top_db=None), n_mfcc=13).T
    ours = FrameDescriptors(cfg).base(np.concatenate([[0.0], x]), n)[:, :13]
    np.testing.assert_allclose(ours, ref[:n], atol=2e-3)


def test_intensity_of_a_sine_is_its_power_in_dbfs():
    cfg = FeatureConfig()
    t = np.arange(641 + 4 * 400) / 16000
    x = 0.5 * np.sin(2 * np.pi * 440 * t)
    base = FrameDescriptors(cfg).base(x, 5)
    np.testing.assert_allclose(base[:, 13], 10 * np.log10(0.125), atol=0.05)


def test_backward_deltas():
    base = np.array([[1.0, 10.0, 30.0, 0.9], [1.0, 12.0, np.nan, 0.2], [1.0, 11.0, 31.0, 0.8], [1.0, 11.5, 32.0, 0.7]])
    out = with_backward_deltas(base, None, n_mfcc=1)
    np.testing.assert_allclose(out[:, 4], [0.0, 2.0, -1.0, 0.5])  # intensity
    assert np.isnan(out[:3, 5]).all() and out[3, 5] == 1.0  # pitch: both frames voiced only
    np.testing.assert_allclose(out[:, 6], [0.0, -0.7, 0.6, -0.1])
    cont = with_backward_deltas(base[1:], base[0], n_mfcc=1)
    np.testing.assert_allclose(cont[:, 4], out[1:, 4])  # a block boundary changes nothing


def test_the_hamming_window_is_periodic():
    """docs/features.md: the DFT-even (periodic) Hamming, as librosa's STFT uses."""
    w = FrameDescriptors(FeatureConfig()).window
    assert len(w) == 640
    np.testing.assert_allclose(w, np.hamming(641)[:-1], atol=1e-7)
    np.testing.assert_allclose(w, librosa.filters.get_window("hamming", 640), atol=1e-7)
    assert w[0] == np.float32(0.08) and w[-1] > 0.08
