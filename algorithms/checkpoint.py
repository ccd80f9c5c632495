"""Atomic training checkpoints.

A checkpoint holds everything the next step depends on: networks (online and target, inside
the loss module's state), optimizer, batch-DQN's replay buffer, NFQ's frozen targets, the
sampler's permutation, every RNG state, the step counter and the history so far. It is written
to a temporary file in the same directory and moved into place with ``os.replace``, so a run
killed while writing leaves the previous checkpoint intact.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from dyad.atomic import atomic_write

CHECKPOINT_NAME = "checkpoint.pt"


def checkpoint_path(ckpt_dir: str | os.PathLike) -> Path:
    """Where :func:`save_checkpoint` writes in ``ckpt_dir``."""
    return Path(ckpt_dir) / CHECKPOINT_NAME


def save_checkpoint(ckpt_dir: str | os.PathLike, state: dict[str, Any]) -> Path:
    """Write ``state`` atomically to ``<ckpt_dir>/checkpoint.pt`` and return the path.

    Examples:
        >>> save_checkpoint(tmp_path, {"step": 3})                       # doctest: +SKIP
    """
    return atomic_write(checkpoint_path(ckpt_dir), lambda f: torch.save(state, f))


def load_checkpoint(ckpt_dir: str | os.PathLike) -> dict[str, Any] | None:
    """The checkpoint in ``ckpt_dir``, or ``None`` if there is none.

    Raises:
        RuntimeError: naming the file, if it exists but cannot be read.
    """
    path = checkpoint_path(ckpt_dir)
    if not path.exists():
        return None
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # a corrupt file must not be silently ignored
        raise RuntimeError(f"{path}: unreadable checkpoint ({err}); delete it to start over") from err


def save_qfunction(path: str | os.PathLike, result) -> Path:
    """Save a trained Q-function (weights plus what rebuilds it) atomically to ``path``.

    Args:
        path: target file.
        result: a :class:`~algorithms.train.TrainResult`.

    Examples:
        >>> save_qfunction("runs/fold0/qfunction.pt", result)           # doctest: +SKIP
        >>> qf = load_qfunction("runs/fold0/qfunction.pt")               # doctest: +SKIP
    """
    qf = result.qnet
    state = {"config": result.config.to_dict(), "policy": result.policy.to_dict(),
             "in_features": _in_features(qf.net), "n_actions": qf.n_actions,
             "group_key": qf.group_key, "state_dict": qf.net.state_dict()}
    return atomic_write(path, lambda f: torch.save(state, f))


def load_qfunction(path: str | os.PathLike):
    """The :class:`~algorithms.networks.QFunction` saved by :func:`save_qfunction`."""
    from algorithms.config import AlgorithmConfig
    from algorithms.networks import QFunction
    from algorithms.train import build_qnetwork

    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:
        raise RuntimeError(f"{path}: unreadable Q-function file ({err})") from err
    cfg = AlgorithmConfig(**state["config"])
    net = build_qnetwork(cfg, state["in_features"], state["n_actions"], state["policy"]["n_groups"])
    net.load_state_dict(state["state_dict"])
    return QFunction(net, state["group_key"], state["n_actions"], chunk_size=cfg.eval_chunk_size)


def _in_features(net) -> int:
    base = net.nets[0]
    first = base.rnn if hasattr(base, "rnn") else base[0]
    return int(first.input_size if hasattr(first, "input_size") else first.in_features)
