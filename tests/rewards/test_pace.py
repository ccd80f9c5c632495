"""Pace / MTBCE: exact values on hand-built event lists, and agreement with a naive implementation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dyad.rewards.pace import (
    covered_seconds,
    mtbce_from_events,
    pace_from_events,
    window_frames,
)

HOP = 0.025
# CE times: two exactly on frame stamps (0.5, 1.0, 2.0) and one between stamps (1.0125)
CES = [0.5, 1.0, 1.0125, 2.0]


def frame_at(stamp: float) -> int:
    """Frame whose stamp (t+1)*hop is ``stamp``."""
    return int(round(stamp / HOP)) - 1


@pytest.mark.parametrize(
    "stamp, count",
    [
        (0.475, 0),  # before the first CE
        (0.5, 1),  # CE exactly at the stamp belongs to the past window
        (1.0, 2),
        (1.025, 3),
        (1.5, 2),  # CE at 0.5 = tau - W exactly: just left the window (0.5, 1.5]
        (2.0, 2),  # (1.0, 2.0]: 1.0 excluded, 2.0 included
        (2.025, 1),
    ],
)
def test_past_window_edges(stamp, count):
    p = pace_from_events(CES, None, 100, HOP, window_s=1.0, alignment="past")
    assert p.dtype == np.float32 and p.shape == (100,)
    assert p[frame_at(stamp)] == pytest.approx(count / 1.0)


@pytest.mark.parametrize(
    "alignment, stamp, count",
    [
        ("centred", 0.475, 1),  # (-0.025, 0.975]
        ("centred", 0.5, 2),  # (0, 1.0]
        ("centred", 1.0, 2),  # (0.5, 1.5]: 0.5 excluded
        ("centred", 1.5, 2),  # (1.0, 2.0]
        ("centred", 1.525, 1),  # (1.025, 2.025]
        ("future", 0.025, 3),  # (0.025, 1.025]
        ("future", 0.5, 2),  # (0.5, 1.5]: the CE at the stamp itself is past, not future
        ("future", 1.0, 2),  # (1.0, 2.0]
        ("future", 2.0, 0),  # (2.0, 3.0]
    ],
)
def test_alignment_modes(alignment, stamp, count):
    p = pace_from_events(CES, None, 100, HOP, window_s=1.0, alignment=alignment)
    assert p[frame_at(stamp)] == pytest.approx(count)


def test_default_fifteen_second_window_edges():
    p = pace_from_events([0.0, 15.0], None, 1300, HOP, window_s=15.0)
    assert p[frame_at(14.975)] == pytest.approx(1 / 15)  # (-0.025, 14.975] holds 0.0
    assert p[frame_at(15.0)] == pytest.approx(1 / 15)  # (0, 15]: 0.0 left, 15.0 entered
    assert p[frame_at(29.975)] == pytest.approx(1 / 15)
    assert p[frame_at(30.0)] == 0.0  # 15.0 = tau - W: left
    # each CE is counted in exactly W / hop = 600 frames
    assert (p > 0).sum() == 599 + 600


def test_weights_and_covered_edge():
    p = pace_from_events([0.5, 1.0], [2.0, 0.5], 100, HOP, window_s=1.0)
    assert p[frame_at(1.0)] == pytest.approx(2.5)
    # covered: at tau = 0.5 only 0.5 s of the past window lies in the dialog
    pc = pace_from_events([0.5], None, 100, HOP, window_s=1.0, edge="covered")
    assert pc[frame_at(0.5)] == pytest.approx(1 / 0.5)
    assert pc[frame_at(1.0)] == pytest.approx(1.0)
    # future window near the end of a 2.5 s dialog: (1.525, 2.525] has 0.975 s inside
    pf = pace_from_events([2.0], None, 100, HOP, window_s=1.0, alignment="future", edge="covered")
    assert pf[frame_at(1.525)] == pytest.approx(1 / 0.975)
    assert covered_seconds(100, HOP, 1.0, "future")[-1] == 0.0
    assert pf[-1] == 0.0 and np.all(np.isfinite(pf))


def test_mtbce_is_inverse_pace():
    m = mtbce_from_events(CES, None, 100, HOP, window_s=1.0)
    assert m[frame_at(1.025)] == pytest.approx(1 / 3)
    assert math.isinf(m[frame_at(0.475)])


def test_bad_inputs():
    with pytest.raises(ValueError, match="whole number of frames"):
        window_frames(1.01, HOP)
    with pytest.raises(ValueError, match="alignment"):
        pace_from_events([1.0], None, 10, HOP, 1.0, "sideways")
    with pytest.raises(ValueError, match="NaN"):
        pace_from_events([float("nan")], None, 10, HOP, 1.0)
    with pytest.raises(ValueError, match="shape"):
        pace_from_events([1.0, 2.0], [1.0], 10, HOP, 1.0)
    assert pace_from_events([], None, 0, HOP, 1.0).shape == (0,)


def naive_pace(ce_ms, weights, n, hop_ms, window_ms, alignment):
    """Frame by frame, CE by CE, on integer milliseconds (no floating-point boundary issues)."""
    wf = window_ms // hop_ms
    future_ms = {"past": 0, "centred": (wf // 2) * hop_ms, "future": window_ms}[alignment]
    out = np.zeros(n)
    for t in range(n):
        tau = (t + 1) * hop_ms
        lo, hi = tau - window_ms + future_ms, tau + future_ms
        total = 0.0
        for c, w in zip(ce_ms, weights):
            if lo < c <= hi:
                total += w
        out[t] = total / (window_ms / 1000)
    return out


def test_matches_naive_implementation_on_random_events():
    rng = np.random.default_rng(7)
    for trial in range(40):
        n = int(rng.integers(1, 400))
        hop_ms = 25
        window_ms = hop_ms * int(rng.integers(1, 120))
        alignment = ["past", "centred", "future"][trial % 3]
        k = int(rng.integers(0, 40))
        ce_ms = rng.integers(0, n * hop_ms + 2000, size=k)
        on_stamp = rng.random(k) < 0.4  # many CEs exactly on frame stamps and window edges
        ce_ms = np.where(on_stamp, (ce_ms // hop_ms) * hop_ms, ce_ms)
        weights = rng.choice([1.0, 0.5, 2.0], size=k)
        fast = pace_from_events(ce_ms / 1000.0, weights, n, hop_ms / 1000, window_ms / 1000, alignment)
        slow = naive_pace(ce_ms, weights, n, hop_ms, window_ms, alignment)
        np.testing.assert_allclose(fast, slow.astype(np.float32), rtol=1e-6, atol=1e-6, err_msg=f"trial {trial}")


def test_window_edges_are_exact_far_into_a_long_dialog():
    # 10 h of frames: CEs on stamps computed as k * hop in floating point; for k = 3, 6, 12
    # (k * 0.025) / 0.025 lands just above k, so without the snap they would fall a frame late
    n = 1_440_000
    ks = np.array([3, 6, 12, 1_000_000, 1_200_003, 1_439_999])
    assert np.all((ks[:3] * HOP) / HOP > ks[:3])
    p = pace_from_events(ks * HOP, None, n, HOP, window_s=15.0)
    step = np.diff(np.r_[0.0, p.astype(np.float64)]) * 15  # +1 where a CE enters, -1 where it leaves
    enters = ks - 1  # the frame whose stamp is the CE time
    leaves = enters + 600
    expected = np.zeros(n)
    expected[enters] += 1
    expected[leaves[leaves < n]] -= 1
    np.testing.assert_allclose(step, expected, atol=1e-5)
