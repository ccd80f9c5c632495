"""The Monte-Carlo standard error of the ground truth, against its closed form.

On the action-reward partner of ``fake_partners.py`` (reward 1 at a frame iff the agent
laughs during it), a Q-function that always prefers "laugh" makes the 0.9-greedy evaluation
policy laugh independently with probability 0.9 at every step, whatever the state. Each
rollout's discounted return is then ``sum_k gamma^k B_k`` with ``B_k ~ Bernoulli(0.9)``
independent: its variance is ``0.9 * 0.1 * sum_k gamma^(2k)`` on every window. The MC SE of the
mean over ``n`` windows x ``R`` rollouts is ``sqrt(var / (R n))``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from evaluation.config import GroundTruthConfig
from evaluation.ground_truth import ground_truth_value

from .fake_partners import action_reward_setup


def test_monte_carlo_se_matches_the_bernoulli_closed_form(monkeypatch):
    T, gamma, p = 10, 0.9, 0.9
    td, w, make, _ = action_reward_setup(monkeypatch, T=T)
    n, R = 60, 8
    cfg = GroundTruthConfig(n_windows=n, n_rollouts=R, seed=4, warmup_s=0.05, tail_s=0.0, max_relative_se=1.0)
    always = lambda t: torch.tensor([[0.0, 1.0]]).expand(t.batch_size[0], 2)  # noqa: E731
    g = ground_truth_value(always, td, w, make, cfg, gamma=gamma, greedy_prob=p, hop_s=0.025)
    assert g["n_windows"] == n and g["n_rollouts"] == R
    var = p * (1 - p) * sum(gamma ** (2 * k) for k in range(T))  # one rollout's return variance
    want = math.sqrt(var / (R * n))
    # the SE is estimated from 60 x 7 degrees of freedom: within 15 % of the closed form (a
    # missing 1/n would be sqrt(60) = 7.7x too large, a missing 1/R sqrt(8) = 2.8x)
    assert g["value_se"] == pytest.approx(want, rel=0.15)
    # and it agrees with the spread of the per-window means (iid here: var / R each)
    between = float(np.std(g["window_values"], ddof=1)) / math.sqrt(n)
    assert g["value_se"] == pytest.approx(between, rel=0.25)
    assert g["relative_se"] == pytest.approx(g["value_se"] / g["value"], rel=1e-12)
