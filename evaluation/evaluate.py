"""One fold's evaluation: every policy against the same windows, behaviour model and dialogs.

:func:`prepare_fold` fits the nearest-neighbour behaviour model on the training fold, scores
the test fold with it (recall, calibration, log-likelihood), builds the OPE windows and draws
the bootstrap multiplicities once, so every policy of the fold is evaluated on identical
windows and identical resampled dialogs (paired comparisons). :func:`evaluate_policy` then
computes, for one Q-function: the Bellman residual (eq. 2), the evaluation policy, every OPE
estimator with CIs and diagnostics (eq. 3), its gain over the behaviour policy, and
naturalness. Per-row outputs go under the ``EVAL_*`` keys of ``dyad.mdp.schema``.
:func:`save_results` writes a JSON document and a flat CSV (atomically).
"""

from __future__ import annotations

import csv
import io
import json
import math
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor

from dyad.atomic import write_text_atomic
from dyad.mdp import schema
from evaluation.behaviour import NearestNeighbourBehaviour
from evaluation.bellman import QFunction, bellman_errors
from evaluation.bootstrap import bootstrap_ci, paired_difference_ci, resampling_plan
from evaluation.config import EvalConfig
from evaluation.diagnostics import reliability, weight_diagnostics
from evaluation.naturalness import naturalness
from evaluation.ope import (
    ESTIMATORS,
    Windows,
    estimates,
    evaluation_policy_probs,
    make_windows,
    taken_probs,
    window_statistics,
)

__all__ = [
    "FoldContext", "prepare_fold", "evaluate_policy", "evaluate_fold", "flat_metrics", "save_results",
    "truth_windows", "compare_with_truth", "ess_curve_metrics", "ESS_CURVE_FRACTIONS",
]

#: Default steps (fractions of the horizon) of the flat ESS-curve metrics; the run's own are
#: ``OPEConfig.ess_curve_fractions`` (this constant is its default, kept for old callers).
ESS_CURVE_FRACTIONS: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)


@dataclass
class FoldContext:
    """What every policy of a fold shares.

    Attributes:
        test_td: the test fold.
        behaviour: fitted :class:`NearestNeighbourBehaviour`.
        pi_b: ``[N, A]`` behaviour probabilities of the test rows.
        pi_b_taken: ``[N]`` pi_b of the logged action.
        windows: OPE windows over the test trajectories, grouped by resampling unit (the
            dialogs; within-dialog blocks when the fold has too few dialogs, see
            ``resampling``).
        counts: ``[B, G]`` bootstrap multiplicities of those units.
        behaviour_report: recall, calibration and log-likelihood of the behaviour model.
        resampling: ``evaluation.bootstrap.resampling_plan``'s info (unit, n_dialogs,
            n_units, block_frames, reason).
    """

    test_td: TensorDictBase
    behaviour: NearestNeighbourBehaviour
    pi_b: Tensor
    pi_b_taken: Tensor
    windows: Windows
    counts: Tensor
    behaviour_report: dict[str, Any]
    resampling: dict[str, Any] = field(default_factory=lambda: {"unit": "dialog", "reason": ""})


def _col(td: TensorDictBase, key: Any) -> Tensor:
    if key not in td.keys(include_nested=True):
        raise KeyError(f"the test TensorDict has no {key!r} key (tuple schema, dyad/mdp/schema.py)")
    return torch.as_tensor(td.get(key)).reshape(-1)


def prepare_fold(train_td: TensorDictBase, test_td: TensorDictBase, n_actions: int, cfg: EvalConfig | None = None) -> FoldContext:
    """Fit pi_b on ``train_td``, score ``test_td``, build windows and bootstrap draws.

    Args:
        train_td: training fold (``observation``, ``action``).
        test_td: test fold (schema keys incl. ``episode``, ``frame``, ``dialog``, reward).
        n_actions: size of the action space.
        cfg: evaluation config.

    Returns:
        :class:`FoldContext`.
    """
    cfg = cfg or EvalConfig()
    behaviour = NearestNeighbourBehaviour(cfg.behaviour).fit(train_td, n_actions)
    pi_b = behaviour.probs(test_td)
    actions = _col(test_td, schema.ACTION).long()
    episode, frame = _col(test_td, schema.EPISODE), _col(test_td, schema.FRAME)
    windows = make_windows(episode, frame, cfg.ope.horizon, group=_col(test_td, schema.DIALOG))
    windows, counts, plan = resampling_plan(windows, episode, frame, cfg.bootstrap, cfg.ope.horizon)
    if plan["unit"] != "dialog":
        warnings.warn(f"bootstrap: {plan['reason']}", RuntimeWarning, stacklevel=2)
    loglik = behaviour.log_likelihood(test_td, pi_b)
    if not loglik["loglik_gain"] > 0:
        warnings.warn(
            f"behaviour model: test-fold log-likelihood gain over the constant rate is {loglik['loglik_gain']:.4g} "
            "nats/frame (<= 0): the nearest-neighbour pi_b predicts the logged actions no better than their "
            "marginal frequency, so importance weights pi_e / pi_b carry no information about the state",
            RuntimeWarning, stacklevel=2)
    calibration = behaviour.calibration(test_td, pi_b)
    worst = max(calibration.items(), key=lambda kv: kv[1]["ece"])
    if worst[1]["ece"] > cfg.behaviour.max_ece:
        warnings.warn(
            f"behaviour model: expected calibration error {worst[1]['ece']:.3g} of pi_b(a={worst[0]}|s) on the test fold "
            f"is above behaviour.max_ece={cfg.behaviour.max_ece}: the importance weights divide by miscalibrated "
            "probabilities", RuntimeWarning, stacklevel=2)
    report = {
        "method": behaviour.index.method,
        "build_seconds": behaviour.build_seconds,
        "from_cache": behaviour.from_cache,
        "n_train": int(train_td.batch_size[0]),
        "recall": behaviour.recall(test_td),
        "loglik": loglik,
        "calibration": calibration,
        "config": asdict(cfg.behaviour),
    }
    return FoldContext(test_td, behaviour, pi_b, taken_probs(pi_b, actions), windows, counts, report, plan)


def evaluate_policy(
    q_fn: QFunction,
    ctx: FoldContext,
    cfg: EvalConfig | None = None,
    *,
    action_names: Sequence[str],
    hop_s: float,
    action_space: Any = None,
    bellman_gamma: float | None = None,
) -> tuple[dict[str, Any], TensorDict]:
    """Evaluate one Q-function's policy on a prepared fold.

    Args:
        q_fn: ``q_values(td) -> [N, A]`` (e.g. ``TrainResult.qnet``).
        ctx: from :func:`prepare_fold`.
        cfg: evaluation config.
        action_names: action-space names (index 0 = "none").
        hop_s: frame hop (s) of the dataset (``FeatureConfig.hop_s``; required: a wrong hop
            silently rescales every naturalness duration).
        action_space: optional ``ActionSpace`` for segmenting (naturalness).
        bellman_gamma: discount of the Bellman residual (eq. 2): the gamma the Q-function was
            **trained** with (``AlgorithmConfig.gamma``), so the test residual measures the
            fixed point the learner targeted and matches its training curves; None =
            ``cfg.ope.gamma`` (the OPE discount, which may differ). Recorded as
            ``result["bellman_gamma"]`` (metric ``bellman_residual.gamma``).

    Returns:
        ``(result, eval_td)``: the JSON-able result and a TensorDict [N] holding every
        per-row output under the ``EVAL_*`` keys.
    """
    cfg = cfg or EvalConfig()
    td = ctx.test_td
    b_gamma = float(cfg.ope.gamma if bellman_gamma is None else bellman_gamma)
    if not 0.0 <= b_gamma <= 1.0:
        raise ValueError(f"bellman_gamma must be in [0, 1], got {b_gamma}")
    out = bellman_errors(q_fn, td, b_gamma, batch_size=cfg.ope.q_batch_size)
    q = out.get(schema.EVAL_Q)
    if q.shape[1] != len(action_names):
        raise ValueError(f"q_fn returns {q.shape[1]} actions but the action space has {len(action_names)}: {list(action_names)}")
    pi_e = evaluation_policy_probs(q, cfg.ope.greedy_prob)
    actions = _col(td, schema.ACTION).long()
    pi_e_taken = taken_probs(pi_e, actions)
    out.set(schema.EVAL_PI_E, pi_e)
    out.set(schema.EVAL_PI_B, ctx.pi_b)
    out.set(schema.EVAL_PI_E_TAKEN, pi_e_taken[:, None])
    out.set(schema.EVAL_PI_B_TAKEN, ctx.pi_b_taken[:, None])
    out.set(schema.EVAL_POLICY_ACTION, out.get(schema.EVAL_GREEDY_ACTION))

    rewards = _col(td, schema.REWARD)
    stats = window_statistics(
        rewards, pi_e_taken, ctx.pi_b_taken, ctx.windows, cfg.ope.gamma,
        block_elems=cfg.ope.block_elems, num_threads=cfg.ope.num_threads,
    )
    ci = bootstrap_ci(stats, cfg.bootstrap, counts=ctx.counts, plan=ctx.resampling)
    gain = paired_difference_ci(
        ci["step_wis"]["replicates"], ci["behaviour"]["replicates"],
        ci["step_wis"]["value"] - ci["behaviour"]["value"], cfg.bootstrap.level,
    )
    if ctx.resampling.get("unit") == "none":
        gain.update(ci_low=math.nan, ci_high=math.nan, se=math.nan)
    diag = weight_diagnostics(stats, cfg.ope.weight_quantiles)
    rel = reliability(diag["ess_fraction_final"], cfg.ope.min_ess_fraction)
    if rel["low_ess"]:
        warnings.warn(f"OPE: {rel['reasons'][0]}; the step-wise WIS estimate rests on a few windows: treat it as unreliable",
                      RuntimeWarning, stacklevel=2)
    greedy = out.get(schema.EVAL_GREEDY_ACTION)
    nat = naturalness(
        greedy, actions, _col(td, schema.EPISODE), _col(td, schema.FRAME), action_names, cfg.naturalness,
        hop_s=hop_s, action_space=action_space,
    )
    result = {
        "n_test": int(td.batch_size[0]),
        "bellman_residual": float(out.get(schema.EVAL_BELLMAN_ERROR).double().mean()),
        "bellman_gamma": b_gamma,
        "greedy_matches_logged": float((greedy == actions).double().mean()),
        "greedy_action_rate": {name: float((greedy == k).double().mean()) for k, name in enumerate(action_names)},
        # "replicates" (bootstrap values, a Tensor) stay for estimator_errors' RMSE;
        # save_results leaves them out of the JSON.
        "ope": ci,
        "ope_gain_over_behaviour": gain,
        "diagnostics": diag,
        "reliability": rel,
        "ess_curve_fractions": list(map(float, cfg.ope.ess_curve_fractions)),
        "windows": {
            "n_windows": ctx.windows.n_windows,
            "n_dialogs": int(ctx.resampling.get("n_dialogs", ctx.windows.n_groups)),
            "horizon": ctx.windows.horizon,
            "n_segments": ctx.windows.n_segments,
            "n_short_segments": ctx.windows.n_short_segments,
        },
        "resampling": dict(ctx.resampling),
        "naturalness": nat,
    }
    return result, out


def evaluate_fold(
    q_fns: Mapping[str, QFunction],
    train_td: TensorDictBase,
    test_td: TensorDictBase,
    cfg: EvalConfig | None = None,
    *,
    action_names: Sequence[str],
    hop_s: float,
    action_space: Any = None,
) -> dict[str, Any]:
    """Evaluate several policies on one LOSO fold with shared windows and bootstrap draws.

    ``hop_s`` (the dataset's frame hop, required) and the other arguments are those of
    :func:`evaluate_policy`.

    Returns:
        ``{"behaviour_model": ..., "behaviour": {"ope": value + CI}, "policies": {name: result}}``.

    Examples:
        >>> res = evaluate_fold({"batch_dqn": result.qnet}, fold.train, fold.test,  # doctest: +SKIP
        ...                     action_names=space.action_names, hop_s=0.025)
        >>> res["policies"]["batch_dqn"]["ope"]["step_wis"]["value"]              # doctest: +SKIP
    """
    cfg = cfg or EvalConfig()
    ctx = prepare_fold(train_td, test_td, len(action_names), cfg)
    policies = {
        name: evaluate_policy(fn, ctx, cfg, action_names=action_names, hop_s=hop_s, action_space=action_space)[0]
        for name, fn in q_fns.items()
    }
    any_result = next(iter(policies.values()), None)
    behaviour = {"ope": {"behaviour": any_result["ope"]["behaviour"]}} if any_result else {}
    return {"behaviour_model": ctx.behaviour_report, "behaviour": behaviour, "policies": policies}


def truth_windows(windows: Windows, positions: Sequence[int]) -> Windows:
    """The OPE windows at ``positions`` (into ``windows.starts``), same order, groups and G.

    Dialog indices (``group``) stay those of the full window set, so bootstrap multiplicities
    drawn for the fold (``FoldContext.counts``) apply unchanged.
    """
    pos = torch.as_tensor(list(positions), dtype=torch.long)
    if pos.numel() == 0:
        raise ValueError("truth_windows: no window positions")
    return Windows(
        order=windows.order, starts=windows.starts[pos], horizon=windows.horizon, group=windows.group[pos],
        group_ids=windows.group_ids, n_segments=windows.n_segments, n_short_segments=windows.n_short_segments,
    )


def compare_with_truth(gt: Mapping[str, Any], eval_td: TensorDictBase, ctx: FoldContext, cfg: EvalConfig | None = None) -> dict[str, Any]:
    """Every OPE estimator on exactly the ground truth's windows, and its error against the truth.

    The truth (:func:`evaluation.ground_truth.ground_truth_value`) is the value on a sample of
    the fold's windows; each estimator is recomputed here on that same sample (same logged
    rewards, pi_e and pi_b of the taken actions), so the difference is the estimator's error
    and not window-sampling error (the truth's own Monte-Carlo SE, ``value_se``, is reported
    next to it).

    * ``bias = V_hat(sample) - V_true(sample)``;
    * ``rmse = sqrt(mean_b (V_hat_b - V_true_b)^2)`` over the fold's bootstrap resamples
      (``ctx.counts``: of whole dialogs, or of within-dialog blocks when the fold has fewer
      than ``bootstrap.min_dialogs`` dialogs, as in the default run; see
      ``evaluation.bootstrap.resampling_plan``), where both sides are recomputed on the
      resampled units' sampled windows (``V_true_b`` = mean per-window truth with the same
      multiplicities):
      bias and the estimator's spread together, paired. Resamples without a sampled window
      are left out (``n_rmse_replicates`` counts the rest).

    Args:
        gt: from ``ground_truth_value`` (needs ``window_positions``, ``window_values``).
        eval_td: the per-row outputs of :func:`evaluate_policy` for the same policy.
        ctx: the fold's context (windows, pi_b, bootstrap multiplicities).
        cfg: evaluation config (gamma, kernels).

    Returns:
        ``{"n_windows", "truth", "n_rmse_replicates", "estimates": {est: V_hat}, "errors":
        {est: {"bias", "rmse"}}}``.
    """
    cfg = cfg or EvalConfig()
    sub = truth_windows(ctx.windows, gt["window_positions"])
    truth_w = torch.as_tensor(gt["window_values"], dtype=torch.float64)
    if truth_w.numel() != sub.n_windows:
        raise ValueError(f"ground truth has {truth_w.numel()} window values for {sub.n_windows} window positions")
    stats = window_statistics(
        _col(ctx.test_td, schema.REWARD), _col(eval_td, schema.EVAL_PI_E_TAKEN), ctx.pi_b_taken, sub, cfg.ope.gamma,
        block_elems=cfg.ope.block_elems, num_threads=cfg.ope.num_threads,
    )
    point = estimates(stats)
    truth = float(truth_w.mean())
    G = sub.n_groups
    t_sum = torch.zeros(G, dtype=torch.float64).index_add_(0, sub.group, truth_w)
    counts = ctx.counts
    reps = estimates(stats, counts)
    n_b = counts @ stats.n
    ok = n_b > 0
    truth_b = (counts @ t_sum)[ok] / n_b[ok]
    out: dict[str, Any] = {"n_windows": sub.n_windows, "truth": truth, "n_rmse_replicates": int(ok.sum()),
                           "estimates": {}, "errors": {}}
    for est in ESTIMATORS:
        v = float(point[est])
        r = reps[est][ok]
        fin = torch.isfinite(r)
        rmse = float(torch.sqrt(((r[fin] - truth_b[fin]) ** 2).mean())) if bool(fin.any()) else abs(v - truth)
        out["estimates"][est] = v
        out["errors"][est] = {"bias": v - truth, "rmse": rmse}
    return out


def ess_curve_metrics(ess: Sequence[float], fractions: Sequence[float] = ESS_CURVE_FRACTIONS) -> dict[str, float]:
    """``{"ope.step_wis.ess.step_<t>": ESS_t}`` at ``fractions`` of the horizon
    (``OPEConfig.ess_curve_fractions``; ``t`` is the 0-based step; the last is ``T - 1``).

    Examples:
        >>> ess_curve_metrics([4.0, 3.0, 2.0], (0.0, 1.0))
        {'ope.step_wis.ess.step_0': 4.0, 'ope.step_wis.ess.step_2': 2.0}
    """
    T = len(ess)
    if T == 0:
        return {}
    bad = [f for f in fractions if not 0.0 <= float(f) <= 1.0]
    if bad:
        raise ValueError(f"ope.ess_curve_fractions must be in [0, 1], got {bad}")
    steps = sorted({min(T - 1, int(round(f * (T - 1)))) for f in fractions})
    return {f"ope.step_wis.ess.step_{t}": float(ess[t]) for t in steps}


def flat_metrics(policy_result: Mapping[str, Any]) -> dict[str, float]:
    """Flatten one :func:`evaluate_policy` result into ``dyad.experiments.results`` metric names
    (``bellman_residual``, ``ope.<estimator>.<stat>``, ``naturalness.<type>.<stat>``)."""
    m: dict[str, float] = {"bellman_residual": policy_result["bellman_residual"]}
    if "bellman_gamma" in policy_result:
        m["bellman_residual.gamma"] = float(policy_result["bellman_gamma"])
    for est in ESTIMATORS:
        for stat in ("value", "ci_low", "ci_high", "se", "n_invalid"):
            if stat in policy_result["ope"][est]:
                m[f"ope.{est}.{stat}"] = float(policy_result["ope"][est][stat])
    res = policy_result.get("resampling")
    if isinstance(res, Mapping):
        m["ope.bootstrap.block_units"] = float(res.get("unit") == "block")
        m["ope.bootstrap.no_interval"] = float(res.get("unit") == "none")
        if isinstance(res.get("n_units"), (int, float)):
            m["ope.bootstrap.n_units"] = float(res["n_units"])
    d = policy_result["diagnostics"]
    m["ope.step_wis.ess"] = float(d["ess_final"])
    m["ope.step_wis.ess_min"] = float(d["ess_min"])
    m["ope.step_wis.ess_fraction"] = float(d["ess_fraction_final"])
    m["ope.step_wis.max_weight_share"] = float(d["max_weight_share"])
    m["ope.step_wis.unsupported_steps"] = float(d["unsupported_steps"])
    m.update(ess_curve_metrics(d["ess"], policy_result.get("ess_curve_fractions", ESS_CURVE_FRACTIONS)))
    rel = policy_result.get("reliability")
    if isinstance(rel, Mapping):
        m["ope.min_ess_fraction"] = float(rel["min_ess_fraction"])
        m["ope.step_wis.low_ess"] = float(rel["low_ess"])
        m["ope.step_wis.unreliable"] = float(rel["low_ess"])
    m["ope.gain_over_behaviour.value"] = float(policy_result["ope_gain_over_behaviour"]["value"])
    m["ope.gain_over_behaviour.ci_low"] = float(policy_result["ope_gain_over_behaviour"]["ci_low"])
    m["ope.gain_over_behaviour.ci_high"] = float(policy_result["ope_gain_over_behaviour"]["ci_high"])
    for name, nat in policy_result["naturalness"].items():
        for stat, v in nat["policy"].items():
            m[f"naturalness.{name}.{stat}"] = float(v)
        m[f"naturalness.{name}.kl"] = float(nat["kl"])
    if "ground_truth" in policy_result:
        for k, v in policy_result["ground_truth"].items():
            if isinstance(v, (int, float)):
                m[f"ground_truth.{k}"] = float(v)
    return m


def _json_default(x: Any) -> Any:
    if isinstance(x, Tensor):
        return x.tolist()
    if hasattr(x, "tolist"):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x)}")


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None  # strict JSON has no NaN/inf
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items() if k != "replicates"}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def _drop_replicates(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {k: _drop_replicates(v) for k, v in x.items() if k != "replicates"}
    return x


def save_results(result: Mapping[str, Any], out_dir: str | Path, stem: str = "evaluation") -> tuple[Path, Path]:
    """Write ``<stem>.json`` (the whole result, NaN as null) and ``<stem>.csv``
    (``policy, metric, value`` from :func:`flat_metrics`), atomically.

    Args:
        result: from :func:`evaluate_fold` (``{"policies": {...}}``) or one policy result.
        out_dir: run directory.
        stem: file name stem.

    Returns:
        ``(json_path, csv_path)``.
    """
    out_dir = Path(out_dir)
    doc = json.loads(json.dumps(_drop_replicates(result), default=_json_default))
    jpath, cpath = out_dir / f"{stem}.json", out_dir / f"{stem}.csv"
    write_text_atomic(jpath, json.dumps(_finite(doc), indent=1, allow_nan=False))
    policies = result.get("policies", {"policy": result})
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["policy", "metric", "value"])
    for name, pres in policies.items():
        for k, v in flat_metrics(pres).items():
            w.writerow([name, k, "" if not math.isfinite(v) else repr(v)])
    write_text_atomic(cpath, buf.getvalue())
    return jpath, cpath
