"""Every ground-truth rollout steps the simulator warm-up + T + tail frames, on the one-by-one
and the lockstep path (reviewer G P2-6: dropping the lockstep tail went unnoticed)."""

from __future__ import annotations

import pytest
import torch

from evaluation.config import GroundTruthConfig

from .fake_partners import action_reward_setup


class StepCounter:
    """Wraps a fake partner: the step() calls between each restore() and the next, and at each
    reward computation (dialog_so_far) the steps since the last restore."""

    def __init__(self, partner) -> None:
        self.p = partner
        self.segments: list[list[int]] = []  # [restore frame, steps, scored 0/1]

    def restore(self, f: int) -> None:
        self.segments.append([f, 0, 0])
        self.p.restore(f)

    def step(self, acts):
        self.segments[-1][1] += 1
        return self.p.step(acts)

    def dialog_so_far(self, include_open: bool = True):
        self.segments[-1][2] = 1
        return self.p.dialog_so_far(include_open)

    def __getattr__(self, name):  # t, done, recorded: what the fake reward reads
        return getattr(self.p, name)


@pytest.mark.parametrize("batch_rollouts", [1, 4])
def test_every_rollout_steps_warmup_horizon_and_tail(monkeypatch, batch_rollouts):
    from evaluation.ground_truth import ground_truth_value

    T, n_windows, n_rollouts = 10, 6, 3
    td, w, make, _ = action_reward_setup(monkeypatch, T=T)
    partners: list[StepCounter] = []

    def counting_make(d):
        partners.append(StepCounter(make(d)))
        return partners[-1]

    hop, warm, tail = 0.025, 4, 3
    cfg = GroundTruthConfig(n_windows=n_windows, n_rollouts=n_rollouts, seed=1, warmup_s=warm * hop, tail_s=tail * hop,
                            max_relative_se=1.0, replay_check_windows=None, batch_rollouts=batch_rollouts)
    q = lambda t: torch.stack([torch.zeros(t.batch_size[0]), (t.get("frame") % 2 == 0).float() - 0.5], 1)  # noqa: E731
    g = ground_truth_value(q, td, w, counting_make, cfg, gamma=0.9, greedy_prob=0.8, hop_s=hop)
    segs = [s for p in partners for s in p.segments]
    scored = [s for s in segs if s[2]]
    # policy rollouts: restore(start + 1), T decisions, then the tail, then the rewards
    rollouts = [s for s in scored if s[1] == T + tail]
    replays = [s for s in scored if s[1] == T + 1 + tail]  # behaviour replay: restore(start), frames start..start+T, tail
    assert len(rollouts) == n_windows * (n_rollouts + 1)  # greedy + R evaluation-policy rollouts per window
    assert len(replays) == n_windows
    assert len(rollouts) + len(replays) == len(scored), sorted({s[1] for s in scored})
    # warm-ups (never scored): restore(start - warm) and behaviour through frame `start`
    warmups = [s for s in segs if not s[2] and s[1] > 0]
    assert len(warmups) == n_windows and all(s[1] == warm + 1 for s in warmups if s[0] > 0)
