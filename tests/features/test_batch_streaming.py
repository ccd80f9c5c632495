"""Batch and streaming give the same rows; shapes follow the timebase."""

import numpy as np
import pytest

from dyad.features import FeatureConfig, StreamingExtractor, extract_features, feature_names
from dyad.timebase import n_frames


def stream(x: np.ndarray, chunk: int | list[int], cfg: FeatureConfig | None = None) -> np.ndarray:
    ex = StreamingExtractor(cfg)
    rows, pos, k = [], 0, 0
    sizes = chunk if isinstance(chunk, list) else None
    while pos < len(x):
        size = sizes[k % len(sizes)] if sizes else chunk
        rows.append(ex.push(x[pos : pos + size]))
        pos, k = pos + size, k + 1
    return np.concatenate(rows) if rows else np.zeros((0, 209), np.float32)


@pytest.mark.parametrize("chunk", [1, 37, 400, 401, 4000, [1, 999, 17, 400, 5000, 3]])
def test_streaming_matches_batch(signals, chunk):
    x = signals.speechlike(1.5 if chunk == 1 else 4.0, seed=5)
    np.testing.assert_allclose(stream(x, chunk), extract_features(x), rtol=0, atol=1e-4)


def test_streaming_ten_second_chunks_match_batch(signals):
    x = signals.speechlike(25.0, seed=6)
    batch = extract_features(x)
    np.testing.assert_allclose(stream(x, 160_000), batch, rtol=0, atol=1e-4)


def test_streaming_matches_batch_with_praat(signals):
    cfg = FeatureConfig(pitch_backend="praat")
    x = signals.speechlike(3.0, seed=7)
    np.testing.assert_allclose(stream(x, [1, 397, 1203], cfg), extract_features(x, cfg), rtol=0, atol=1e-4)


def test_rows_arrive_as_soon_as_their_window_is_complete():
    ex = StreamingExtractor()
    assert ex.push(np.zeros(399, np.float32)).shape == (0, 209)
    assert ex.push(np.zeros(1, np.float32)).shape == (1, 209)  # 400 samples = frame 0 ends at 25 ms
    assert ex.push(np.zeros(399, np.float32)).shape == (0, 209)
    assert ex.push(np.zeros(801, np.float32)).shape == (3, 209)
    assert ex.frames_emitted == 4 and ex.time_s == pytest.approx(0.1)
    ex.reset()
    assert ex.frames_emitted == 0 and ex.push(np.zeros(400, np.float32)).shape == (1, 209)


def test_reset_starts_a_new_dialog(signals):
    x = signals.speechlike(2.0, seed=8)
    ex = StreamingExtractor()
    ex.push(signals.speechlike(1.3, seed=9))
    ex.reset()
    np.testing.assert_allclose(ex.push(x), extract_features(x), atol=1e-4)


def test_results_do_not_depend_on_the_block_size(signals):
    x = signals.speechlike(3.0, seed=10)
    np.testing.assert_array_equal(extract_features(x, FeatureConfig(block_frames=7)), extract_features(x))


@pytest.mark.parametrize("n_samples", [0, 1, 399, 400, 639, 640, 641, 16001])
def test_row_count_follows_the_timebase(n_samples):
    x = np.random.default_rng(0).standard_normal(n_samples).astype(np.float32) * 0.1
    out = extract_features(x)
    assert out.shape == (n_frames(n_samples / 16000), 209) and out.dtype == np.float32
    assert np.isfinite(out).all()


def test_pyin_cannot_stream():
    # Even with the opt-in that batch extraction accepts.
    with pytest.raises(ValueError, match="cannot stream"):
        StreamingExtractor(FeatureConfig(pitch_backend="pyin", allow_noncausal=True))


def test_noncausal_pitch_needs_an_explicit_opt_in(signals, tmp_path):
    from omegaconf import OmegaConf

    from dyad.corpus.model import AudioChannel, Dialog, Speaker
    from dyad.features import cached_features

    speakers = tuple(
        Speaker(id=s, role=s, audio=AudioChannel.from_array(signals.speechlike(1.0, seed=2))) for s in "AB"
    )
    dialog = Dialog(id="d", session="s", speakers=speakers, duration=1.0)

    with pytest.raises(ValueError, match="'pyin' is not causal.*allow_noncausal=true"):
        FeatureConfig(pitch_backend="pyin")
    with pytest.raises(ValueError, match="not causal"):  # the way a Hydra run would build it
        extract_features(np.zeros(800, np.float32), OmegaConf.create({"pitch_backend": "pyin"}))
    with pytest.raises(ValueError, match="not causal"):
        cached_features(dialog, 0, {"pitch_backend": "pyin"}, tmp_path)
    assert not any(tmp_path.iterdir())  # nothing was cached
    # With the opt-in, batch extraction runs it (over the whole channel at once).
    x = signals.harmonic(signals.contour("vibrato", 1.0))
    out = extract_features(x, FeatureConfig(pitch_backend="pyin", allow_noncausal=True))
    assert out.shape == (40, 209) and np.isfinite(out).all()


def test_output_is_finite_and_named(signals):
    out = extract_features(signals.speechlike(3.0, seed=11))
    assert out.shape[1] == len(feature_names()) == 209 and np.isfinite(out).all()
