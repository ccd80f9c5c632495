"""Golden-value tests of the OPE estimators (written first; the arithmetic is spelled out).

Paper eq. 3: V = sum_i sum_t gamma^t (rho_t^(i) / sum_j rho_t^(j)) r_t^(i),
rho_t = prod_{k<=t} pi_e(a_k|s_k) / pi_b(a_k|s_k).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from evaluation.ope import (
    behaviour_value,
    effective_sample_size,
    estimates,
    evaluation_policy_probs,
    gather_windows,
    log_importance_weights,
    make_windows,
    ordinary_is,
    per_decision_is,
    step_wis,
    taken_probs,
    weighted_is,
    window_log_weights,
    window_statistics,
)



def T_(x) -> torch.Tensor:
    """Exact literals: Python floats become float64 (float32 0.9 is not 0.9)."""
    return torch.from_numpy(np.asarray(x))


# --- golden case 1: two windows, T = 2, gamma = 0.5 -------------------------------------------
# window 1: pi_e = [0.9, 0.9], pi_b = [0.5, 0.5], r = [1, 2]  -> rho = [1.8, 3.24]
# window 2: pi_e = [0.1, 0.5], pi_b = [0.5, 0.5], r = [3, 4]  -> rho = [0.2, 0.2]
# step 0: sum rho = 2.0,  WIS_0 = (1.8*1 + 0.2*3) / 2.0 = 2.4 / 2.0 = 1.2
# step 1: sum rho = 3.44, WIS_1 = (3.24*2 + 0.2*4) / 3.44 = 7.28 / 3.44 = 91/43
# step-WIS = 1.2 + 0.5 * 91/43 = 6/5 + 91/86 = 971/430
# PDIS = (1.8*1 + 0.2*3)/2 + 0.5 * (3.24*2 + 0.2*4)/2 = 1.2 + 0.5 * 3.64 = 3.02
# returns G = [1 + 0.5*2, 3 + 0.5*4] = [2, 5]
# OIS = (3.24*2 + 0.2*5) / 2 = 7.48 / 2 = 3.74 ; trajectory WIS = 7.48 / 3.44 = 187/86
# behaviour value = (2 + 5) / 2 = 3.5
# ESS_0 = 2.0^2 / (1.8^2 + 0.2^2) = 4 / 3.28 ; ESS_1 = 3.44^2 / (3.24^2 + 0.2^2) = 11.8336 / 10.5376
CASE1 = dict(
    r=T_([[1.0, 2.0], [3.0, 4.0]]),
    e=T_([[0.9, 0.9], [0.1, 0.5]]),
    b=T_([[0.5, 0.5], [0.5, 0.5]]),
    gamma=0.5,
)


def test_golden_case1_step_wis_and_friends():
    c = CASE1
    assert float(step_wis(c["r"], c["e"], c["b"], c["gamma"])) == pytest.approx(971 / 430, rel=1e-6)
    assert float(per_decision_is(c["r"], c["e"], c["b"], c["gamma"])) == pytest.approx(3.02, rel=1e-6)
    assert float(ordinary_is(c["r"], c["e"], c["b"], c["gamma"])) == pytest.approx(3.74, rel=1e-6)
    assert float(weighted_is(c["r"], c["e"], c["b"], c["gamma"])) == pytest.approx(187 / 86, rel=1e-6)
    assert float(behaviour_value(c["r"], c["gamma"])) == pytest.approx(3.5)
    ess = effective_sample_size(c["e"], c["b"])
    assert ess.tolist() == pytest.approx([4 / 3.28, 11.8336 / 10.5376], rel=1e-6)


# --- golden case 2: zero evaluation probability on a taken action, T = 2, gamma = 1 -----------
# window 1: pi_e = [0.9, 0.9], pi_b = [0.6, 0.6], r = [1, 1]   -> rho = [1.5, 2.25]
# window 2: pi_e = [0.0, 0.9], pi_b = [0.4, 0.6], r = [10, 10] -> rho = [0, 0]   (dead from t=0)
# window 3: pi_e = [0.9, 0.0], pi_b = [0.6, 0.4], r = [2, 20]  -> rho = [1.5, 0] (dead from t=1)
# step 0: sum = 3.0, WIS_0 = (1.5*1 + 0*10 + 1.5*2) / 3 = 1.5
# step 1: sum = 2.25, WIS_1 = 2.25*1 / 2.25 = 1      -> step-WIS = 2.5
# PDIS = (1.5 + 0 + 3)/3 + (2.25 + 0 + 0)/3 = 1.5 + 0.75 = 2.25
# G = [2, 20, 22]; OIS = 2.25*2 / 3 = 1.5 ; trajectory WIS = 2.25*2 / 2.25 = 2
CASE2 = dict(
    r=T_([[1.0, 1.0], [10.0, 10.0], [2.0, 20.0]]),
    e=T_([[0.9, 0.9], [0.0, 0.9], [0.9, 0.0]]),
    b=T_([[0.6, 0.6], [0.4, 0.6], [0.6, 0.4]]),
    gamma=1.0,
)


def test_golden_case2_zero_probability_actions():
    c = CASE2
    assert float(step_wis(c["r"], c["e"], c["b"], c["gamma"])) == pytest.approx(2.5, rel=1e-9)
    assert float(per_decision_is(c["r"], c["e"], c["b"], c["gamma"])) == pytest.approx(2.25, rel=1e-9)
    assert float(ordinary_is(c["r"], c["e"], c["b"], c["gamma"])) == pytest.approx(1.5, rel=1e-9)
    assert float(weighted_is(c["r"], c["e"], c["b"], c["gamma"])) == pytest.approx(2.0, rel=1e-9)
    logw = log_importance_weights(c["e"], c["b"])
    assert torch.isneginf(logw[1]).all() and torch.isneginf(logw[2, 1])
    assert not torch.isnan(logw).any()


# --- golden case 3: no support at one step, T = 2 ----------------------------------------------
# window 1: pi_e = [0.5, 0], pi_b = [0.25, 0.5], r = [4, 100] -> rho = [2, 0]
# window 2: pi_e = [0.5, 0], pi_b = [0.5, 0.5],  r = [1, 100] -> rho = [1, 0]
# step 0: (2*4 + 1*1) / 3 = 3 ; step 1: every weight is 0 -> contributes 0 (documented)
# step-WIS = 3 for any gamma ; PDIS = (2*4 + 1*1)/2 = 4.5 ; OIS = 0 ; trajectory WIS = 0
CASE3 = dict(
    r=T_([[4.0, 100.0], [1.0, 100.0]]),
    e=T_([[0.5, 0.0], [0.5, 0.0]]),
    b=T_([[0.25, 0.5], [0.5, 0.5]]),
    gamma=0.9,
)


def test_golden_case3_step_without_support():
    c = CASE3
    assert float(step_wis(c["r"], c["e"], c["b"], c["gamma"])) == pytest.approx(3.0, rel=1e-9)
    assert float(per_decision_is(c["r"], c["e"], c["b"], c["gamma"])) == pytest.approx(4.5, rel=1e-9)
    assert float(ordinary_is(c["r"], c["e"], c["b"], c["gamma"])) == 0.0
    assert float(weighted_is(c["r"], c["e"], c["b"], c["gamma"])) == 0.0
    assert effective_sample_size(c["e"], c["b"]).tolist() == pytest.approx([9 / 5, 0.0])


# --- golden case 4: a single window is its own discounted return -------------------------------
# r = [1, 2, 3], gamma = 0.9: 1 + 0.9*2 + 0.81*3 = 1 + 1.8 + 2.43 = 5.23 whatever the weights
def test_golden_case4_single_window_is_its_return():
    r = T_([[1.0, 2.0, 3.0]])
    e = T_([[0.9, 0.1, 0.9]])
    b = T_([[0.3, 0.7, 0.2]])
    assert float(step_wis(r, e, b, 0.9)) == pytest.approx(5.23, rel=1e-9)
    assert float(weighted_is(r, e, b, 0.9)) == pytest.approx(5.23, rel=1e-9)
    # PDIS: rho = [3, 3/7, 27/14] -> 3*1 + 0.9*(3/7)*2 + 0.81*(27/14)*3
    assert float(per_decision_is(r, e, b, 0.9)) == pytest.approx(3 + 0.9 * 6 / 7 + 0.81 * 81 / 14, rel=1e-9)


def test_on_policy_wis_equals_mean_return():
    g = torch.Generator().manual_seed(1)
    r = torch.rand(50, 7, generator=g) * 3
    p = torch.rand(50, 7, generator=g) * 0.9 + 0.05
    mean_return = behaviour_value(r, 0.95)
    for fn in (step_wis, per_decision_is, ordinary_is, weighted_is):
        assert float(fn(r, p, p, 0.95)) == pytest.approx(float(mean_return), rel=1e-12)


def test_zero_behaviour_probability_is_rejected():
    r, e = T_([[1.0, 1.0]]), T_([[0.5, 0.5]])
    with pytest.raises(ValueError, match="pi_b"):
        step_wis(r, e, T_([[0.5, 0.0]]), 0.9)
    with pytest.raises(ValueError, match="pi_e"):
        step_wis(r, T_([[1.5, 0.5]]), T_([[0.5, 0.5]]), 0.9)
    with pytest.raises(ValueError, match="n_windows, T"):
        step_wis(r, e, T_([0.5, 0.5]), 0.9)


def test_long_horizon_weights_do_not_overflow():
    # Two windows, constant per-step ratios 1.8 and 0.2: rho_t ratio = 9^(t+1), naive products
    # overflow float64 after ~320 steps. Normalised weight of window 1 at step t:
    # 1 / (1 + 9^-(t+1)); rewards 1 and 0, gamma = 1 -> V = sum_t 1 / (1 + 9^-(t+1)).
    T = 2000
    r = torch.stack([torch.ones(T), torch.zeros(T)])
    e = torch.stack([torch.full((T,), 0.9, dtype=torch.float64), torch.full((T,), 0.1, dtype=torch.float64)])
    b = torch.full((2, T), 0.5, dtype=torch.float64)
    expected = sum(1.0 / (1.0 + 9.0 ** -(t + 1)) for t in range(T))
    assert float(step_wis(r, e, b, 1.0)) == pytest.approx(expected, rel=1e-12)
    assert math.isinf(float(per_decision_is(r, e, b, 1.0)))  # the true value: 1.8^2000 / 2


def test_evaluation_policy_probs():
    q = T_([[0.0, 1.0, 0.5], [2.0, 1.0, 0.0]])
    p = evaluation_policy_probs(q, 0.9)
    assert p.flatten().tolist() == pytest.approx([0.05, 0.9, 0.05, 0.9, 0.05, 0.05])
    assert taken_probs(p, T_([1, 2])).tolist() == pytest.approx([0.9, 0.05])
    p2 = evaluation_policy_probs(T_([[0.3, 0.1]]), 0.9)  # the paper's binary case
    assert p2.flatten().tolist() == pytest.approx([0.9, 0.1])
    with pytest.raises(ValueError):
        taken_probs(p, T_([0, 3]))


def test_evaluation_policy_rejects_non_finite_q():
    # argmax would pick the NaN: [[nan, 1]] must not silently become [0.9, 0.1]
    with pytest.raises(ValueError, match=r"non-finite .* in 2 of 3 rows"):
        evaluation_policy_probs(T_([[float("nan"), 1.0], [0.0, 1.0], [0.0, float("inf")]]), 0.9)


def test_make_windows_shuffled_rows_and_gaps():
    # episode 0: frames 0..4 (5), episode 1: frames 0..2 then a gap then 10..13
    ep = T_([0] * 5 + [1] * 3 + [1] * 4)
    fr = T_([0, 1, 2, 3, 4, 0, 1, 2, 10, 11, 12, 13])
    perm = torch.randperm(12, generator=torch.Generator().manual_seed(0))
    w = make_windows(ep[perm], fr[perm], horizon=3, group=(ep[perm] + 7))
    # sorted sequence: ep0 f0..4 at 0..4, ep1 f0..2 at 5..7, ep1 f10..13 at 8..11
    assert w.starts.tolist() == [0, 1, 2, 5, 8, 9]
    assert w.n_segments == 3 and w.n_short_segments == 0
    assert w.group_ids.tolist() == [7, 8] and w.group.tolist() == [0, 0, 0, 1, 1, 1]
    frames = gather_windows(fr[perm][w.order], w)
    assert frames.tolist() == [[0, 1, 2], [1, 2, 3], [2, 3, 4], [0, 1, 2], [10, 11, 12], [11, 12, 13]]
    with pytest.raises(ValueError, match="duplicate"):
        make_windows(T_([0, 0]), T_([1, 1]), 1)


def _random_fold(seed: int, lengths=(40, 25, 9, 60), n_actions=3, zero_frac=0.02):
    g = torch.Generator().manual_seed(seed)
    ep = torch.cat([torch.full((n,), i) for i, n in enumerate(lengths)])
    fr = torch.cat([torch.arange(n) for n in lengths])
    dialog = ep // 2
    n = ep.numel()
    r = torch.rand(n, generator=g) * 2
    pe = torch.rand(n, generator=g) * 0.95 + 0.05
    pe[torch.rand(n, generator=g) < zero_frac] = 0.0
    pb = torch.rand(n, generator=g) * 0.9 + 0.1
    perm = torch.randperm(n, generator=g)
    return ep[perm], fr[perm], dialog[perm], r[perm], pe[perm], pb[perm]


@pytest.mark.parametrize(
    "horizon,block_elems,factorise,zero_frac",
    [(1, 1 << 19, True, 0.02), (5, 1 << 19, True, 0.02), (20, 1 << 19, True, 0.0), (20, 1 << 19, False, 0.02),
     (5, 7, True, 0.0), (20, 45, True, 0.02), (20, 45, False, 0.0),
     # every pi_e = 0: every final weight is 0, trajectory WIS is 0 (not NaN) in both paths
     (5, 1 << 19, True, 1.0), (5, 45, False, 1.0)],
)
def test_streaming_statistics_match_pure_estimators(horizon, block_elems, factorise, zero_frac):
    ep, fr, dialog, r, pe, pb = _random_fold(3, zero_frac=zero_frac)
    w = make_windows(ep, fr, horizon, group=dialog)
    o = w.order
    R, E, B = gather_windows(r[o], w), gather_windows(pe[o], w), gather_windows(pb[o], w)
    # cumulative-log-ratio construction == direct per-window cumulative product
    direct = log_importance_weights(E, B)
    cum = window_log_weights(pe[o], pb[o], w)
    finite = torch.isfinite(direct)
    assert torch.equal(finite, torch.isfinite(cum))
    assert torch.allclose(direct[finite], cum[finite], rtol=0, atol=1e-10)
    est = estimates(window_statistics(r, pe, pb, w, 0.97, block_elems=block_elems, factorise=factorise))
    assert float(est["step_wis"]) == pytest.approx(float(step_wis(R, E, B, 0.97)), rel=1e-10)
    assert float(est["per_decision_is"]) == pytest.approx(float(per_decision_is(R, E, B, 0.97)), rel=1e-10)
    assert float(est["ordinary_is"]) == pytest.approx(float(ordinary_is(R, E, B, 0.97)), rel=1e-10, abs=1e-12)
    assert float(est["weighted_is"]) == pytest.approx(float(weighted_is(R, E, B, 0.97)), rel=1e-10, abs=1e-12)
    assert float(est["behaviour"]) == pytest.approx(float(behaviour_value(R, 0.97)), rel=1e-10)
    assert est["ess"].tolist() == pytest.approx(effective_sample_size(E, B).tolist(), rel=1e-10)


def test_group_counts_equal_duplicating_windows():
    # Counting dialog 1 twice must equal the pure estimator on windows with dialog 1 repeated.
    ep, fr, dialog, r, pe, pb = _random_fold(4, zero_frac=0.0)
    w = make_windows(ep, fr, 4, group=dialog)
    stats = window_statistics(r, pe, pb, w, 0.9)
    counts = torch.tensor([[1.0, 2.0]])
    o = w.order
    R, E, B = gather_windows(r[o], w), gather_windows(pe[o], w), gather_windows(pb[o], w)
    rep = torch.cat([torch.arange(w.n_windows), torch.nonzero(w.group == 1).squeeze(1)])
    got = estimates(stats, counts)
    assert float(got["step_wis"][0]) == pytest.approx(float(step_wis(R[rep], E[rep], B[rep], 0.9)), rel=1e-10)
    assert float(got["ordinary_is"][0]) == pytest.approx(float(ordinary_is(R[rep], E[rep], B[rep], 0.9)), rel=1e-10)


def test_no_window_fits_raises():
    w = make_windows(T_([0, 0]), T_([0, 1]), 5)
    with pytest.raises(ValueError, match="lower ope.horizon"):
        window_statistics(torch.ones(2), torch.ones(2) * 0.5, torch.ones(2) * 0.5, w, 0.9)


def test_bootstrap_ci_resamples_whole_dialogs():
    from evaluation.bootstrap import bootstrap_ci, dialog_resample_counts
    from evaluation.config import BootstrapConfig

    # 6 dialogs; in dialog d every reward is d, pi_e = pi_b: the estimate is the mean over
    # windows, and the bootstrap distribution must be that of a dialog-level mean.
    lengths = [30] * 6
    ep = torch.cat([torch.full((n,), i) for i, n in enumerate(lengths)])
    fr = torch.cat([torch.arange(n) for n in lengths])
    r = ep.double()
    p = torch.full_like(r, 0.5)
    w = make_windows(ep, fr, 5)
    stats = window_statistics(r, p, p, w, 1.0)
    ci = bootstrap_ci(stats, BootstrapConfig(n_resamples=400, level=0.9, seed=1))
    wis = ci["step_wis"]
    assert wis["value"] == pytest.approx(5 * 2.5)  # mean reward 2.5, 5 undiscounted steps
    assert wis["ci_low"] < wis["value"] < wis["ci_high"]
    # each replicate is 5 * (mean of 6 dialog ids drawn with replacement): matches exactly
    counts = dialog_resample_counts(6, 400, 1)
    want = 5 * (counts @ torch.arange(6.0, dtype=torch.float64)) / 6
    assert torch.allclose(wis["replicates"], want)
    assert wis["se"] == pytest.approx(float(want.std()), rel=1e-9)
    # same seed -> same interval
    again = bootstrap_ci(stats, BootstrapConfig(n_resamples=400, level=0.9, seed=1))["step_wis"]
    assert (again["ci_low"], again["ci_high"]) == (wis["ci_low"], wis["ci_high"])


def test_bootstrap_warns_below_min_dialogs():
    import warnings

    from evaluation.bootstrap import bootstrap_ci
    from evaluation.config import BootstrapConfig

    def stats_for(n_dialogs: int):
        ep = torch.arange(n_dialogs).repeat_interleave(12)
        fr = torch.arange(12).repeat(n_dialogs)
        p = torch.full((12 * n_dialogs,), 0.5)
        return window_statistics(ep.double(), p, p, make_windows(ep, fr, 4), 0.9)

    cfg = BootstrapConfig(n_resamples=20)
    with pytest.warns(RuntimeWarning, match="only 4 dialog"):
        bootstrap_ci(stats_for(4), cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        bootstrap_ci(stats_for(5), cfg)  # 5 = cfg.min_dialogs: no warning


def test_windowed_long_horizon_matches_pure_and_does_not_overflow():
    # Episode 0 is a "V" of log-ratios: 150 frames of ln 1.8 then ln 0.04 (= -3.2 nats each),
    # so C's detrended spread inside a chunk is far above 300 nats: chunks are halved and
    # end on the exact per-step path. Episode 1 is well behaved (factorised path). Both are
    # merged across chunks with the running per-step scale.
    import evaluation.ope as ope

    T = 300
    g = torch.Generator().manual_seed(7)
    lengths = [T + 40, T + 20]
    ep = torch.cat([torch.full((n,), i) for i, n in enumerate(lengths)])
    fr = torch.cat([torch.arange(n) for n in lengths])
    n = ep.numel()
    r = torch.rand(n, generator=g, dtype=torch.float64)
    pb = torch.full((n,), 0.5, dtype=torch.float64)
    pe = torch.rand(n, generator=g, dtype=torch.float64) * 0.4 + 0.3
    pe[:lengths[0]] = torch.where(fr[:lengths[0]] < 150, 0.9, 0.02).double()
    w = make_windows(ep, fr, T, group=ep)
    o = w.order
    R, E, B = gather_windows(r[o], w), gather_windows(pe[o], w), gather_windows(pb[o], w)
    calls = {"stepwise": 0}
    real = ope._chunk_stepwise

    def counting(*a):
        calls["stepwise"] += 1
        return real(*a)

    ope._chunk_stepwise = counting
    try:
        est = estimates(window_statistics(r, pe, pb, w, 0.999))
    finally:
        ope._chunk_stepwise = real
    assert calls["stepwise"] >= 1  # the wide chunk really took the exact path
    assert float(est["step_wis"]) == pytest.approx(float(step_wis(R, E, B, 0.999)), rel=1e-10)
    assert float(est["weighted_is"]) == pytest.approx(float(weighted_is(R, E, B, 0.999)), rel=1e-10)
    assert float(est["per_decision_is"]) == pytest.approx(float(per_decision_is(R, E, B, 0.999)), rel=1e-10)
    assert est["ess"].tolist() == pytest.approx(effective_sample_size(E, B).tolist(), rel=1e-9)
    assert math.isfinite(float(est["step_wis"]))


@pytest.mark.parametrize("horizon,block_elems,factorise", [(5, 1 << 19, True), (5, 45, False), (12, 45, True)])
def test_streaming_statistics_match_pure_estimators_with_gaps_inside_episodes(horizon, block_elems, factorise):
    # every episode has a gap of 3 missing frames after its first 15 (and episode 2, 9 frames
    # long, ends up as runs of 9 < 12): windows never bridge a gap, and the streaming path
    # (cumulative log-ratios across the gap) must still equal the pure functions
    ep, fr, dialog, r, pe, pb = _random_fold(5, lengths=(40, 25, 9, 60))
    fr = torch.where(fr >= 15, fr + 3, fr)
    w = make_windows(ep, fr, horizon, group=dialog)
    o = w.order
    frames = gather_windows(fr[o], w)
    assert bool(((frames[:, 1:] - frames[:, :-1]) == 1).all())  # no window spans the gap
    assert w.n_segments == 7  # episodes 0, 1, 3 split in two; episode 2 (9 frames) is not
    R, E, B = gather_windows(r[o], w), gather_windows(pe[o], w), gather_windows(pb[o], w)
    est = estimates(window_statistics(r, pe, pb, w, 0.97, block_elems=block_elems, factorise=factorise))
    assert float(est["step_wis"]) == pytest.approx(float(step_wis(R, E, B, 0.97)), rel=1e-10)
    assert float(est["per_decision_is"]) == pytest.approx(float(per_decision_is(R, E, B, 0.97)), rel=1e-10)
    assert float(est["weighted_is"]) == pytest.approx(float(weighted_is(R, E, B, 0.97)), rel=1e-10, abs=1e-12)
    assert est["ess"].tolist() == pytest.approx(effective_sample_size(E, B).tolist(), rel=1e-10)
