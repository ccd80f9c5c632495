"""Bootstrap confidence intervals for the OPE estimators, resampling whole dialogs.

Windows of one dialog overlap and share a partner, so they are not independent; the resampling
unit is the dialog (the ``group`` of :class:`~evaluation.ope.Windows`). A replicate draws G
dialogs with replacement; because :class:`~evaluation.ope.WindowStats` keeps per-dialog sums,
a replicate is a row of multiplicities and every estimator of every replicate is one matrix
product (:func:`~evaluation.ope.estimates`). The interval is the percentile interval at
``level``. The same multiplicities can be reused for another policy on the same windows, which
gives paired intervals for differences (:func:`paired_difference_ci`).
"""

from __future__ import annotations

import warnings
from typing import Any

import torch
from torch import Tensor

from evaluation.config import BootstrapConfig
from evaluation.ope import ESTIMATORS, WindowStats, estimates

__all__ = ["dialog_resample_counts", "percentile_interval", "bootstrap_ci", "paired_difference_ci"]


def dialog_resample_counts(n_groups: int, n_resamples: int, seed: int) -> Tensor:
    """``[B, G]`` float64 multiplicities: each row draws ``G`` groups with replacement.

    Examples:
        >>> c = dialog_resample_counts(5, 3, 0)
        >>> c.shape, c.sum(1).tolist()
        (torch.Size([3, 5]), [5.0, 5.0, 5.0])
    """
    if n_groups < 1 or n_resamples < 1:
        raise ValueError(f"need >= 1 group and >= 1 resample, got {n_groups} and {n_resamples}")
    g = torch.Generator().manual_seed(int(seed))
    draws = torch.randint(0, n_groups, (n_resamples, n_groups), generator=g)
    counts = torch.zeros(n_resamples, n_groups, dtype=torch.float64)
    counts.scatter_add_(1, draws, torch.ones_like(draws, dtype=torch.float64))
    return counts


def percentile_interval(replicates: Tensor, level: float) -> tuple[float, float]:
    """Two-sided percentile interval of the finite replicates (NaN if there are none)."""
    if not 0 < level < 1:
        raise ValueError(f"bootstrap.level must be in (0, 1), got {level}")
    x = replicates[torch.isfinite(replicates)].to(torch.float64)
    if x.numel() == 0:
        return float("nan"), float("nan")
    alpha = (1.0 - level) / 2.0
    lo, hi = torch.quantile(x, torch.tensor([alpha, 1.0 - alpha], dtype=torch.float64)).tolist()
    return lo, hi


def bootstrap_ci(stats: WindowStats, cfg: BootstrapConfig | None = None, counts: Tensor | None = None) -> dict[str, dict[str, Any]]:
    """Point estimate, percentile CI and bootstrap SE of every estimator.

    Args:
        stats: per-dialog window statistics.
        cfg: number of resamples, level, seed.
        counts: optional ``[B, G]`` multiplicities (to pair with another policy's run).

    Returns:
        ``{estimator: {"value", "ci_low", "ci_high", "se", "n_invalid", "replicates"}}``;
        ``n_invalid`` counts replicates where the estimator is undefined (NaN).

    Warns (``RuntimeWarning``) when fewer than ``cfg.min_dialogs`` dialogs have windows.
    """
    cfg = cfg or BootstrapConfig()
    n_dialogs = int((stats.n > 0).sum())
    if n_dialogs < cfg.min_dialogs:
        warnings.warn(
            f"bootstrap over only {n_dialogs} dialog(s) with windows (bootstrap.min_dialogs="
            f"{cfg.min_dialogs}): resampling so few dialogs understates the spread; treat the "
            "confidence intervals as unreliable",
            RuntimeWarning,
            stacklevel=2,
        )
    if counts is None:
        counts = dialog_resample_counts(stats.n.numel(), cfg.n_resamples, cfg.seed)
    point = estimates(stats)
    reps = estimates(stats, counts)
    out: dict[str, dict[str, Any]] = {}
    for name in ESTIMATORS:
        r = reps[name]
        lo, hi = percentile_interval(r, cfg.level)
        fin = r[torch.isfinite(r)]
        out[name] = {
            "value": float(point[name]),
            "ci_low": lo,
            "ci_high": hi,
            "se": float(fin.std()) if fin.numel() > 1 else float("nan"),
            "n_invalid": int((~torch.isfinite(r)).sum()),
            "replicates": r,
        }
    return out


def paired_difference_ci(a: Tensor, b: Tensor, point: float, level: float) -> dict[str, float]:
    """CI of a difference from replicates drawn with the *same* dialog multiplicities."""
    lo, hi = percentile_interval(a - b, level)
    d = (a - b)[torch.isfinite(a - b)]
    return {"value": float(point), "ci_low": lo, "ci_high": hi, "se": float(d.std()) if d.numel() > 1 else float("nan")}
