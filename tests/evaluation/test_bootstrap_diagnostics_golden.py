"""Golden values, computed by hand, of the bootstrap interval, the weight diagnostics and the
behaviour model's calibration (each pins a formula that a plausible slip would change)."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from evaluation.behaviour import NearestNeighbourBehaviour
from evaluation.bootstrap import percentile_interval
from evaluation.config import BehaviourConfig
from evaluation.diagnostics import weight_diagnostics
from evaluation.ope import make_windows, window_statistics


def _stats(r, pe, pb, gamma):
    """WindowStats of rows given per window ([n_windows, T] nested lists, one episode each)."""
    r, pe, pb = (torch.tensor(v, dtype=torch.float64) for v in (r, pe, pb))
    n, T = r.shape
    ep = torch.arange(n).repeat_interleave(T)
    fr = torch.arange(T).repeat(n)
    w = make_windows(ep, fr, T, group=ep)
    return window_statistics(r.reshape(-1), pe.reshape(-1), pb.reshape(-1), w, gamma)


def test_percentile_interval_golden():
    # torch.quantile interpolates linearly between order statistics: position q * (n - 1).
    # arange(1000) at level 0.95: alpha = 0.025 -> 0.025 * 999 = 24.975, 0.975 * 999 = 974.025
    lo, hi = percentile_interval(torch.arange(1000, dtype=torch.float64), 0.95)
    assert (lo, hi) == pytest.approx((24.975, 974.025), rel=1e-12)
    # level 0.5 on 0..10: quartiles 2.5 and 7.5; non-finite replicates are left out
    x = torch.tensor([*range(11), float("nan"), float("inf")], dtype=torch.float64)
    assert percentile_interval(x, 0.5) == pytest.approx((2.5, 7.5), rel=1e-12)


# golden case 1 of test_ope.py: final weights rho_1 = [1.8 * 1.8, 0.2 * 1.0] = [3.24, 0.2]
CASE1 = dict(r=[[1.0, 2.0], [3.0, 4.0]], pe=[[0.9, 0.9], [0.1, 0.5]], pb=[[0.5, 0.5], [0.5, 0.5]], gamma=0.5)


def test_weight_diagnostics_golden_case1():
    d = weight_diagnostics(_stats(**CASE1), [0.0, 0.5, 1.0])
    assert d["n_windows"] == 2 and d["horizon"] == 2
    # ESS_0 = 2.0^2 / (1.8^2 + 0.2^2) = 4 / 3.28; ESS_1 = 3.44^2 / (3.24^2 + 0.2^2) = 11.8336 / 10.5376
    assert d["ess"] == pytest.approx([4 / 3.28, 11.8336 / 10.5376], rel=1e-12)
    assert d["ess_min"] == pytest.approx(11.8336 / 10.5376, rel=1e-12)
    assert d["ess_final"] == pytest.approx(11.8336 / 10.5376, rel=1e-12)
    assert d["ess_fraction_final"] == pytest.approx(11.8336 / 10.5376 / 2, rel=1e-12)
    # largest normalised final weight: 3.24 / 3.44
    assert d["max_weight_share"] == pytest.approx(3.24 / 3.44, rel=1e-12)
    # relative weights w * n / sum w = [3.24, 0.2] * 2 / 3.44; quantiles 0, 0.5, 1 of the two
    lo, hi = 0.2 * 2 / 3.44, 3.24 * 2 / 3.44
    assert d["relative_weight_quantiles"] == pytest.approx([lo, (lo + hi) / 2, hi], rel=1e-12)
    assert d["log10_weight_quantiles"] == pytest.approx(
        [math.log10(0.2), (math.log10(0.2) + math.log10(3.24)) / 2, math.log10(3.24)], rel=1e-12)
    assert d["zero_weight_fraction"] == 0.0
    assert d["unsupported_steps"] == 0


def test_weight_diagnostics_golden_case2_zero_weights():
    # golden case 2 of test_ope.py: final weights [1.5 * 1.5, 0 (dead at t=0), 0 (dead at t=1)]
    # = [2.25, 0, 0]: 2 of 3 windows have weight 0; the one left carries everything
    d = weight_diagnostics(_stats(r=[[1.0, 1.0], [10.0, 10.0], [2.0, 20.0]], pe=[[0.9, 0.9], [0.0, 0.9], [0.9, 0.0]],
                                  pb=[[0.6, 0.6], [0.4, 0.6], [0.6, 0.4]], gamma=1.0), [0.0, 1.0])
    assert d["zero_weight_fraction"] == pytest.approx(2 / 3, rel=1e-12)
    assert d["max_weight_share"] == pytest.approx(1.0, rel=1e-12)
    # the only non-zero window's relative weight: 2.25 * 3 / 2.25 = 3 (zeros are excluded)
    assert d["relative_weight_quantiles"] == pytest.approx([3.0, 3.0], rel=1e-12)
    # ESS_0 = 3^2 / (1.5^2 + 1.5^2) = 2; ESS_1 = 2.25^2 / 2.25^2 = 1
    assert d["ess"] == pytest.approx([2.0, 1.0], rel=1e-12)


def test_calibration_ece_golden():
    # predicted pi_b(1|s) = [0.05, 0.15, 0.95], logged actions [0, 1, 1], 10 bins:
    # bins 0, 1 and 9 hold one row each; |0.05 - 0| + |0.15 - 1| + |0.95 - 1| = 0.95 -> / 3
    # action 0 (pi_b(0|s) = [0.95, 0.85, 0.05], hits [1, 0, 0]): the same 0.95 / 3
    td = TensorDict({"observation": torch.tensor([[0.0], [1.0], [2.0]]), "action": torch.tensor([0, 1, 1])}, batch_size=[3])
    nn = NearestNeighbourBehaviour(BehaviourConfig(k=1, calibration_bins=10)).fit(td, 2)
    p1 = torch.tensor([0.05, 0.15, 0.95], dtype=torch.float64)
    cal = nn.calibration(td, torch.stack([1 - p1, p1], 1))
    assert cal["1"]["ece"] == pytest.approx(0.95 / 3, rel=1e-12)
    assert cal["0"]["ece"] == pytest.approx(0.95 / 3, rel=1e-12)
    bins = {(b["lo"], b["hi"]): b for b in cal["1"]["bins"]}
    assert sorted(bins) == [(0.0, 0.1), (0.1, 0.2), (0.9, 1.0)]
    assert bins[(0.1, 0.2)]["freq"] == 1.0 and bins[(0.1, 0.2)]["mean_pred"] == pytest.approx(0.15)
    assert bins[(0.0, 0.1)]["freq"] == 0.0 and bins[(0.0, 0.1)]["count"] == 1
