"""Every evaluator on one trained policy and one test fold, as metric records.

This module only orchestrates the evaluation stage (``evaluation``): the Bellman residual
(paper eq. 2), the OPE estimators with dialog-bootstrap CIs (eq. 3 and its neighbours),
naturalness per backchannel type, and the ground truth on the simulated partner. It writes
the numbers into a :class:`~dyad.experiments.results.FoldResult` under the metric names of
:mod:`dyad.experiments.results`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import Tensor

from dyad.experiments.results import (
    METRIC_BELLMAN, FoldResult, naturalness_metric, ope_metric,
)
from dyad.mdp import schema

#: Estimators reported per policy (``behaviour`` is the logged policy's own value).
REPORTED_ESTIMATORS = ("step_wis", "per_decision_is", "ordinary_is", "weighted_is")


@dataclass
class OpeInputs:
    """What OPE needs from a test fold, computed once per fold and shared by every policy.

    Attributes:
        windows: ``evaluation.ope.Windows`` over the test rows (groups = dialogs).
        rewards: ``[N]`` rewards of the test rows.
        pi_b_taken: ``[N]`` behaviour-policy probability of each logged action.
        actions: ``[N]`` logged actions.
        horizon, gamma: as used.
    """

    windows: Any
    rewards: Tensor
    pi_b_taken: Tensor
    actions: Tensor
    horizon: int
    gamma: float


def ope_inputs(test: TensorDictBase, pi_b: Tensor, *, horizon: int, gamma: float) -> OpeInputs:
    """Windows over the test fold (bootstrap unit: the dialog) and the logged-action pi_b."""
    from evaluation.ope import make_windows, taken_probs

    actions = test.get(schema.ACTION).reshape(-1).long()
    windows = make_windows(test.get(schema.EPISODE), test.get(schema.FRAME), horizon, group=test.get(schema.DIALOG))
    return OpeInputs(windows=windows, rewards=test.get(schema.REWARD).reshape(-1).to(torch.float64),
                     pi_b_taken=taken_probs(pi_b, actions).reshape(-1), actions=actions, horizon=horizon, gamma=gamma)


def ope_estimates(inp: OpeInputs, pi_e_taken: Tensor, *, n_resamples: int, level: float, seed: int) -> dict[str, float]:
    """Point estimates of every estimator plus percentile CIs over bootstrapped dialogs.

    Returns flat metrics ``ope.<estimator>.value|ci_low|ci_high`` and ``ope.<estimator>.ess_final``
    (effective sample size at the last step, step-WIS only).
    """
    from evaluation.ope import estimates, window_statistics

    stats = window_statistics(inp.rewards, pi_e_taken.reshape(-1), inp.pi_b_taken, inp.windows, inp.gamma)
    point = estimates(stats)
    out: dict[str, float] = {}
    g = inp.windows.n_groups
    boot: dict[str, Tensor] = {}
    if n_resamples > 0 and g > 1:
        gen = torch.Generator().manual_seed(int(seed))
        # Resample whole dialogs: multiplicities of the G groups, G draws with replacement.
        idx = torch.randint(0, g, (n_resamples, g), generator=gen)
        counts = torch.zeros(n_resamples, g, dtype=torch.float64).scatter_add_(1, idx, torch.ones(n_resamples, g, dtype=torch.float64))
        boot = estimates(stats, counts)
    alpha = (1.0 - level) / 2.0
    for name in (*REPORTED_ESTIMATORS, "behaviour"):
        if name not in point:
            continue
        out[ope_metric(name)] = float(point[name])
        if name in boot:
            b = boot[name][torch.isfinite(boot[name])]
            if b.numel():
                q = torch.quantile(b, torch.tensor([alpha, 1.0 - alpha], dtype=torch.float64))
                out[ope_metric(name, "ci_low")] = float(q[0])
                out[ope_metric(name, "ci_high")] = float(q[1])
    ess = point.get("ess")
    if ess is not None and ess.numel():
        out[ope_metric("step_wis", "ess_final")] = float(ess[-1])
        out[ope_metric("step_wis", "ess_min")] = float(ess.min())
    out[ope_metric("step_wis", "unsupported_steps")] = float(point.get("unsupported_steps", 0.0))
    out["ope.n_windows"] = float(inp.windows.n_windows)
    out["ope.n_dialogs"] = float(g)
    return out


def evaluate_policy(
    result: FoldResult,
    q_fn: Callable[[TensorDictBase], Tensor],
    test: TensorDictBase,
    *,
    eval_cfg: Any,
    gamma: float,
    n_actions: int,
    action_names: Sequence[str],
    ope: OpeInputs,
    hop_s: float,
    action_space: Any = None,
    seed: int = 0,
) -> Tensor:
    """Run every evaluator of one policy on one test fold; fills ``result`` and returns the greedy actions.

    Args:
        result: the fold result to fill (metrics and durations).
        q_fn: ``q_values(td) -> [N, A]`` of the trained policy (on standardised observations).
        test: the test fold's tuples (standardised as the policy expects).
        eval_cfg: :class:`evaluation.config.EvalConfig`.
        gamma: the discount of the Bellman residual.
        n_actions, action_names: the action space.
        ope: shared per-fold OPE inputs (windows, pi_b of logged actions).
        hop_s: frame hop.
        action_space: the ``ActionSpace`` (for its ``segments``), or ``None``.
        seed: bootstrap seed.
    """
    from evaluation.bellman import bellman_errors
    from evaluation.naturalness import naturalness
    from evaluation.ope import evaluation_policy_probs, taken_probs

    errs = bellman_errors(q_fn, test, gamma, batch_size=eval_cfg.ope.q_batch_size)
    result.metrics[METRIC_BELLMAN] = float(errs.get(schema.EVAL_BELLMAN_ERROR).double().mean())
    q = errs.get(schema.EVAL_Q)
    result.metrics["q.mean"] = float(q.double().mean())
    greedy = errs.get(schema.EVAL_GREEDY_ACTION).reshape(-1)
    pi_e = evaluation_policy_probs(q, eval_cfg.ope.greedy_prob)
    pi_e_taken = taken_probs(pi_e, ope.actions)
    result.metrics.update(ope_estimates(ope, pi_e_taken, n_resamples=eval_cfg.bootstrap.n_resamples,
                                        level=eval_cfg.bootstrap.level, seed=seed))
    nat = naturalness(greedy, ope.actions, test.get(schema.EPISODE), test.get(schema.FRAME), list(action_names),
                      eval_cfg.naturalness, hop_s=hop_s, action_space=action_space)
    for typ, block in nat.items():
        for stat, value in (block.get("policy") or {}).items():
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                result.metrics[naturalness_metric(typ, stat)] = float(value)
        kl = block.get("kl", float("nan"))
        result.metrics[naturalness_metric(typ, "kl")] = float(kl) if kl is not None else float("nan")
        result.durations[typ] = [float(d) for d in block.get("policy_durations", [])]
    result.metrics["greedy.rate." + str(action_names[min(1, n_actions - 1)])] = float((greedy == 1).double().mean())
    return greedy


def human_durations(test: TensorDictBase, action_names: Sequence[str], eval_cfg: Any, *, hop_s: float,
                    action_space: Any = None) -> tuple[dict[str, list[float]], dict[str, float]]:
    """Durations and statistics of the logged (human) backchannels of a test fold."""
    from evaluation.naturalness import naturalness

    actions = test.get(schema.ACTION).reshape(-1)
    nat = naturalness(actions, actions, test.get(schema.EPISODE), test.get(schema.FRAME), list(action_names),
                      eval_cfg.naturalness, hop_s=hop_s, action_space=action_space)
    durs = {typ: [float(d) for d in block.get("human_durations", [])] for typ, block in nat.items()}
    metrics = {naturalness_metric(typ, stat): float(v) for typ, block in nat.items()
               for stat, v in (block.get("human") or {}).items()
               if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v))}
    return durs, metrics


def finite(x: float) -> bool:
    return isinstance(x, float) and math.isfinite(x)


__all__ = ["OpeInputs", "ope_inputs", "ope_estimates", "evaluate_policy", "human_durations", "REPORTED_ESTIMATORS",
           "np"]
