"""Importance-weight diagnostics: effective sample size per step and the weight distribution.

Reported next to every OPE estimate, because a step-WIS value resting on a handful of windows
is not an estimate of anything: ``ess[t]`` is Kish's ``(sum rho_t)^2 / sum rho_t^2`` over
windows (n when all weights agree, 1 when one window carries all the weight).
"""

from __future__ import annotations

from typing import Any, Sequence

import math

import numpy as np
import torch

from evaluation.ope import WindowStats, estimates

__all__ = ["weight_diagnostics"]


def weight_diagnostics(stats: WindowStats, quantiles: Sequence[float]) -> dict[str, Any]:
    """ESS per step and the distribution of the final-step (trajectory) weights.

    Returns:
        ``ess`` (list [T]), ``ess_min``, ``ess_final``, ``ess_fraction_final`` (ESS / n),
        ``unsupported_steps``, and for rho_{T-1}: ``relative_weight_quantiles`` (weights x n /
        sum, 1 = uniform), ``max_weight_share`` (largest normalised weight),
        ``zero_weight_fraction`` and ``log10_weight_quantiles``.
    """
    est = estimates(stats)
    ess = est["ess"]
    n = float(stats.n.sum())
    lw = stats.final_log_weights
    finite = torch.isfinite(lw)
    q = np.asarray(list(quantiles), dtype=np.float64)
    out: dict[str, Any] = {
        "n_windows": int(n),
        "horizon": stats.horizon,
        "ess": ess.tolist(),
        "ess_min": float(ess.min()),
        "ess_final": float(ess[-1]),
        "ess_fraction_final": float(ess[-1]) / n if n else math.nan,
        "unsupported_steps": int(est["unsupported_steps"]),
        "zero_weight_fraction": float((~finite).double().mean()),
        "quantiles": list(map(float, quantiles)),
    }
    if finite.any():
        w = torch.exp(lw[finite] - lw[finite].max())
        rel = w / w.sum() * n  # zero-weight windows are 0 and excluded from the quantiles
        # numpy: torch.quantile refuses inputs above 16 M elements
        out["relative_weight_quantiles"] = np.quantile(rel.numpy(), q).tolist()
        out["max_weight_share"] = float(w.max() / w.sum())
        out["log10_weight_quantiles"] = np.quantile((lw[finite] / math.log(10.0)).numpy(), q).tolist()
    else:
        out["relative_weight_quantiles"] = [math.nan] * len(q)
        out["max_weight_share"] = math.nan
        out["log10_weight_quantiles"] = [math.nan] * len(q)
    return out
