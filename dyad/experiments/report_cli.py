"""``dyad report RUN_DIR | MULTIRUN_DIR``: (re)write a job's report or aggregate a sweep.

- A job directory (holding ``results.json``) gets its ``report.md``, tables and figures
  rewritten from the stored results (no recomputation).
- A sweep directory (``multirun/<date>/<time>/`` holding one sub-directory per job) gets
  ``aggregate.md``, ``aggregate.csv``, ``comparisons.csv`` and ``aggregate.json``:

  * rows are grouped by the swept keys (read from each job's ``.hydra/overrides.yaml``),
    ``seed`` excepted: seeds and folds are the replicates of a row;
  * each row is also split by the algorithm trained (a job may train baselines too);
  * every pair of rows that differs in exactly one factor (one swept key, or the algorithm)
    is compared with a paired test over the (seed, fold) units both have: the paired
    t-test and the Wilcoxon signed-rank test.

Examples::

    dyad report outputs/2026-12-13/10-00-00
    dyad report multirun/2026-12-13/10-00-00
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from collections import defaultdict
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dyad.experiments.cache import write_json_atomic, write_text_atomic
from dyad.experiments.report import render_tables, table_numbers, write_csv, write_report
from dyad.experiments.rundir import DONE_FILE, job_overrides
from dyad.experiments.results import (
    BEHAVIOUR, DISPLAY_ORDER, HUMAN, METRIC_BELLMAN, PAPER_ESTIMATOR, RunResults, naturalness_metric, ope_metric, truth_metric,
)
from dyad.experiments.tables import display, fmt, markdown_table, pm

RESULTS_FILE = "results.json"
#: Keys that never define a group (replicates, or bookkeeping that does not change numbers).
NON_GROUPING_KEYS = ("seed", "folds", "algorithm", "overwrite", "progress", "cache_dir", "torch_threads", "hydra.verbose")


@dataclass
class Job:
    """One finished job of a sweep."""

    path: Path
    overrides: dict[str, str]
    results: RunResults
    seed: int = 0


@dataclass
class Row:
    """One aggregate row: a group of jobs (fixed swept values) and one algorithm."""

    factors: dict[str, str]
    algorithm: str
    units: dict[str, dict[tuple[int, int], float]] = field(default_factory=lambda: defaultdict(dict))
    durations: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))

    def label(self) -> str:
        parts = [f"{k}={v}" for k, v in self.factors.items()]
        return ", ".join(parts) if parts else "(all jobs)"


def _read_overrides(job_dir: Path, results: RunResults | None = None) -> dict[str, str]:
    """The job's overrides: its own record (``DONE.json``, else ``results.json``), else ``.hydra``.

    The job's own record comes first because Hydra rewrites ``.hydra/overrides.yaml`` before
    a rerun into the directory is refused (see :mod:`dyad.experiments.rundir`).
    """
    items = None
    if not (job_dir / DONE_FILE).is_file() and results is not None and isinstance(results.meta.get("overrides"), list):
        items = results.meta["overrides"]
    if items is None:
        items = job_overrides(job_dir) or []
    out: dict[str, str] = {}
    for item in items:
        key, _, value = str(item).partition("=")
        out[key.lstrip("+~")] = value
    return out


def find_jobs(root: Path) -> list[Job]:
    """Every job under ``root`` with a ``results.json`` (nested sweeps included)."""
    jobs: list[Job] = []
    for res in sorted(root.rglob(RESULTS_FILE)):
        job_dir = res.parent
        results = RunResults.load(res)
        ov = _read_overrides(job_dir, results)
        seed = int(results.meta.get("seed", ov.get("seed", 0)) or 0)
        jobs.append(Job(path=job_dir, overrides=ov, results=results, seed=seed))
    return jobs


def swept_keys(jobs: Sequence[Job]) -> list[str]:
    """Override keys whose value is not the same in every job (in first-seen order)."""
    keys: list[str] = []
    for j in jobs:
        for k in j.overrides:
            if k not in keys:
                keys.append(k)
    return [k for k in keys if len({j.overrides.get(k) for j in jobs}) > 1]


#: Per-unit metrics aggregated for each row: (column name, metric in FoldResult.metrics).
ROW_METRICS: tuple[tuple[str, str], ...] = (
    ("bellman_residual", METRIC_BELLMAN),
    ("ope_value", ope_metric(PAPER_ESTIMATOR)),
    ("behaviour_value", ope_metric("behaviour")),
    ("ground_truth", truth_metric()),
    # the estimate recomputed on exactly the truth's sampled windows (only these compare with it)
    ("ope_value_on_truth_windows", f"ground_truth.ope.{PAPER_ESTIMATOR}.value"),
    ("behaviour_value_on_truth_windows", "ground_truth.ope.behaviour.value"),
    ("ope_bias_on_truth_windows", ope_metric(PAPER_ESTIMATOR, "bias")),
)


def build_rows(jobs: Sequence[Job]) -> tuple[list[str], list[Row]]:
    """Group the jobs' fold results into rows keyed by (swept values, algorithm)."""
    factors = [k for k in swept_keys(jobs) if k not in NON_GROUPING_KEYS]
    rows: dict[tuple[Any, ...], Row] = {}
    rank = {a: i for i, a in enumerate((BEHAVIOUR, *DISPLAY_ORDER))}
    for j in jobs:
        fvals = {k: j.overrides.get(k, "(default)") for k in factors}
        action_names = j.results.meta.get("action_names", ["none", "laugh"])
        for f in j.results.folds:
            if f.algorithm == HUMAN:
                continue
            key = (*fvals.values(), f.algorithm)
            row = rows.setdefault(key, Row(factors=dict(fvals), algorithm=f.algorithm))
            unit = (j.seed, f.fold)
            for col, metric in ROW_METRICS:
                if metric in f.metrics and math.isfinite(f.metrics[metric]):
                    row.units[col][unit] = f.metrics[metric]
            for action in action_names[1:]:
                kl = f.metrics.get(naturalness_metric(action, "kl"))
                if kl is not None and math.isfinite(kl):
                    row.units[f"{action}_kl"][unit] = kl
                d = f.durations.get(action, [])
                if d:
                    row.units[f"{action}_mean"][unit] = float(np.mean(d))
                    row.durations[action].extend(d)
    # factor values in the order the sweep lists them (first seen), algorithms in display order
    seen = {k: list(dict.fromkeys(j.overrides.get(k, "(default)") for j in jobs)) for k in factors}
    ordered = sorted(rows.values(), key=lambda r: (tuple(seen[k].index(r.factors[k]) for k in factors),
                                                  rank.get(r.algorithm, len(rank)), r.algorithm))
    return factors, ordered


def _stats(values: Sequence[float]) -> tuple[float, float, int]:
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return float("nan"), float("nan"), 0
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0, int(v.size)


def paired_test(a: dict[tuple[int, int], float], b: dict[tuple[int, int], float]) -> dict[str, float]:
    """Paired comparison of two rows over their common (seed, fold) units.

    Returns the number of pairs, the mean difference a - b, the paired t-test p-value and the
    Wilcoxon signed-rank p-value (NaN when undefined: fewer than 2 pairs, or all differences 0).
    """
    from scipy import stats

    common = sorted(set(a) & set(b))
    out = {"n_pairs": float(len(common)), "mean_diff": float("nan"), "t_pvalue": float("nan"), "wilcoxon_pvalue": float("nan")}
    if not common:
        return out
    x = np.asarray([a[u] for u in common])
    y = np.asarray([b[u] for u in common])
    d = x - y
    out["mean_diff"] = float(d.mean())
    if len(common) >= 2 and np.any(d != 0):
        import warnings

        with warnings.catch_warnings():
            # near-constant differences (e.g. a deterministic shift) trigger scipy's precision warning
            warnings.simplefilter("ignore", RuntimeWarning)
            out["t_pvalue"] = float(stats.ttest_rel(x, y).pvalue)
            try:
                out["wilcoxon_pvalue"] = float(stats.wilcoxon(x, y).pvalue)
            except ValueError:
                pass
    return out


def comparisons(factors: Sequence[str], rows: Sequence[Row]) -> list[dict[str, Any]]:
    """Paired tests between every two rows that differ in exactly one factor."""
    out: list[dict[str, Any]] = []
    for r1, r2 in itertools.combinations(rows, 2):
        diff = [k for k in factors if r1.factors.get(k) != r2.factors.get(k)]
        if r1.algorithm != r2.algorithm:
            diff.append("algorithm")
        if len(diff) != 1 or BEHAVIOUR in (r1.algorithm, r2.algorithm):
            continue
        factor = diff[0]
        fixed = {k: v for k, v in r1.factors.items() if k != factor}
        if factor != "algorithm":
            fixed["algorithm"] = r1.algorithm
        a_val = r1.algorithm if factor == "algorithm" else r1.factors[factor]
        b_val = r2.algorithm if factor == "algorithm" else r2.factors[factor]
        for col in sorted(set(r1.units) & set(r2.units)):
            if col == "behaviour_value":
                continue
            t = paired_test(r1.units[col], r2.units[col])
            out.append({"factor": factor, "a": a_val, "b": b_val,
                        "fixed": ", ".join(f"{k}={v}" for k, v in fixed.items()), "metric": col, **t})
    return out


def aggregate(root: Path) -> Path:
    """Aggregate the sweep under ``root``; returns the path of ``aggregate.md``."""
    jobs = find_jobs(root)
    if not jobs:
        raise FileNotFoundError(f"{root}: no {RESULTS_FILE} found (not a dyad run or sweep directory, or no job finished)")
    factors, rows = build_rows(jobs)
    metric_cols = sorted({c for r in rows for c in r.units})
    table_rows: list[dict[str, Any]] = []
    for r in rows:
        rec: dict[str, Any] = {**r.factors, "algorithm": r.algorithm}
        for col in metric_cols:
            m, s, n = _stats(list(r.units.get(col, {}).values()))
            rec[f"{col}_mean"], rec[f"{col}_std"], rec[f"{col}_n"] = m, s, n
        for action, d in r.durations.items():
            rec[f"{action}_max"] = float(np.max(d)) if d else float("nan")
        table_rows.append(rec)
    cols = [*factors, "algorithm"] + [f"{c}_{s}" for c in metric_cols for s in ("mean", "std", "n")] + \
        sorted({k for rec in table_rows for k in rec if k.endswith("_max")})
    write_csv(root / "aggregate.csv", cols, table_rows)
    comps = comparisons(factors, rows)
    ccols = ["factor", "a", "b", "fixed", "metric", "n_pairs", "mean_diff", "t_pvalue", "wilcoxon_pvalue"]
    write_csv(root / "comparisons.csv", ccols, comps)
    write_json_atomic(root / "aggregate.json", {"jobs": [str(j.path.relative_to(root)) for j in jobs], "factors": factors,
                                                "rows": table_rows, "comparisons": comps})

    lines = [f"# dyad sweep report: {root}", "", f"{len(jobs)} jobs; rows grouped by the swept keys "
             f"{factors or '(none)'} and the algorithm trained; mean ± std over (seed, fold) units (n).",
             "", "`ope_value` / `behaviour_value`: over all OPE windows of every test fold. `ground_truth` is on a "
             "sample of windows of the ground-truth folds only: compare it with `*_on_truth_windows` (the same "
             "estimator on exactly those windows; `ope_bias_on_truth_windows` = that minus the truth), over the "
             "units that have a truth (n).", ""]
    show = [c for c in ("bellman_residual", "ope_value", "behaviour_value", "ope_value_on_truth_windows",
                        "behaviour_value_on_truth_windows", "ground_truth", "ope_bias_on_truth_windows") if c in metric_cols]
    show += [c for c in metric_cols if c.endswith(("_mean", "_kl")) and c not in show]
    header = [*factors, "algorithm", *show]
    body = []
    for rec in table_rows:
        cells = [str(rec.get(k, "")) for k in factors] + [display(rec["algorithm"])]
        for c in show:
            m, s, n = rec[f"{c}_mean"], rec[f"{c}_std"], rec[f"{c}_n"]
            cells.append(f"{pm(m, s)} (n={n})" if n else "–")
        body.append(cells)
    lines += [markdown_table(header, body), ""]
    if comps:
        lines += ["## Paired comparisons", "", "Pairs of rows that differ in one factor, paired on (seed, fold); "
                  "mean_diff = a − b; p-values of the paired t-test and the Wilcoxon signed-rank test.", ""]
        lines.append(markdown_table(
            ["factor", "a", "b", "fixed", "metric", "pairs", "mean diff", "t-test p", "Wilcoxon p"],
            [[c["factor"], str(c["a"]), str(c["b"]), c["fixed"] or "–", c["metric"], str(int(c["n_pairs"])),
              fmt(c["mean_diff"]), fmt(c["t_pvalue"]), fmt(c["wilcoxon_pvalue"])] for c in comps]))
        lines.append("")
    lines += render_groups(jobs, factors, comps)
    lines += ["Jobs:", ""] + [f"- `{j.path.relative_to(root)}`: {' '.join(f'{k}={v}' for k, v in j.overrides.items())}"
                              for j in jobs] + [""]
    out = root / "aggregate.md"
    write_text_atomic(out, "\n".join(lines))
    return out


def merge_results(jobs: Sequence[Job]) -> RunResults:
    """One :class:`RunResults` of several jobs, each (seed, fold) unit renumbered as a fold.

    The paper's tables average over folds; merged, they average over the (seed, fold) units
    of a group of jobs, so a group's Table 1 is mean ± std over folds *and* seeds. The
    behaviour and human rows are the same for every job with the same seed and fold (the
    logged data does not depend on the algorithm trained), so they are kept once per unit;
    a trained algorithm seen twice on one unit (two jobs that differ only in a non-grouping
    key) keeps its first result.
    """
    units: dict[tuple[int, int], int] = {}
    merged = RunResults()
    seen: set[tuple[str, int]] = set()
    gt_folds: list[int] = []
    for j in jobs:
        jmeta = j.results.meta
        for key in ("action_names", "ope_horizon"):
            merged.meta.setdefault(key, jmeta.get(key))
        for name in jmeta.get("algorithms", []):
            merged.meta.setdefault("algorithms", [])
            if name not in merged.meta["algorithms"]:
                merged.meta["algorithms"].append(name)
        for f in j.results.folds:
            unit = units.setdefault((j.seed, f.fold), len(units))
            if (f.algorithm, unit) in seen:
                continue
            seen.add((f.algorithm, unit))
            if f.fold in (jmeta.get("ground_truth_folds") or []) and unit not in gt_folds:
                gt_folds.append(unit)
            merged.add(dataclasses.replace(f, fold=unit, test_session=f"seed {j.seed}, fold {f.fold} ({f.test_session})"))
    merged.meta["ground_truth_folds"] = gt_folds
    merged.meta["units"] = [{"seed": s, "fold": k} for (s, k) in units]
    return merged


def job_groups(jobs: Sequence[Job], factors: Sequence[str]) -> list[tuple[dict[str, str], list[Job]]]:
    """The jobs grouped by their values of the swept keys (``factors``), in first-seen order."""
    groups: dict[tuple[str, ...], tuple[dict[str, str], list[Job]]] = {}
    for j in jobs:
        fvals = {k: j.overrides.get(k, "(default)") for k in factors}
        groups.setdefault(tuple(fvals.values()), (fvals, []))[1].append(j)
    return list(groups.values())


def render_groups(jobs: Sequence[Job], factors: Sequence[str], comps: Sequence[dict[str, Any]]) -> list[str]:
    """The paper's three tables for each group of swept keys, with that group's paired tests."""
    lines: list[str] = []
    for fvals, group in job_groups(jobs, factors):
        label = ", ".join(f"{k}={v}" for k, v in fvals.items()) or "all jobs"
        merged = merge_results(group)
        n_units = len(merged.meta["units"])
        lines += [f"## Group: {label}", "", f"{len(group)} job(s), {n_units} (seed, fold) unit(s).", ""]
        lines += render_tables(merged, level=3, unit="units")
        fixed = ", ".join(f"{k}={v}" for k, v in fvals.items())
        mine = [c for c in comps if c["factor"] == "algorithm" and c["fixed"] == fixed]
        if mine:
            lines += ["### Paired tests between the algorithms of this group", "",
                      "Paired on the (seed, fold) units both have; mean diff = a − b.", ""]
            lines.append(markdown_table(
                ["a", "b", "metric", "pairs", "mean diff", "t-test p", "Wilcoxon p"],
                [[display(c["a"]), display(c["b"]), c["metric"], str(int(c["n_pairs"])), fmt(c["mean_diff"]),
                  fmt(c["t_pvalue"]), fmt(c["wilcoxon_pvalue"])] for c in mine]))
            lines.append("")
    return lines


def group_table_numbers(root: Path) -> dict[str, dict[str, list[float]]]:
    """:func:`~dyad.experiments.report.table_numbers` of every group of a sweep (for tests)."""
    jobs = find_jobs(root)
    factors = [k for k in swept_keys(jobs) if k not in NON_GROUPING_KEYS]
    return {", ".join(f"{k}={v}" for k, v in fvals.items()) or "all jobs": table_numbers(merge_results(group))
            for fvals, group in job_groups(jobs, factors)}


def rewrite_job_report(job_dir: Path) -> Path:
    """Rewrite one job's report from its stored ``results.json`` and ``config.yaml``."""
    results = RunResults.load(job_dir / RESULTS_FILE)
    config = None
    if (job_dir / "config.yaml").is_file():
        from omegaconf import OmegaConf

        config = OmegaConf.load(job_dir / "config.yaml")
    return write_report(results, job_dir, config=config, title=f"dyad run report: {results.meta.get('name', job_dir.name)}",
                        config_summary=results.meta.get("summary"))


def main(argv: Sequence[str] | None = None) -> int:
    """``dyad report PATH``: a job directory (rewrite its report) or a sweep (aggregate)."""
    parser = argparse.ArgumentParser(prog="dyad report", description=__doc__.split("\n\n")[0])
    parser.add_argument("path", type=Path, help="a run directory (holding results.json) or a multirun directory")
    args = parser.parse_args(list(argv) if argv is not None else None)
    path: Path = args.path
    if not path.is_dir():
        parser.error(f"{path}: no such directory")
    try:
        if (path / RESULTS_FILE).is_file():
            out = rewrite_job_report(path)
        else:
            out = aggregate(path)
    except (FileNotFoundError, ValueError) as exc:
        print(f"dyad report: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {out}")
    return 0
