"""The named algorithms as :class:`AlgorithmConfig` presets (the same values as
``conf/algorithm/<name>.yaml``): the paper's ablation NFQ -> offline DQN -> batch-DQN and the
baselines beyond it."""

from __future__ import annotations

from typing import Any

from algorithms.config import AlgorithmConfig

#: field overrides of each named algorithm over the dataclass defaults
PRESETS: dict[str, dict[str, Any]] = {
    "nfq": {"name": "nfq", "objective": "td", "target": "iteration", "sampling": "epoch",
            "optimizer": "adam"},
    "dqn": {"name": "dqn", "objective": "td", "target": "network", "sampling": "uniform"},
    "batch_dqn": {"name": "batch_dqn", "objective": "td", "target": "network",
                  "sampling": "policy_filtered"},
    "drqn": {"name": "drqn", "objective": "td", "target": "network", "sampling": "slices",
             "recurrent": True},
    "cql": {"name": "cql", "objective": "cql", "target": "network", "sampling": "uniform"},
    "bc": {"name": "bc", "objective": "bc", "target": "none", "sampling": "uniform"},
}


def algorithm_preset(name: str, **overrides: Any) -> AlgorithmConfig:
    """The :class:`AlgorithmConfig` of a named algorithm, with field overrides.

    Examples:
        >>> algorithm_preset("nfq", epochs=10).target
        'iteration'
    """
    if name not in PRESETS:
        raise ValueError(f"unknown algorithm {name!r}; known: {sorted(PRESETS)}")
    return AlgorithmConfig(**{**PRESETS[name], **overrides})
