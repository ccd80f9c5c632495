"""The paper's three tables, computed from :class:`RunResults`, beside its published numbers.

Each ``*_table`` function returns ``(columns, rows)``: rows are dicts keyed by column, so the
same rows feed ``report.md`` (:func:`markdown_table`), the CSV files and ``dyad report``.

Published numbers (Hussain et al.): Table 1 Bellman residual on the test folds, mean +- std
over 5 folds; Table 2 step-wise WIS estimate of V over 250-step windows; Table 3 laugh
durations of the greedy policy against the human's, with the symmetric KL divergence.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

import numpy as np

from dyad.experiments.results import (
    BEHAVIOUR,
    HUMAN,
    METRIC_BELLMAN,
    PAPER_ESTIMATOR,
    RunResults,
    naturalness_metric,
    ope_metric,
    truth_metric,
)

#: Table 1 (test-set Bellman residual, mean, std over 5 folds).
PAPER_BELLMAN: dict[str, tuple[float, float]] = {"nfq": (0.0571, 0.0097), "batch_dqn": (0.0371, 0.0130)}
#: Table 2 (step-wise WIS estimate of V, T = 250).
PAPER_OPE: dict[str, float] = {BEHAVIOUR: 23.15, "nfq": 24.32, "batch_dqn": 27.57}
#: Table 3 (laugh duration in seconds: mean, max, std; symmetric KL against the human).
PAPER_LAUGH: dict[str, dict[str, float]] = {
    HUMAN: {"mean": 0.95, "max": 9.17, "std": 0.89, "kl": float("nan")},
    "nfq": {"mean": 1.15, "max": 198.45, "std": 3.18, "kl": 0.2890},
    "batch_dqn": {"mean": 0.76, "max": 46.45, "std": 0.99, "kl": 0.1921},
}

#: Display names; unknown algorithms are shown by their config name.
DISPLAY_NAMES: dict[str, str] = {
    BEHAVIOUR: "Dataset (behaviour policy)",
    HUMAN: "Human",
    "nfq": "Neural Fitted Q-Iterations",
    "dqn": "Offline DQN (ablation)",
    "batch_dqn": "Batch-DQN",
    "double_dqn": "Double DQN",
    "drqn": "DRQN",
    "cql": "Discrete CQL",
    "bc": "Behaviour cloning",
}

Columns = list[str]
Rows = list[dict[str, Any]]


def display(name: str) -> str:
    return DISPLAY_NAMES.get(name, name)


def mean_std(values: Sequence[float]) -> tuple[float, float, int]:
    """Mean and sample std (ddof=1, as across folds) of the finite values, and their count."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return float("nan"), float("nan"), 0
    std = float(v.std(ddof=1)) if v.size > 1 else 0.0
    return float(v.mean()), std, int(v.size)


def across_fold_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """Two-sided Student-t interval of the mean of the finite per-fold values.

    ``mean ± t_{(1 + level) / 2, K - 1} * s / sqrt(K)`` over the K folds (sample std ``s``,
    ddof = 1): the folds' values are the replicates of an across-fold mean (each fold's own
    bootstrap interval describes that fold only; averaging their bounds is not a CI of the
    mean). NaN with fewer than 2 finite values.

    Examples:
        >>> lo, hi = across_fold_ci([1.0, 2.0, 3.0])  # mean 2, s = 1, t_{0.975, 2} = 4.3027
        >>> round(lo, 4), round(hi, 4)
        (-0.4841, 4.4841)
    """
    from scipy.stats import t as student_t

    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)
    if v.size < 2:
        return float("nan"), float("nan")
    half = float(student_t.ppf(0.5 + level / 2.0, v.size - 1)) * float(v.std(ddof=1)) / math.sqrt(v.size)
    return float(v.mean() - half), float(v.mean() + half)


def fold_ci(results: RunResults, algo: str, estimator: str, level: float = 0.95) -> tuple[float, float, str]:
    """The CI of an algorithm's across-fold mean estimate, and what it is.

    With two or more folds: :func:`across_fold_ci` of the per-fold values (``"t over K
    folds"``). With one fold: that fold's own bootstrap interval (``"bootstrap, 1 fold"``).
    """
    vals = [v for v in results.values(algo, ope_metric(estimator)) if v is not None and math.isfinite(v)]
    if len(vals) >= 2:
        lo, hi = across_fold_ci(vals, level)
        return lo, hi, f"t over {len(vals)} folds"
    lo = results.values(algo, ope_metric(estimator, "ci_low"))
    hi = results.values(algo, ope_metric(estimator, "ci_high"))
    if len(vals) == 1 and lo and hi:
        return float(lo[0]), float(hi[0]), "bootstrap, 1 fold"
    return float("nan"), float("nan"), ""


def _default_min_ess_fraction() -> float:
    from evaluation.config import OPEConfig

    return float(OPEConfig().min_ess_fraction)


def _default_error_flag_z() -> float:
    from evaluation.config import OPEConfig

    return float(OPEConfig().error_flag_z)


def ope_reliability(results: RunResults, algo: str, estimator: str = PAPER_ESTIMATOR) -> dict[str, Any]:
    """Which folds flag an algorithm's OPE estimate as unreliable, and why.

    Per fold: ``low_ess`` (``ope.step_wis.low_ess``, else final-step ESS / windows below
    ``ope.min_ess_fraction``; step-wise WIS only) and ``error_exceeds_gain``
    (``evaluation.diagnostics.error_exceeds_gain`` of the fold's ``error_full`` and gain, else
    the stored ``ope.<est>.error_exceeds_gain``:
    |``error_full``| less ``ope.error_flag_z`` times ``error_full_se`` larger than the smaller
    of the estimated and the true gain over the behaviour policy; folds with a full-fold
    ground truth only; a fold where the truth's SE leaves it undetermined counts in
    ``undetermined_folds``, neither in ``truth_folds`` nor as flagged).

    Returns:
        ``{"folds", "low_ess_folds", "error_exceeds_gain_folds", "truth_folds", "undetermined_folds",
        "unreliable", "ess_fraction", "low_ess_fractions", "min_ess_fraction", "error_full",
        "gain"}``: counts of folds, ``unreliable`` = any flag raised, the mean ESS fraction
        over all folds and the flagged folds' own fractions, and the means over the
        ground-truth folds of the error and the estimated gain (for the report's warning).
    """
    folds = results.of(algo)
    low = exceeds = with_truth = undetermined = 0
    frac, thr, err, gain, flagged = [], [], [], [], []
    for f in folds:
        m = f.metrics
        if estimator == "step_wis":
            t = m.get("ope.min_ess_fraction", _default_min_ess_fraction())
            fr_ = m.get("ope.step_wis.ess_fraction", float("nan"))
            flag = m.get("ope.step_wis.low_ess")
            if flag is None and math.isfinite(fr_):
                flag = float(fr_ < t)
            low += int(flag == 1.0)
            if flag == 1.0:
                flagged.append(fr_)
            frac.append(fr_)
            thr.append(t)
        e = m.get(ope_metric(estimator, "error_full"), float("nan"))
        g = m.get("ope.gain_over_behaviour.value", float("nan")) if estimator == "step_wis" else \
            m.get(ope_metric(estimator), float("nan")) - m.get(ope_metric("behaviour"), float("nan"))
        # recomputed from the numbers when they are there (the stored flag otherwise), so a
        # report re-rendered from older results applies the current rule
        x = m.get(ope_metric(estimator, "error_exceeds_gain"))
        if math.isfinite(e) and math.isfinite(g):
            from evaluation.diagnostics import error_exceeds_gain

            # results filed without the truth's SE: the error is taken as exact (se 0)
            se = m.get(ope_metric(estimator, "error_full_se"), 0.0)
            x = error_exceeds_gain(e, g, se, m.get("ope.error_flag_z", _default_error_flag_z()))
            undetermined += int(not math.isfinite(x))
        if x is not None and math.isfinite(x):
            with_truth += 1
            exceeds += int(x == 1.0)
            err.append(e)
            gain.append(g)
    return {"folds": len(folds), "low_ess_folds": low, "error_exceeds_gain_folds": exceeds, "truth_folds": with_truth,
            "undetermined_folds": undetermined,
            "unreliable": bool(low or exceeds), "ess_fraction": mean_std(frac)[0], "low_ess_fractions": flagged,
            "true_gain": mean_std([g_ - e_ for g_, e_ in zip(gain, err)])[0],
            "min_ess_fraction": mean_std(thr)[0],
            "error_full": mean_std(err)[0], "gain": mean_std(gain)[0]}


def bellman_table(results: RunResults) -> tuple[Columns, Rows]:
    """Table 1: test-fold Bellman residual per algorithm, mean and std over folds."""
    cols = ["technique", "algorithm", "folds", "bellman_residual_mean", "bellman_residual_std", "paper_mean", "paper_std"]
    rows: Rows = []
    for algo in results.algorithms():
        m, s, n = mean_std(results.values(algo, METRIC_BELLMAN))
        pm, ps = PAPER_BELLMAN.get(algo, (float("nan"), float("nan")))
        rows.append(
            {"technique": display(algo), "algorithm": algo, "folds": n, "bellman_residual_mean": m,
             "bellman_residual_std": s, "paper_mean": pm, "paper_std": ps}
        )
    return cols, rows


def truth_metric_on_windows(estimator: str) -> str:
    """``ground_truth.ope.<estimator>.value``: the estimator recomputed on exactly the truth's windows."""
    return f"ground_truth.ope.{estimator}.value"


def truth_coverage(results: RunResults) -> dict[str, Any]:
    """Which folds and how many windows the ground truth covers (for Table 2's caption).

    The truth is the simulator's value on ``eval.ground_truth.n_windows`` windows sampled from
    each ground-truth fold's test windows (``ground_truth_folds``), not on all of them.

    Returns:
        ``{"folds": [fold, ...], "labels": [test session, ...], "n_windows": [per fold],
        "n_windows_total": [per fold]}``: the folds where a trained algorithm has a truth, its
        sample size and the fold's number of OPE windows (from the metrics, else NaN).
    """
    out: dict[str, Any] = {"folds": [], "labels": [], "n_windows": [], "n_windows_total": []}
    by_fold: dict[int, Any] = {}
    for algo in results.algorithms():
        for f in results.of(algo):
            if math.isfinite(f.metrics.get(truth_metric(), float("nan"))):
                by_fold.setdefault(f.fold, f)
    for k in sorted(by_fold):
        f = by_fold[k]
        out["folds"].append(k)
        out["labels"].append(f.test_session or f"fold {k}")
        out["n_windows"].append(f.metrics.get(truth_metric("n_windows"), float("nan")))
        total = f.metrics.get(truth_metric("n_windows_total"), f.metrics.get("ope.n_windows", float("nan")))
        out["n_windows_total"].append(total)
    return out


def ope_table(results: RunResults, estimator: str = PAPER_ESTIMATOR) -> tuple[Columns, Rows]:
    """Table 2: OPE estimate of V (mean over folds) with its CI and, on simulated data, the truth.

    Three sets of numbers, kept apart:

    - ``value`` (± ``value_std``, CI): the estimate over **all** OPE windows of every test
      fold, the paper's number. The CI (``ci_kind``) is the 95 % Student-t interval of the
      across-fold mean from the per-fold values (:func:`fold_ci`; one fold: its bootstrap
      interval); ``value_std`` is the spread across folds. The behaviour row is the logged
      policy's own value (mean discounted window return). ``unreliable`` (with
      ``low_ess_folds`` and ``error_exceeds_gain_folds``, :func:`ope_reliability`) flags an
      estimate that rests on too few windows or whose error against the truth exceeds the
      gain over the behaviour policy it claims.
    - ``ground_truth_full`` (± ``ground_truth_full_se``): the simulator's value over **all** OPE
      windows of the ground-truth folds, by control variate (``ground_truth.value_full``: the
      recorded return is the behaviour's exact truth on every window, and only the policy's
      difference to it is estimated on the sampled windows); beside it ``value_on_truth_folds``
      (the all-window estimate on the same folds) and ``error_full`` = that minus the
      full-fold truth (one error per fold, averaged: a single-sample error, not a bias, unless
      several folds or seeds are averaged). This validates the reported number itself.
    - ``ground_truth`` (± ``ground_truth_se``, the Monte-Carlo SE) and, beside it,
      ``value_on_truth_windows``: the same estimator recomputed on exactly the truth's sampled
      windows (``ground_truth.ope.<est>.value``), with ``bias_on_truth_windows`` = estimate
      minus truth on those windows (mean of the per-fold ``ope.<est>.bias``). All three are
      means over the ground-truth folds only (``truth_folds``); ``truth_windows`` is the number
      of sampled windows summed over them. Only these are comparable with each other.
    """
    cols = ["technique", "algorithm", "folds", "value", "value_std", "ci_low", "ci_high", "truth_folds", "truth_windows",
            "value_on_truth_folds", "ground_truth_full", "ground_truth_full_se", "error_full", "value_on_truth_windows",
            "ground_truth", "ground_truth_se", "bias_on_truth_windows", "paper_value", "ci_kind", "unreliable",
            "low_ess_folds", "error_exceeds_gain_folds"]
    rows: Rows = []
    for algo in [BEHAVIOUR, *results.algorithms()]:
        est = "behaviour" if algo == BEHAVIOUR else estimator
        m, s, n = mean_std(results.values(algo, ope_metric(est)))
        if n == 0 and algo == BEHAVIOUR:
            continue
        lo, hi, ci_kind = fold_ci(results, algo, est)
        rel = ope_reliability(results, algo, est) if algo != BEHAVIOUR else None
        truth_folds = [f for f in results.of(algo) if math.isfinite(f.metrics.get(truth_metric(), float("nan")))]
        gt, _, _ = mean_std([f.metrics[truth_metric()] for f in truth_folds])
        se = _pooled_se([f.metrics.get(truth_metric("se"), float("nan")) for f in truth_folds])
        on_truth = [f.metrics.get(truth_metric_on_windows(est), float("nan")) for f in truth_folds]
        v_truth, _, n_on = mean_std(on_truth)
        if algo == BEHAVIOUR:
            # the behaviour row's truth is its recorded return on the sampled windows: the error
            # is computed here (the policies' ope.behaviour.bias is against *their* truth)
            errs = [v - f.metrics[truth_metric()] for v, f in zip(on_truth, truth_folds)]
        else:
            errs = [f.metrics.get(ope_metric(est, "bias"), float("nan")) for f in truth_folds]
        bias, _, _ = mean_std(errs)
        n_windows = [f.metrics.get(truth_metric("n_windows"), float("nan")) for f in truth_folds]
        # the full-fold truth (control variate) and the all-window estimate on the same folds
        full = [f for f in truth_folds if math.isfinite(f.metrics.get(truth_metric("value_full"), float("nan")))]
        v_full, _, n_full = mean_std([f.metrics[truth_metric("value_full")] for f in full])
        se_full = _pooled_se([f.metrics.get(truth_metric("value_full_se"), float("nan")) for f in full])
        v_on_folds, _, _ = mean_std([f.metrics.get(ope_metric(est), float("nan")) for f in full])
        err_full, _, _ = mean_std([f.metrics.get(ope_metric(est), float("nan")) - f.metrics[truth_metric("value_full")]
                                   for f in full])
        full_ok = n_full == len(truth_folds) and n_full > 0
        rows.append(
            {"technique": display(algo), "algorithm": algo, "folds": n, "value": m, "value_std": s, "ci_low": lo,
             "ci_high": hi, "truth_folds": len(truth_folds),
             "truth_windows": float(sum(n_windows)) if n_windows and all(math.isfinite(x) for x in n_windows) else float("nan"),
             "value_on_truth_folds": v_on_folds if full_ok else float("nan"),
             "ground_truth_full": v_full if full_ok else float("nan"),
             "ground_truth_full_se": se_full if full_ok else float("nan"),
             "error_full": err_full if full_ok else float("nan"),
             "value_on_truth_windows": v_truth if n_on == len(truth_folds) else float("nan"),
             "ground_truth": gt, "ground_truth_se": se,
             "bias_on_truth_windows": bias if n_on == len(truth_folds) else float("nan"),
             "paper_value": PAPER_OPE.get(algo, float("nan")), "ci_kind": ci_kind,
             "unreliable": bool(rel and rel["unreliable"]),
             "low_ess_folds": rel["low_ess_folds"] if rel else 0,
             "error_exceeds_gain_folds": rel["error_exceeds_gain_folds"] if rel else 0}
        )
    return cols, rows


def estimator_table(results: RunResults, estimators: Iterable[str]) -> tuple[Columns, Rows]:
    """Every OPE estimator per algorithm: V over all windows, its error against the full-fold
    truth, and its error on the truth's windows.

    ``error_full`` (± ``error_full_se``) = mean over the ground-truth folds of the per-fold
    ``ope.<est>.error_full`` (all-window estimate minus the control-variate full-fold truth
    ``ground_truth.value_full``; one sample per fold, so a single-sample error unless several
    folds or seeds are averaged); ``ground_truth_full`` is that truth.

    ``value`` (± std) is over all windows of every test fold; its CI is the across-fold
    Student-t interval (:func:`fold_ci`). ``value_on_truth_windows``,
    ``bias`` and ``rmse`` are on the ground truth's own sampled windows, over the folds that
    have a truth: ``bias`` = mean over those folds of the per-fold ``ope.<est>.bias`` (the
    estimate recomputed on the truth's windows minus the truth), ``rmse`` = root mean square
    of the per-fold ``ope.<est>.rmse`` (paired bootstrap RMSE): ``sqrt(mean_k rmse_k^2)``, the
    RMSE of all folds' resamples pooled with equal weight per fold. A fold without these per-fold errors
    contributes none: the full-fold estimate minus a sampled truth would mix window-sampling
    error into the estimator's error.
    """
    cols = ["technique", "algorithm", "estimator", "value", "value_std", "ci_low", "ci_high", "truth_folds",
            "ground_truth_full", "ground_truth_full_se", "error_full", "error_full_se", "value_on_truth_windows", "bias",
            "rmse", "ci_kind", "unreliable", "error_exceeds_gain_folds"]
    rows: Rows = []
    for algo in results.algorithms():
        for est in estimators:
            vals = results.values(algo, ope_metric(est))
            if not vals:
                continue
            m, s, _ = mean_std(vals)
            lo, hi, ci_kind = fold_ci(results, algo, est)
            rel = ope_reliability(results, algo, est)
            matched = [f for f in results.of(algo) if math.isfinite(f.metrics.get(ope_metric(est, "bias"), float("nan")))
                       and math.isfinite(f.metrics.get(truth_metric(), float("nan")))]
            bias, _, n_b = mean_std([f.metrics[ope_metric(est, "bias")] for f in matched])
            rmse_sq, _, _ = mean_std([f.metrics.get(ope_metric(est, "rmse"), float("nan")) ** 2 for f in matched])
            rmse = math.sqrt(rmse_sq) if math.isfinite(rmse_sq) else float("nan")
            v_truth, _, _ = mean_std([f.metrics.get(truth_metric_on_windows(est), float("nan")) for f in matched])
            full = [f for f in results.of(algo) if math.isfinite(f.metrics.get(ope_metric(est, "error_full"), float("nan")))]
            err_full, _, _ = mean_std([f.metrics[ope_metric(est, "error_full")] for f in full])
            err_full_se = _pooled_se([f.metrics.get(ope_metric(est, "error_full_se"), float("nan")) for f in full])
            if est == "behaviour":  # its full-fold truth is the recorded return itself
                v_full = mean_std([f.metrics.get(truth_metric("behaviour_value_full"), float("nan")) for f in full])[0]
            else:
                v_full = mean_std([f.metrics.get(truth_metric("value_full"), float("nan")) for f in full])[0]
            rows.append({"technique": display(algo), "algorithm": algo, "estimator": est, "value": m, "value_std": s,
                         "ci_low": lo, "ci_high": hi, "truth_folds": n_b, "ground_truth_full": v_full,
                         "ground_truth_full_se": err_full_se, "error_full": err_full, "error_full_se": err_full_se,
                         "value_on_truth_windows": v_truth, "bias": bias, "rmse": rmse, "ci_kind": ci_kind,
                         "unreliable": rel["unreliable"], "error_exceeds_gain_folds": rel["error_exceeds_gain_folds"]})
    return cols, rows


def naturalness_table(results: RunResults, action: str = "laugh") -> tuple[Columns, Rows]:
    """Table 3: duration statistics of one backchannel type, policies against the human.

    Durations are pooled over the test folds (so ``max`` is the longest segment anywhere);
    ``kl`` is the per-fold symmetric KL against that fold's human durations, averaged.
    """
    cols = ["technique", "algorithm", "segments", "mean", "max", "std", "iqr", "kl", "kl_std",
            "paper_mean", "paper_max", "paper_std", "paper_kl"]
    rows: Rows = []
    for algo in [HUMAN, *results.algorithms()]:
        durs: list[float] = []
        for f in results.of(algo):
            durs.extend(f.durations.get(action, []))
        if algo == HUMAN and not results.of(HUMAN):
            continue
        d = np.asarray(durs, dtype=np.float64)
        kl_m, kl_s, _ = mean_std(results.values(algo, naturalness_metric(action, "kl")))
        paper = PAPER_LAUGH.get(algo, {}) if action == "laugh" else {}
        rows.append(
            {"technique": display(algo), "algorithm": algo, "segments": int(d.size),
             "mean": float(d.mean()) if d.size else float("nan"),
             "max": float(d.max()) if d.size else float("nan"),
             "std": float(d.std(ddof=0)) if d.size else float("nan"),
             "iqr": float(np.subtract(*np.percentile(d, [75, 25]))) if d.size else float("nan"),
             "kl": kl_m if algo != HUMAN else float("nan"), "kl_std": kl_s if algo != HUMAN else float("nan"),
             "paper_mean": paper.get("mean", float("nan")), "paper_max": paper.get("max", float("nan")),
             "paper_std": paper.get("std", float("nan")), "paper_kl": paper.get("kl", float("nan"))}
        )
    return cols, rows


#: Diagnostics shown beside the tables, by metric name (the first found of each tuple is used;
#: names from ``evaluation.evaluate.flat_metrics`` / ``dyad.experiments.evaluate``).
DIAGNOSTICS: dict[str, tuple[str, ...]] = {
    "behaviour_ece": ("behaviour_model.calibration.ece", "behaviour_model.ece"),
    "behaviour_recall": ("behaviour_model.recall.recall_at_k", "behaviour_model.recall.recall", "behaviour_model.recall"),
    "behaviour_loglik": ("behaviour_model.loglik.loglik_model", "behaviour_model.loglik.mean", "behaviour_model.loglik"),
    "behaviour_loglik_gain": ("behaviour_model.loglik.loglik_gain",),
    "ess_final": ("ope.step_wis.ess",),
    "ess_min": ("ope.step_wis.ess_min",),
    "ess_fraction": ("ope.step_wis.ess_fraction",),
    "max_weight_share": ("ope.step_wis.max_weight_share",),
    "gain": ("ope.gain_over_behaviour.value",),
    "gain_ci_low": ("ope.gain_over_behaviour.ci_low",),
    "gain_ci_high": ("ope.gain_over_behaviour.ci_high",),
    "ground_truth_se": ("ground_truth.value_se", "ground_truth.se"),
    "ground_truth_relative_se": ("ground_truth.relative_se",),
    "ground_truth_gain": ("ground_truth.gain", "ground_truth.greedy_gain"),
    "ground_truth_gain_se": ("ground_truth.gain_se", "ground_truth.greedy_gain_se"),
}
DIAGNOSTIC_LABELS: dict[str, str] = {
    "behaviour_ece": "pi_b ECE", "behaviour_recall": "pi_b recall@k", "behaviour_loglik": "pi_b log-lik", "behaviour_loglik_gain": "log-lik gain over marginal",
    "ess_final": "ESS (final step)", "ess_min": "ESS (min)", "ess_fraction": "ESS / windows", "max_weight_share": "max weight share",
    "gain": "V gain over pi_b", "gain_ci_low": "gain CI low", "gain_ci_high": "gain CI high",
    "ground_truth_se": "ground truth MC SE", "ground_truth_relative_se": "truth relative SE", "ground_truth_gain": "true greedy gain over pi_b", "ground_truth_gain_se": "true gain SE",
}
DIAGNOSTICS_NOTE = ("pi_b: the nearest-neighbour behaviour model on the test fold (ECE = expected calibration error "
                    "of its action probabilities, lower is better). ESS: Kish effective sample size of the step-wise "
                    "WIS weights over the windows (a small ESS means V rests on few windows); max weight share: the largest "
                    "window's share of the final weights. Gain: the policy's V minus the behaviour policy's, on the same "
                    "windows, mean over folds, with the 95 % CI of that mean (Student-t across folds; one fold: its bootstrap CI). "
                    "Ground truth MC SE: the Monte-Carlo standard error of the simulator's "
                    "value on its sampled windows, as the SE of the mean over folds (relative SE = per-fold SE / |value|, "
                    "mean over folds); true greedy gain: the greedy policy's true "
                    "value minus the recorded behaviour's on the same windows, with the SE of its mean over folds.")


def _diag(results: RunResults, algo: str, names: tuple[str, ...]) -> float:
    for name in names:
        vals = results.values(algo, name)
        if vals:
            return mean_std(vals)[0]
    return float("nan")


#: Diagnostics that are standard errors of a per-fold estimate: the table shows the SE of the
#: across-fold mean (:func:`_pooled_se`), not the mean per-fold SE.
_DIAGNOSTIC_SES: tuple[str, ...] = ("ground_truth_se", "ground_truth_gain_se")


def _diag_values(results: RunResults, algo: str, names: tuple[str, ...]) -> list[float]:
    for name in names:
        vals = results.values(algo, name)
        if vals:
            return [v for v in vals if v is not None]
    return []


def diagnostics_table(results: RunResults, level: float = 0.95) -> tuple[Columns, Rows]:
    """The estimates' diagnostics per row (behaviour first), mean over folds; NaN where absent.

    The gain's CI (``gain_ci_low`` / ``gain_ci_high``, ``gain_ci_kind``) is that of the
    across-fold mean gain, as in Table 2: the Student-t interval of the per-fold gains
    (:func:`across_fold_ci`) with two or more folds, the fold's own bootstrap interval with
    one. The SE columns (``ground_truth_se``, ``ground_truth_gain_se``) are the SE of the
    across-fold mean, ``sqrt(sum se_k^2) / K`` (:func:`_pooled_se`). ``unreliable`` is
    :func:`ope_reliability`'s flag of the step-wise WIS estimate (False for the behaviour row).
    """
    cols = ["technique", "algorithm", *DIAGNOSTICS, "gain_ci_kind", "unreliable"]
    rows: Rows = []
    for algo in [BEHAVIOUR, *results.algorithms()]:
        if not results.of(algo):
            continue
        row: dict[str, Any] = {"technique": display(algo), "algorithm": algo}
        for col, names in DIAGNOSTICS.items():
            row[col] = _pooled_se(_diag_values(results, algo, names)) if col in _DIAGNOSTIC_SES else _diag(results, algo, names)
        gains = [g for g in _diag_values(results, algo, DIAGNOSTICS["gain"]) if math.isfinite(g)]
        row["gain_ci_kind"] = ""
        if len(gains) >= 2:
            row["gain_ci_low"], row["gain_ci_high"] = across_fold_ci(gains, level)
            row["gain_ci_kind"] = f"t over {len(gains)} folds"
        elif len(gains) == 1:
            lo = _diag_values(results, algo, DIAGNOSTICS["gain_ci_low"])
            hi = _diag_values(results, algo, DIAGNOSTICS["gain_ci_high"])
            row["gain_ci_low"] = float(lo[0]) if len(lo) == 1 else float("nan")
            row["gain_ci_high"] = float(hi[0]) if len(hi) == 1 else float("nan")
            row["gain_ci_kind"] = "bootstrap, 1 fold" if len(lo) == 1 and len(hi) == 1 else ""
        else:
            row["gain_ci_low"] = row["gain_ci_high"] = float("nan")
        row["unreliable"] = bool(algo != BEHAVIOUR and ope_reliability(results, algo)["unreliable"])
        rows.append(row)
    return cols, rows


def _pooled_se(ses: Sequence[float]) -> float:
    # SE of a mean of independent per-fold estimates: sqrt(sum se_k^2) / K.
    v = [x for x in ses if x is not None and math.isfinite(x)]
    if not v:
        return float("nan")
    return float(math.sqrt(sum(x * x for x in v)) / len(v))


#: Magnitudes below this print as 0: they are rounding residue, not measurements.
ZERO_DISPLAY_TOLERANCE = 1e-9


def fmt(x: Any, digits: int = 4) -> str:
    """Format a cell: floats to ``digits`` significant decimals, NaN as an en dash, and
    ``|x| <`` :data:`ZERO_DISPLAY_TOLERANCE` as 0."""
    if x is None:
        return "–"
    if isinstance(x, (float, np.floating)):
        if not math.isfinite(float(x)):
            return "–"
        ax = abs(float(x))
        if ax < ZERO_DISPLAY_TOLERANCE:  # float noise of a difference of equal numbers (e.g. -1.4e-15)
            return f"{0.0:.{digits}f}"
        if ax != 0 and (ax < 10 ** -(digits - 1) or ax >= 10**6):
            return f"{float(x):.{digits - 1}e}"
        return f"{float(x):.{digits}f}" if ax < 1 else f"{float(x):.{max(digits - 2, 2)}f}"
    return str(x)


def pm(mean: float, std: float, digits: int = 4) -> str:
    """``mean ± std`` (an en dash when undefined)."""
    if not (isinstance(mean, (float, int)) and math.isfinite(mean)):
        return "–"
    m = fmt(float(mean), digits)
    if not (isinstance(std, (float, int)) and math.isfinite(std)):
        return m
    if "e" in m:
        return f"{m} ± {float(std):.{digits - 1}e}"
    decimals = len(m.split(".")[1]) if "." in m else 0
    return f"{m} ± {float(std):.{decimals}f}"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub-flavoured markdown table from display strings."""
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for r in rows:
        out.append("| " + " | ".join(fmt(c) if not isinstance(c, str) else c for c in r) + " |")
    return "\n".join(out)
