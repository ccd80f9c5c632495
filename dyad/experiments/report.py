"""Write a job's report: ``report.md``, figures, CSV/JSON of every number, config, versions.

Layout of a run directory after :func:`write_report`::

    report.md               the paper's three tables beside its numbers, figures, provenance
    results.json            RunResults (every fold, metric, training history, durations)
    metrics.csv             long format: algorithm, fold, test_session, seed, metric, value
    history.csv             long format: algorithm, fold, epoch, key, value
    tables/*.csv            each table of report.md as CSV
    figures/*.png           bellman_residual_vs_epoch, <action>_durations, timeline
    config.yaml             the resolved config of the job
    versions.json           dyad version, git commit (at job start), Python and package versions

Examples:
    >>> write_report(results, Path("outputs/run"), config=cfg)   # doctest: +SKIP
"""

from __future__ import annotations

import csv
import importlib.metadata
import io
import json
import math
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any, Iterable, Sequence

from dyad.experiments import figures, tables
from dyad.experiments.cache import to_plain, write_json_atomic, write_text_atomic
from dyad.experiments.results import BEHAVIOUR, PAPER_ESTIMATOR, RunResults
from dyad.experiments.tables import fmt, markdown_table, pm

#: Packages whose versions are recorded with every report.
RECORDED_PACKAGES = (
    "torch", "torchrl", "tensordict", "numpy", "scipy", "hydra-core", "omegaconf", "pettingzoo",
    "gymnasium", "librosa", "pynndescent", "soundfile", "soxr", "matplotlib", "filelock", "tqdm",
    "praat-parselmouth", "pympi-ling", "hydra-joblib-launcher", "hydra-submitit-launcher",
)

OPE_ESTIMATORS = ("step_wis", "per_decision_is", "ordinary_is")

#: Mark next to an OPE estimate that :func:`dyad.experiments.tables.ope_reliability` flags.
UNRELIABLE_MARK = "⚠"


def reliability_warnings(results: RunResults, rows: Sequence[dict[str, Any]], unit: str = "folds") -> list[str]:
    """One warning line per algorithm whose step-wise WIS estimate is flagged unreliable."""
    out = []
    for r in rows:
        if r["algorithm"] == BEHAVIOUR or not r.get("unreliable"):
            continue
        rel = tables.ope_reliability(results, r["algorithm"])
        why = []
        if rel["low_ess_folds"]:
            low = [x for x in rel["low_ess_fractions"] if math.isfinite(x)]
            what = (f"{fmt(min(low))}" + (f" to {fmt(max(low))}" if len(low) > 1 else "")) if low else "undefined"
            why.append(f"final-step ESS / windows {what} below `eval.ope.min_ess_fraction` = "
                       f"{fmt(rel['min_ess_fraction'])} in {rel['low_ess_folds']} of {rel['folds']} {unit} (mean over all "
                       f"{unit}: {fmt(rel['ess_fraction'])})")
        if rel["error_exceeds_gain_folds"]:
            why.append(f"its error against the simulator's full-fold truth, less `eval.ope.error_flag_z` times the truth's "
                       f"SE, is larger than the smaller of the estimated and the true gain over the behaviour "
                       f"policy in {rel['error_exceeds_gain_folds']} of {rel['truth_folds']} ground-truth "
                       f"{unit} (means over them: error {fmt(rel['error_full'])}, estimated gain {fmt(rel['gain'])}, true gain "
                       f"{fmt(rel['true_gain'])}): it cannot rank this policy against the behaviour")
        out.append(f"- {UNRELIABLE_MARK} **{r['technique']}: unreliable estimate**: " + "; ".join(why) + ".")
    return out


def versions() -> dict[str, Any]:
    """dyad's version and git commit (with a dirty flag), Python, and the recorded packages."""
    import dyad

    out: dict[str, Any] = {"dyad": dyad.__version__, "python": sys.version.split()[0], "platform": platform.platform()}
    repo = Path(dyad.__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if commit.returncode == 0:
            out["git_commit"] = commit.stdout.strip()
            dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=10)
            out["git_dirty"] = bool(dirty.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        pass
    pkgs: dict[str, str | None] = {}
    for name in RECORDED_PACKAGES:
        try:
            pkgs[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            pkgs[name] = None
    out["packages"] = pkgs
    return out


def write_csv(path: Path, columns: Sequence[str], rows: Iterable[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()})
    write_text_atomic(path, buf.getvalue())


def _history_rows(results: RunResults) -> Iterable[dict[str, Any]]:
    for f in results.folds:
        for row in f.history:
            epoch = row.get("epoch")
            for k, v in row.items():
                if k != "epoch":
                    yield {"algorithm": f.algorithm, "fold": f.fold, "epoch": epoch, "key": k, "value": v}


def render_markdown(results: RunResults, *, title: str = "dyad run report", figure_paths: dict[str, Path | None] | None = None,
                    config_summary: dict[str, Any] | None = None) -> str:
    """The report's markdown text (figures referenced relative to the run directory)."""
    meta = results.meta
    lines: list[str] = [f"# {title}", ""]
    if config_summary:
        lines += ["| setting | value |", "|---|---|"] + [f"| {k} | `{v}` |" for k, v in config_summary.items()] + [""]
    if meta.get("dataset"):
        ds = meta["dataset"]
        lines += [f"Dataset: {fmt(ds.get('n_tuples', float('nan')))} tuples, {ds.get('n_dialogs', '?')} dialogs, "
                  f"{ds.get('n_sessions', '?')} sessions, actions {ds.get('action_names', '?')}.", ""]
    skipped = (meta.get("corpus") or {}).get("skipped")
    if isinstance(skipped, dict):
        n = int(skipped.get("count", 0))
        if n:
            lines += [f"Corpus: **{n} item(s) skipped** while reading (malformed or unusable input; "
                      "`dyad inspect CORPUS` lists them all). First ones:", ""]
            lines += [f"- `{x}`" for x in skipped.get("first", [])] + [""]
        else:
            lines += ["Corpus: nothing skipped while reading.", ""]

    lines += render_tables(results)

    if figure_paths:
        lines += ["## Figures", ""]
        captions = {"bellman": "Bellman residual vs epoch (paper Figure 2)", "durations": "durations, policy vs human",
                    "timeline": "one test dialog: partner speech and cues, agent actions, reward"}
        for key, p in figure_paths.items():
            if p is not None:
                cap = captions.get(key.split(":")[0], key)
                if ":" in key:
                    cap = f"{key.split(':')[1]} {cap}"
                lines += [f"![{cap}]({p.as_posix()})", ""]

    timings = meta.get("timings")
    if timings:
        cpu = meta.get("cpu_timings") or {}
        lines += ["## Wall time per stage", "", "CPU: this process's CPU time in the stage (on a shared machine the wall "
                  "time also counts the other processes; `total` CPU is the job's, from config to report; the process start-up before it, mostly imports, is not "
                  "counted).", "",
                  "| stage | seconds | CPU seconds |", "|---|---|---|"]
        lines += [f"| {k} | {v:.1f} | {fmt(float(cpu[k]), 3) if k in cpu and cpu[k] is not None else '–'} |"
                  for k, v in timings.items()] + [""]
    lines += ["Every number of this report is in `metrics.csv` / `results.json`; the resolved config is `config.yaml`, "
              "the code and package versions `versions.json`.", ""]
    return "\n".join(lines)




#: Table 2's note on the full-fold truth columns.
FULL_TRUTH_CAPTION = (
    "True V, all windows: the simulator's value of the policy over **all** OPE windows of the ground-truth folds "
    "(the windows the reported V is computed over), by control variate: the recorded return is the behaviour "
    "policy's exact truth on every window, so true V = mean recorded return of all windows + mean over the sampled "
    "windows of (policy's true window value - recorded return); ± its SE (between-window spread of that difference "
    "over the sample, finite-population corrected, plus Monte Carlo). Error, all windows = the all-window V of the "
    "same folds minus it: one fold's error per fold (a single sample, not a bias, unless several folds or seeds "
    "are averaged). The behaviour row's all-window truth is its recorded return (SE 0).")


def truth_caption(cov: dict[str, Any], horizon: Any, unit: str = "folds") -> str:
    """Table 2's ground-truth note: which folds and how many windows the truth covers."""
    folds = cov["folds"]
    n = cov["n_windows"]
    tot = cov["n_windows_total"]
    per = []
    for label, k, w, wt in zip(cov["labels"], folds, n, tot):
        size = f"{int(w)} sampled" if math.isfinite(w) else "sampled"
        of = f" of {int(wt)}" if math.isfinite(wt) else ""
        per.append(f"{label}: {size}{of} windows")
    what = "fold" if unit == "folds" else "unit"
    return (f"Ground truth: the simulator's Monte-Carlo value of the same policy on a **sample of windows of "
            f"{len(folds)} ground-truth {what}(s) only** ({'; '.join(per)}; `ground_truth_folds`, "
            f"`eval.ground_truth.n_windows`), not on all the windows V is computed over, so it is compared with "
            f"\"V on the truth's windows\" (the same estimator recomputed on exactly those {horizon}-step windows; bias = "
            f"that minus the truth, mean over the ground-truth {what}s), never with the all-window V. The behaviour row's "
            f"truth is its recorded return on those windows. Simulated corpora only.")


def render_tables(results: RunResults, *, level: int = 2, unit: str = "folds") -> list[str]:
    """The paper's three tables (plus the estimator and diagnostics tables) as markdown lines.

    Used by a job's ``report.md`` and, per group of swept keys, by ``dyad report`` on a sweep.

    Args:
        results: one job's results, or a group's merged results (folds renumbered per (seed, fold) unit).
        level: markdown heading level of the tables.
        unit: what the replicates are called in the text (``folds``, or ``(seed, fold) units``).
    """
    meta = results.meta
    h = "#" * level
    lines: list[str] = []
    cols, rows = tables.bellman_table(results)
    lines += [f"{h} Table 1: Bellman residual on the test folds", "",
              f"Mean ± std over the leave-one-session-out {unit} (paper eq. 2, computed with each fold's final network).", ""]
    lines.append(markdown_table(
        ["Technique", unit, "Bellman residual (this run)", "Bellman residual (paper)"],
        [[r["technique"], str(r["folds"]), pm(r["bellman_residual_mean"], r["bellman_residual_std"]),
          pm(r["paper_mean"], r["paper_std"])] for r in rows]))
    lines.append("")

    cols, rows = tables.ope_table(results)
    t = meta.get("ope_horizon", "T")
    lines += [f"{h} Table 2: off-policy evaluation", "",
              f"V: the step-wise WIS estimate over **all** {t}-step windows of every test fold (mean over {unit} ± std "
              f"across them; CI = 95 % Student-t interval of that mean from the per-{unit[:-1] if unit.endswith('s') else unit} "
              "values; with a single one, its own bootstrap interval), the paper's number. "
              f"The behaviour row is the logged policy's own mean discounted window return. {UNRELIABLE_MARK} marks an "
              "estimate flagged unreliable (warnings below the table).", ""]
    has_truth = any(r["truth_folds"] for r in rows)
    cov = tables.truth_coverage(results) if has_truth else None
    has_full = has_truth and any(math.isfinite(r.get("ground_truth_full", float("nan"))) for r in rows)
    header = ["Technique", unit, "V, all windows (this run)", "95 % CI", "V (paper)"]
    if has_full:
        header += ["V, all windows of the truth folds", "true V, all windows ± SE", "error, all windows"]
    if has_truth:
        header += ["V on the truth's windows", "ground truth ± MC SE", "bias on the truth's windows"]
    body = []
    for r in rows:
        mark = f" {UNRELIABLE_MARK}" if r.get("unreliable") else ""
        cells = [r["technique"], str(r["folds"]), pm(r["value"], r["value_std"]) + mark,
                 f"[{fmt(r['ci_low'])}, {fmt(r['ci_high'])}]" if math.isfinite(r["ci_low"]) else "–", fmt(r["paper_value"])]
        if has_full:
            cells += [fmt(r["value_on_truth_folds"]),
                      (f"{fmt(r['ground_truth_full'])} ± {fmt(r['ground_truth_full_se'])}"
                       if math.isfinite(r["ground_truth_full_se"]) else fmt(r["ground_truth_full"])),
                      fmt(r["error_full"])]
        if has_truth:
            cells += [fmt(r["value_on_truth_windows"]),
                      (f"{fmt(r['ground_truth'])} ± {fmt(r['ground_truth_se'])}" if math.isfinite(r["ground_truth_se"])
                       else fmt(r["ground_truth"])),
                      fmt(r["bias_on_truth_windows"])]
        body.append(cells)
    lines.append(markdown_table(header, body))
    warn = reliability_warnings(results, rows, unit)
    if warn:
        lines += ["", "**Warning: off-policy estimates that cannot be trusted here** (docs/evaluation.md, \"How far to "
                  "trust OPE\"):", "", *warn]
    if has_full:
        lines += ["", FULL_TRUTH_CAPTION]
    if cov is not None:
        lines += ["", truth_caption(cov, t, unit)]
    dialogs = [f.metrics.get("ope.n_dialogs") for a in results.algorithms() for f in results.of(a)]
    dialogs = [int(d) for d in dialogs if d is not None and math.isfinite(d)]
    if dialogs and min(dialogs) < 5:
        folds_ = [f for a in results.algorithms() for f in results.of(a)]
        n_block = sum(f.metrics.get("ope.bootstrap.block_units") == 1.0 for f in folds_)
        n_none = sum(f.metrics.get("ope.bootstrap.no_interval") == 1.0 for f in folds_)
        if n_block or n_none:
            how = ("a dialog bootstrap over so few dialogs is no 95 % interval, so (`eval.bootstrap.few_dialogs`) "
                   f"{n_block} of {len(folds_)} (algorithm, fold) intervals are a block bootstrap of windows within the "
                   f"test dialogs (conditional on those dialogs) and {n_none} have no interval (too few blocks: NaN)")
        else:
            how = "a bootstrap over so few dialogs understates the uncertainty"
        lines += ["", f"Note: the test folds hold {min(dialogs)}-{max(dialogs)} dialogs: {how}. The CI above is across "
                  f"{unit}, which is what covers the variation between partners."]
    lines.append("")
    ecols, erows = tables.estimator_table(results, OPE_ESTIMATORS)
    if erows:
        lines += [f"{h}# All estimators", "", "V and CI over all windows of every test fold. Error, all windows: that "
                  "V minus the full-fold truth (control variate, see Table 2) on the ground-truth folds, ± the truth's SE. "
                  "On the ground truth's own "
                  "sampled windows only (the folds that have a truth, `ground_truth_folds`): the estimate recomputed there, "
                  "its bias against the truth (mean of the per-fold biases) and its RMSE (the per-fold paired "
                  "bootstrap RMSEs, root mean square over folds); CI: Student-t across folds. "
                  f"{UNRELIABLE_MARK}: in some fold, the error against the full-fold truth, less `eval.ope.error_flag_z` times "
                  "the truth's SE, exceeds the smaller of the estimated and the true gain over the behaviour policy. Per-decision and ordinary IS are unnormalised: over long windows their weights "
                  "explode, which is why the paper uses step-wise WIS.", "", markdown_table(
            ["Technique", "estimator", "V, all windows", "95 % CI", "truth folds", "error, all windows ± SE",
             "V on the truth's windows", "bias vs truth", "RMSE vs truth"],
            [[r["technique"], r["estimator"], pm(r["value"], r["value_std"]) + (f" {UNRELIABLE_MARK}" if r.get("error_exceeds_gain_folds") else ""),
              f"[{fmt(r['ci_low'])}, {fmt(r['ci_high'])}]",
              str(r["truth_folds"]),
              (f"{fmt(r['error_full'])} ± {fmt(r['error_full_se'])}" if math.isfinite(r["error_full_se"])
               else fmt(r["error_full"])),
              fmt(r["value_on_truth_windows"]), fmt(r["bias"]), fmt(r["rmse"])] for r in erows]), ""]

    for action in meta.get("action_names", ["none", "laugh"])[1:]:
        ncols, nrows = tables.naturalness_table(results, action)
        if not nrows:
            continue
        label = "Table 3: " if action == "laugh" else ""
        lines += [f"{h} {label}{action} naturalness", "",
                  f"Durations (s) of contiguous {action} segments of the greedy policy on the test states, pooled over "
                  "folds, against the human segments of the same folds; KL = symmetric KL divergence of the duration "
                  "histograms (mean over folds).", ""]
        lines.append(markdown_table(
            ["", "segments", "mean", "max", "std", "IQR", "KL", "paper mean", "paper max", "paper std", "paper KL"],
            [[r["technique"], str(r["segments"]), fmt(r["mean"]), fmt(r["max"]), fmt(r["std"]), fmt(r["iqr"]),
              pm(r["kl"], r["kl_std"]) if math.isfinite(r["kl"]) else "–",
              fmt(r["paper_mean"]), fmt(r["paper_max"]), fmt(r["paper_std"]), fmt(r["paper_kl"])] for r in nrows]))
        lines.append("")
    lines += render_diagnostics(results, level=level)
    return lines


def behaviour_model_warnings(results: RunResults) -> list[str]:
    """The behaviour model's warnings of the evaluation log, as report lines: folds whose
    test-fold log-likelihood gain over the constant rate is <= 0, and folds whose ECE of
    pi_b(a|s) exceeds ``eval.behaviour.max_ece`` for some action a.

    The behaviour row's folds are read (the behaviour model is per fold, shared by all
    policies); without a behaviour row, the first algorithm's.
    """
    folds = results.of(BEHAVIOUR) or next((results.of(a) for a in results.algorithms()), [])
    no_gain, miscal = [], []
    for f in folds:
        m = f.metrics
        g = m.get("behaviour_model.loglik.loglik_gain")
        if isinstance(g, (int, float)) and math.isfinite(g) and g <= 0:
            no_gain.append((f.fold, g))
        thr = m.get("behaviour_model.max_ece")
        eces = {k.rsplit(".", 1)[1]: v for k, v in m.items() if k.startswith("behaviour_model.calibration.ece.")
                and isinstance(v, (int, float)) and math.isfinite(v)}
        if isinstance(thr, (int, float)) and eces:
            a, e = max(eces.items(), key=lambda kv: kv[1])
            if e > thr:
                miscal.append((f.fold, a, e, thr))
    out = []
    if no_gain:
        out.append(f"- {UNRELIABLE_MARK} **pi_b predicts no better than the marginal rate** in {len(no_gain)} of {len(folds)} "
                   "folds (test-fold log-likelihood gain over the constant rate <= 0: "
                   + ", ".join(f"fold {k}: {fmt(g)} nats/frame" for k, g in no_gain)
                   + "): the importance weights pi_e / pi_b carry no information about the state there.")
    if miscal:
        out.append(f"- {UNRELIABLE_MARK} **pi_b miscalibrated** in {len(miscal)} of {len(folds)} folds (ECE above "
                   f"`eval.behaviour.max_ece` = {fmt(miscal[0][3])}: "
                   + ", ".join(f"fold {k}: {fmt(e)} for action {a}" for k, a, e, _ in miscal)
                   + "): the importance weights divide by miscalibrated probabilities.")
    return out


def render_diagnostics(results: RunResults, *, level: int = 2) -> list[str]:
    """Per-algorithm diagnostics of the estimates (mean over folds): what makes a V trustworthy.

    The metrics shown are those of :data:`DIAGNOSTICS` present in the results.
    """
    cols, rows = tables.diagnostics_table(results)
    shown = [c for c in cols if c not in ("technique", "algorithm", "gain_ci_kind", "unreliable")
             and any(math.isfinite(r.get(c, float("nan"))) for r in rows)]
    if not rows or not shown:
        return []
    h = "#" * level
    labels = {c: tables.DIAGNOSTIC_LABELS.get(c, c) for c in shown}

    def cell(r: dict[str, Any], c: str) -> str:
        # the gain is the step-wise WIS estimate's: mark it as Table 2 marks that estimate
        return fmt(r.get(c, float("nan"))) + (f" {UNRELIABLE_MARK}" if c == "gain" and r.get("unreliable") else "")

    kinds = sorted({r["gain_ci_kind"] for r in rows if r.get("gain_ci_kind")})
    note = f" Gain CI: {', '.join(kinds)}." if kinds else ""
    lines = [f"{h} Diagnostics", "", "Mean over folds. " + tables.DIAGNOSTICS_NOTE + note
             + f" {UNRELIABLE_MARK}: the step-wise WIS estimate is flagged unreliable (see Table 2).", ""]
    lines.append(markdown_table(["Technique", *[labels[c] for c in shown]],
                                [[r["technique"], *[cell(r, c) for c in shown]] for r in rows]))
    lines.append("")
    warn = behaviour_model_warnings(results)
    if warn:
        lines += [*warn, ""]
    return lines


def write_report(results: RunResults, run_dir: str | Path, *, config: Any = None, title: str = "dyad run report",
                 config_summary: dict[str, Any] | None = None, progress: bool = False) -> Path:
    """Write the whole report of one job into ``run_dir``; returns the path of ``report.md``.

    Args:
        results: the job's results.
        run_dir: the job's output directory (created if needed).
        config: the resolved config (OmegaConf node or plain mapping), written as ``config.yaml``.
        title: heading of ``report.md``.
        config_summary: a few ``setting -> value`` lines shown at the top of the report.
        progress: a progress bar over the report's parts (data, tables, figures, report.md).
    """
    from tqdm.auto import tqdm

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    action_names = results.meta.get("action_names", ["none", "laugh"])
    with tqdm(total=4 + len(action_names), desc="report (data, tables, figures)", disable=not progress) as bar:
        return _write_report(results, run_dir, config=config, title=title, config_summary=config_summary, bar=bar)


def _write_report(results: RunResults, run_dir: Path, *, config: Any, title: str, config_summary: dict[str, Any] | None,
                  bar: Any) -> Path:
    write_json_atomic(run_dir / "results.json", results.to_dict())
    write_csv(run_dir / "metrics.csv", ["algorithm", "fold", "test_session", "seed", "metric", "value"], results.records())
    write_csv(run_dir / "history.csv", ["algorithm", "fold", "epoch", "key", "value"], _history_rows(results))
    bar.update(1)
    tdir = run_dir / "tables"
    write_csv(tdir / "bellman_residual.csv", *tables.bellman_table(results))
    write_csv(tdir / "ope.csv", *tables.ope_table(results))
    write_csv(tdir / "ope_estimators.csv", *tables.estimator_table(results, OPE_ESTIMATORS))
    write_csv(tdir / "diagnostics.csv", *tables.diagnostics_table(results))
    action_names = results.meta.get("action_names", ["none", "laugh"])
    for action in action_names[1:]:
        write_csv(tdir / f"naturalness_{action}.csv", *tables.naturalness_table(results, action))
    bar.update(1)

    fig_dir = run_dir / "figures"
    figs: dict[str, Path | None] = {"bellman": figures.bellman_curve_figure(results, fig_dir / "bellman_residual_vs_epoch.png")}
    bar.update(1)
    for action in action_names[1:]:
        figs[f"durations:{action}"] = figures.duration_histogram_figure(results, fig_dir / f"{action}_durations.png", action=action)
        bar.update(1)
    figs["timeline"] = figures.timeline_figure(results.timeline, fig_dir / "timeline.png")
    bar.update(1)
    rel = {k: (p.relative_to(run_dir) if p is not None else None) for k, p in figs.items()}

    if config is not None:
        from omegaconf import OmegaConf

        write_text_atomic(run_dir / "config.yaml", OmegaConf.to_yaml(OmegaConf.create(to_plain(config))))
    # the versions recorded at job start (the code that computed the numbers), else now's
    write_json_atomic(run_dir / "versions.json", results.meta.get("versions") or {**versions(), "recorded": "at report time"})
    report = run_dir / "report.md"
    write_text_atomic(report, render_markdown(results, title=title, figure_paths=rel, config_summary=config_summary))
    bar.update(1)
    return report


def table_numbers(results: RunResults) -> dict[str, list[float]]:
    """The numeric cells of the three tables that must be filled (what tests check for finiteness).

    - ``bellman_residual``: mean and std of every trained algorithm;
    - ``ope``: V of every row, the CI bounds of every trained algorithm;
    - ``ground_truth``: when the results have ground-truth folds (simulated corpus,
      ``meta["ground_truth_folds"]`` non-empty), the true value of every row, behaviour
      included, and the SE of every trained algorithm; beside them the estimate recomputed on
      the truth's windows and its bias there, of every row; and, when the folds carry
      ``ground_truth.value_full``, the full-fold truth of every row and its SE for every
      trained algorithm;
    - ``naturalness.<type>``, for **every** backchannel type of the action space: the human's
      mean duration, and for every trained algorithm its KL against the human and, when it
      produced segments of that type, its mean duration.

    A table that exists but has no cell yields an empty list (tests assert non-empty).
    """
    out: dict[str, list[float]] = {}
    algos = results.algorithms()
    _, rows = tables.bellman_table(results)
    out["bellman_residual"] = [r["bellman_residual_mean"] for r in rows] + [r["bellman_residual_std"] for r in rows]
    _, rows = tables.ope_table(results)
    out["ope"] = [r["value"] for r in rows] + [r["ci_low"] for r in rows if r["algorithm"] != BEHAVIOUR] + \
                 [r["ci_high"] for r in rows if r["algorithm"] != BEHAVIOUR]
    if results.meta.get("ground_truth_folds"):
        by = {r["algorithm"]: r for r in rows}
        out["ground_truth"] = [by[a]["ground_truth"] if a in by else float("nan") for a in [BEHAVIOUR, *algos]] + \
                              [by[a]["ground_truth_se"] if a in by else float("nan") for a in algos] + \
                              [by[a]["value_on_truth_windows"] if a in by else float("nan") for a in [BEHAVIOUR, *algos]] + \
                              [by[a]["bias_on_truth_windows"] if a in by else float("nan") for a in [BEHAVIOUR, *algos]]
        if any(math.isfinite(r.get("ground_truth_full", float("nan"))) for r in rows):
            # the full-fold (control variate) truth of every row and its SE for every trained algorithm
            out["ground_truth"] += [by[a]["ground_truth_full"] if a in by else float("nan") for a in [BEHAVIOUR, *algos]] + \
                                   [by[a]["ground_truth_full_se"] if a in by else float("nan") for a in algos]
    for action in results.meta.get("action_names", ["none", "laugh"])[1:]:
        _, rows = tables.naturalness_table(results, action)
        by = {r["algorithm"]: r for r in rows}
        cells = [by["human"]["mean"] if "human" in by else float("nan")]
        for a in algos:
            r = by.get(a)
            if r is None:
                cells.append(float("nan"))
                continue
            cells.append(r["kl"])
            if r["segments"]:
                cells.append(r["mean"])
        out[f"naturalness.{action}"] = cells
    return out


__all__ = ["write_report", "render_markdown", "render_tables", "render_diagnostics", "behaviour_model_warnings", "versions", "write_csv", "table_numbers", "PAPER_ESTIMATOR"]
