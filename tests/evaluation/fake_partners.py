"""Fake simulated partners and extractors for the ground-truth tests: rollouts whose true
values are known exactly (shared by test_ground_truth.py and test_ground_truth_se.py)."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from evaluation.ope import make_windows


class FakeStep:
    audio = np.zeros((2, 4), dtype=np.float32)


class FakePartner:
    def restore(self, f: int) -> None:
        self.t = f

    def step(self, acts):
        self.t += 1
        return FakeStep()

    def dialog_so_far(self, include_open: bool = True):
        return None


class FakeExtractor:
    """Two partner 'features' per frame; rows carry the frame they describe."""

    n_features = 2

    def __init__(self, cfg=None) -> None:
        self.reset()

    def reset(self) -> None:
        self.n = 0

    def push(self, chunk):
        self.n += 1
        return np.array([[float(self.n), 0.5]], dtype=np.float32)


class ActionRewardPartner:
    """Reward 1 at frame t iff the agent's action during frame t is 1 (behaviour: the recording)."""

    def __init__(self, recorded: np.ndarray, agent: int = 0) -> None:
        self.recorded, self.agent = recorded, agent
        self.done = np.full(recorded.size + 1000, -1)

    def restore(self, f: int) -> None:
        self.t = f
        self.done[f:] = -1

    def step(self, acts):
        a = int(acts[self.agent])
        self.done[self.t] = self.recorded[self.t] if a < 0 else a
        self.t += 1
        return FakeStep()

    def dialog_so_far(self, include_open: bool = True):
        return self


def action_reward_setup(monkeypatch, n=160, T=10):
    import dyad.features
    import dyad.rewards
    from dyad.mdp import schema

    monkeypatch.setattr(dyad.features, "StreamingExtractor", FakeExtractor)

    def rewards(p, cfg, hop_s):
        out = np.zeros((2, p.t), dtype=np.float64)
        acts = np.where(p.done[: p.t] >= 0, p.done[: p.t], p.recorded[: p.t])
        out[0] = (acts == 1).astype(np.float64)
        return out

    monkeypatch.setattr(dyad.rewards, "agent_rewards", rewards)
    recorded = (np.random.default_rng(5).random(n + 50) < 0.3).astype(np.int64)
    td = TensorDict({
        schema.OBSERVATION: torch.zeros(n, 2), schema.ACTION: torch.from_numpy(recorded[:n]),
        schema.AGENT: torch.zeros(n, dtype=torch.long), schema.DIALOG: torch.arange(n) // 40,
        schema.EPISODE: torch.arange(n) // 40, schema.FRAME: torch.arange(n) % 40 + 40 * 0,
        schema.REWARD: torch.from_numpy((recorded[1 : n + 1] == 1).astype(np.float32))[:, None],
    }, batch_size=[n])
    # one recording per dialog: frames restart at 0 in every dialog of 40 frames
    td.set(schema.REWARD, torch.from_numpy(np.concatenate(
        [(recorded[d * 40 + 1 : d * 40 + 41] == 1) for d in range(n // 40)]).astype(np.float32))[:, None])
    w = make_windows(td.get(schema.EPISODE), td.get(schema.FRAME), T, group=td.get(schema.DIALOG))
    make = lambda d: ActionRewardPartner(recorded[d * 40 : d * 40 + 40 + 50].copy())  # noqa: E731
    return td, w, make, recorded
