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
