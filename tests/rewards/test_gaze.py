"""Head-pose gaze proxy: partner direction, hysteresis, hold time, interval membership."""

from __future__ import annotations

import numpy as np
import pytest

from dyad.corpus.model import HeadMotion, Turn
from dyad.rewards import GazeProxyConfig, facing_partner, partner_direction
from dyad.rewards.gaze import in_intervals

RATE = 120.0


def head_with_yaw(yaw, t, pitch=None):
    pitch = np.zeros_like(t) if pitch is None else pitch
    return HeadMotion(t, np.c_[pitch, np.zeros_like(t), yaw], rate=RATE)


def test_in_intervals_matches_a_direct_check():
    rng = np.random.default_rng(1)
    for _ in range(50):
        iv = np.sort(rng.uniform(0, 10, (rng.integers(0, 6), 2)), axis=1)
        iv = np.round(iv, 1)
        times = np.round(rng.uniform(-1, 11, 200), 1)
        direct = np.array([any(a <= x < b for a, b in iv) for x in times])
        np.testing.assert_array_equal(in_intervals(times, [tuple(r) for r in iv]), direct)


def test_partner_direction_is_the_median_while_the_partner_speaks():
    t = np.arange(0, 30, 1 / RATE)
    yaw = np.where(t < 10, 25.0, -5.0)  # looks at 25 deg while the partner speaks (0-10 s)
    pitch = np.where(t < 10, -3.0, 0.0)
    ref = partner_direction(head_with_yaw(yaw, t, pitch), [Turn(0, 10)])
    np.testing.assert_allclose(ref, [-3.0, 25.0])
    # too little partner speech: no reference, no proxy
    assert partner_direction(head_with_yaw(yaw, t), [Turn(0, 4)]) is None
    assert facing_partner(head_with_yaw(yaw, t), [Turn(0, 4)]) == []


def test_reference_near_plus_minus_180_degrees():
    t = np.arange(0, 20, 1 / RATE)
    yaw = np.where(np.arange(t.size) % 2 == 0, 179.0, -179.0)
    ref = partner_direction(head_with_yaw(yaw, t), [Turn(0, 20)])
    assert abs(abs(ref[1]) - 180.0) < 1.01
    ev = facing_partner(head_with_yaw(yaw, t), [Turn(0, 20)])
    assert len(ev) == 1 and ev[0].end == pytest.approx(20.0, abs=0.01)


def test_hysteresis_and_hold():
    t = np.arange(0, 30, 1 / RATE)
    yaw = np.zeros_like(t)
    yaw[(t >= 10) & (t < 11)] = 12.0  # between enter (10) and exit (15): stays facing
    yaw[(t >= 15) & (t < 18)] = 20.0  # beyond exit: leaves
    yaw[(t >= 18) & (t < 20)] = 12.0  # between: does not re-enter until within 10 deg
    yaw[(t >= 25) & (t < 25.2)] = 20.0  # a 0.2 s glance away ...
    yaw[(t >= 25.2) & (t < 25.4)] = 0.0  # ... a 0.2 s return (shorter than hold_s) ...
    yaw[(t >= 25.4) & (t < 27)] = 20.0
    ev = facing_partner(head_with_yaw(yaw, t), [Turn(0, 10)])
    spans = [(round(e.start, 2), round(e.end, 2)) for e in ev]
    assert spans == [(0.0, 15.0), (20.0, 25.0), (27.0, 30.0)]
    assert all(e.type == "gaze_at_partner" and e.source == "head_pose_proxy" for e in ev)
    short_hold = facing_partner(head_with_yaw(yaw, t), [Turn(0, 10)], GazeProxyConfig(hold_s=0.1))
    assert (25.2, 25.4) in [(round(e.start, 2), round(e.end, 2)) for e in short_hold]


def test_dropouts_end_facing():
    t = np.arange(0, 20, 1 / RATE)
    yaw = np.zeros_like(t)
    yaw[(t >= 8) & (t < 9)] = np.nan
    spans = [(round(e.start, 2), round(e.end, 2)) for e in facing_partner(head_with_yaw(yaw, t), [Turn(0, 20)])]
    assert spans == [(0.0, 8.0), (9.0, 20.0)]


def test_missing_columns_name_the_file():
    t = np.arange(0, 10, 1 / RATE)
    head = HeadMotion(t, np.zeros((t.size, 3)), names=("h1", "h2", "h3"), source="head/d1/a.tsv")
    with pytest.raises(ValueError, match=r"head/d1/a.tsv.*gaze proxy"):
        facing_partner(head, [Turn(0, 10)])
