"""A tiny fold in the tuple schema for the evaluation tests (no upstream stages needed)."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict


def tiny_fold(n_dialogs: int = 4, n_frames: int = 120, n_features: int = 6, seed: int = 0, dialog_offset: int = 0) -> TensorDict:
    """Both agents of ``n_dialogs`` dialogs; action 1 is likelier when feature 0 is high and
    the reward is higher after action 1 (so a sensible policy beats the behaviour one)."""
    rng = np.random.default_rng(seed)
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "nobs", "a", "r", "agent", "dialog", "episode", "frame", "trunc")}
    for d in range(n_dialogs):
        for agent in range(2):
            x = rng.standard_normal((n_frames + 1, n_features)).astype(np.float32)
            p = 1 / (1 + np.exp(-2 * x[:-1, 0]))
            a = (rng.random(n_frames) < p).astype(np.int64)
            r = (0.2 + 0.3 * a + 0.05 * rng.standard_normal(n_frames)).astype(np.float32)
            cols["obs"].append(x[:-1])
            cols["nobs"].append(x[1:])
            cols["a"].append(a)
            cols["r"].append(r)
            cols["agent"].append(np.full(n_frames, agent))
            cols["dialog"].append(np.full(n_frames, d + dialog_offset))
            cols["episode"].append(np.full(n_frames, 2 * (d + dialog_offset) + agent))
            cols["frame"].append(np.arange(n_frames))
            tr = np.zeros(n_frames, bool)
            tr[-1] = True
            cols["trunc"].append(tr)
    c = {k: np.concatenate(v) for k, v in cols.items()}
    n = len(c["a"])
    return TensorDict(
        {
            "observation": torch.from_numpy(c["obs"]),
            "action": torch.from_numpy(c["a"]),
            "agent": torch.from_numpy(c["agent"]),
            "dialog": torch.from_numpy(c["dialog"]),
            "session": torch.from_numpy(c["dialog"] // 2),
            "episode": torch.from_numpy(c["episode"]),
            "frame": torch.from_numpy(c["frame"]),
            "time": torch.from_numpy(((c["frame"] + 1) * 0.025).astype(np.float32)),
            "next": {
                "observation": torch.from_numpy(c["nobs"]),
                "reward": torch.from_numpy(c["r"])[:, None],
                "done": torch.from_numpy(c["trunc"])[:, None],
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
                "truncated": torch.from_numpy(c["trunc"])[:, None],
            },
        },
        batch_size=[n],
    )


def feature0_q(td: TensorDict) -> torch.Tensor:
    """Q(s, .) = [0, x_0]: greedy backchannels when feature 0 is positive."""
    x = td.get("observation")[:, 0]
    return torch.stack([torch.zeros_like(x), x], 1)
