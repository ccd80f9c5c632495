"""Backchannel naturalness: segments, duration statistics, symmetric KL (hand-computed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from evaluation.config import NaturalnessConfig
from evaluation.naturalness import (
    duration_histogram,
    duration_stats,
    histogram_edges,
    naturalness,
    run_length_segments,
    symmetric_kl,
)


def test_run_length_segments_golden():
    # frames: 0 1 1 0 2 2 2 1 ; hop 0.025 -> action 1: [0.025,0.075), [0.175,0.2); action 2: [0.1,0.175)
    seg = run_length_segments(np.array([0, 1, 1, 0, 2, 2, 2, 1]), 0.025, 3)
    assert seg[1].ravel().tolist() == pytest.approx([0.025, 0.075, 0.175, 0.2])
    assert seg[2].ravel().tolist() == pytest.approx([0.1, 0.175])
    assert run_length_segments(np.array([0, 0]), 0.025, 2)[1].shape == (0, 2)


def test_duration_stats_golden():
    # durations 1, 2, 3, 10 s over 120 s: mean 4, max 10, std = sqrt((9+4+1+36)/4) = sqrt(12.5)
    # percentiles (linear): q25 = 1.75, q75 = 4.75 -> IQR 3; rate = 4 per 2 min = 2 / min
    s = duration_stats(np.array([1.0, 2.0, 3.0, 10.0]), 120.0)
    assert s["mean"] == 4.0 and s["max"] == 10.0 and s["std"] == pytest.approx(math.sqrt(12.5))
    assert s["iqr"] == pytest.approx(3.0) and s["rate"] == 2.0 and s["count"] == 4
    assert s["occupancy"] == pytest.approx(16 / 120)
    assert math.isnan(duration_stats(np.zeros(0), 10.0)["mean"])


def test_histogram_and_symmetric_kl_golden():
    cfg = NaturalnessConfig(bin_width_s=1.0, max_duration_s=2.0, smoothing=1.0, symmetric="sum")
    assert histogram_edges(cfg).tolist() == [0.0, 1.0, 2.0, math.inf]
    # policy durations 0.5, 0.7, 5 (overflow) -> counts [2, 0, 1] + 1 = [3, 1, 2] / 6
    # human durations 0.5, 1.5            -> counts [1, 1, 0] + 1 = [2, 2, 1] / 5
    p = duration_histogram(np.array([0.5, 0.7, 5.0]), cfg)
    q = duration_histogram(np.array([0.5, 1.5]), cfg)
    assert p.tolist() == pytest.approx([3 / 6, 1 / 6, 2 / 6])
    assert q.tolist() == pytest.approx([2 / 5, 2 / 5, 1 / 5])
    # J = sum (p - q) ln(p / q)
    want = (0.5 - 0.4) * math.log(0.5 / 0.4) + (1 / 6 - 0.4) * math.log((1 / 6) / 0.4) + (1 / 3 - 0.2) * math.log((1 / 3) / 0.2)
    assert symmetric_kl(p, q, "sum") == pytest.approx(want)
    assert symmetric_kl(p, q, "mean") == pytest.approx(want / 2)
    assert symmetric_kl(p, p) == 0.0
    with pytest.raises(ValueError):
        symmetric_kl(np.array([1.0, 0.0]), np.array([0.5, 0.5]))


def test_naturalness_policy_vs_human_per_type():
    names = ("none", "laugh", "nod")
    # two episodes, rows shuffled; episode 1 has a frame gap that must split a segment
    human = np.array([0, 1, 1, 0, 0, 2, 0, 0] + [1, 1, 0, 1])
    policy = np.array([1, 1, 1, 1, 0, 0, 0, 0] + [1, 1, 1, 1])
    ep = np.array([0] * 8 + [1] * 4)
    fr = np.concatenate([np.arange(8), [0, 1, 5, 6]])  # gap between frames 1 and 5
    perm = np.random.default_rng(0).permutation(12)
    res = naturalness(policy[perm], human[perm], ep[perm], fr[perm], names, NaturalnessConfig(bin_width_s=0.05, max_duration_s=0.2), hop_s=0.025)
    laugh = res["laugh"]
    # policy laughs: ep0 frames 0-3 (0.1 s), ep1 frames 0-1 (0.05 s) and 5-6 (0.05 s): gap splits
    assert sorted(laugh["policy_durations"]) == pytest.approx([0.05, 0.05, 0.1])
    # human laughs: ep0 frames 1-2 (0.05), ep1 0-1 (0.05), ep1 frame 6 (0.025)
    assert sorted(laugh["human_durations"]) == pytest.approx([0.025, 0.05, 0.05])
    assert laugh["policy"]["count"] == 3 and laugh["human"]["count"] == 3
    assert laugh["policy"]["rate"] == pytest.approx(3 / (12 * 0.025 / 60))
    assert laugh["policy"]["occupancy"] == pytest.approx(8 / 12)
    assert laugh["kl"] > 0
    assert res["nod"]["human"]["count"] == 1 and math.isnan(res["nod"]["kl"])  # policy never nods


class _FakeSpace:
    """Stands in for dyad.actions.ActionSpace: segments keyed by name."""

    def segments(self, actions, hop_s):
        return {"laugh": run_length_segments(actions, hop_s, 2)[1]}


def test_naturalness_uses_action_space_segments_when_given():
    res = naturalness(np.array([1, 1, 0]), np.array([0, 1, 0]), np.zeros(3), np.arange(3), ("none", "laugh"), hop_s=0.025, action_space=_FakeSpace())
    assert res["laugh"]["policy_durations"] == pytest.approx([0.05])


def test_real_action_space_segments_agree_with_fallback():
    from dyad.actions import get_action_space

    space = get_action_space("multi")
    rng = np.random.default_rng(4)
    acts = np.repeat(rng.integers(0, space.n, 60), rng.integers(1, 9, 60))
    human = np.roll(acts, 7)
    ep, fr = np.zeros(acts.size, int), np.arange(acts.size)
    a = naturalness(acts, human, ep, fr, space.action_names, hop_s=0.025, action_space=space)
    b = naturalness(acts, human, ep, fr, space.action_names, hop_s=0.025)
    for name in space.action_names[1:]:
        assert a[name]["policy_durations"] == pytest.approx(b[name]["policy_durations"])
        assert a[name]["kl"] == pytest.approx(b[name]["kl"])
