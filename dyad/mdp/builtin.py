"""The small built-in dialog that ``DyadParallelEnv()`` replays when given no arguments.

It is a short dialog of the simulated dyad (``dyad.simulate``), turned into arrays through
the real feature, reward and action stages, and cached under ``$DYAD_CACHE/builtin`` (default
``~/.cache/dyad/builtin``) so later envs start at once. If the simulator or an upstream stage
cannot be imported, it falls back to random arrays of the right shapes
(:mod:`dyad.mdp.synthetic`) with a warning, so the env still runs.
"""

from __future__ import annotations

import functools
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

from dyad.mdp.tuples import DialogArrays

#: Length of the built-in dialog in seconds.
BUILTIN_DURATION_S = 20.0
BUILTIN_SEED = 0


@dataclass(frozen=True)
class BuiltinDialog:
    arrays: DialogArrays
    action_names: tuple[str, ...]
    feature_names: tuple[str, ...]
    source: str  # "simulated" or "synthetic"


def cache_root() -> Path:
    return Path(os.environ.get("DYAD_CACHE", Path.home() / ".cache" / "dyad")) / "builtin"


@functools.lru_cache(maxsize=1)
def builtin_dialog() -> BuiltinDialog:
    """The built-in dialog (simulated when the simulator is available)."""
    try:
        return _simulated()
    except ImportError as exc:
        warnings.warn(
            f"dyad.mdp: the simulated built-in dialog is unavailable ({exc}); using random arrays instead",
            stacklevel=2,
        )
        return _synthetic()


def _synthetic() -> BuiltinDialog:
    from dyad.mdp.synthetic import synthetic_dialog

    n_features = 209
    try:
        from dyad.features import feature_names

        names = tuple(feature_names())
        n_features = len(names)
    except ImportError:
        names = tuple(f"feature_{i}" for i in range(n_features))
    T = int(BUILTIN_DURATION_S / 0.025)
    arrays = synthetic_dialog("builtin", "builtin", n_frames=T, n_features=n_features, n_actions=2, seed=BUILTIN_SEED)
    return BuiltinDialog(arrays, ("none", "laugh"), names, "synthetic")


def _simulated() -> BuiltinDialog:
    from dyad.mdp.simulated import builtin_corpus
    from dyad.mdp.wiring import dialog_arrays, resolve_action_space
    from dyad.features import FeatureConfig, feature_names
    from dyad.rewards import RewardConfig
    from dyad.mdp.config import MdpConfig

    root = cache_root()
    corpus = builtin_corpus(root)
    dialog = corpus.dialogs[0]
    space = resolve_action_space(None)
    feats = FeatureConfig()
    arrays = dialog_arrays(
        dialog, features=feats, reward=RewardConfig(), action_space=space,
        mdp=MdpConfig(allow_agents_without_events=True), feature_cache_dir=root / "features",
    )
    return BuiltinDialog(arrays, tuple(space.action_names), tuple(feature_names(feats)), "simulated")
