"""The paper's ablation (its Figure 2): NFQ -> offline DQN -> batch-DQN on the same budget.

The three runs share every setting except the parts that define them (``target``,
``sampling``), so their Bellman-residual-vs-epoch curves are comparable.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from tensordict import TensorDictBase

from algorithms.config import PolicyConfig
from algorithms.presets import algorithm_preset
from algorithms.train import TrainResult, train

#: the ablation's steps, in the paper's order
ABLATION = ("nfq", "dqn", "batch_dqn")


def run_ablation(train_td: TensorDictBase, *, n_actions: int, eval_td: TensorDictBase | None = None,
                 policy_cfg: PolicyConfig | None = None, overrides: dict[str, Any] | None = None,
                 seed: int = 0, ckpt_dir: str | os.PathLike | None = None) -> dict[str, TrainResult]:
    """Train NFQ, offline DQN and batch-DQN with the same shared settings.

    Args:
        train_td: training tuples in the schema.
        n_actions: size of the action space.
        eval_td: held-out tuples (for the test Bellman residual curves).
        policy_cfg: symmetric (default) or asymmetric.
        overrides: :class:`AlgorithmConfig` fields applied to all three (epochs, lr, ...).
        seed: the same seed for all three (same initial network).
        ckpt_dir: if given, each run checkpoints (and resumes) in ``<ckpt_dir>/<name>``.

    Returns:
        ``{name: TrainResult}`` in :data:`ABLATION` order.

    Examples:
        >>> results = run_ablation(fold.train, n_actions=2, eval_td=fold.test,
        ...                        overrides={"epochs": 20})                     # doctest: +SKIP
        >>> curves = bellman_curves(results)                                     # doctest: +SKIP
    """
    results = {}
    for name in ABLATION:
        cfg = algorithm_preset(name, **(overrides or {}))
        run_dir = Path(ckpt_dir) / name if ckpt_dir is not None else None
        results[name] = train(train_td, cfg, policy_cfg, n_actions=n_actions, eval_td=eval_td,
                              ckpt_dir=run_dir, seed=seed)
    return results


def bellman_curves(results: dict[str, TrainResult]) -> dict[str, dict[str, list[float]]]:
    """``{name: {"epoch": [...], "train": [...], "test": [...]}}``: Figure 2's data."""
    return {name: {"epoch": res.column("epoch"), "train": res.column("train_bellman_residual"),
                   "test": res.column("test_bellman_residual")}
            for name, res in results.items()}
