"""Bad input gives defined, finite features or a clear error."""

import warnings

import numpy as np
import pytest

from dyad.features import FeatureConfig, StreamingExtractor, extract_features, feature_names

NAMES = feature_names()


def col(name: str) -> int:
    return NAMES.index(name)


def test_digital_silence(signals):
    out = extract_features(np.zeros(3 * 16000, np.float32))
    assert np.isfinite(out).all()
    pitch = [i for i, n in enumerate(NAMES) if n.startswith(("pitch_st__", "d_pitch_st__"))]
    assert (out[:, pitch] == 0.0).all()  # no voiced frame: the defined empty value
    assert (out[:, col("pitch_conf__max")] == 0.0).all()
    assert np.allclose(out[5:, col("intensity_db__mean")], -100.0)  # the absolute floor


def test_clipping(signals):
    x = np.clip(signals.harmonic(signals.contour("glide", 2.0)) * 20, -1, 1)
    out = extract_features(x)
    assert np.isfinite(out).all()
    assert np.median(out[10:, col("pitch_conf__mean")]) > 0.6  # still voiced


def test_dc_offset_changes_nothing_that_matters(signals):
    x = signals.speechlike(3.0, seed=12)
    a, b = extract_features(x), extract_features(x + np.float32(0.4))
    assert np.isfinite(b).all()
    # Each window's own mean is removed, so the offset only leaves float round-off, except
    # in the first second: frame 0's window straddles time 0, where the causal zero padding
    # meets the offset (a step).
    # (float32 input at an offset of 0.4 keeps ~3e-8 absolute precision; kurtosis of
    # heavy-tailed windows magnifies that slightly, hence the relative tolerance.)
    np.testing.assert_allclose(b[41:], a[41:], rtol=5e-3, atol=2e-2)


def test_extreme_amplitude_is_clipped_and_finite(signals):
    x = signals.speechlike(2.0, seed=13)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow anywhere up to the limit
        loud = extract_features(x * np.float32(0.999e6 / np.abs(x).max()))
    assert np.isfinite(loud).all()
    with pytest.warns(RuntimeWarning, match="clipped"):
        out = extract_features(x * np.float32(1e30))
    assert np.isfinite(out).all()
    # The level is carried by intensity, not lost: 1e30 is clipped at 1e6 = +120 dBFS.
    assert out[-1, 13 * 11 + 6] > 100.0


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_samples_zeroed_with_a_warning(signals, bad):
    x = signals.speechlike(2.0, seed=14)
    x[5000:5100] = bad
    with pytest.warns(RuntimeWarning, match="100 non-finite"):
        out = extract_features(x)
    assert np.isfinite(out).all()
    y = x.copy()
    y[5000:5100] = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(out, extract_features(y))


def test_nonfinite_samples_error_policy(signals):
    x = signals.speechlike(1.0, seed=15)
    x[123] = np.nan
    with pytest.raises(ValueError, match="1 non-finite.*first at sample 123"):
        extract_features(x, FeatureConfig(nonfinite="error"), where="a.wav")
    with pytest.raises(ValueError, match="StreamingExtractor.push: 1 non-finite"):
        StreamingExtractor(FeatureConfig(nonfinite="error")).push(x)


@pytest.mark.parametrize("n", [0, 100, 399, 400, 500, 639])
def test_channels_shorter_than_one_window(n):
    x = (np.random.default_rng(0).standard_normal(n) * 0.1).astype(np.float32)
    out = extract_features(x)
    assert out.shape == (n // 400, 209) and np.isfinite(out).all()
    s = StreamingExtractor().push(x)
    np.testing.assert_allclose(s, out, atol=1e-4)


def test_wrong_shapes_and_types_are_clear_errors():
    with pytest.raises(ValueError, match="mono"):
        extract_features(np.zeros((1000, 2), np.float32))
    with pytest.raises(ValueError, match="int16 / 32768"):
        extract_features(np.zeros(1000, np.int16))
