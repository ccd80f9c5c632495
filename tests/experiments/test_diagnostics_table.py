"""The Diagnostics table: across-fold gain CI, pooled SEs, the unreliable mark, notes, zero noise."""

from __future__ import annotations

import math

import pytest

from dyad.experiments.report import render_diagnostics
from dyad.experiments.results import FoldResult, RunResults, ope_metric
from dyad.experiments.tables import across_fold_ci, diagnostics_table, fmt

# reviewer G's default run, offline DQN: five per-fold gains and their per-fold bootstrap bounds
GAINS = [12.03, -1.28, 3.40, 20.98, 15.36]
TRUE_GAIN_SE = [0.9, 1.0, 1.1, 0.95, 0.9]


def _results(gains=GAINS) -> RunResults:
    r = RunResults()
    for k, g in enumerate(gains):
        f = FoldResult(algorithm="dqn", fold=k)
        f.metrics.update({"ope.gain_over_behaviour.value": g, "ope.gain_over_behaviour.ci_low": g - 1.0,
                          "ope.gain_over_behaviour.ci_high": g + 1.0, "ground_truth.gain": 0.9,
                          "ground_truth.gain_se": TRUE_GAIN_SE[k], "ground_truth.value_se": 0.5,
                          ope_metric("step_wis"): 20.0 + g, ope_metric("behaviour"): 20.0,
                          "ope.step_wis.ess_fraction": 0.2, "ope.min_ess_fraction": 0.001})
        r.add(f)
    return r


def test_gain_ci_is_the_t_interval_of_the_per_fold_gains_not_the_mean_of_bounds():
    _, rows = diagnostics_table(_results())
    row = next(x for x in rows if x["algorithm"] == "dqn")
    want = across_fold_ci(GAINS)
    assert (row["gain_ci_low"], row["gain_ci_high"]) == pytest.approx(want, rel=1e-12)
    assert want == pytest.approx((-1.08, 21.27), abs=0.01)  # reviewer G's hand value
    assert row["gain_ci_kind"] == "t over 5 folds"
    # the mean of the per-fold bounds would be mean -+ 1
    assert row["gain_ci_high"] - row["gain_ci_low"] > 10


def test_gain_ci_of_one_fold_is_its_bootstrap_interval():
    _, rows = diagnostics_table(_results([4.0]))
    row = next(x for x in rows if x["algorithm"] == "dqn")
    assert (row["gain_ci_low"], row["gain_ci_high"]) == (3.0, 5.0) and row["gain_ci_kind"] == "bootstrap, 1 fold"


def test_se_columns_are_the_se_of_the_across_fold_mean():
    _, rows = diagnostics_table(_results())
    row = next(x for x in rows if x["algorithm"] == "dqn")
    assert row["ground_truth_gain_se"] == pytest.approx(math.sqrt(sum(s * s for s in TRUE_GAIN_SE)) / 5, rel=1e-12)
    assert row["ground_truth_se"] == pytest.approx(math.sqrt(5 * 0.25) / 5, rel=1e-12)


def test_unreliable_gain_is_marked_in_the_diagnostics():
    r = _results()
    text = "\n".join(render_diagnostics(r))
    assert "⚠" not in next(x for x in text.splitlines() if x.startswith("| Offline DQN"))
    r.of("dqn")[2].metrics["ope.step_wis.ess_fraction"] = 1e-5  # one low-ESS fold
    _, rows = diagnostics_table(r)
    assert next(x for x in rows if x["algorithm"] == "dqn")["unreliable"]
    text = "\n".join(render_diagnostics(r))
    assert "⚠" in next(x for x in text.splitlines() if x.startswith("| Offline DQN"))
    assert "t over 5 folds" in text


def test_float_noise_prints_as_zero():
    assert fmt(-1.421e-15) == "0.0000" and fmt(0.0) == "0.0000"
    assert fmt(2e-6) == "2.000e-06"  # a real small number keeps its digits


def test_behaviour_model_warnings_reach_the_report():
    from dyad.experiments.evaluate import behaviour_metrics
    from dyad.experiments.results import BEHAVIOUR

    r = _results()
    before = "\n".join(render_diagnostics(r))
    assert "marginal rate" not in before and "miscalibrated" not in before
    reports = [{"loglik": {"loglik_gain": -0.002}, "calibration": {"laugh": {"ece": 0.03}}, "config": {"max_ece": 0.1}},
               {"loglik": {"loglik_gain": 0.05}, "calibration": {"laugh": {"ece": 0.25}}, "config": {"max_ece": 0.1}},
               {"loglik": {"loglik_gain": 0.05}, "calibration": {"laugh": {"ece": 0.02}}, "config": {"max_ece": 0.1}}]
    for k, rep in enumerate(reports):
        f = FoldResult(algorithm=BEHAVIOUR, fold=k)
        f.metrics.update(behaviour_metrics({}, rep))
        r.add(f)
    assert r.of(BEHAVIOUR)[1].metrics["behaviour_model.max_ece"] == 0.1
    text = "\n".join(render_diagnostics(r))
    assert "no better than the marginal rate** in 1 of 3 folds" in text and "fold 0: -0.0020" in text
    assert "miscalibrated** in 1 of 3 folds" in text and "fold 1: 0.2500 for action laugh" in text
    assert "max_ece` = 0.1000" in text
