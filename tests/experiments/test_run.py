"""`dyad run` end to end as a subprocess: smoke run, rerun guard, multirun + `dyad report`, multi actions."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dyad.experiments.pipeline import DONE_FILE, JobExists, guard_run_dir
from dyad.experiments.report import table_numbers
from dyad.experiments.results import METRIC_BELLMAN, RunResults

TIMING = ("seconds", "build_seconds", "steps_per_s", "samples_per_s")


def dyad(*args: str, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONWARNINGS": "ignore"}
    return subprocess.run([sys.executable, "-m", "dyad.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd, env=env)


def _numbers(run: Path) -> dict[tuple[str, str, str], float]:
    rows = csv.DictReader((run / "metrics.csv").open())
    return {(r["algorithm"], r["fold"], r["metric"]): float(r["value"]) if r["value"] else math.nan
            for r in rows if not any(t in r["metric"] for t in TIMING)}


def test_guard_refuses_finished_job_unless_asked(tmp_path):
    (tmp_path / "folds").mkdir()
    (tmp_path / "folds" / "x.json").write_text("{}")
    guard_run_dir(tmp_path, overwrite=False)  # unfinished job: resumes, keeps its folds
    assert (tmp_path / "folds" / "x.json").is_file()
    (tmp_path / DONE_FILE).write_text("{}")
    with pytest.raises(JobExists, match="overwrite=true"):
        guard_run_dir(tmp_path, overwrite=False)
    assert (tmp_path / "folds" / "x.json").is_file()
    guard_run_dir(tmp_path, overwrite=True)
    assert not (tmp_path / "folds").exists() and not (tmp_path / DONE_FILE).exists()


@pytest.mark.slow
def test_smoke_run_end_to_end(tmp_path):
    run = tmp_path / "run"
    args = ("run", "experiment=smoke", f"cache_dir={tmp_path / 'cache'}", f"hydra.run.dir={run}")
    t0 = time.perf_counter()
    proc = dyad(*args, cwd=tmp_path)
    wall = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr[-4000:]
    report = (run / "report.md").read_text()
    for needle in ("Table 1", "Table 2", "Table 3", "0.0571 ± 0.0097", "23.15", "198.45", "ground truth"):
        assert needle in report
    results = RunResults.load(run / "results.json")
    assert results.algorithms() == ["nfq", "dqn", "batch_dqn"]
    for algo in results.algorithms():
        assert len(results.values(algo, METRIC_BELLMAN)) == 5
    nums = table_numbers(results)
    for table, values in nums.items():
        assert values, f"table {table} is empty"
        assert all(math.isfinite(v) for v in values), (table, values)
    for fig in ("bellman_residual_vs_epoch", "laugh_durations", "timeline"):
        assert (run / "figures" / f"{fig}.png").stat().st_size > 10_000
    assert json.loads((run / "versions.json").read_text())["packages"]["torchrl"]
    assert (run / "config.yaml").is_file() and (run / DONE_FILE).is_file()
    print(f"smoke wall time {wall:.1f} s")

    # A rerun into the finished job's directory is refused and leaves the results alone.
    before = (run / "metrics.csv").read_bytes()
    proc = dyad(*args, cwd=tmp_path)
    assert proc.returncode == 3 and "overwrite=true" in proc.stderr
    assert (run / "metrics.csv").read_bytes() == before

    # Same config and seed, recomputed from scratch (cache reused): the same numbers.
    proc = dyad(*args, "overwrite=true", "folds=[0]", "train_baselines=false", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-4000:]
    again = _numbers(run)
    first = {k: v for k, v in _numbers_from_bytes(before).items() if k[0] in ("batch_dqn",) and k[1] == "0"}
    assert first and all(again[k] == pytest.approx(v, rel=1e-9, abs=1e-12, nan_ok=True) for k, v in first.items())


def _numbers_from_bytes(blob: bytes) -> dict[tuple[str, str, str], float]:
    rows = csv.DictReader(blob.decode().splitlines())
    return {(r["algorithm"], r["fold"], r["metric"]): float(r["value"]) if r["value"] else math.nan
            for r in rows if not any(t in r["metric"] for t in TIMING)}


@pytest.mark.slow
def test_multirun_then_report(tmp_path):
    sweep = tmp_path / "multi"
    cache = tmp_path / "cache"
    proc = dyad("run", "-m", "experiment=smoke", "algorithm=batch_dqn,nfq", f"cache_dir={cache}",
                f"hydra.sweep.dir={sweep}", cwd=tmp_path, timeout=400)
    assert proc.returncode == 0, proc.stderr[-4000:]
    jobs = sorted(p.parent for p in sweep.rglob("results.json"))
    assert len(jobs) == 2
    assert [RunResults.load(j / "results.json").algorithms() for j in jobs] == [["batch_dqn"], ["nfq"]]
    # the second job reused the first job's corpus, features and dataset
    assert len([p for p in (cache / "datasets").iterdir() if p.is_dir() and not p.name.startswith(".")]) == 1
    proc = dyad("report", str(sweep), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader((sweep / "aggregate.csv").open()))
    assert {r["algorithm"] for r in rows} >= {"batch_dqn", "nfq", "behaviour"}
    for r in rows:
        if r["algorithm"] != "behaviour":
            assert int(r["bellman_residual_n"]) == 5 and math.isfinite(float(r["bellman_residual_mean"]))
    comps = list(csv.DictReader((sweep / "comparisons.csv").open()))
    br = [c for c in comps if c["factor"] == "algorithm" and c["metric"] == "bellman_residual"]
    assert len(br) == 1 and int(float(br[0]["n_pairs"])) == 5
    assert math.isfinite(float(br[0]["t_pvalue"]))
    assert "Paired comparisons" in (sweep / "aggregate.md").read_text()

    # Rerunning the sweep into the same directory skips the finished jobs, never overwrites them.
    stamps = [(j / "results.json").stat().st_mtime_ns for j in jobs]
    proc = dyad("run", "-m", "experiment=smoke", "algorithm=batch_dqn,nfq", f"cache_dir={cache}",
                f"hydra.sweep.dir={sweep}", cwd=tmp_path, timeout=400)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert proc.stderr.count("skipping finished job") == 2
    assert [(j / "results.json").stat().st_mtime_ns for j in jobs] == stamps


@pytest.mark.slow
def test_smoke_with_multi_action_space_and_asymmetric_policy(tmp_path):
    run = tmp_path / "run"
    proc = dyad("run", "experiment=smoke", "action_space=multi", "policy=asymmetric", "train_baselines=false",
                f"cache_dir={tmp_path / 'cache'}", f"hydra.run.dir={run}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-4000:]
    results = RunResults.load(run / "results.json")
    assert results.meta["action_names"] == ["none", "laugh", "nod", "smile"]
    report = (run / "report.md").read_text()
    for action in ("laugh", "nod", "smile"):
        assert f"{action} naturalness" in report
        assert (run / "tables" / f"naturalness_{action}.csv").is_file()
    assert all(math.isfinite(v) for v in results.values("batch_dqn", METRIC_BELLMAN))
    cfg = (run / "config.yaml").read_text()
    assert "kind: asymmetric" in cfg


@pytest.mark.slow
@pytest.mark.parametrize("launcher", ["local", "submitit_local"])
def test_parallel_launchers_run_jobs_in_other_processes(tmp_path, launcher):
    # Workers unpickle the config: the schemas must be importable (not defined in __main__).
    sweep = tmp_path / "multi"
    proc = dyad("run", "-m", f"hydra/launcher={launcher}", "experiment=smoke", "folds=[0]", "train_baselines=false",
                "ground_truth_folds=[]", "seed=0,1", f"cache_dir={tmp_path / 'cache'}", f"hydra.sweep.dir={sweep}",
                cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    results = [RunResults.load(p) for p in sorted(sweep.rglob("results.json"))]
    assert [r.meta["seed"] for r in results] == [0, 1]
    assert all(math.isfinite(r.values("batch_dqn", METRIC_BELLMAN)[0]) for r in results)
