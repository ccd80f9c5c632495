"""`dyad report`: job rewrite and sweep aggregation with paired tests (on synthetic results)."""

from __future__ import annotations

import csv
import math

import pytest

from dyad.cli import main as dyad_main
from dyad.experiments.cache import write_json_atomic
from dyad.experiments.report import write_report
from dyad.experiments.report_cli import aggregate, group_table_numbers, paired_test

from .conftest import make_results


def _fake_sweep(root):
    # 2 policies x 2 seeds; each job trains batch_dqn; asymmetric has a higher residual.
    for i, (policy, seed) in enumerate([(p, s) for p in ("symmetric", "asymmetric") for s in (0, 1)]):
        job = root / f"{i}_policy={policy},seed={seed}"
        r = make_results(seed=seed, shift=0.01 if policy == "asymmetric" else 0.0, algorithms=("batch_dqn",))
        r.meta["seed"] = seed
        r.meta["ground_truth_folds"] = list(range(5))
        write_json_atomic(job / "results.json", r.to_dict())  # all the aggregation reads
        (job / ".hydra").mkdir()
        (job / ".hydra" / "overrides.yaml").write_text(f"- policy={policy}\n- seed={seed}\n- experiment=smoke\n")


def test_aggregate_groups_by_swept_keys_and_pairs_folds_and_seeds(tmp_path):
    _fake_sweep(tmp_path)
    out = aggregate(tmp_path)
    rows = list(csv.DictReader((tmp_path / "aggregate.csv").open()))
    keyed = {(r["policy"], r["algorithm"]): r for r in rows}
    assert set(keyed) == {("symmetric", "batch_dqn"), ("asymmetric", "batch_dqn"),
                          ("symmetric", "behaviour"), ("asymmetric", "behaviour")}
    assert "experiment" not in rows[0]  # not swept: same in every job
    assert keyed[("symmetric", "batch_dqn")]["bellman_residual_n"] == "10"  # 2 seeds x 5 folds
    comps = list(csv.DictReader((tmp_path / "comparisons.csv").open()))
    br = next(c for c in comps if c["factor"] == "policy" and c["metric"] == "bellman_residual")
    assert int(float(br["n_pairs"])) == 10
    assert float(br["mean_diff"]) == pytest.approx(-0.01, abs=0.002)  # symmetric - asymmetric
    assert float(br["t_pvalue"]) < 1e-6
    text = out.read_text()
    assert "Paired comparisons" in text


def test_aggregate_renders_the_three_tables_per_group(tmp_path):
    _fake_sweep(tmp_path)
    text = aggregate(tmp_path).read_text()
    for policy in ("symmetric", "asymmetric"):
        start = text.index(f"## Group: policy={policy}")
        block = text[start:text.find("## Group:", start + 5) if text.find("## Group:", start + 5) > 0 else len(text)]
        for needle in ("Table 1", "Table 2", "Table 3", "0.0371 ± 0.0130", "23.15", "ground truth", "Diagnostics"):
            assert needle in block, (policy, needle)
        assert "2 job(s), 10 (seed, fold) unit(s)" in block
    nums = group_table_numbers(tmp_path)
    assert set(nums) == {"policy=symmetric", "policy=asymmetric"}
    for group, tables in nums.items():
        assert {"bellman_residual", "ope", "ground_truth", "naturalness.laugh"} <= set(tables)
        for name, values in tables.items():
            assert values and all(math.isfinite(v) for v in values), (group, name, values)


def test_table_numbers_see_a_missing_ground_truth_or_backchannel_type(fake_results):
    from dyad.experiments.report import table_numbers
    from dyad.experiments.results import truth_metric

    fake_results.meta["ground_truth_folds"] = [0]
    for f in fake_results.of("behaviour"):
        f.metrics[truth_metric()] = 23.0
    assert all(math.isfinite(v) for v in table_numbers(fake_results)["ground_truth"])
    for f in fake_results.of("nfq"):
        del f.metrics[truth_metric()]
    assert not all(math.isfinite(v) for v in table_numbers(fake_results)["ground_truth"])
    fake_results.meta["action_names"] = ["none", "laugh", "nod"]  # no nod durations or KL anywhere
    nod = table_numbers(fake_results)["naturalness.nod"]
    assert nod and not all(math.isfinite(v) for v in nod)


def test_paired_test_known_values():
    a = {(0, k): float(k) for k in range(5)}
    b = {(0, k): float(k) + 1.0 + 0.1 * k for k in range(5)}
    t = paired_test(a, b)
    assert t["n_pairs"] == 5 and t["mean_diff"] == pytest.approx(-1.2)
    assert t["t_pvalue"] < 0.001
    same = paired_test(a, a)
    assert same["mean_diff"] == 0 and math.isnan(same["t_pvalue"])


def test_cli_report_rewrites_job_and_rejects_empty_dir(tmp_path, capsys):
    write_report(make_results(), tmp_path / "job")
    (tmp_path / "job" / "report.md").unlink()
    assert dyad_main(["report", str(tmp_path / "job")]) == 0
    assert (tmp_path / "job" / "report.md").is_file()
    (tmp_path / "empty").mkdir()
    capsys.readouterr()
    assert dyad_main(["report", str(tmp_path / "empty")]) == 1
    captured = capsys.readouterr()
    assert "no results.json" in captured.err and "no results.json" not in captured.out


def test_aggregate_puts_the_truth_beside_the_estimate_on_its_windows(tmp_path):
    _fake_sweep(tmp_path)
    aggregate(tmp_path)
    rows = list(csv.DictReader((tmp_path / "aggregate.csv").open()))
    r = next(x for x in rows if x["policy"] == "symmetric" and x["algorithm"] == "batch_dqn")
    assert float(r["ope_value_on_truth_windows_mean"]) == pytest.approx(24.4)   # conftest: 24.4 + i, i = 0
    assert float(r["ope_bias_on_truth_windows_mean"]) == pytest.approx(-0.1)
    b = next(x for x in rows if x["policy"] == "symmetric" and x["algorithm"] == "behaviour")
    assert float(b["behaviour_value_on_truth_windows_mean"]) == pytest.approx(23.5)
    text = (tmp_path / "aggregate.md").read_text()
    assert "ope_value_on_truth_windows" in text and "sample of windows of the ground-truth folds only" in text
