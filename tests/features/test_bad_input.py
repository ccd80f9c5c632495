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


def test_float64_beyond_float32_range_is_clipped_not_zeroed(signals):
    x = signals.speechlike(2.0, seed=16).astype(np.float64)
    x[8000:8010] = 1e39  # finite in float64, inf in float32
    x[9000] = -1e300
    with pytest.warns(RuntimeWarning, match="11 samples beyond") as record:
        out = extract_features(x)
    assert not any("non-finite" in str(w.message) for w in record)
    assert np.isfinite(out).all()
    y = np.clip(x, -1e6, 1e6).astype(np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(out, extract_features(y))
    # The burst is at the limit (+120 dBFS), not silence.
    assert out[int(8010 / 400) + 1, col("intensity_db__max")] > 100.0
    # The caller's array is left alone.
    assert x[8000] == 1e39


def _stream(x: np.ndarray, cfg: FeatureConfig | None, sizes: list[int]) -> np.ndarray:
    ex, rows, pos, k = StreamingExtractor(cfg), [], 0, 0
    while pos < len(x):
        size = sizes[k % len(sizes)]
        rows.append(ex.push(x[pos : pos + size]))
        pos, k = pos + size, k + 1
    return np.concatenate(rows)


def test_streaming_reports_stream_positions_not_chunk_positions(signals):
    x = signals.speechlike(1.0, seed=17)
    ex = StreamingExtractor()
    ex.push(x[:1000])
    chunk = x[1000:2000].copy()
    chunk[5:8] = np.nan
    with pytest.warns(RuntimeWarning, match="3 non-finite .* first at sample 1005"):
        ex.push(chunk)
    loud = x[2000:3000] * np.float32(1e8)
    loud[: int(np.argmax(np.abs(loud) > 1e6))] = 0.0
    with pytest.warns(RuntimeWarning, match=f"first at sample {2000 + int(np.argmax(np.abs(loud) > 1e6))}"):
        ex.push(loud)
    assert ex.samples_pushed == 3000
    ex.reset()  # a new stream counts from 0 again
    with pytest.raises(ValueError, match="first at sample 1010"):
        strict = StreamingExtractor(FeatureConfig(nonfinite="error"))
        strict.push(x[:1000])
        bad = x[1000:1100].copy()
        bad[10] = np.inf
        strict.push(bad)
    assert ex.samples_pushed == 0


@pytest.mark.parametrize("sizes", [[1, 399, 4001], [160_000]])
def test_streaming_bad_input_matches_batch(signals, sizes):
    """NaN (zero policy), clipping and a DC offset of 10 give the batch rows when streamed."""
    x = signals.speechlike(2.5, seed=18)
    nan = x.copy()
    nan[3000:3400] = np.nan
    nan[20000] = np.inf
    clipped = np.clip(x * 30, -1, 1).astype(np.float32)
    dc = x + np.float32(10.0)
    for name, y in (("nan", nan), ("clipped", clipped), ("dc", dc)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            batch, streamed = extract_features(y), _stream(y, None, sizes)
        assert np.isfinite(batch).all(), name
        np.testing.assert_allclose(streamed, batch, rtol=0, atol=1e-4, err_msg=name)
