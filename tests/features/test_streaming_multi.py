"""Many streams pushed together give, bit for bit, the rows of one StreamingExtractor per stream."""

from __future__ import annotations

import numpy as np
import pytest

from dyad.features import FeatureConfig, StreamingExtractor
from dyad.features.streaming import MultiStreamExtractor

HOP = 400


def laughter(seconds: float, seed: int = 0) -> np.ndarray:
    """Laughter-like: breathy voiced 'ha' pulses at ~5 Hz with a falling pitch, then a pause."""
    from .conftest import SR, harmonic

    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * SR)) / SR
    f0 = 300 - 60 * (t % 1.0)
    x = harmonic(f0, amp=0.3, seed=seed)
    pulses = (np.sin(2 * np.pi * 5 * t) > 0.2) & ((t % 1.0) < 0.7)
    breath = rng.standard_normal(t.size).astype(np.float32) * 0.05
    return (np.where(pulses, x + breath, 1e-4 * breath)).astype(np.float32)


def _signals(signals, seconds: float) -> list[np.ndarray]:
    return [
        signals.speechlike(seconds, seed=1),
        np.zeros(int(seconds * 16000), np.float32),  # digital silence
        laughter(seconds, seed=2),
        signals.speechlike(seconds, seed=3) * np.float32(1e-3),  # near-silent speech
        signals.speechlike(seconds, seed=4),
    ]


def _check_forks_match(cfg: FeatureConfig, sigs: list[np.ndarray], warm_frames: list[int], chunks: list[int]) -> int:
    """Warm each stream up on its own, fork them into one MultiStreamExtractor, push the same
    chunk sizes to both; every row must be identical. Returns the rows compared."""
    singles = []
    for x, w in zip(sigs, warm_frames):
        ex = StreamingExtractor(cfg)
        ex.push(x[: w * HOP])
        singles.append(ex)
    multi = MultiStreamExtractor.from_extractors(singles)
    assert multi.frames_emitted.tolist() == [max(0, w) for w in warm_frames]
    pos = np.array(warm_frames) * HOP
    compared = 0
    for size in chunks:
        block = np.stack([x[p : p + size] for x, p in zip(sigs, pos)])
        got = multi.push(block)
        assert got.dtype == np.float32 and got.shape[0] == len(sigs)
        for b, ex in enumerate(singles):
            want = ex.push(block[b])
            assert got[b].shape == want.shape
            np.testing.assert_array_equal(got[b], want, err_msg=f"stream {b}, chunk {size}")
            compared += len(want)
        pos += size
    assert multi.frames_emitted.tolist() == [ex.frames_emitted for ex in singles]
    assert multi.samples_pushed.tolist() == [ex.samples_pushed for ex in singles]
    return compared


@pytest.mark.parametrize("chunks", [[HOP] * 30, [3 * HOP, HOP, 10 * HOP, 2 * HOP, 45 * HOP], [1, 37, 401, 399, 1600, 3 * HOP]])
def test_forked_streams_match_independent_extractors_exactly(signals, chunks):
    # different states: fresh, inside the first second (short history), past it (full 1 s history)
    sigs = _signals(signals, 4.0)
    assert _check_forks_match(FeatureConfig(), sigs, [0, 3, 17, 41, 60], chunks) > 0


def test_forked_streams_match_with_praat(signals):
    sigs = _signals(signals, 2.5)
    assert _check_forks_match(FeatureConfig(pitch_backend="praat"), sigs, [0, 5, 40, 2, 44], [HOP] * 6 + [4 * HOP, 7 * HOP]) > 0


def test_fresh_streams_match_and_reset(signals):
    sigs = _signals(signals, 2.0)
    multi = MultiStreamExtractor(len(sigs))
    X = np.stack(sigs)
    first = multi.push(X[:, :12_000])
    for b, x in enumerate(sigs):
        np.testing.assert_array_equal(first[b], StreamingExtractor().push(x[:12_000]))
    multi.reset()
    assert multi.frames_emitted.tolist() == [0] * len(sigs)
    np.testing.assert_array_equal(multi.push(X[:, :12_000]), first)


def test_forks_do_not_touch_their_sources_and_export_continues(signals):
    x = signals.speechlike(3.0, seed=9)
    src = StreamingExtractor()
    src.push(x[: 50 * HOP])
    before = (src.frames_emitted, src._buffer.copy(), src._pipe._history.copy())
    multi = MultiStreamExtractor.from_extractors([src, src, src])  # three forks of one warm-up
    noise = np.random.default_rng(0).standard_normal((3, 20 * HOP)).astype(np.float32) * 0.05
    noise[0] = x[50 * HOP : 70 * HOP]
    rows = multi.push(noise)
    assert src.frames_emitted == before[0]
    np.testing.assert_array_equal(src._buffer, before[1])
    np.testing.assert_array_equal(src._pipe._history, before[2])
    np.testing.assert_array_equal(rows[0], src.push(x[50 * HOP : 70 * HOP]))  # the source continues alike
    # a stream exported as a StreamingExtractor continues it on its own; select keeps streams
    ex2 = multi.extractor(2)
    assert ex2.frames_emitted == 70
    multi.select([2, 0])
    more = np.random.default_rng(1).standard_normal((2, 5 * HOP)).astype(np.float32) * 0.05
    got = multi.push(more)
    np.testing.assert_array_equal(got[0], ex2.push(more[0]))
    assert multi.n_streams == 2 and got.shape == (2, 5, 209)


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="cannot stream"):
        MultiStreamExtractor(2, FeatureConfig(pitch_backend="pyin", allow_noncausal=True))
    a, b = StreamingExtractor(), StreamingExtractor()
    a.push(np.zeros(400, np.float32))
    b.push(np.zeros(500, np.float32))
    with pytest.raises(ValueError, match="different phases"):
        MultiStreamExtractor.from_extractors([a, b])
    with pytest.raises(ValueError, match="another FeatureConfig"):
        MultiStreamExtractor.from_extractors([a, StreamingExtractor(FeatureConfig(n_mfcc=12))])
    with pytest.raises(TypeError, match="not a StreamingExtractor"):
        MultiStreamExtractor.from_extractors([a, object()])
    with pytest.raises(ValueError, match=r"shape \(2, n\)"):
        MultiStreamExtractor(2).push(np.zeros(400, np.float32))


def test_nonfinite_and_loud_samples_follow_the_single_stream_policy(signals):
    x = signals.speechlike(1.5, seed=12)
    bad = x.copy()
    bad[5000:5010] = np.nan
    bad[9000] = 7.0
    multi = MultiStreamExtractor(2)
    with pytest.warns(RuntimeWarning, match=r"stream 1\).*first at sample 5000"):
        got = multi.push(np.stack([x, bad]))
    with pytest.warns(RuntimeWarning):
        want = StreamingExtractor().push(bad)
    np.testing.assert_array_equal(got[1], want)
    np.testing.assert_array_equal(got[0], StreamingExtractor().push(x))


@pytest.mark.parametrize("backend", ["yin", "praat"])
def test_one_push_of_many_frames_equals_one_push_per_frame(signals, backend):
    """What a warm-up pushed in one chunk relies on: the rows, and the state they leave, do not
    depend on the chunking (exactly)."""
    cfg = FeatureConfig(pitch_backend=backend)
    for x in _signals(signals, 2.5):
        a, b = StreamingExtractor(cfg), StreamingExtractor(cfg)
        one = a.push(x[: 61 * HOP])
        per = np.concatenate([b.push(x[k * HOP : (k + 1) * HOP]) for k in range(61)])
        np.testing.assert_array_equal(one, per)
        nxt = x[61 * HOP : 70 * HOP]
        np.testing.assert_array_equal(a.push(nxt), b.push(nxt))  # and the same state after
