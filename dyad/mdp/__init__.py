"""The dyad MDP: the tuple schema, the dataset, folds, the two-agent env and offline collection.

Public API::

    from dyad.mdp import (MdpConfig, DialogArrays, build_dataset, build_dataset_from_arrays,
                          DyadDataset, loso_fold, Fold, view, views, DyadParallelEnv,
                          OfflineCollector, DatasetCollector, collect_fold, FoldData, schema)

See ``docs/schema.md``.
"""

from __future__ import annotations

from typing import Any

from dyad.mdp import schema
from dyad.mdp.config import MdpConfig

__all__ = [
    "DialogArrays",
    "DyadDataset",
    "DatasetCollector",
    "DyadParallelEnv",
    "Fold",
    "FoldData",
    "MdpConfig",
    "MdpError",
    "OfflineCollector",
    "build_dataset",
    "build_dataset_from_arrays",
    "check_policy_view",
    "check_tuples",
    "collect_fold",
    "loso_fold",
    "schema",
    "view",
    "views",
]

_LAZY = {
    "DialogArrays": "dyad.mdp.tuples",
    "MdpError": "dyad.mdp.tuples",
    "check_tuples": "dyad.mdp.tuples",
    "DyadDataset": "dyad.mdp.dataset",
    "build_dataset_from_arrays": "dyad.mdp.dataset",
    "build_dataset": "dyad.mdp.wiring",
    "Fold": "dyad.mdp.folds",
    "loso_fold": "dyad.mdp.folds",
    "view": "dyad.mdp.folds",
    "views": "dyad.mdp.folds",
    "DyadParallelEnv": "dyad.mdp.env",
    "OfflineCollector": "dyad.mdp.collector",
    "DatasetCollector": "dyad.mdp.collector",
    "FoldData": "dyad.mdp.fold_data",
    "collect_fold": "dyad.mdp.fold_data",
    "check_policy_view": "dyad.mdp.config",
}


def __getattr__(name: str) -> Any:
    # Lazy so that `import dyad.mdp.schema` stays cheap (no torchrl / PettingZoo import).
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'dyad.mdp' has no attribute {name!r}")


def _register_env() -> None:
    """Register ``dyad/Backchannel-v0`` with PettingZoo on ``import dyad.mdp`` (cheap: the
    entry point is a string, so torch is only imported when the env is made)."""
    try:
        from pettingzoo import parallel_registry, register
    except ImportError:  # pragma: no cover - PettingZoo without the registry
        return
    if "dyad/Backchannel-v0" not in parallel_registry:
        register("parallel", "dyad/Backchannel-v0", entry_point="dyad.mdp.env:make_env")


_register_env()
