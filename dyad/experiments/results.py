"""The results of one ``dyad run`` job, as plain data the report and ``dyad report`` read.

Every number is a *metric record*: ``(algorithm, fold, metric) -> value``. Metric names are
dotted paths (the ``METRIC_*`` constants and helpers below), so the whole run flattens into
one long CSV with no schema change when an evaluator adds a number.

Pseudo-algorithms: ``"behaviour"`` carries the numbers of the logged (behaviour) policy, such
as its OPE value and, on simulated data, its ground-truth value; ``"human"`` carries the
backchannel durations of the dataset.

Examples:
    >>> r = RunResults()
    >>> f = r.fold("batch_dqn", 0, test_session="s0")
    >>> f.metrics[METRIC_BELLMAN] = 0.04
    >>> [m["value"] for m in r.records()]
    [0.04]
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterator

#: Test-fold Bellman residual of the final network (paper eq. 2, Table 1).
METRIC_BELLMAN = "bellman_residual"
#: Train-fold Bellman residual of the final network.
METRIC_BELLMAN_TRAIN = "bellman_residual_train"
#: The estimator shown in the paper's Table 2.
PAPER_ESTIMATOR = "step_wis"
#: Pseudo-algorithm names.
BEHAVIOUR = "behaviour"
HUMAN = "human"
#: Table rows start with the paper's ablation, in the order its Figure 2 builds it up.
DISPLAY_ORDER = ("nfq", "dqn", "batch_dqn")


def ope_metric(estimator: str, stat: str = "value") -> str:
    """``ope.<estimator>.<stat>``; stat in value, ci_low, ci_high, ess, ..."""
    return f"ope.{estimator}.{stat}"


def truth_metric(stat: str = "value") -> str:
    """``ground_truth.<stat>``: the simulator's true value of the evaluated policy."""
    return f"ground_truth.{stat}"


def naturalness_metric(action: str, stat: str) -> str:
    """``naturalness.<action>.<stat>``; stat in mean, max, std, iqr, count, rate, kl."""
    return f"naturalness.{action}.{stat}"


@dataclass
class FoldResult:
    """Everything measured for one algorithm (or pseudo-algorithm) on one LOSO fold.

    Args:
        algorithm: the algorithm's config name (``batch_dqn``, ``nfq``, ...) or ``behaviour``/``human``.
        fold: fold index (0-based).
        test_session: the held-out session id.
        seed: the job's seed.
        metrics: flat ``metric name -> value``.
        history: per-epoch training log rows (``{"epoch": e, "train_bellman_residual": ..,
            "test_bellman_residual": .., ...}``), used for the paper's Figure 2.
        durations: backchannel type -> durations (s) of the contiguous segments this policy
            produces on the test states (the human's for ``human``).
        seconds: wall time of the fold for this algorithm.
        config_hash: hash of the config that produced this result (``fold_config_hash`` in
            the pipeline); a resumed job reuses a saved fold only when it matches.
    """

    algorithm: str
    fold: int
    test_session: str = ""
    seed: int = 0
    metrics: dict[str, float] = field(default_factory=dict)
    history: list[dict[str, float]] = field(default_factory=list)
    durations: dict[str, list[float]] = field(default_factory=dict)
    seconds: float = 0.0
    config_hash: str = ""

    def to_dict(self) -> dict[str, Any]:
        return _finite_or_none(asdict(self))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "FoldResult":
        d = dict(d)
        d["metrics"] = {k: _nan_if_none(v) for k, v in d.get("metrics", {}).items()}
        d["history"] = [{k: _nan_if_none(v) for k, v in row.items()} for row in d.get("history", [])]
        return cls(**d)


@dataclass
class RunResults:
    """All fold results of a job plus what the figures need.

    Args:
        folds: one :class:`FoldResult` per (algorithm, fold).
        timeline: data of one test dialog for the timeline figure (see
            :func:`dyad.experiments.figures.timeline_figure`): arrays as lists.
        meta: run facts: action names, dataset counts, corpus provenance, stage timings.
    """

    folds: list[FoldResult] = field(default_factory=list)
    timeline: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def fold(self, algorithm: str, fold: int, **kw: Any) -> FoldResult:
        """Get or create the result of ``(algorithm, fold)``."""
        for f in self.folds:
            if f.algorithm == algorithm and f.fold == fold:
                return f
        f = FoldResult(algorithm=algorithm, fold=fold, **kw)
        self.folds.append(f)
        return f

    def add(self, result: FoldResult) -> None:
        self.folds = [f for f in self.folds if not (f.algorithm == result.algorithm and f.fold == result.fold)]
        self.folds.append(result)
        self.folds.sort(key=lambda f: (f.algorithm, f.fold))

    def algorithms(self) -> list[str]:
        """Trained algorithms (pseudo-algorithms excluded), in display order: the paper's
        ablation order (NFQ, offline DQN, batch-DQN) first, then the others as trained."""
        present = {f.algorithm for f in self.folds if f.algorithm not in (BEHAVIOUR, HUMAN)}
        order = [a for a in DISPLAY_ORDER if a in present]
        order += [a for a in self.meta.get("algorithms", []) if a in present and a not in order]
        order += sorted(present - set(order))
        return order

    def of(self, algorithm: str) -> list[FoldResult]:
        return sorted((f for f in self.folds if f.algorithm == algorithm), key=lambda f: f.fold)

    def values(self, algorithm: str, metric: str) -> list[float]:
        """The metric over folds (folds missing it are left out)."""
        return [f.metrics[metric] for f in self.of(algorithm) if metric in f.metrics]

    def records(self) -> Iterator[dict[str, Any]]:
        """Long-format rows: algorithm, fold, test_session, seed, metric, value."""
        for f in sorted(self.folds, key=lambda f: (f.algorithm, f.fold)):
            for name, value in sorted(f.metrics.items()):
                yield {
                    "algorithm": f.algorithm,
                    "fold": f.fold,
                    "test_session": f.test_session,
                    "seed": f.seed,
                    "metric": name,
                    "value": value,
                }

    def to_dict(self) -> dict[str, Any]:
        return {
            "folds": [f.to_dict() for f in self.folds],
            "timeline": _finite_or_none(self.timeline),
            "meta": _finite_or_none(self.meta),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "RunResults":
        return cls(
            folds=[FoldResult.from_dict(f) for f in d.get("folds", [])],
            timeline=d.get("timeline", {}) or {},
            meta=d.get("meta", {}) or {},
        )

    @classmethod
    def load(cls, path: str | Path) -> "RunResults":
        path = Path(path)
        try:
            return cls.from_dict(json.loads(path.read_text(encoding="utf-8")))
        except (json.JSONDecodeError, TypeError, KeyError) as exc:
            raise ValueError(f"{path}: not a dyad results file ({exc})") from exc


def _finite_or_none(obj: Any) -> Any:
    # JSON has no NaN: a missing/undefined number is written as null and read back as NaN.
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_none(v) for v in obj]
    if hasattr(obj, "item") and hasattr(obj, "dtype"):
        return _finite_or_none(obj.item() if getattr(obj, "ndim", 0) == 0 else obj.tolist())
    return obj


def _nan_if_none(v: Any) -> Any:
    return float("nan") if v is None else v
