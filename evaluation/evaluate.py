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
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor

from dyad.mdp import schema
from evaluation.behaviour import NearestNeighbourBehaviour
from evaluation.bellman import QFunction, bellman_errors
from evaluation.bootstrap import bootstrap_ci, dialog_resample_counts, paired_difference_ci
from evaluation.config import EvalConfig
from evaluation.diagnostics import weight_diagnostics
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

__all__ = ["FoldContext", "prepare_fold", "evaluate_policy", "evaluate_fold", "flat_metrics", "save_results"]


@dataclass
class FoldContext:
    """What every policy of a fold shares.

    Attributes:
        test_td: the test fold.
        behaviour: fitted :class:`NearestNeighbourBehaviour`.
        pi_b: ``[N, A]`` behaviour probabilities of the test rows.
        pi_b_taken: ``[N]`` pi_b of the logged action.
        windows: OPE windows over the test trajectories (grouped by dialog).
        counts: ``[B, G]`` bootstrap dialog multiplicities.
        behaviour_report: recall, calibration and log-likelihood of the behaviour model.
    """

    test_td: TensorDictBase
    behaviour: NearestNeighbourBehaviour
    pi_b: Tensor
    pi_b_taken: Tensor
    windows: Windows
    counts: Tensor
    behaviour_report: dict[str, Any]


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
    windows = make_windows(_col(test_td, schema.EPISODE), _col(test_td, schema.FRAME), cfg.ope.horizon, group=_col(test_td, schema.DIALOG))
    counts = dialog_resample_counts(max(windows.n_groups, 1), cfg.bootstrap.n_resamples, cfg.bootstrap.seed)
    report = {
        "method": behaviour.index.method,
        "build_seconds": behaviour.build_seconds,
        "from_cache": behaviour.from_cache,
        "n_train": int(train_td.batch_size[0]),
        "recall": behaviour.recall(test_td),
        "loglik": behaviour.log_likelihood(test_td, pi_b),
        "calibration": behaviour.calibration(test_td, pi_b),
        "config": asdict(cfg.behaviour),
    }
    return FoldContext(test_td, behaviour, pi_b, taken_probs(pi_b, actions), windows, counts, report)


def evaluate_policy(
    q_fn: QFunction,
    ctx: FoldContext,
    cfg: EvalConfig | None = None,
    *,
    action_names: Sequence[str],
    hop_s: float = 0.025,
    action_space: Any = None,
) -> tuple[dict[str, Any], TensorDict]:
    """Evaluate one Q-function's policy on a prepared fold.

    Args:
        q_fn: ``q_values(td) -> [N, A]`` (e.g. ``TrainResult.qnet``).
        ctx: from :func:`prepare_fold`.
        cfg: evaluation config.
        action_names: action-space names (index 0 = "none").
        hop_s: frame hop (s).
        action_space: optional ``ActionSpace`` for segmenting (naturalness).

    Returns:
        ``(result, eval_td)``: the JSON-able result and a TensorDict [N] holding every
        per-row output under the ``EVAL_*`` keys.
    """
    cfg = cfg or EvalConfig()
    td = ctx.test_td
    out = bellman_errors(q_fn, td, cfg.ope.gamma, batch_size=cfg.ope.q_batch_size)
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
    ci = bootstrap_ci(stats, cfg.bootstrap, counts=ctx.counts)
    gain = paired_difference_ci(
        ci["step_wis"]["replicates"], ci["behaviour"]["replicates"],
        ci["step_wis"]["value"] - ci["behaviour"]["value"], cfg.bootstrap.level,
    )
    greedy = out.get(schema.EVAL_GREEDY_ACTION)
    nat = naturalness(
        greedy, actions, _col(td, schema.EPISODE), _col(td, schema.FRAME), action_names, cfg.naturalness,
        hop_s=hop_s, action_space=action_space,
    )
    result = {
        "n_test": int(td.batch_size[0]),
        "bellman_residual": float(out.get(schema.EVAL_BELLMAN_ERROR).double().mean()),
        "greedy_matches_logged": float((greedy == actions).double().mean()),
        "greedy_action_rate": {name: float((greedy == k).double().mean()) for k, name in enumerate(action_names)},
        # "replicates" (bootstrap values, a Tensor) stay for estimator_errors' RMSE;
        # save_results leaves them out of the JSON.
        "ope": ci,
        "ope_gain_over_behaviour": gain,
        "diagnostics": weight_diagnostics(stats, cfg.ope.weight_quantiles),
        "windows": {
            "n_windows": ctx.windows.n_windows,
            "n_dialogs": ctx.windows.n_groups,
            "horizon": ctx.windows.horizon,
            "n_segments": ctx.windows.n_segments,
            "n_short_segments": ctx.windows.n_short_segments,
        },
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
    hop_s: float = 0.025,
    action_space: Any = None,
) -> dict[str, Any]:
    """Evaluate several policies on one LOSO fold with shared windows and bootstrap draws.

    Returns:
        ``{"behaviour_model": ..., "behaviour": {"ope": value + CI}, "policies": {name: result}}``.

    Examples:
        >>> res = evaluate_fold({"batch_dqn": result.qnet}, fold.train, fold.test,  # doctest: +SKIP
        ...                     action_names=space.action_names)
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


def flat_metrics(policy_result: Mapping[str, Any]) -> dict[str, float]:
    """Flatten one :func:`evaluate_policy` result into ``dyad.experiments.results`` metric names
    (``bellman_residual``, ``ope.<estimator>.<stat>``, ``naturalness.<type>.<stat>``)."""
    m: dict[str, float] = {"bellman_residual": policy_result["bellman_residual"]}
    for est in ESTIMATORS:
        for stat in ("value", "ci_low", "ci_high", "se"):
            m[f"ope.{est}.{stat}"] = float(policy_result["ope"][est][stat])
    d = policy_result["diagnostics"]
    m["ope.step_wis.ess"] = float(d["ess_final"])
    m["ope.step_wis.ess_min"] = float(d["ess_min"])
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


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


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
    _atomic_write(jpath, json.dumps(_finite(doc), indent=1, allow_nan=False))
    policies = result.get("policies", {"policy": result})
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["policy", "metric", "value"])
    for name, pres in policies.items():
        for k, v in flat_metrics(pres).items():
            w.writerow([name, k, "" if not math.isfinite(v) else repr(v)])
    _atomic_write(cpath, buf.getvalue())
    return jpath, cpath
