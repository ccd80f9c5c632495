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

__all__ = ["weight_diagnostics", "reliability", "error_exceeds_gain"]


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


def reliability(ess_fraction_final: float, min_ess_fraction: float) -> dict[str, Any]:
    """Whether an OPE estimate rests on too few windows: final-step ESS / n below a threshold.

    Args:
        ess_fraction_final: Kish ESS of the final-step weights over the number of windows.
        min_ess_fraction: ``OPEConfig.min_ess_fraction``.

    Returns:
        ``{"ess_fraction_final", "min_ess_fraction", "low_ess", "reasons"}``; ``low_ess`` is
        True (and ``reasons`` says why) when the fraction is below the threshold or undefined.

    Examples:
        >>> reliability(0.0002, 0.001)["low_ess"], reliability(0.02, 0.001)["low_ess"]
        (True, False)
    """
    if not 0.0 <= min_ess_fraction <= 1.0:
        raise ValueError(f"ope.min_ess_fraction must be in [0, 1], got {min_ess_fraction}")
    frac = float(ess_fraction_final)
    low = not (math.isfinite(frac) and frac >= min_ess_fraction)
    reasons = [f"final-step ESS / windows = {frac:.3g} < ope.min_ess_fraction = {min_ess_fraction:.3g}"] if low else []
    return {"ess_fraction_final": frac, "min_ess_fraction": float(min_ess_fraction), "low_ess": low, "reasons": reasons}


def error_exceeds_gain(error_full: float, estimated_gain: float, error_se: float = 0.0, z: float = 0.0) -> float:
    """1.0 when the estimate's error against the full-fold truth is, beyond the truth's own
    noise, larger than the gain over the behaviour policy, claimed or true; 0.0 when not; NaN
    when undetermined or an input is unknown.

    ``estimated_gain = V_hat - V_hat_behaviour``; the behaviour's estimate is its exact
    full-fold truth (the mean recorded return), so the true gain is ``estimated_gain -
    error_full``. An error larger than the claimed gain means the estimate cannot rank the
    policy against the behaviour; one larger than the true gain means the claimed gain is
    mostly error (e.g. +25 claimed where the truth is +1). The error is measured to within
    ``error_se`` (the truth's Monte-Carlo SE): flagged when ``|e| - z * se > min(|g|, |g - e|)``;
    otherwise, when ``z * se >= |g - e|`` (the true gain is not resolved from 0 by the truth),
    undetermined (NaN); otherwise 0.

    Args:
        error_full: all-window estimate minus the full-fold truth.
        estimated_gain: the estimate minus the behaviour policy's value.
        error_se: the truth's SE (0: the error is taken as exact).
        z: how many SEs the error must clear (``OPEConfig.error_flag_z``).

    Examples:
        >>> error_exceeds_gain(-8.8, 0.33), error_exceeds_gain(0.5, 2.0)
        (1.0, 0.0)
        >>> error_exceeds_gain(24.4, 25.3)  # claimed +25.3, true +0.9: mostly error
        1.0
        >>> error_exceeds_gain(0.82, 1.43, 0.96, 2.0)  # within the truth's noise: undetermined
        nan
        >>> error_exceeds_gain(14.73, 16.60, 1.18, 2.0)
        1.0
    """
    e, g, se, z_ = float(error_full), float(estimated_gain), float(error_se), float(z)
    if not (math.isfinite(e) and math.isfinite(g)):
        return math.nan
    if not math.isfinite(se):
        return math.nan
    if se < 0 or z_ < 0:
        raise ValueError(f"error_exceeds_gain: error_se and z must be >= 0, got {se} and {z_}")
    margin = z_ * se
    if abs(e) - margin > min(abs(g), abs(g - e)):
        return 1.0
    if margin > 0 and margin >= abs(g - e):
        return math.nan
    return 0.0
