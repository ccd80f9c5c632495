"""The fold pipeline: schema outputs, results JSON/CSV, shared windows across policies."""

from __future__ import annotations

import csv
import json
import math

import pytest
import torch

from dyad.mdp import schema
from evaluation.config import BehaviourConfig, BootstrapConfig, EvalConfig, OPEConfig
from evaluation.evaluate import evaluate_fold, evaluate_policy, flat_metrics, prepare_fold, save_results
from evaluation.ope import ESTIMATORS, gather_windows, step_wis

from .helpers import feature0_q, tiny_fold

NAMES = ("none", "laugh")


def _cfg() -> EvalConfig:
    return EvalConfig(
        behaviour=BehaviourConfig(k=15),
        ope=OPEConfig(horizon=20, gamma=0.95),
        bootstrap=BootstrapConfig(n_resamples=200, min_dialogs=3),  # the tiny folds: 3 test dialogs
    )


def test_evaluate_policy_schema_outputs_and_consistency():
    train, test = tiny_fold(6, seed=1), tiny_fold(3, seed=2, dialog_offset=10)
    cfg = _cfg()
    ctx = prepare_fold(train, test, 2, cfg)
    res, out = evaluate_policy(feature0_q, ctx, cfg, action_names=NAMES, hop_s=0.025)
    n = test.batch_size[0]
    assert out.get(schema.EVAL_PI_E).shape == (n, 2) and out.get(schema.EVAL_PI_B).shape == (n, 2)
    assert out.get(schema.EVAL_BELLMAN_ERROR).shape == (n, 1)
    greedy = out.get(schema.EVAL_GREEDY_ACTION)
    assert torch.equal(greedy, (test.get("observation")[:, 0] > 0).long())
    pe = out.get(schema.EVAL_PI_E_TAKEN)[:, 0]
    want = torch.where(greedy == test.get("action"), 0.9, 0.1).double()
    assert torch.allclose(pe, want)
    # the pipeline's step-WIS equals the pure eq.-3 function on the materialised windows
    w = ctx.windows
    o = w.order
    r = test.get(schema.REWARD).reshape(-1)[o]
    ref = step_wis(gather_windows(r, w), gather_windows(pe[o], w), gather_windows(ctx.pi_b_taken[o], w), 0.95)
    assert res["ope"]["step_wis"]["value"] == pytest.approx(float(ref), rel=1e-10)
    # 3 dialogs x 2 agents x (120 - 20 + 1) windows
    assert res["windows"]["n_windows"] == 6 * 101 and res["windows"]["n_dialogs"] == 3
    # r = 0.2 + 0.3 a: the behaviour laughs half the time (0.35 per step), "always laugh" at
    # 0.9 earns 0.47 per step and "never" 0.23; sum_t 0.95^t over 20 steps = 12.83
    disc = sum(0.95**t for t in range(20))
    assert res["ope"]["behaviour"]["value"] == pytest.approx(0.35 * disc, rel=0.05)
    always = evaluate_policy(lambda td: torch.tensor([[0.0, 1.0]]).expand(td.batch_size[0], 2), ctx, cfg, action_names=NAMES, hop_s=0.025)[0]
    never = evaluate_policy(lambda td: torch.tensor([[1.0, 0.0]]).expand(td.batch_size[0], 2), ctx, cfg, action_names=NAMES, hop_s=0.025)[0]
    assert always["ope"]["step_wis"]["value"] == pytest.approx(0.47 * disc, rel=0.1)
    assert never["ope"]["step_wis"]["value"] == pytest.approx(0.23 * disc, rel=0.1)
    assert always["ope_gain_over_behaviour"]["ci_low"] > 0 > never["ope_gain_over_behaviour"]["ci_high"]
    for est in ESTIMATORS:
        e = res["ope"][est]
        assert e["ci_low"] <= e["value"] <= e["ci_high"] or est == "ordinary_is"
    assert len(res["diagnostics"]["ess"]) == 20
    assert 1.0 <= res["diagnostics"]["ess_final"] <= 6 * 101
    assert res["naturalness"]["laugh"]["policy"]["count"] > 0
    assert ctx.behaviour_report["loglik"]["loglik_gain"] > 0


def test_evaluate_fold_and_save_results(tmp_path):
    train, test = tiny_fold(6, seed=1), tiny_fold(3, seed=2, dialog_offset=10)
    res = evaluate_fold({"f0": feature0_q, "never": lambda td: torch.tensor([[1.0, 0.0]]).expand(td.batch_size[0], 2)},
                        train, test, _cfg(), action_names=NAMES, hop_s=0.025)
    # identical windows and dialog draws: behaviour value identical across policies
    b = [p["ope"]["behaviour"]["value"] for p in res["policies"].values()]
    assert b[0] == b[1]
    assert math.isnan(res["policies"]["never"]["naturalness"]["laugh"]["kl"])
    jpath, cpath = save_results(res, tmp_path)
    doc = json.loads(jpath.read_text())  # strict JSON (NaN written as null)
    assert doc["policies"]["never"]["naturalness"]["laugh"]["kl"] is None
    rows = list(csv.DictReader(cpath.open()))
    m = {(r["policy"], r["metric"]): r["value"] for r in rows}
    assert float(m[("f0", "ope.step_wis.value")]) == pytest.approx(res["policies"]["f0"]["ope"]["step_wis"]["value"])
    assert set(flat_metrics(res["policies"]["f0"])) >= {"bellman_residual", "ope.step_wis.ci_low", "naturalness.laugh.kl"}
    assert not list(tmp_path.glob("*.tmp"))


def test_estimator_errors_use_the_kept_bootstrap_replicates():
    from evaluation.ground_truth import estimator_errors

    train, test = tiny_fold(6, seed=1), tiny_fold(3, seed=2, dialog_offset=10)
    cfg = _cfg()
    ctx = prepare_fold(train, test, 2, cfg)
    res, _ = evaluate_policy(feature0_q, ctx, cfg, action_names=NAMES, hop_s=0.025)
    truth = res["ope"]["behaviour"]["value"]
    err = estimator_errors(res["ope"], truth)
    reps = res["ope"]["step_wis"]["replicates"]
    want = float(torch.sqrt(((reps - truth) ** 2).mean()))
    assert err["step_wis"]["rmse"] == pytest.approx(want)
    assert err["step_wis"]["rmse"] >= abs(err["step_wis"]["bias"]) * 0.5
    assert err["behaviour"]["bias"] == 0.0


def test_on_a_real_memmapped_dataset_fold(tmp_path):
    """The MDP stage's own dataset and LOSO fold (memmap, [N, 1] reward/done, id tables)."""
    from dyad.mdp.dataset import build_dataset_from_arrays
    from dyad.mdp.folds import loso_fold, normalize_td
    from dyad.mdp.synthetic import synthetic_corpus_arrays

    arrays = synthetic_corpus_arrays(5, 2, n_frames=150, n_features=8, seed=3)
    ds = build_dataset_from_arrays(arrays, feature_names=[f"f{i}" for i in range(8)], action_names=NAMES,
                                   cache_dir=tmp_path)
    fold = loso_fold(ds, 0)
    train, test = normalize_td(fold.normalizer, fold.train), normalize_td(fold.normalizer, fold.test)
    cfg = EvalConfig(behaviour=BehaviourConfig(k=10), ope=OPEConfig(horizon=25), bootstrap=BootstrapConfig(n_resamples=50))
    res = evaluate_fold({"f0": feature0_q}, train, test, cfg, action_names=NAMES, hop_s=0.025)
    p = res["policies"]["f0"]
    n_test = test.batch_size[0]
    assert p["n_test"] == n_test and p["windows"]["n_dialogs"] == 2  # session s0's two dialogs
    # windows: per trajectory of L transitions, L - 25 + 1
    ep = test.get("episode")
    want = sum(max(0, int((ep == e).sum()) - 24) for e in ep.unique())
    assert p["windows"]["n_windows"] == want
    assert all(math.isfinite(p["ope"][e]["value"]) for e in ESTIMATORS)
    save_results(res, tmp_path / "run")


def test_bellman_residual_uses_the_training_gamma_when_given():
    """The Bellman residual is eq. 2 with the gamma the network was trained with, not the OPE
    discount (Table 1 must not mix them); it is recorded with the result."""
    from evaluation.bellman import bellman_residual

    train, test = tiny_fold(4, seed=1), tiny_fold(2, seed=2, dialog_offset=10)
    cfg = _cfg()  # ope.gamma = 0.95
    ctx = prepare_fold(train, test, 2, cfg)
    default, _ = evaluate_policy(feature0_q, ctx, cfg, action_names=NAMES, hop_s=0.025)
    trained, _ = evaluate_policy(feature0_q, ctx, cfg, action_names=NAMES, hop_s=0.025, bellman_gamma=0.5)
    assert default["bellman_gamma"] == 0.95 and trained["bellman_gamma"] == 0.5
    assert default["bellman_residual"] == pytest.approx(bellman_residual(feature0_q, test, 0.95), rel=1e-12)
    assert trained["bellman_residual"] == pytest.approx(bellman_residual(feature0_q, test, 0.5), rel=1e-12)
    assert abs(trained["bellman_residual"] - default["bellman_residual"]) > 1e-3
    # the OPE numbers keep the OPE discount
    assert trained["ope"]["step_wis"]["value"] == default["ope"]["step_wis"]["value"]
    assert flat_metrics(trained)["bellman_residual.gamma"] == 0.5
    with pytest.raises(ValueError, match="bellman_gamma"):
        evaluate_policy(feature0_q, ctx, cfg, action_names=NAMES, hop_s=0.025, bellman_gamma=1.5)


def test_fold_evaluation_file_keeps_the_diagnostics_and_the_behaviour_report(tmp_path):
    """folds/<algo>/evaluation_fold_<k>.json holds what the flat metrics drop (the whole ESS
    curve, the weight quantiles, pi_b's reliability tables, the per-window truth), and a resumed
    job gets the same behaviour_model.* metrics back from it (only under the same config hash)."""
    from dyad.experiments.evaluate import behaviour_metrics, save_fold_evaluation, saved_behaviour_report

    cfg = EvalConfig(behaviour=BehaviourConfig(k=15), ope=OPEConfig(horizon=20, gamma=0.95),
                     bootstrap=BootstrapConfig(n_resamples=50))
    ctx = prepare_fold(tiny_fold(4, seed=1), tiny_fold(2, seed=2, dialog_offset=10), 2, cfg)
    res, _ = evaluate_policy(feature0_q, ctx, cfg, action_names=NAMES, hop_s=0.025)
    gt = {"value": 1.0, "window_values": [0.5, 1.5]}
    jpath, cpath = save_fold_evaluation(tmp_path / "folds" / "nfq", 3, "nfq", res, config_hash="abc",
                                        behaviour_report=ctx.behaviour_report, ground_truth=gt)
    assert jpath == tmp_path / "folds" / "nfq" / "evaluation_fold_3.json" and cpath.is_file()
    doc = json.loads(jpath.read_text())
    assert doc["config_hash"] == "abc" and doc["fold"] == 3
    d = doc["policies"]["nfq"]["diagnostics"]
    assert d["ess"] == pytest.approx(res["diagnostics"]["ess"]) and len(d["ess"]) == 20  # the whole per-step curve
    assert d["log10_weight_quantiles"] == pytest.approx(res["diagnostics"]["log10_weight_quantiles"])
    assert len(d["relative_weight_quantiles"]) == len(cfg.ope.weight_quantiles)
    cal = doc["behaviour_model"]["calibration"]
    assert set(cal) == {"0", "1"} and len(cal["1"]["bins"]) == cfg.behaviour.calibration_bins
    assert sum(b["count"] for b in cal["1"]["bins"]) == ctx.test_td.batch_size[0]
    assert doc["ground_truth"]["window_values"] == [0.5, 1.5]
    assert "replicates" not in json.dumps(doc)
    # resume: the report comes back from the file of a matching config only
    fold_dir = tmp_path / "folds"
    got = saved_behaviour_report(fold_dir, 3, {"batch_dqn": "zzz", "nfq": "abc"})
    assert got is not None
    want = behaviour_metrics({}, ctx.behaviour_report)
    assert "behaviour_model.calibration.ece" in want and behaviour_metrics({}, got) == pytest.approx(want)
    assert saved_behaviour_report(fold_dir, 3, {"nfq": "other config"}) is None
    assert saved_behaviour_report(fold_dir, 4, {"nfq": "abc"}) is None


def _flipped_fold(n_dialogs: int, seed: int, sign: float, dialog_offset: int = 0):
    """tiny_fold whose logged action follows ``sign * feature 0`` (deterministically)."""
    td = tiny_fold(n_dialogs, seed=seed, dialog_offset=dialog_offset)
    td.set(schema.ACTION, (sign * td.get("observation")[:, 0] > 0).long())
    return td


def test_behaviour_model_is_fit_on_the_training_fold_only():
    # training fold: action 1 iff x0 > 0; test fold: action 1 iff x0 < 0. A pi_b fit on the
    # training fold predicts the test actions worse than the marginal rate (gain < 0); one fit
    # on the test fold would predict them well (gain > 0).
    train, test = _flipped_fold(4, 1, +1.0), _flipped_fold(2, 2, -1.0, dialog_offset=10)
    ctx = prepare_fold(train, test, 2, _cfg())
    assert ctx.behaviour_report["n_train"] == train.batch_size[0]
    assert ctx.behaviour_report["loglik"]["loglik_gain"] < -1.0
    # pi_b of a test row with a large x0 favours the training fold's action 1
    x0 = test.get("observation")[:, 0]
    assert float(ctx.pi_b[x0 > 1.0, 1].mean()) > 0.8


def test_loglik_gain_at_or_below_zero_warns():
    train, test = _flipped_fold(4, 1, +1.0), _flipped_fold(2, 2, -1.0, dialog_offset=10)
    with pytest.warns(RuntimeWarning, match="log-likelihood gain"):
        prepare_fold(train, test, 2, _cfg())


def test_hop_s_is_required():
    train, test = tiny_fold(6, seed=1), tiny_fold(3, seed=2, dialog_offset=10)
    ctx = prepare_fold(train, test, 2, _cfg())
    with pytest.raises(TypeError, match="hop_s"):
        evaluate_policy(feature0_q, ctx, _cfg(), action_names=NAMES)
    # durations scale with the hop: the same segments at 100 Hz are 0.4x as long as at 40 Hz
    a = evaluate_policy(feature0_q, ctx, _cfg(), action_names=NAMES, hop_s=0.025)[0]["naturalness"]["laugh"]["policy"]
    b = evaluate_policy(feature0_q, ctx, _cfg(), action_names=NAMES, hop_s=0.01)[0]["naturalness"]["laugh"]["policy"]
    assert b["mean"] == pytest.approx(0.4 * a["mean"], rel=1e-9) and b["count"] == a["count"]


def test_low_ess_flag_ess_curve_and_n_invalid_in_the_metrics(tmp_path):
    import dataclasses
    import warnings

    train, test = tiny_fold(6, seed=1), tiny_fold(3, seed=2, dialog_offset=10)
    cfg = _cfg()
    ctx = prepare_fold(train, test, 2, cfg)
    ok_cfg = dataclasses.replace(cfg, ope=dataclasses.replace(cfg.ope, min_ess_fraction=0.0, ess_curve_fractions=[0.0, 0.5]))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        ok = evaluate_policy(feature0_q, ctx, ok_cfg, action_names=NAMES, hop_s=0.025)[0]
    m = flat_metrics(ok)
    assert m["ope.step_wis.low_ess"] == 0.0 and m["ope.min_ess_fraction"] == 0.0 and m["ope.step_wis.unreliable"] == 0.0
    # T = 20: steps round(0.5 * 19) = 10 (banker's rounding of 9.5) and 0 only
    assert sorted(k for k in m if k.startswith("ope.step_wis.ess.step_")) == ["ope.step_wis.ess.step_0", "ope.step_wis.ess.step_10"]
    frac = ok["diagnostics"]["ess_fraction_final"]
    strict = dataclasses.replace(cfg, ope=dataclasses.replace(cfg.ope, min_ess_fraction=min(1.0, frac * 1.01)))
    with pytest.warns(RuntimeWarning, match="min_ess_fraction"):
        low = evaluate_policy(feature0_q, ctx, strict, action_names=NAMES, hop_s=0.025)[0]
    assert low["reliability"]["low_ess"] and flat_metrics(low)["ope.step_wis.low_ess"] == 1.0
    for est in ESTIMATORS:
        assert m[f"ope.{est}.n_invalid"] == float(ok["ope"][est]["n_invalid"])
    _, cpath = save_results({"policies": {"f0": ok}}, tmp_path)
    rows = {(r["policy"], r["metric"]): r["value"] for r in csv.DictReader(cpath.open())}
    assert ("f0", "ope.step_wis.n_invalid") in rows and ("f0", "ope.step_wis.low_ess") in rows


def test_fold_with_few_dialogs_gets_a_block_bootstrap_or_nan():
    import dataclasses

    train, test = tiny_fold(6, seed=1), tiny_fold(2, n_frames=400, seed=2, dialog_offset=10)
    cfg = _cfg()  # min_dialogs = 3: 2 test dialogs are too few
    blocked = dataclasses.replace(cfg, bootstrap=dataclasses.replace(cfg.bootstrap, block_frames=40, min_blocks=10))
    with pytest.warns(RuntimeWarning, match="block bootstrap"):
        ctx = prepare_fold(train, test, 2, blocked)
    # 2 dialogs x ceil(381 window starts / 40) = 2 x 10 blocks (each holds both agents' windows)
    assert ctx.resampling["unit"] == "block" and ctx.resampling["n_units"] == 20 and ctx.windows.n_groups == 20
    res = evaluate_policy(feature0_q, ctx, blocked, action_names=NAMES, hop_s=0.025)[0]
    assert res["windows"]["n_dialogs"] == 2 and res["resampling"]["unit"] == "block"
    e = res["ope"]["step_wis"]
    assert e["ci_low"] < e["value"] < e["ci_high"] and e["resampling"] == "block"
    assert flat_metrics(res)["ope.bootstrap.block_units"] == 1.0
    none = dataclasses.replace(cfg, bootstrap=dataclasses.replace(cfg.bootstrap, few_dialogs="nan"))
    with pytest.warns(RuntimeWarning, match="few_dialogs=nan"):
        ctx = prepare_fold(train, test, 2, none)
    res = evaluate_policy(feature0_q, ctx, none, action_names=NAMES, hop_s=0.025)[0]
    assert math.isnan(res["ope"]["step_wis"]["ci_low"]) and math.isnan(res["ope_gain_over_behaviour"]["ci_low"])
    assert "2 dialog(s)" in res["resampling"]["reason"] and flat_metrics(res)["ope.bootstrap.no_interval"] == 1.0


def test_saved_behaviour_report_names_an_unreadable_file(tmp_path):
    from dyad.experiments.evaluate import saved_behaviour_report

    d = tmp_path / "folds" / "nfq"
    d.mkdir(parents=True)
    (d / "evaluation_fold_0.json").write_text('{"config_hash": "abc", "behaviour_mod')
    with pytest.raises(ValueError, match=r"evaluation_fold_0\.json: unreadable fold evaluation file"):
        saved_behaviour_report(tmp_path / "folds", 0, {"nfq": "abc"})


def test_large_calibration_error_warns():
    import dataclasses

    train, test = tiny_fold(6, seed=1), tiny_fold(3, seed=2, dialog_offset=10)
    cfg = _cfg()
    strict = dataclasses.replace(cfg, behaviour=dataclasses.replace(cfg.behaviour, max_ece=0.0))
    with pytest.warns(RuntimeWarning, match=r"expected calibration error .* above behaviour.max_ece=0.0"):
        prepare_fold(train, test, 2, strict)
