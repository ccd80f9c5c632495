"""Confidence intervals of folds with too few dialogs: block bootstrap within dialogs, or NaN."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from evaluation.bootstrap import block_units, bootstrap_ci, resampling_plan, stratified_block_counts
from evaluation.config import BootstrapConfig
from evaluation.ope import make_windows, window_statistics


def test_block_units_golden():
    # one dialog, two episodes (its two agents) of 7 frames, T = 2 -> 6 windows each, starts at
    # frames 0..5; blocks of 3 frames of window start: frames {0,1,2} and {3,4,5} of the
    # dialog, each holding both agents' windows of that span = 2 blocks
    ep = torch.tensor([0] * 7 + [1] * 7)
    fr = torch.cat([torch.arange(7), torch.arange(7)])
    w = make_windows(ep, fr, 2, group=torch.zeros(14, dtype=torch.long))
    bw, block_dialog = block_units(w, ep, fr, 3)
    assert bw.group.tolist() == [0, 0, 0, 1, 1, 1, 0, 0, 0, 1, 1, 1]
    assert bw.n_groups == 2 and block_dialog.tolist() == [0, 0]
    assert torch.equal(bw.starts, w.starts) and torch.equal(bw.order, w.order)
    # a second dialog's windows never share a block with the first's
    ep2 = torch.cat([ep, ep + 2])
    fr2 = torch.cat([fr, fr])
    w2 = make_windows(ep2, fr2, 2, group=torch.tensor([0] * 14 + [1] * 14))
    bw2, block_dialog2 = block_units(w2, ep2, fr2, 3)
    assert bw2.n_groups == 4 and block_dialog2.tolist() == [0, 0, 1, 1]


def test_stratified_block_counts_keep_each_dialogs_share():
    c = stratified_block_counts(torch.tensor([0, 0, 1, 1, 1]), 500, 3)
    assert c[:, :2].sum(1).eq(2).all() and c[:, 2:].sum(1).eq(3).all()
    assert torch.equal(c, stratified_block_counts(torch.tensor([0, 0, 1, 1, 1]), 500, 3))
    # each block is drawn n_d times with prob 1 / n_d: mean multiplicity 1
    assert c.mean(0).tolist() == pytest.approx([1.0] * 5, abs=0.1)


def _ar1_fold(seed: int, n_frames: int = 4000, phi: float = 0.8, mu: float = 1.0):
    """One dialog, two agents, AR(1) rewards around ``mu`` (pi_e = pi_b: every estimator is
    the mean discounted window return, whose expectation is mu * sum_t gamma^t)."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    eps = rng.standard_normal((2, n_frames))
    eps[:, 0] /= math.sqrt(1 - phi**2)  # stationary start
    x = lfilter([1.0], [1.0, -phi], eps, axis=1)  # x_t = phi x_{t-1} + eps_t
    ep = torch.arange(2).repeat_interleave(n_frames)
    fr = torch.arange(n_frames).repeat(2)
    return ep, fr, torch.from_numpy(mu + x.reshape(-1))


@pytest.mark.slow
def test_block_bootstrap_covers_the_true_value_about_95_percent():
    """150 synthetic folds of one dialog (AR(1) rewards, correlation length ~5 frames): the
    block bootstrap's 95 % interval covers the known expectation in ~95 % of them; the dialog
    bootstrap, with a single dialog, never does (its interval has width 0; checked on 20)."""
    T, gamma = 10, 0.9
    truth = sum(gamma**t for t in range(T))  # mu = 1
    cfg = BootstrapConfig(n_resamples=300, min_dialogs=5, few_dialogs="block", block_frames=100, min_blocks=10)
    hits, dialog_hits, n = 0, 0, 150
    for seed in range(n):
        ep, fr, r = _ar1_fold(seed)
        p = torch.full_like(r, 0.5)
        w = make_windows(ep, fr, T, group=torch.zeros_like(ep))
        bw, counts, info = resampling_plan(w, ep, fr, cfg, T)
        assert info["unit"] == "block" and info["n_units"] == 40
        ci = bootstrap_ci(window_statistics(r, p, p, bw, gamma), cfg, counts=counts, plan=info)["step_wis"]
        hits += ci["ci_low"] <= truth <= ci["ci_high"]
        if seed < 20:
            with pytest.warns(RuntimeWarning, match="only 1 dialog"):
                d = bootstrap_ci(window_statistics(r, p, p, w, gamma), BootstrapConfig(n_resamples=50))["step_wis"]
            dialog_hits += d["ci_low"] <= truth <= d["ci_high"]
    assert 0.88 <= hits / n <= 0.99, hits / n  # 0.93 measured over 400 seeds
    assert dialog_hits == 0


def test_resampling_plan_modes():
    ep, fr, r = _ar1_fold(0, n_frames=600)
    w = make_windows(ep, fr, 10, group=torch.zeros_like(ep))
    p = torch.full_like(r, 0.5)
    # enough dialogs (min_dialogs = 1): dialogs, unchanged
    ww, c, info = resampling_plan(w, ep, fr, BootstrapConfig(n_resamples=20, min_dialogs=1), 10)
    assert info["unit"] == "dialog" and ww is w and c.shape == (20, 1)
    # few dialogs, blocks of 50 frames of the dialog (both agents in each): 12 >= min_blocks 10
    ww, c, info = resampling_plan(w, ep, fr, BootstrapConfig(n_resamples=20, block_frames=50), 10)
    assert info["unit"] == "block" and info["n_units"] == 12 and c.shape == (20, 12) and info["n_dialogs"] == 1
    ci = bootstrap_ci(window_statistics(r, p, p, ww, 0.9), BootstrapConfig(n_resamples=20), counts=c, plan=info)
    assert ci["step_wis"]["ci_low"] < ci["step_wis"]["value"] < ci["step_wis"]["ci_high"]
    assert ci["step_wis"]["resampling"] == "block"
    # too few blocks: NaN with the reason
    ww, c, info = resampling_plan(w, ep, fr, BootstrapConfig(n_resamples=20, block_frames=300), 10)
    assert info["unit"] == "none" and "min_blocks" in info["reason"]
    ci = bootstrap_ci(window_statistics(r, p, p, ww, 0.9), BootstrapConfig(n_resamples=20), counts=c, plan=info)
    assert math.isnan(ci["step_wis"]["ci_low"]) and math.isnan(ci["step_wis"]["se"])
    assert math.isfinite(ci["step_wis"]["value"])
    # few_dialogs = nan
    _, _, info = resampling_plan(w, ep, fr, BootstrapConfig(few_dialogs="nan"), 10)
    assert info["unit"] == "none" and "few_dialogs=nan" in info["reason"]
    # blocks shorter than a window, unknown mode
    with pytest.raises(ValueError, match="block_frames"):
        resampling_plan(w, ep, fr, BootstrapConfig(block_frames=5), 10)
    with pytest.raises(ValueError, match="few_dialogs"):
        resampling_plan(w, ep, fr, BootstrapConfig(few_dialogs="maybe"), 10)


def _correlated_agents_fold(seed: int, n_frames: int = 4000, phi: float = 0.8, rho: float = 0.9, mu: float = 1.0):
    """One dialog whose two agents' AR(1) rewards share a common component: corr ``rho`` at
    the same frame (0.68-0.88 on the simulated corpus)."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    eps = rng.standard_normal((3, n_frames))
    eps[:, 0] /= math.sqrt(1 - phi**2)
    x = lfilter([1.0], [1.0, -phi], eps, axis=1)
    agents = math.sqrt(rho) * x[0] + math.sqrt(1 - rho) * x[1:]
    ep = torch.arange(2).repeat_interleave(n_frames)
    fr = torch.arange(n_frames).repeat(2)
    return ep, fr, torch.from_numpy(mu + agents.reshape(-1))


@pytest.mark.slow
def test_block_bootstrap_covers_with_correlated_agents():
    """150 folds of one dialog whose agents' rewards correlate 0.9: blocks that hold both
    agents' windows cover the known expectation in ~95 % of folds; redrawing each agent's
    blocks independently (the previous keying) covered 116 of 150 (0.77) here."""
    T, gamma = 10, 0.9
    truth = sum(gamma**t for t in range(T))
    cfg = BootstrapConfig(n_resamples=300, min_dialogs=5, few_dialogs="block", block_frames=100, min_blocks=10)
    hits, n = 0, 150
    for seed in range(n):
        ep, fr, r = _correlated_agents_fold(seed)
        p = torch.full_like(r, 0.5)
        w = make_windows(ep, fr, T, group=torch.zeros_like(ep))
        bw, counts, info = resampling_plan(w, ep, fr, cfg, T)
        ci = bootstrap_ci(window_statistics(r, p, p, bw, gamma), cfg, counts=counts, plan=info)["step_wis"]
        hits += ci["ci_low"] <= truth <= ci["ci_high"]
    assert hits / n >= 0.89, hits / n
