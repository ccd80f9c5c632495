"""Evaluation of backchannel policies (see ``docs/evaluation.md``).

* :func:`bellman_residual` (paper eq. 2) and per-sample :func:`bellman_errors`;
* :class:`NearestNeighbourBehaviour`: the behaviour policy by k nearest neighbours
  (exact torch search or pynndescent), with recall, calibration and log-likelihood checks;
* :mod:`evaluation.ope`: step-wise WIS exactly as paper eq. 3 (:func:`step_wis`),
  per-decision IS, ordinary IS, trajectory WIS and the behaviour policy's own value, as pure
  functions on ``[n_windows, T]`` tensors, plus the windowed statistics over whole folds;
* :mod:`evaluation.bootstrap`: dialog-resampling CIs; :mod:`evaluation.diagnostics`: ESS and
  weights; :mod:`evaluation.naturalness`: duration statistics and symmetric KL;
* :mod:`evaluation.ground_truth`: true values by simulator rollouts;
* :mod:`evaluation.evaluate`: one fold end to end, JSON/CSV results.

Submodules import lazily, so ``import evaluation`` stays cheap.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "EvalConfig": "evaluation.config",
    "BehaviourConfig": "evaluation.config",
    "OPEConfig": "evaluation.config",
    "BootstrapConfig": "evaluation.config",
    "NaturalnessConfig": "evaluation.config",
    "GroundTruthConfig": "evaluation.config",
    "bellman_residual": "evaluation.bellman",
    "bellman_errors": "evaluation.bellman",
    "NearestNeighbourBehaviour": "evaluation.behaviour",
    "step_wis": "evaluation.ope",
    "per_decision_is": "evaluation.ope",
    "ordinary_is": "evaluation.ope",
    "weighted_is": "evaluation.ope",
    "behaviour_value": "evaluation.ope",
    "effective_sample_size": "evaluation.ope",
    "evaluation_policy_probs": "evaluation.ope",
    "make_windows": "evaluation.ope",
    "window_statistics": "evaluation.ope",
    "estimates": "evaluation.ope",
    "bootstrap_ci": "evaluation.bootstrap",
    "resampling_plan": "evaluation.bootstrap",
    "weight_diagnostics": "evaluation.diagnostics",
    "reliability": "evaluation.diagnostics",
    "naturalness": "evaluation.naturalness",
    "ground_truth_value": "evaluation.ground_truth",
    "estimator_errors": "evaluation.ground_truth",
    "prepare_fold": "evaluation.evaluate",
    "evaluate_policy": "evaluation.evaluate",
    "evaluate_fold": "evaluation.evaluate",
    "flat_metrics": "evaluation.evaluate",
    "save_results": "evaluation.evaluate",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'evaluation' has no attribute {name!r}")
