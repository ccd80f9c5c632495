"""Bellman residual, paper eq. 2: B_r = mean (Q(s,a) - [r + gamma max_a' Q(s',a')])^2."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from dyad.mdp import schema
from evaluation.bellman import bellman_errors, bellman_residual


def _q(td):
    # Q(s, .) = [s, 2 s] for a 1-d state; agent 1 adds 10 to action 0 (uses an id key).
    s = td.get("observation")[:, 0]
    q = torch.stack([s, 2 * s], 1)
    q[:, 0] += 10.0 * td.get("agent").float()
    return q


def test_golden_bellman_residual():
    # row 0: s=1, a=0, r=1, s'=2, agent 0: Q=1,  target = 1 + 0.5*max(2, 4)  = 3    -> (1-3)^2 = 4
    # row 1: s=2, a=1, r=0, s'=1, agent 0: Q=4,  target = 0 + 0.5*max(1, 2)  = 1    -> (4-1)^2 = 9
    # row 2: s=1, a=0, r=2, s'=3, agent 1: Q=11, target = 2 + 0.5*max(13, 6) = 8.5  -> 2.5^2 = 6.25
    # B_r = (4 + 9 + 6.25) / 3 = 6.4166...
    td = TensorDict(
        {
            "observation": torch.tensor([[1.0], [2.0], [1.0]]),
            "action": torch.tensor([0, 1, 0]),
            "agent": torch.tensor([0, 0, 1]),
            "next": {
                "observation": torch.tensor([[2.0], [1.0], [3.0]]),
                "reward": torch.tensor([[1.0], [0.0], [2.0]]),
                "terminated": torch.zeros(3, 1, dtype=torch.bool),
                "truncated": torch.tensor([[False], [False], [True]]),
            },
        },
        batch_size=[3],
    )
    out = td.clone()
    br = bellman_residual(_q, td, 0.5, batch_size=2, out=out)
    assert br == pytest.approx((4 + 9 + 6.25) / 3)
    assert out.get(schema.EVAL_BELLMAN_ERROR).flatten().tolist() == pytest.approx([4, 9, 6.25])
    assert out.get(schema.EVAL_TD_TARGET).flatten().tolist() == pytest.approx([3, 1, 8.5])
    assert out.get(schema.EVAL_GREEDY_ACTION).tolist() == [1, 1, 0]
    # a terminal transition would drop the bootstrap term (never happens in a conversation)
    td.set(schema.TERMINATED, torch.tensor([[True], [False], [False]]))
    assert bellman_errors(_q, td, 0.5).get(schema.EVAL_TD_TARGET)[0, 0] == pytest.approx(1.0)


def test_matches_algorithms_residual_stats():
    # The training history's residual (algorithms.bellman.residual_stats) and the report's
    # (evaluation.bellman_residual) must be the same number on the same network and tuples,
    # through both evaluation paths (QFunction.q_and_next, and a plain callable + next view).
    from algorithms.bellman import residual_stats
    from algorithms.networks import GroupedQNetwork, QFunction, make_mlp

    torch.manual_seed(0)
    n, f = 7, 3
    qf = QFunction(GroupedQNetwork(lambda: make_mlp(f, 2, hidden=(5,))), None, 2)
    term = torch.zeros(n, 1, dtype=torch.bool)
    term[3] = True
    td = TensorDict({
        schema.OBSERVATION: torch.randn(n, f), schema.ACTION: torch.randint(0, 2, (n,)),
        schema.NEXT_OBSERVATION: torch.randn(n, f), schema.REWARD: torch.randn(n, 1),
        schema.TERMINATED: term,
    }, batch_size=[n])
    want = residual_stats(qf, td, 0.9)["bellman_residual"]
    assert want > 0
    assert bellman_residual(qf.q_values, td, 0.9) == pytest.approx(want, rel=1e-6)
    plain = lambda t: qf.net(t.get(schema.OBSERVATION), None)  # noqa: E731  no q_and_next: uses the next view
    assert bellman_residual(plain, td, 0.9) == pytest.approx(want, rel=1e-6)
