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
    for bar in ("features (channel-minutes)", "dataset (tuples: build or cache read)", "train+evaluate (algorithm x fold)",
                "behaviour policy (folds)", "ground truth (algorithm x fold)", "report (data, tables, figures)"):
        assert bar in proc.stderr, bar  # a progress bar per stage
    report = (run / "report.md").read_text()
    for needle in ("Table 1", "Table 2", "Table 3", "0.0571 ± 0.0097", "23.15", "198.45", "ground truth",
                   "Corpus: nothing skipped", "Diagnostics", "ESS"):
        assert needle in report, needle
    results = RunResults.load(run / "results.json")
    assert results.algorithms() == ["nfq", "dqn", "batch_dqn"]
    for algo in results.algorithms():
        assert len(results.values(algo, METRIC_BELLMAN)) == 5
    nums = table_numbers(results)
    assert {"bellman_residual", "ope", "ground_truth", "naturalness.laugh"} <= set(nums)
    for table, values in nums.items():
        assert values, f"table {table} is empty"
        assert all(math.isfinite(v) for v in values), (table, values)
    for fig in ("bellman_residual_vs_epoch", "laugh_durations", "timeline"):
        assert (run / "figures" / f"{fig}.png").stat().st_size > 10_000
    versions = json.loads((run / "versions.json").read_text())
    assert versions["packages"]["torchrl"] and versions == results.meta["versions"]  # recorded at job start
    assert "V on the truth's windows" in report and "ground-truth fold(s) only" in report
    assert (run / "config.yaml").is_file() and (run / DONE_FILE).is_file()
    assert json.loads((run / DONE_FILE).read_text())["overrides"] == list(args[1:-1])
    fold_file = json.loads((run / "folds" / "batch_dqn" / "fold_0.json").read_text())
    assert len(fold_file["config_hash"]) == 16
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
    # the per-fold evaluation document keeps what the flat metrics drop
    doc = json.loads((run / "folds" / "batch_dqn" / "evaluation_fold_0.json").read_text())
    assert len(doc["policies"]["batch_dqn"]["diagnostics"]["ess"]) == results.meta["ope_horizon"]
    assert doc["behaviour_model"]["calibration"] and doc["ground_truth"]["window_values"]
    assert again[("batch_dqn", "0", "bellman_residual.gamma")] == 0.99  # the training gamma
    truth = again[("batch_dqn", "0", "ground_truth.value_full")]
    assert math.isfinite(truth) and math.isfinite(again[("batch_dqn", "0", "ground_truth.value_full_se")])
    assert again[("batch_dqn", "0", "ope.step_wis.error_full")] == pytest.approx(
        again[("batch_dqn", "0", "ope.step_wis.value")] - truth)

    # Resumed with every fold already done: the behaviour row keeps its pi_b quality metrics.
    (run / DONE_FILE).unlink()
    proc = dyad(*args, "folds=[0]", "train_baselines=false", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-4000:]
    resumed = _numbers(run)
    ece = ("behaviour", "0", "behaviour_model.calibration.ece")
    assert math.isfinite(resumed[ece]) and resumed[ece] == again[ece]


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
    text = (sweep / "aggregate.md").read_text()
    assert "Paired comparisons" in text and "## Group: all jobs" in text  # algorithm is a row, not a group
    for needle in ("Table 1", "Table 2", "Table 3", "Paired tests between the algorithms of this group"):
        assert needle in text, needle
    from dyad.experiments.report_cli import group_table_numbers

    (group,) = group_table_numbers(sweep).values()
    for name, values in group.items():
        assert values and all(math.isfinite(v) for v in values), (name, values)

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
    nums = table_numbers(results)
    for action in ("laugh", "nod", "smile"):  # every backchannel type's table is filled
        assert nums[f"naturalness.{action}"] and all(math.isfinite(v) for v in nums[f"naturalness.{action}"]), action
    report = (run / "report.md").read_text()
    for action in ("laugh", "nod", "smile"):
        assert f"{action} naturalness" in report
        assert (run / "tables" / f"naturalness_{action}.csv").is_file()
    assert all(math.isfinite(v) for v in results.values("batch_dqn", METRIC_BELLMAN))
    cfg = (run / "config.yaml").read_text()
    assert "kind: asymmetric" in cfg


@pytest.mark.slow
@pytest.mark.parametrize("launcher", ["joblib", "submitit_local"])
def test_parallel_launchers_run_jobs_in_other_processes(tmp_path, launcher):
    # Workers unpickle the config: the schemas must be importable (not defined in __main__).
    sweep = tmp_path / "multi"
    proc = dyad("run", "-m", f"hydra/launcher={launcher}", "hydra.launcher.n_jobs=2" if launcher == "joblib" else "hydra.launcher.timeout_min=10", "experiment=smoke", "folds=[0]", "train_baselines=false",
                "ground_truth_folds=[]", "seed=0,1", f"cache_dir={tmp_path / 'cache'}", f"hydra.sweep.dir={sweep}",
                cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    results = [RunResults.load(p) for p in sorted(sweep.rglob("results.json"))]
    assert [r.meta["seed"] for r in results] == [0, 1]
    assert all(math.isfinite(r.values("batch_dqn", METRIC_BELLMAN)[0]) for r in results)


def _fake_finished_job(run: Path, overrides: list[str]) -> None:
    """A finished job's directory as `dyad run` leaves it (results, .hydra, DONE.json)."""
    from tests.experiments.conftest import make_results

    from dyad.experiments.cache import write_json_atomic
    from dyad.experiments.rundir import done_record

    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    (run / ".hydra" / "config.yaml").write_text("seed: 0\nname: finished\n")
    r = make_results()
    r.meta["overrides"] = overrides
    write_json_atomic(run / "results.json", r.to_dict())
    write_json_atomic(run / DONE_FILE, done_record(run, overrides=overrides, seconds=1.0))


def test_refused_rerun_keeps_the_finished_jobs_config_and_labels(tmp_path):
    """Hydra rewrites .hydra/*.yaml before the guard runs: the refusal puts them back, and
    `dyad report` reads the job's own record of its overrides."""
    from dyad.experiments.report_cli import find_jobs

    run = tmp_path / "run"
    _fake_finished_job(run, ["experiment=smoke", "policy=symmetric"])
    before = {p.name: p.read_bytes() for p in (run / ".hydra").iterdir()}
    results_before = (run / "results.json").read_bytes()
    proc = dyad("run", "experiment=smoke", "policy=asymmetric", "seed=5", f"hydra.run.dir={run}",
                f"cache_dir={tmp_path / 'cache'}", cwd=tmp_path, timeout=120)
    assert proc.returncode == 3, proc.stderr[-3000:]
    assert "finished job" in proc.stderr and "overwrite=true" in proc.stderr
    after = {p.name: p.read_bytes() for p in (run / ".hydra").iterdir()}
    assert after["overrides.yaml"] == before["overrides.yaml"] and after["config.yaml"] == before["config.yaml"]
    assert (run / "results.json").read_bytes() == results_before
    assert not (tmp_path / "cache").exists()  # refused before any work
    # even if .hydra is clobbered (e.g. a job finished before this record existed), the report
    # labels the job by its own DONE.json record
    (run / ".hydra" / "overrides.yaml").write_text("- policy=asymmetric\n- seed=5\n")
    (job,) = find_jobs(tmp_path)
    assert job.overrides == {"experiment": "smoke", "policy": "symmetric"}


def test_bad_override_fails_fast_without_importing_torch(tmp_path):
    """A wrong key or value is reported before the pipeline (and torch) is imported."""
    probe = ("import sys, atexit; atexit.register(lambda: print('TORCH_IMPORTED=%s' % ('torch' in sys.modules), "
             "file=sys.stderr)); from dyad.cli import main; sys.exit(main(sys.argv[1:]))")
    cases = [("algorithm.lrr=0.1", "lrr", 1), ("algorithm.gamma=1.5", "algorithm: AlgorithmConfig.gamma", 2),
             ("folds=[7]", "folds=[7]", 2)]
    for override, needle, code in cases:
        proc = subprocess.run([sys.executable, "-c", probe, "run", override, f"hydra.run.dir={tmp_path / 'r'}",
                               f"cache_dir={tmp_path / 'cache'}"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
        assert proc.returncode == code, (override, proc.stderr[-2000:])
        assert needle in proc.stderr, (override, proc.stderr[-2000:])
        assert "Traceback" not in proc.stderr
        assert "TORCH_IMPORTED=False" in proc.stderr, (override, proc.stderr[-2000:])
    assert not (tmp_path / "cache").exists() and not (tmp_path / "r" / "results.json").exists()


@pytest.mark.slow
def test_light_config_import_is_the_same_schema_as_the_package_import():
    proc = subprocess.run([sys.executable, "-c", (
        "import sys, dyad.config as c; assert 'torch' not in sys.modules, 'torch imported by dyad.config'; "
        "import algorithms, dyad.features; from algorithms import AlgorithmConfig; from dyad.features import FeatureConfig; "
        "c.bind_light_modules(); "
        "assert c.AlgorithmConfig is AlgorithmConfig is algorithms.config.AlgorithmConfig; "
        "assert c.FeatureConfig is FeatureConfig; print('ok')")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "ok" in proc.stdout, proc.stderr[-2000:]


def test_fold_file_of_another_config_is_recomputed(tmp_path):
    from dyad.experiments.pipeline import fold_config_hash, load_fold_result
    from dyad.experiments.results import FoldResult
    from dyad.experiments.cache import write_json_atomic
    from dyad.config import compose_run_config, to_run_config

    rc = to_run_config(compose_run_config(["experiment=smoke"]))
    key = fold_config_hash(rc, rc.algorithm, 0, dataset_hash="d", ground_truth=True)
    rc2 = to_run_config(compose_run_config(["experiment=smoke", "algorithm.lr=0.01"]))
    assert fold_config_hash(rc2, rc2.algorithm, 0, dataset_hash="d", ground_truth=True) != key
    assert fold_config_hash(rc, rc.algorithm, 1, dataset_hash="d", ground_truth=True) != key
    assert fold_config_hash(rc, rc.algorithm, 0, dataset_hash="e", ground_truth=True) != key
    rc3 = to_run_config(compose_run_config(["experiment=smoke", "progress=false", "algorithm.progress=true"]))
    assert fold_config_hash(rc3, rc3.algorithm, 0, dataset_hash="d", ground_truth=True) == key  # bookkeeping only

    saved, ckpt = tmp_path / "folds" / "batch_dqn" / "fold_0.json", tmp_path / "ckpt"
    fr = FoldResult(algorithm="batch_dqn", fold=0, metrics={"bellman_residual": 0.1}, config_hash=key)
    write_json_atomic(saved, fr.to_dict())
    ckpt.mkdir()
    assert load_fold_result(saved, key, ckpt).metrics == {"bellman_residual": 0.1}
    assert load_fold_result(saved, "other", ckpt) is None  # another config: removed, recomputed
    assert not saved.exists() and not ckpt.exists()
    write_json_atomic(saved, {k: v for k, v in fr.to_dict().items() if k != "config_hash"})  # an old file: no hash
    assert load_fold_result(saved, key, ckpt) is None


def test_behaviour_index_built_under_the_cache_lock(tmp_path, monkeypatch):
    """Above exact_threshold the index is cached: its build holds the lock, so a parallel
    job on the same fold waits for it and loads it instead of building it again."""
    import dataclasses

    import torch
    from filelock import FileLock, Timeout
    from tensordict import TensorDict

    import evaluation.evaluate as ev
    from dyad.experiments.cache import ArtifactCache
    from dyad.experiments.pipeline import fit_behaviour
    from dyad.config import compose_run_config, to_run_config

    cache = ArtifactCache(tmp_path / "cache")
    rc = to_run_config(compose_run_config(["experiment=smoke"]))
    held = []

    def fake_prepare(train, test, n_actions, cfg):
        locks = list(cache.dir("behaviour_index").glob("*.lock"))
        for p in locks:
            try:
                FileLock(str(p), timeout=0).acquire()
                held.append(False)
            except Timeout:
                held.append(True)
        return "ctx"

    monkeypatch.setattr(ev, "prepare_fold", fake_prepare)
    train = TensorDict({"observation": torch.zeros(100, 3)}, batch_size=[100])
    cached = dataclasses.replace(rc.eval, behaviour=dataclasses.replace(
        rc.eval.behaviour, exact_threshold=50, cache_dir=str(cache.dir("behaviour_index"))))
    assert fit_behaviour(cache, train, train, 2, cached, dataset_hash="d", fold=0) == "ctx"
    assert held == [True]
    held.clear()
    exact = dataclasses.replace(cached, behaviour=dataclasses.replace(cached.behaviour, exact_threshold=1000))
    assert fit_behaviour(cache, train, train, 2, exact, dataset_hash="d", fold=1) == "ctx"
    assert held == [False]  # exact search: nothing cached, no lock held


def test_corpus_error_is_one_readable_line(tmp_path):
    """A CorpusError raised while reading (an empty folder given as a generic corpus): one line
    on stderr naming the folder and what was expected, exit 4, no traceback, no results."""
    root = tmp_path / "not_a_corpus"
    root.mkdir()
    proc = dyad("run", "corpus=generic", f"corpus.root={root}", "progress=false", f"hydra.run.dir={tmp_path / 'r'}",
                f"cache_dir={tmp_path / 'cache'}", cwd=tmp_path, timeout=120)
    assert proc.returncode == 4, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("dyad run:")]
    assert len(lines) == 1 and "CorpusError" in lines[0] and str(root) in lines[0] and "speakers.tsv" in lines[0], lines
    assert not (tmp_path / "r" / "results.json").exists()


def test_input_errors_are_dyads_own_only():
    from dyad.apps.run import is_input_error, one_line
    from dyad.corpus.errors import CorpusError, ParseError
    from dyad.mdp.tuples import MdpError

    assert is_input_error(ParseError("turns.tsv", 3, "4 columns", "a\tb")) and is_input_error(MdpError("dialog d1: x"))
    assert not is_input_error(ValueError("a bug")) and not is_input_error(KeyError("k"))
    assert one_line(CorpusError("a.wav:\n  truncated\n")) == "CorpusError: a.wav: truncated"


@pytest.mark.parametrize("done", [True, False])
def test_overwrite_moves_away_every_report_output(tmp_path, done):
    """overwrite=true (or an unfinished rerun) leaves nothing `dyad report` would aggregate."""
    from dyad.experiments.report import write_report
    from dyad.experiments.report_cli import find_jobs
    from dyad.experiments.rundir import REPORT_OUTPUTS
    from tests.experiments.conftest import make_results

    run = tmp_path / "run"
    write_report(make_results(), run, config={"seed": 0})
    (run / "folds").mkdir()
    if done:
        (run / DONE_FILE).write_text("{}")
    assert find_jobs(tmp_path) and all((run / n).exists() for n in REPORT_OUTPUTS)
    guard_run_dir(run, overwrite=True)
    assert not find_jobs(tmp_path)
    left = [n for n in REPORT_OUTPUTS if (run / n).exists()]
    assert left == [] and not (run / DONE_FILE).exists()
    assert (run / "folds").exists() != done  # an unfinished job keeps its folds (resume), a finished one does not


def test_versions_are_the_job_starts(tmp_path, fake_results):
    """versions.json holds the versions recorded when the job started (results.meta), not the
    report time's (a long job may outlive commits; `dyad report` rewrites keep them)."""
    from dyad.experiments.report import versions, write_report

    fake_results.meta["versions"] = {**versions(), "git_commit": "0" * 40}
    write_report(fake_results, tmp_path)
    assert json.loads((tmp_path / "versions.json").read_text())["git_commit"] == "0" * 40
    del fake_results.meta["versions"]
    write_report(fake_results, tmp_path)
    assert json.loads((tmp_path / "versions.json").read_text())["recorded"] == "at report time"


@pytest.mark.slow
def test_prepare_only_builds_the_caches_and_no_results(tmp_path):
    """prepare_only=true: corpus, features, dataset, behaviour indexes in the cache; PREPARED.json;
    no results, no DONE.json; a later run with the same cache builds nothing again."""
    from dyad.experiments.rundir import PREPARED_FILE

    cache, run = tmp_path / "cache", tmp_path / "prep"
    # exact_threshold=1000: the smoke folds' ~14 k training states get a cached pynndescent index
    common = ("experiment=smoke", "eval.behaviour.exact_threshold=1000", f"cache_dir={cache}")
    proc = dyad("run", *common, "prepare_only=true", "folds=[0,1]", f"hydra.run.dir={run}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-4000:]
    rec = json.loads((run / PREPARED_FILE).read_text())
    assert set(rec["folds"]) == {"0", "1"} and all(f["behaviour_index"] == "cached" for f in rec["folds"].values())
    assert rec["dataset"]["n_tuples"] > 0 and rec["versions"]["packages"]["torch"]
    for name in ("results.json", "report.md", "metrics.csv", DONE_FILE, "versions.json"):
        assert not (run / name).exists(), name
    assert not (run / "folds").exists() and not (run / "checkpoints").exists()
    built = {p.relative_to(cache) for p in cache.rglob("*") if p.is_file() and not p.name.endswith(".lock")}
    assert any(str(p).startswith("behaviour_index") for p in built) and any(str(p).startswith("datasets") for p in built)
    # the real run of fold 0 reuses them: no new file in the dataset, feature or index caches
    proc = dyad("run", *common, "folds=[0]", "train_baselines=false", "ground_truth_folds=[]",
                f"hydra.run.dir={tmp_path / 'real'}", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-4000:]
    after = {p.relative_to(cache) for p in cache.rglob("*") if p.is_file() and not p.name.endswith(".lock")}
    new = {p for p in after - built if str(p).split("/")[0] in ("datasets", "features", "behaviour_index", "corpus")}
    assert not new, sorted(map(str, new))[:10]
