"""Glue between one fold's evaluation (``evaluation.evaluate``) and the run's results.

The evaluation stage computes the numbers (``prepare_fold`` once per fold, then
``evaluate_policy`` per trained policy: Bellman residual, OPE with dialog-bootstrap CIs,
diagnostics, naturalness); this module files them into
:class:`~dyad.experiments.results.FoldResult` records under the metric names of
:mod:`dyad.experiments.results` and extracts what the figures need.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

from tensordict import TensorDictBase
from torch import Tensor

from dyad.experiments.results import FoldResult, naturalness_metric
from dyad.mdp import schema

#: Prefix of the behaviour policy's own OPE numbers inside every policy's flat metrics.
BEHAVIOUR_PREFIX = "ope.behaviour."


def file_policy_result(fr: FoldResult, result: dict[str, Any]) -> None:
    """Copy one ``evaluation.evaluate.evaluate_policy`` result into ``fr`` (metrics, durations)."""
    from evaluation.evaluate import flat_metrics

    for k, v in flat_metrics(result).items():
        fr.metrics[k] = float(v)
    for typ, block in (result.get("naturalness") or {}).items():
        fr.durations[typ] = [float(d) for d in block.get("policy_durations", [])]
    for name, rate in (result.get("greedy_action_rate") or {}).items():
        fr.metrics[f"greedy.rate.{name}"] = float(rate)
    for key in ("n_windows", "n_dialogs", "horizon"):
        if isinstance((result.get("windows") or {}).get(key), (int, float)):
            fr.metrics[f"ope.{key}"] = float(result["windows"][key])
    if "greedy_matches_logged" in result:
        fr.metrics["greedy.matches_logged"] = float(result["greedy_matches_logged"])


def file_ground_truth(fr: FoldResult, gt: dict[str, Any], result: dict[str, Any], *, eval_td: TensorDictBase | None = None,
                      ctx: Any = None, cfg: Any = None) -> None:
    """The simulator's truth for this policy, and every estimator's error against it.

    Scalars of ``gt`` go under ``ground_truth.<key>``. With ``eval_td`` and ``ctx`` (the
    policy's per-row outputs and the fold context), every estimator is recomputed on exactly
    the truth's windows (``evaluation.evaluate.compare_with_truth``): its value there is
    ``ground_truth.ope.<estimator>.value`` and ``ope.<estimator>.bias`` / ``.rmse`` are its
    errors against the truth on the same windows. Without them (older callers) the errors
    compare the full-fold estimate with the sampled truth (window sampling included).
    With ``gt["value_full"]`` (the control-variate truth over all windows), every full-fold
    estimate's error against it is ``ope.<estimator>.error_full`` (± ``error_full_se``,
    :func:`full_fold_errors`), and ``ope.<estimator>.error_exceeds_gain`` is 1 when that error,
    less ``cfg.ope.error_flag_z`` times the truth's SE (filed as ``ope.error_flag_z``), is
    larger in magnitude than the smaller of the claimed and the true gain over the behaviour
    policy, NaN when the truth's noise leaves it undetermined
    (``evaluation.diagnostics.error_exceeds_gain``: the estimate then cannot rank the policy
    against the behaviour, or its claimed gain is mostly error); ``ope.step_wis.unreliable``
    becomes 1 when it is (or when the ESS was already too low).
    """
    for k, v in gt.items():
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            fr.metrics[f"ground_truth.{k}"] = float(v)
    truth = float(gt.get("value", float("nan")))
    if not math.isfinite(truth):
        return
    if eval_td is not None and ctx is not None and "window_positions" in gt:
        from evaluation.evaluate import compare_with_truth

        cmp = compare_with_truth(gt, eval_td, ctx, cfg)
        for est, v in cmp["estimates"].items():
            fr.metrics[f"ground_truth.ope.{est}.value"] = float(v)
        errors = cmp["errors"]
    else:
        from evaluation.ground_truth import estimator_errors

        errors = estimator_errors(result.get("ope", {}), truth)
    for est, err in errors.items():
        for stat, v in err.items():
            fr.metrics[f"ope.{est}.{stat}"] = float(v)
    from evaluation.diagnostics import error_exceeds_gain

    ope = result.get("ope") or {}
    beh = (ope.get("behaviour") or {}).get("value")
    z = _error_flag_z(cfg)
    fr.metrics["ope.error_flag_z"] = z
    for est, err in full_fold_errors(gt, result).items():
        for stat, v in err.items():
            fr.metrics[f"ope.{est}.{stat}"] = float(v)
        if est == "behaviour" or not isinstance(beh, (int, float)):
            continue
        claimed = float(ope[est]["value"]) - float(beh)
        flag = error_exceeds_gain(err["error_full"], claimed, err["error_full_se"], z)
        fr.metrics[f"ope.{est}.error_exceeds_gain"] = flag
        if est == "step_wis" and flag == 1.0:
            fr.metrics["ope.step_wis.unreliable"] = 1.0


def _error_flag_z(cfg: Any) -> float:
    # EvalConfig (or a mapping of it) -> ope.error_flag_z; the dataclass default without one
    ope = getattr(cfg, "ope", None) if cfg is not None else None
    if ope is None and isinstance(cfg, dict):
        ope = cfg.get("ope")
    z = getattr(ope, "error_flag_z", None) if ope is not None else None
    if z is None and isinstance(ope, dict):
        z = ope.get("error_flag_z")
    if z is None:
        from evaluation.config import OPEConfig

        z = OPEConfig().error_flag_z
    return float(z)


def full_fold_errors(gt: dict[str, Any], result: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Every reported (full-fold) estimate minus the full-fold truth ``gt["value_full"]``.

    ``{est: {"error_full": V_hat(all windows) - value_full, "error_full_se": value_full_se}}``:
    the SE is the truth's (control variate) SE, i.e. how precisely this one error is measured;
    it is one fold's single-sample error, not the estimator's bias (average several folds or
    seeds for that). The behaviour estimator's full-fold truth is ``behaviour_value_full``
    (exact: SE 0). Empty without ``value_full``.
    """
    truth = gt.get("value_full")
    if not isinstance(truth, (int, float)) or not math.isfinite(float(truth)):
        return {}
    se = float(gt.get("value_full_se", float("nan")))
    out: dict[str, dict[str, float]] = {}
    for est, block in (result.get("ope") or {}).items():
        if not isinstance(block, dict) or not isinstance(block.get("value"), (int, float)):
            continue
        if est == "behaviour" and isinstance(gt.get("behaviour_value_full"), (int, float)):
            out[est] = {"error_full": float(block["value"]) - float(gt["behaviour_value_full"]), "error_full_se": 0.0}
        else:
            out[est] = {"error_full": float(block["value"]) - float(truth), "error_full_se": se}
    return out


def behaviour_metrics(policy_metrics: dict[str, float], behaviour_report: dict[str, Any] | None) -> dict[str, float]:
    """The behaviour policy's row: its own OPE value (+CI) and the quality of the pi_b model."""
    # the policy's ope.behaviour.{bias,rmse} compare the behaviour estimate with the *policy's*
    # truth; the behaviour row's own errors are against its recorded return (the pipeline)
    policy_relative = {f"{BEHAVIOUR_PREFIX}bias", f"{BEHAVIOUR_PREFIX}rmse"}
    out = {k: v for k, v in policy_metrics.items() if k.startswith(BEHAVIOUR_PREFIX) and k not in policy_relative}
    rep = behaviour_report or {}
    for key in ("build_seconds",):
        if isinstance(rep.get(key), (int, float)):
            out[f"behaviour_model.{key}"] = float(rep[key])
    max_ece = (rep.get("config") or {}).get("max_ece")
    if isinstance(max_ece, (int, float)):  # the threshold of the calibration warning, for the report
        out["behaviour_model.max_ece"] = float(max_ece)
    cal = rep.get("calibration")
    if isinstance(cal, dict):
        # per action a: ECE of pi_b(a|s) on the test fold; the headline is their mean (with two
        # actions both are the same number: pi_b(0|s) = 1 - pi_b(1|s))
        eces = {a: float(b["ece"]) for a, b in cal.items() if isinstance(b, dict) and isinstance(b.get("ece"), (int, float))}
        for a, e in eces.items():
            out[f"behaviour_model.calibration.ece.{a}"] = e
        if eces:
            out["behaviour_model.calibration.ece"] = float(sum(eces.values()) / len(eces))
    for block in ("recall", "loglik"):
        sub = rep.get(block)
        if isinstance(sub, dict):
            for k, v in sub.items():
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    out[f"behaviour_model.{block}.{k}"] = float(v)
        elif isinstance(sub, (int, float)):
            out[f"behaviour_model.{block}"] = float(sub)
    return out


#: Stem of the per-(algorithm, fold) evaluation document: ``folds/<algorithm>/evaluation_fold_<k>.json``.
EVALUATION_STEM = "evaluation_fold_{fold}"


def save_fold_evaluation(algo_dir: Path, fold: int, name: str, result: dict[str, Any], *, config_hash: str,
                         behaviour_report: dict[str, Any] | None = None, ground_truth: dict[str, Any] | None = None,
                         ) -> tuple[Path, Path]:
    """Save everything one (algorithm, fold) evaluation computed but the flat metrics drop.

    ``<algo_dir>/evaluation_fold_<k>.json`` (``evaluation.evaluate.save_results``, atomic; a
    CSV of the flat metrics beside it) holds the policy's whole result under
    ``policies.<name>`` (``diagnostics``: the full per-step ESS curve ``ess``, the final-weight
    quantiles ``weight_quantiles`` and ``log10_weight_quantiles``; per-estimator CIs;
    naturalness with every segment duration), the fold's behaviour-model report under
    ``behaviour_model`` (recall, log-likelihood, the calibration reliability tables), the
    ground truth with its per-window lists under ``ground_truth``, and the fold's config hash
    (so a resumed job reuses it only for the same config).

    Examples:
        >>> save_fold_evaluation(run / "folds" / "nfq", 0, "nfq", result, config_hash=key,  # doctest: +SKIP
        ...                      behaviour_report=ctx.behaviour_report)
    """
    from evaluation.evaluate import save_results

    doc: dict[str, Any] = {"config_hash": config_hash, "fold": int(fold), "policies": {name: result}}
    if behaviour_report is not None:
        doc["behaviour_model"] = behaviour_report
    if ground_truth is not None:
        doc["ground_truth"] = ground_truth
    return save_results(doc, algo_dir, stem=EVALUATION_STEM.format(fold=int(fold)))


def saved_behaviour_report(fold_dir: Path, fold: int, fold_keys: dict[str, str]) -> dict[str, Any] | None:
    """The behaviour-model report of ``fold`` saved by an earlier run of the same config.

    Looks in ``<fold_dir>/<algorithm>/evaluation_fold_<k>.json`` of every algorithm of
    ``fold_keys`` (``{algorithm: that fold's config hash}``) and returns the first
    ``behaviour_model`` whose file was written under the matching hash (the behaviour model
    is part of every algorithm's fold hash), else None. A resumed job whose algorithms were all
    loaded from their fold files fits no behaviour model, so this is where its pi_b quality
    metrics come from.

    Raises:
        ValueError: naming the file, when one of those files exists but is not readable JSON.
    """
    for name, key in fold_keys.items():
        path = Path(fold_dir) / name / f"{EVALUATION_STEM.format(fold=int(fold))}.json"
        if not path.is_file():
            continue
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            # a fold file of the same name that cannot be read is a damaged run directory:
            # say which file, rather than silently losing the behaviour model's metrics
            raise ValueError(f"{path}: unreadable fold evaluation file (expected the JSON written by "
                             f"save_fold_evaluation): {e}; delete it to recompute the fold") from e
        if isinstance(doc, dict) and doc.get("config_hash") == key and isinstance(doc.get("behaviour_model"), dict):
            return doc["behaviour_model"]
    return None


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


def greedy_actions(eval_td: TensorDictBase) -> Tensor:
    """The greedy policy's action on every test row (``EVAL_POLICY_ACTION``)."""
    return eval_td.get(schema.EVAL_POLICY_ACTION).reshape(-1)


__all__ = ["file_policy_result", "file_ground_truth", "full_fold_errors", "save_fold_evaluation", "saved_behaviour_report",
           "EVALUATION_STEM", "behaviour_metrics", "human_durations", "greedy_actions", "BEHAVIOUR_PREFIX"]
