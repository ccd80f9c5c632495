"""error_exceeds_gain counts the truth's own Monte-Carlo SE (reviewer G, P1-2)."""

from __future__ import annotations

import math

import pytest

from dyad.experiments.evaluate import file_ground_truth
from dyad.experiments.results import FoldResult, RunResults, ope_metric
from dyad.experiments.tables import ope_reliability
from evaluation.config import EvalConfig
from evaluation.diagnostics import error_exceeds_gain


def test_error_within_the_truths_noise_is_not_flagged():
    # NFQ fold 2 of the default run: error 0.82 +- 0.96, claimed gain 1.43 (true 0.61)
    assert error_exceeds_gain(0.82, 1.43) == 1.0  # the old rule, without the SE
    assert not error_exceeds_gain(0.82, 1.43, 0.96, 2.0) == 1.0
    assert math.isnan(error_exceeds_gain(0.82, 1.43, 0.96, 2.0))  # true gain not resolved: undetermined
    # an error far beyond the truth's noise is still flagged
    assert error_exceeds_gain(14.73, 16.60, 1.18, 2.0) == 1.0
    # resolved and small: not flagged (|e| - 2 se = 0.3 - 0.2 < min(3, 2.7); 2 se < 2.7)
    assert error_exceeds_gain(0.3, 3.0, 0.1, 2.0) == 0.0
    with pytest.raises(ValueError, match="error_se and z"):
        error_exceeds_gain(1.0, 2.0, -0.1, 2.0)


def _fold(k: int, e: float, g: float, se: float) -> FoldResult:
    f = FoldResult(algorithm="nfq", fold=k)
    f.metrics.update({ope_metric("step_wis"): 20.0 + g, ope_metric("behaviour"): 20.0, "ope.gain_over_behaviour.value": g,
                      ope_metric("step_wis", "error_full"): e, ope_metric("step_wis", "error_full_se"): se,
                      "ope.step_wis.ess_fraction": 0.2, "ope.min_ess_fraction": 0.001, "ope.error_flag_z": 2.0})
    return f


def test_ope_reliability_applies_the_se_rule():
    r = RunResults()
    r.add(_fold(0, 0.82, 1.43, 0.96))
    r.add(_fold(1, 0.3, 3.0, 0.1))
    rel = ope_reliability(r, "nfq")
    assert rel["error_exceeds_gain_folds"] == 0 and rel["undetermined_folds"] == 1 and rel["truth_folds"] == 1
    assert not rel["unreliable"]
    r.add(_fold(2, 14.73, 16.60, 1.18))
    rel = ope_reliability(r, "nfq")
    assert rel["error_exceeds_gain_folds"] == 1 and rel["unreliable"]


def test_file_ground_truth_files_z_and_uses_the_truths_se():
    result = {"ope": {"step_wis": {"value": 21.43}, "behaviour": {"value": 20.0}}}
    gt = {"value": 20.6, "value_full": 20.61, "value_full_se": 0.96, "behaviour_value_full": 20.0}
    fr = FoldResult(algorithm="nfq", fold=0)
    file_ground_truth(fr, gt, result)
    assert fr.metrics["ope.error_flag_z"] == 2.0
    assert math.isnan(fr.metrics["ope.step_wis.error_exceeds_gain"])  # 0.82 +- 0.96
    assert fr.metrics.get("ope.step_wis.unreliable", 0.0) != 1.0
    cfg = EvalConfig()
    cfg.ope.error_flag_z = 0.0  # config reaches the rule: z = 0 is the old rule
    fr0 = FoldResult(algorithm="nfq", fold=0)
    file_ground_truth(fr0, gt, result, cfg=cfg)
    assert fr0.metrics["ope.step_wis.error_exceeds_gain"] == 1.0 and fr0.metrics["ope.error_flag_z"] == 0.0


def test_error_beyond_the_gain_alone_makes_the_estimate_unreliable(tmp_path, fake_results):
    """A fold with a healthy ESS (0.5) whose error against the truth exceeds the gain: the
    error flag alone marks the estimate (reviewer G P2-5: ``bool(low or exceeds)``)."""
    from dyad.experiments.report import write_report
    from dyad.experiments.tables import ope_table

    for algo in fake_results.algorithms():
        for f in fake_results.of(algo):
            f.metrics.update({"ope.step_wis.ess_fraction": 0.5, "ope.min_ess_fraction": 0.001, "ope.step_wis.low_ess": 0.0})
    bad = next(f for f in fake_results.of("batch_dqn") if f.fold == 0)
    bad.metrics.update({"ope.gain_over_behaviour.value": 16.60, ope_metric("step_wis", "error_full"): 14.73,
                        ope_metric("step_wis", "error_full_se"): 1.18, "ope.error_flag_z": 2.0})
    rel = ope_reliability(fake_results, "batch_dqn")
    assert rel["low_ess_folds"] == 0 and rel["error_exceeds_gain_folds"] == 1 and rel["unreliable"]
    assert next(r for r in ope_table(fake_results)[1] if r["algorithm"] == "batch_dqn")["unreliable"]
    text = write_report(fake_results, tmp_path).read_text()
    table2 = text[text.index("Table 2"):text.index("All estimators")]
    assert "⚠" in next(x for x in table2.splitlines() if x.startswith("| Batch-DQN"))
    assert "⚠" not in next(x for x in table2.splitlines() if x.startswith("| Neural Fitted"))
    assert "Batch-DQN: unreliable estimate" in table2 and "error_flag_z" in table2
