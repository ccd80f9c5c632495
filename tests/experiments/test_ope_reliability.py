"""The report's honesty about OPE: reliability flags, across-fold CIs, pooled RMSE."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dyad.experiments.evaluate import file_ground_truth
from dyad.experiments.report import write_report
from dyad.experiments.results import FoldResult, ope_metric
from dyad.experiments.tables import across_fold_ci, estimator_table, ope_reliability, ope_table


def test_across_fold_ci_golden_t_interval():
    # values 1, 2, 3: mean 2, s = 1, K = 3, t_{0.975, 2} = 4.302652729749464
    lo, hi = across_fold_ci([1.0, 2.0, 3.0])
    half = 4.302652729749464 / math.sqrt(3)
    assert (lo, hi) == pytest.approx((2 - half, 2 + half), rel=1e-12)
    # level 0.9, t_{0.95, 4} = 2.131846786326649, values 0..4: s = sqrt(2.5)
    lo, hi = across_fold_ci([0.0, 1.0, 2.0, 3.0, 4.0], 0.9)
    half = 2.131846786326649 * math.sqrt(2.5) / math.sqrt(5)
    assert (lo, hi) == pytest.approx((2 - half, 2 + half), rel=1e-12)
    assert all(math.isnan(x) for x in across_fold_ci([5.0, float("nan")]))


def test_table2_ci_is_across_folds_not_the_mean_of_fold_bounds(fake_results):
    _, rows = ope_table(fake_results)
    row = next(r for r in rows if r["algorithm"] == "batch_dqn")
    vals = fake_results.values("batch_dqn", ope_metric("step_wis"))
    want = across_fold_ci(vals)
    assert (row["ci_low"], row["ci_high"]) == pytest.approx(want, rel=1e-12)
    # the fixture's per-fold bounds are v -+ 1: their mean would be mean -+ 1 exactly
    assert row["ci_high"] - row["ci_low"] != pytest.approx(2.0)
    assert row["ci_kind"] == "t over 5 folds"
    _, erows = estimator_table(fake_results, ("step_wis",))
    e = next(r for r in erows if r["algorithm"] == "batch_dqn")
    assert (e["ci_low"], e["ci_high"]) == pytest.approx(want, rel=1e-12)


def test_estimator_table_rmse_is_the_root_mean_square_over_folds(fake_results):
    rmses = [0.1, 0.2, 0.3, 0.4, 0.7]
    for f, v in zip(fake_results.of("nfq"), rmses):
        f.metrics[ope_metric("step_wis", "rmse")] = v
    _, erows = estimator_table(fake_results, ("step_wis",))
    e = next(r for r in erows if r["algorithm"] == "nfq")
    assert e["rmse"] == pytest.approx(math.sqrt(np.mean(np.square(rmses))), rel=1e-12)  # 0.3975, not the mean 0.34


def _reviewer_fold() -> tuple[FoldResult, dict, dict]:
    """Reviewer C's default-run fold 0 (batch-DQN, T = 250): step-WIS 18.44, behaviour 24.43,
    full-fold truth 27.21 (error -8.77 against an estimated gain of -5.99), ESS 10 of 56 600."""
    result = {"ope": {"step_wis": {"value": 18.44}, "behaviour": {"value": 24.43}, "per_decision_is": {"value": 24.0}},
              "ope_gain_over_behaviour": {"value": 18.44 - 24.43}}
    gt = {"value": 27.0, "value_full": 27.21, "value_full_se": 0.24, "behaviour_value_full": 24.43}
    fr = FoldResult(algorithm="batch_dqn", fold=0)
    fr.metrics.update({"ope.step_wis.ess_fraction": 10 / 56600, "ope.min_ess_fraction": 0.001, "ope.step_wis.low_ess": 1.0,
                       "ope.step_wis.unreliable": 1.0, ope_metric("step_wis"): 18.44, ope_metric("behaviour"): 24.43,
                       "ope.gain_over_behaviour.value": 18.44 - 24.43})
    return fr, result, gt


def test_file_ground_truth_flags_an_error_larger_than_the_estimated_gain():
    fr, result, gt = _reviewer_fold()
    fr.metrics["ope.step_wis.unreliable"] = 0.0  # as if the ESS were fine: the truth alone must flag it
    file_ground_truth(fr, gt, result)
    assert fr.metrics["ope.step_wis.error_full"] == pytest.approx(18.44 - 27.21)
    assert fr.metrics["ope.step_wis.error_exceeds_gain"] == 1.0  # |-8.77| > |-5.99|
    assert fr.metrics["ope.step_wis.unreliable"] == 1.0
    # PDIS: error 24.0 - 27.21 = -3.21 against a claimed gain 24.0 - 24.43 = -0.43: flagged too
    assert fr.metrics["ope.per_decision_is.error_exceeds_gain"] == 1.0
    assert "ope.behaviour.error_exceeds_gain" not in fr.metrics
    # an estimate whose error is smaller than its claimed gain is not flagged
    fr2, result2, gt2 = _reviewer_fold()
    result2["ope"]["step_wis"]["value"] = 27.0
    result2["ope_gain_over_behaviour"]["value"] = 27.0 - 24.43
    file_ground_truth(fr2, gt2, result2)
    assert fr2.metrics["ope.step_wis.error_exceeds_gain"] == 0.0  # |27.0 - 27.21| < 2.57 and < true 2.78
    # an over-claimed gain: estimated 49.39 - 24.12 = +25.27 against a truth of 24.99 (true gain
    # +0.87): the error +24.40 is below the claimed gain but far above the true one
    fr3, result3, gt3 = _reviewer_fold()
    result3["ope"]["step_wis"]["value"], result3["ope"]["behaviour"]["value"] = 49.39, 24.12
    result3["ope_gain_over_behaviour"]["value"] = 49.39 - 24.12
    gt3.update(value_full=24.99, behaviour_value_full=24.12)
    file_ground_truth(fr3, gt3, result3)
    assert fr3.metrics["ope.step_wis.error_full"] == pytest.approx(24.40)
    assert fr3.metrics["ope.step_wis.error_exceeds_gain"] == 1.0


def test_report_warns_next_to_an_unreliable_estimate(tmp_path, fake_results):
    # fold 0 of batch_dqn: an ESS fraction far below the threshold; nfq: all fine
    for algo in fake_results.algorithms():
        for f in fake_results.of(algo):
            f.metrics.update({"ope.step_wis.ess_fraction": 0.2, "ope.min_ess_fraction": 0.001, "ope.step_wis.low_ess": 0.0})
    bad = next(f for f in fake_results.of("batch_dqn") if f.fold == 0)
    bad.metrics.update({"ope.step_wis.ess_fraction": 1.8e-4, "ope.step_wis.low_ess": 1.0})
    rel = ope_reliability(fake_results, "batch_dqn")
    assert rel["unreliable"] and rel["low_ess_folds"] == 1 and rel["folds"] == 5
    assert not ope_reliability(fake_results, "nfq")["unreliable"]
    # without the stored flag it is derived from the ESS fraction and the threshold
    del bad.metrics["ope.step_wis.low_ess"]
    assert ope_reliability(fake_results, "batch_dqn")["low_ess_folds"] == 1
    text = write_report(fake_results, tmp_path).read_text()
    table2 = text[text.index("Table 2"):text.index("All estimators")]
    line = next(x for x in table2.splitlines() if x.startswith("| Batch-DQN"))
    assert "⚠" in line
    assert "⚠" not in next(x for x in table2.splitlines() if x.startswith("| Neural Fitted"))
    assert "Batch-DQN: unreliable estimate" in table2 and "1 of 5 folds" in table2 and "min_ess_fraction" in table2


def test_reliability_and_error_exceeds_gain_helpers():
    from evaluation.diagnostics import error_exceeds_gain, reliability

    r = reliability(10 / 56600, 0.001)
    assert r["low_ess"] and "0.001" in r["reasons"][0]
    assert not reliability(0.001, 0.001)["low_ess"]  # at the threshold: not flagged
    assert reliability(float("nan"), 0.001)["low_ess"]
    with pytest.raises(ValueError, match="min_ess_fraction"):
        reliability(0.1, 1.5)
    assert error_exceeds_gain(-8.77, -5.99) == 1.0 and error_exceeds_gain(0.2, 2.5) == 0.0
    # claimed +25.27, error +24.40: true gain +0.87 < error -> flagged; claimed 3, error 1: true 2 > 1 -> not
    assert error_exceeds_gain(24.40, 25.27) == 1.0 and error_exceeds_gain(1.0, 3.0) == 0.0
    assert math.isnan(error_exceeds_gain(float("nan"), 1.0))
