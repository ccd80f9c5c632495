"""The report writer: tables beside the paper's numbers, CSV/JSON, figures, round trip."""

from __future__ import annotations

import csv
import json
import math

from dyad.experiments.report import table_numbers, write_report
from dyad.experiments.results import METRIC_BELLMAN, RunResults
from dyad.experiments.tables import PAPER_BELLMAN, bellman_table, naturalness_table, ope_table


def test_tables_compute_fold_statistics(fake_results):
    _, rows = bellman_table(fake_results)
    by = {r["algorithm"]: r for r in rows}
    vals = fake_results.values("batch_dqn", METRIC_BELLMAN)
    assert by["batch_dqn"]["folds"] == 5
    assert math.isclose(by["batch_dqn"]["bellman_residual_mean"], sum(vals) / 5)
    assert by["batch_dqn"]["paper_mean"] == PAPER_BELLMAN["batch_dqn"][0]
    assert math.isnan(by["dqn"]["paper_mean"])
    _, rows = ope_table(fake_results)
    assert rows[0]["algorithm"] == "behaviour" and rows[0]["paper_value"] == 23.15
    assert math.isclose(next(r for r in rows if r["algorithm"] == "nfq")["ground_truth"], 24.5)
    _, rows = naturalness_table(fake_results, "laugh")
    human = rows[0]
    assert human["algorithm"] == "human" and human["segments"] == 100 and human["paper_max"] == 9.17
    pooled = [d for f in fake_results.of("human") for d in f.durations["laugh"]]
    assert math.isclose(human["max"], max(pooled))


def test_write_report_files_and_round_trip(tmp_path, fake_results):
    report = write_report(fake_results, tmp_path, config={"seed": 3, "algorithm": {"name": "x"}})
    text = report.read_text()
    assert "Table 1" in text and "Table 2" in text and "Table 3" in text
    assert "0.0571 ± 0.0097" in text and "23.15" in text and "198.45" in text
    for name in ("results.json", "metrics.csv", "history.csv", "config.yaml", "versions.json",
                 "figures/bellman_residual_vs_epoch.png", "figures/laugh_durations.png", "figures/timeline.png",
                 "tables/ope.csv", "tables/naturalness_laugh.csv"):
        assert (tmp_path / name).is_file(), name
    assert (tmp_path / "figures/timeline.png").stat().st_size > 5000
    back = RunResults.load(tmp_path / "results.json")
    assert back.values("nfq", METRIC_BELLMAN) == fake_results.values("nfq", METRIC_BELLMAN)
    rows = list(csv.DictReader((tmp_path / "metrics.csv").open()))
    assert len(rows) == sum(len(f.metrics) for f in fake_results.folds)
    versions = json.loads((tmp_path / "versions.json").read_text())
    assert versions["packages"]["torch"]
    nums = table_numbers(back)
    assert all(math.isfinite(x) for v in nums.values() for x in v) and all(nums.values())


def test_undefined_numbers_show_as_dash_not_nan(tmp_path, fake_results):
    for f in fake_results.of("nfq"):
        f.metrics[METRIC_BELLMAN] = float("nan")
    text = write_report(fake_results, tmp_path).read_text()
    assert "nan" not in text.lower().replace("financ", "")
    back = RunResults.load(tmp_path / "results.json")
    assert all(math.isnan(v) for v in back.values("nfq", METRIC_BELLMAN))


def test_report_lists_the_corpus_skips(tmp_path, fake_results):
    from dyad.experiments.pipeline import report_skips
    from dyad.corpus.model import Corpus, Skip

    corpus = Corpus("c", [], skipped=[Skip("turns.tsv", 12, "end before start"), Skip("b.wav", None, "unreadable")])
    fake_results.meta["corpus"] = {"reader": "generic", "skipped": report_skips(corpus)}
    text = write_report(fake_results, tmp_path).read_text()
    assert "**2 item(s) skipped**" in text and "`turns.tsv:12: end before start`" in text
    fake_results.meta["corpus"]["skipped"] = report_skips(Corpus("c", []))
    assert "nothing skipped" in write_report(fake_results, tmp_path).read_text()


def _truth_on_fold_0(r: RunResults) -> RunResults:
    """Ground truth on 8 sampled windows of fold 0 only (the default ground_truth_folds=[0])."""
    from dyad.experiments.results import BEHAVIOUR, ope_metric, truth_metric

    r.meta["ground_truth_folds"] = [0]
    for algo in [BEHAVIOUR, *r.algorithms()]:
        for f in r.of(algo):
            for key in [k for k in f.metrics if k.startswith("ground_truth.") or k.endswith((".bias", ".rmse"))]:
                del f.metrics[key]
            if f.fold != 0:
                continue
            est = "behaviour" if algo == BEHAVIOUR else "step_wis"
            f.metrics[truth_metric()] = 40.0
            f.metrics[truth_metric("se")] = 0.5
            f.metrics[truth_metric("n_windows")] = 8.0
            f.metrics[truth_metric("n_windows_total")] = 500.0
            f.metrics[f"ground_truth.ope.{est}.value"] = 41.5   # far from the all-window V (~24)
            if algo != BEHAVIOUR:
                for e in ("step_wis", "per_decision_is", "ordinary_is"):
                    f.metrics[f"ground_truth.ope.{e}.value"] = 41.5
                    f.metrics[ope_metric(e, "bias")] = 1.5
                    f.metrics[ope_metric(e, "rmse")] = 2.0
    return r


def test_table2_puts_the_truth_beside_the_estimate_on_the_same_windows(tmp_path, fake_results):
    """The truth covers 8 windows of fold 0: it sits beside the estimate on those windows, and
    the all-window V (mean over 5 folds) is a separate column."""
    from dyad.experiments.results import BEHAVIOUR, ope_metric
    from dyad.experiments.tables import estimator_table

    r = _truth_on_fold_0(fake_results)
    _, rows = ope_table(r)
    by = {x["algorithm"]: x for x in rows}
    for algo in ("nfq", "batch_dqn", BEHAVIOUR):
        row = by[algo]
        est = "behaviour" if algo == BEHAVIOUR else "step_wis"
        all_windows = r.values(algo, ope_metric(est))
        assert len(all_windows) == 5 and math.isclose(row["value"], sum(all_windows) / 5)
        assert row["truth_folds"] == 1 and row["truth_windows"] == 8
        assert row["ground_truth"] == 40.0 and row["value_on_truth_windows"] == 41.5
        assert math.isclose(row["bias_on_truth_windows"], 1.5)
        assert abs(row["value"] - row["ground_truth"]) > 10  # the two numbers the old table put side by side
    text = write_report(r, tmp_path).read_text()
    table2 = text[text.index("Table 2"):text.index("All estimators")]
    assert "V on the truth's windows" in table2 and "V, all windows" in table2
    assert "1 ground-truth fold(s) only" in table2 and "s0: 8 sampled of 500 windows" in table2
    assert "from the same windows" not in text
    # the estimator table: per-fold matched bias (1.5), not the full-fold V minus the truth (~ -16)
    _, erows = estimator_table(r, ("step_wis", "per_decision_is"))
    for e in erows:
        assert e["bias"] == 1.5 and e["rmse"] == 2.0 and e["truth_folds"] == 1 and e["value_on_truth_windows"] == 41.5
    nums = table_numbers(RunResults.load(tmp_path / "results.json"))
    assert len(nums["ground_truth"]) == 4 + 3 + 4 + 4 and all(math.isfinite(x) for x in nums["ground_truth"])


def test_table2_and_estimator_table_show_the_full_fold_truth(tmp_path, fake_results):
    """The control-variate truth over all windows of fold 0 sits beside the all-window V of the
    same fold (with its SE), and the error is that V minus it; the captions say what it is."""
    from dyad.experiments.results import BEHAVIOUR, ope_metric, truth_metric
    from dyad.experiments.tables import estimator_table

    r = _truth_on_fold_0(fake_results)
    for algo in [BEHAVIOUR, *r.algorithms()]:
        f = next(x for x in r.of(algo) if x.fold == 0)
        f.metrics[truth_metric("value_full")] = 22.0
        f.metrics[truth_metric("value_full_se")] = 0.0 if algo == BEHAVIOUR else 0.4
        if algo != BEHAVIOUR:
            f.metrics[ope_metric("step_wis", "error_full")] = f.metrics[ope_metric("step_wis")] - 22.0
            f.metrics[ope_metric("step_wis", "error_full_se")] = 0.4
    _, rows = ope_table(r)
    by = {x["algorithm"]: x for x in rows}
    for algo in ("nfq", "batch_dqn", BEHAVIOUR):
        row, est = by[algo], "behaviour" if algo == BEHAVIOUR else "step_wis"
        f0 = next(x for x in r.of(algo) if x.fold == 0)
        assert row["ground_truth_full"] == 22.0 and row["value_on_truth_folds"] == f0.metrics[ope_metric(est)]
        assert math.isclose(row["error_full"], f0.metrics[ope_metric(est)] - 22.0)
        assert row["ground_truth_full_se"] == (0.0 if algo == BEHAVIOUR else 0.4)
    text = write_report(r, tmp_path).read_text()
    table2 = text[text.index("Table 2"):text.index("All estimators")]
    assert "true V, all windows ± SE" in table2 and "by control variate" in table2 and "22.00 ± 0.4000" in table2
    _, erows = estimator_table(r, ("step_wis",))
    for e in erows:
        f0 = next(x for x in r.of(e["algorithm"]) if x.fold == 0)
        assert e["error_full"] == f0.metrics[ope_metric("step_wis")] - 22.0 and e["error_full_se"] == 0.4
        assert e["ground_truth_full"] == 22.0
    assert "error, all windows ± SE" in text[text.index("All estimators"):]
    nums = table_numbers(RunResults.load(tmp_path / "results.json"))
    assert len(nums["ground_truth"]) == 4 + 3 + 4 + 4 + 4 + 3 and all(math.isfinite(x) for x in nums["ground_truth"])


def test_estimator_table_has_no_bias_without_matched_windows(fake_results):
    """Without per-fold errors on the truth's windows no bias is made up from mismatched windows."""
    from dyad.experiments.tables import estimator_table

    for f in fake_results.folds:  # results whose truth was not compared on its own windows
        for key in [k for k in f.metrics if k.endswith((".bias", ".rmse"))]:
            del f.metrics[key]
    _, erows = estimator_table(fake_results, ("step_wis",))
    assert erows and all(math.isnan(e["bias"]) and math.isnan(e["rmse"]) for e in erows)


def _gids(fig):
    return [a.get_gid() for ax in fig.axes for a in ax.get_children() if a.get_gid()]


def test_figure2_has_one_curve_per_ablation_algorithm(fake_results):
    from dyad.experiments.figures import bellman_curve_data, draw_bellman_curves

    fold, curves = bellman_curve_data(fake_results)
    assert fold == 0 and list(curves) == ["nfq", "dqn", "batch_dqn"]
    for algo, parts in curves.items():
        hist = next(f.history for f in fake_results.of(algo) if f.fold == 0)
        assert parts["test"] == ([float(r["epoch"]) for r in hist], [r["test_bellman_residual"] for r in hist])
        assert parts["train"][1] == [r["train_bellman_residual"] for r in hist]
    fig = draw_bellman_curves(fake_results)
    lines = {ln.get_gid(): ln for ln in fig.axes[0].get_lines()}
    assert set(lines) == {f"{a}:{p}" for a in ("nfq", "dqn", "batch_dqn") for p in ("test", "train")}
    assert list(lines["dqn:test"].get_ydata()) == curves["dqn"]["test"][1]
    for f in fake_results.of("dqn"):  # an algorithm without a history has no curve
        f.history = []
    assert list(bellman_curve_data(fake_results)[1]) == ["nfq", "batch_dqn"]


def test_duration_histogram_uses_the_kl_bins_and_shows_every_series(fake_results):
    import numpy as np

    from dyad.experiments.figures import draw_duration_histogram, duration_histogram_data
    from evaluation.config import NaturalnessConfig
    from evaluation.naturalness import histogram_edges

    fake_results.meta["naturalness"] = {"bin_width_s": 0.5, "max_duration_s": 4.0}
    fake_results.of("nfq")[0].durations["laugh"].append(30.0)  # one very long laugh: the overflow bin
    data = duration_histogram_data(fake_results, "laugh")
    assert list(data["series"]) == ["human", "nfq", "dqn", "batch_dqn"]
    kl_edges = histogram_edges(NaturalnessConfig(bin_width_s=0.5, max_duration_s=4.0))
    assert np.allclose(data["edges"][:-1], kl_edges[:-1]) and data["edges"][-1] == 4.5  # overflow drawn [4, 4.5)
    for algo, share in data["series"].items():
        d = [x for f in fake_results.of(algo) for x in f.durations["laugh"]]
        counts, _ = np.histogram(d, bins=kl_edges)
        assert np.allclose(share, counts / len(d)) and data["counts"][algo] == len(d)
    assert data["series"]["nfq"][-1] > 0 and data["xmax"] == 4.5
    fig = draw_duration_histogram(fake_results, "laugh")
    assert set(_gids(fig)) >= {"human", "nfq", "dqn", "batch_dqn"}
    assert fig.axes[0].get_xlim() == (0.0, 4.5)
    # without overflow the axis ends at the last bin that holds a segment
    for algo in ("human", "nfq", "dqn", "batch_dqn"):
        for f in fake_results.of(algo):
            f.durations["laugh"] = [0.3, 0.6, 1.2]
    data = duration_histogram_data(fake_results, "laugh")
    assert data["xmax"] == 1.5
    assert draw_duration_histogram(fake_results, "laugh").axes[0].get_xlim() == (0.0, 1.5)


def test_timeline_draws_its_series(fake_results):
    import numpy as np

    from dyad.experiments.figures import draw_timeline

    tl = fake_results.timeline
    fig = draw_timeline(tl)
    gids = _gids(fig)
    assert gids.count("partner_turn") == len(tl["partner_turns"]) and gids.count("event:laugh") == 1
    assert gids.count("cue") == len(tl["cues"])
    assert "track:recorded (behaviour):laugh" in gids and "track:Batch-DQN:laugh" in gids
    reward = next(a for ax in fig.axes for a in ax.get_lines() if a.get_gid() == "reward")
    assert np.allclose(reward.get_ydata(), tl["reward"]) and np.allclose(reward.get_xdata(), tl["time"])
    assert draw_timeline({}) is None
