"""`dyad report`: job rewrite and sweep aggregation with paired tests (on synthetic results)."""

from __future__ import annotations

import csv
import math

import pytest

from dyad.cli import main as dyad_main
from dyad.experiments.cache import write_json_atomic
from dyad.experiments.report import write_report
from dyad.experiments.report_cli import aggregate, paired_test

from .conftest import make_results


def _fake_sweep(root):
    # 2 policies x 2 seeds; each job trains batch_dqn; asymmetric has a higher residual.
    for i, (policy, seed) in enumerate([(p, s) for p in ("symmetric", "asymmetric") for s in (0, 1)]):
        job = root / f"{i}_policy={policy},seed={seed}"
        r = make_results(seed=seed, shift=0.01 if policy == "asymmetric" else 0.0, algorithms=("batch_dqn",))
        r.meta["seed"] = seed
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
    assert "Paired comparisons" in out.read_text()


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
    assert dyad_main(["report", str(tmp_path / "empty")]) == 1
    assert "no results.json" in capsys.readouterr().out
