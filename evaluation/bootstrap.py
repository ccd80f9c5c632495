"""Bootstrap confidence intervals for the OPE estimators, resampling whole dialogs.

Windows of one dialog overlap and share a partner, so they are not independent; the resampling
unit is the dialog (the ``group`` of :class:`~evaluation.ope.Windows`). A replicate draws G
dialogs with replacement; because :class:`~evaluation.ope.WindowStats` keeps per-dialog sums,
a replicate is a row of multiplicities and every estimator of every replicate is one matrix
product (:func:`~evaluation.ope.estimates`). The interval is the percentile interval at
``level``. The same multiplicities can be reused for another policy on the same windows, which
gives paired intervals for differences (:func:`paired_difference_ci`).

A fold with fewer than ``min_dialogs`` dialogs cannot support a dialog bootstrap (2 dialogs
give 3 distinct replicates). :func:`resampling_plan` then switches, per
``BootstrapConfig.few_dialogs``, to a block bootstrap of the windows within each dialog
(blocks of ``block_frames`` window starts of a dialog, both agents' windows of the span
together, resampled with replacement inside their dialog: :func:`stratified_block_counts`), or to no interval at all (NaN, with the
reason). The block units simply replace the dialogs as the ``group`` of the windows, so every
estimator and replicate is computed the same way.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace
from typing import Any

import torch
from torch import Tensor

from evaluation.config import BootstrapConfig
from evaluation.ope import ESTIMATORS, Windows, WindowStats, estimates

__all__ = [
    "dialog_resample_counts", "stratified_block_counts", "block_units", "resampling_plan", "percentile_interval",
    "bootstrap_ci", "paired_difference_ci", "FEW_DIALOGS_MODES",
]

#: What a fold with fewer than ``min_dialogs`` dialogs gets (``BootstrapConfig.few_dialogs``).
FEW_DIALOGS_MODES = ("block", "nan", "dialog")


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


def stratified_block_counts(block_dialog: Tensor, n_resamples: int, seed: int) -> Tensor:
    """``[B, G]`` multiplicities of ``G`` blocks: each dialog's ``n_d`` blocks are redrawn
    ``n_d`` times with replacement among themselves (the dialogs stay fixed).

    Args:
        block_dialog: ``[G]`` dialog index of each block.
        n_resamples: replicates B.
        seed: generator seed.

    Examples:
        >>> c = stratified_block_counts(torch.tensor([0, 0, 0, 1, 1]), 4, 0)
        >>> c[:, :3].sum(1).tolist(), c[:, 3:].sum(1).tolist()
        ([3.0, 3.0, 3.0, 3.0], [2.0, 2.0, 2.0, 2.0])
    """
    if block_dialog.numel() < 1 or n_resamples < 1:
        raise ValueError(f"need >= 1 block and >= 1 resample, got {block_dialog.numel()} and {n_resamples}")
    g = torch.Generator().manual_seed(int(seed))
    counts = torch.zeros(n_resamples, block_dialog.numel(), dtype=torch.float64)
    for d in torch.unique(block_dialog).tolist():
        cols = torch.nonzero(block_dialog == d).squeeze(1)
        draws = cols[torch.randint(0, cols.numel(), (n_resamples, cols.numel()), generator=g)]
        counts.scatter_add_(1, draws, torch.ones_like(draws, dtype=torch.float64))
    return counts


def block_units(windows: Windows, episode: Tensor, frame: Tensor, block_frames: int) -> tuple[Windows, Tensor]:
    """The windows regrouped into blocks: window starts ``[b L, (b+1) L)`` of one dialog,
    every agent's together.

    The two agents of a dialog are scored on the same conversation: their rewards at the
    same frame correlate strongly (0.68-0.88 on the simulated corpus), so a block holds the
    windows of *both* agents over its span and they are redrawn together; redrawing each
    agent's blocks independently would treat correlated halves as independent and give
    intervals too narrow.

    Args:
        windows: OPE windows grouped by dialog (``group`` = dense dialog index).
        episode: ``[N]`` episode of every row (the rows ``windows.order`` sorts); kept for
            the call's shape, the blocks span every episode of the dialog.
        frame: ``[N]`` frame of every row (the dialog's shared clock).
        block_frames: L, in frames of window start.

    Returns:
        ``(block_windows, block_dialog)``: the same windows with ``group`` = dense block index
        (``group_ids`` = the blocks' dense indices) and ``[G_blocks]`` the dense dialog index
        of each block.
    """
    if block_frames < 1:
        raise ValueError(f"bootstrap.block_frames must be >= 1, got {block_frames}")
    rows = windows.order[windows.starts]
    key = torch.stack([windows.group.long(),
                       torch.div(frame.reshape(-1)[rows].long(), block_frames, rounding_mode="floor")], 1)
    uniq, inverse = torch.unique(key, dim=0, return_inverse=True)
    regrouped = replace(windows, group=inverse, group_ids=torch.arange(uniq.shape[0]))
    return regrouped, uniq[:, 0]


def resampling_plan(windows: Windows, episode: Tensor, frame: Tensor, cfg: BootstrapConfig, horizon: int
                    ) -> tuple[Windows, Tensor, dict[str, Any]]:
    """The resampling units of a fold and their bootstrap multiplicities.

    With at least ``cfg.min_dialogs`` dialogs (or ``few_dialogs="dialog"``) the units are the
    dialogs. Below it, ``few_dialogs="block"`` regroups the windows into within-dialog blocks
    (:func:`block_units`, :func:`stratified_block_counts`) and ``"nan"`` gives no interval;
    a block bootstrap with fewer than ``cfg.min_blocks`` blocks gives none either.

    Args:
        windows: OPE windows grouped by dialog.
        episode: ``[N]`` episode of every row.
        frame: ``[N]`` frame of every row.
        cfg: bootstrap config.
        horizon: the OPE horizon T (``block_frames`` must be at least T).

    Returns:
        ``(windows, counts, info)``: the windows grouped by resampling unit, ``[B, G]``
        multiplicities, and ``info = {"unit": "dialog" | "block" | "none", "n_dialogs",
        "n_units", "block_frames", "reason"}`` (``unit="none"``: the CIs are NaN, ``reason``
        says why).
    """
    if cfg.few_dialogs not in FEW_DIALOGS_MODES:
        raise ValueError(f"bootstrap.few_dialogs must be one of {FEW_DIALOGS_MODES}, got {cfg.few_dialogs!r}")
    n_dialogs = windows.n_groups
    info: dict[str, Any] = {"unit": "dialog", "n_dialogs": n_dialogs, "n_units": n_dialogs, "block_frames": None, "reason": ""}
    if n_dialogs >= cfg.min_dialogs or cfg.few_dialogs == "dialog":
        return windows, dialog_resample_counts(max(n_dialogs, 1), cfg.n_resamples, cfg.seed), info
    few = f"{n_dialogs} dialog(s) in the fold, below bootstrap.min_dialogs={cfg.min_dialogs}"
    if cfg.few_dialogs == "nan":
        info.update(unit="none", reason=f"{few} (bootstrap.few_dialogs=nan)")
        return windows, dialog_resample_counts(max(n_dialogs, 1), cfg.n_resamples, cfg.seed), info
    if cfg.block_frames < horizon:
        raise ValueError(f"bootstrap.block_frames={cfg.block_frames} must be >= the OPE horizon T={horizon} "
                         "(blocks shorter than a window leave overlapping windows in different blocks)")
    blocked, block_dialog = block_units(windows, episode, frame, cfg.block_frames)
    info.update(unit="block", n_units=blocked.n_groups, block_frames=int(cfg.block_frames))
    if blocked.n_groups < cfg.min_blocks:
        info.update(unit="none", reason=f"{few}, and only {blocked.n_groups} blocks of {cfg.block_frames} frames, below "
                                        f"bootstrap.min_blocks={cfg.min_blocks}")
        return windows, dialog_resample_counts(max(n_dialogs, 1), cfg.n_resamples, cfg.seed), info
    info["reason"] = f"{few}: block bootstrap of windows within dialogs ({blocked.n_groups} blocks)"
    return blocked, stratified_block_counts(block_dialog, cfg.n_resamples, cfg.seed), info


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


def bootstrap_ci(stats: WindowStats, cfg: BootstrapConfig | None = None, counts: Tensor | None = None,
                 plan: dict[str, Any] | None = None) -> dict[str, dict[str, Any]]:
    """Point estimate, percentile CI and bootstrap SE of every estimator.

    Args:
        stats: per-unit window statistics (units = dialogs, or blocks: see ``plan``).
        cfg: number of resamples, level, seed.
        counts: optional ``[B, G]`` multiplicities (to pair with another policy's run).
        plan: the ``info`` of :func:`resampling_plan` (None = dialogs). ``unit="none"`` gives
            NaN intervals and SEs; ``unit="block"`` skips the dialog-count warning.

    Returns:
        ``{estimator: {"value", "ci_low", "ci_high", "se", "n_invalid", "replicates",
        "resampling"}}``; ``n_invalid`` counts replicates where the estimator is undefined
        (NaN); ``resampling`` is the unit ("dialog", "block", "none").

    Warns (``RuntimeWarning``) when fewer than ``cfg.min_dialogs`` dialogs have windows and
    the units are dialogs (``few_dialogs="dialog"`` or no plan).
    """
    cfg = cfg or BootstrapConfig()
    unit = (plan or {}).get("unit", "dialog")
    n_dialogs = int((stats.n > 0).sum())
    if unit == "dialog" and n_dialogs < cfg.min_dialogs:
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
        fin = r[torch.isfinite(r)]
        if unit == "none":
            lo = hi = se = math.nan
        else:
            lo, hi = percentile_interval(r, cfg.level)
            se = float(fin.std()) if fin.numel() > 1 else math.nan
        out[name] = {
            "value": float(point[name]),
            "ci_low": lo,
            "ci_high": hi,
            "se": se,
            "n_invalid": int((~torch.isfinite(r)).sum()),
            "replicates": r,
            "resampling": unit,
        }
    return out


def paired_difference_ci(a: Tensor, b: Tensor, point: float, level: float) -> dict[str, float]:
    """CI of a difference from replicates drawn with the *same* dialog multiplicities."""
    lo, hi = percentile_interval(a - b, level)
    d = (a - b)[torch.isfinite(a - b)]
    return {"value": float(point), "ci_low": lo, "ci_high": hi, "se": float(d.std()) if d.numel() > 1 else float("nan")}
