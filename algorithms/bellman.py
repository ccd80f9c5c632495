"""Bellman residual and Q statistics of a Q-function on a whole dataset (the training history).

The residual is the paper's equation (2) summand averaged over tuples, with the evaluated
network on both sides::

    BR(Q) = mean_i ( r_i + gamma * (1 - terminated_i) * max_a' Q(s'_i, a') - Q(s_i, a_i) )^2

(the evaluation stage's ``bellman_residual`` computes the same quantity for final reports).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from algorithms.networks import QFunction
from dyad.mdp import schema


@torch.no_grad()
def residual_stats(qf: QFunction, td: TensorDictBase, gamma: float) -> dict[str, float]:
    """Bellman residual, mean max-Q, mean Q of the logged action, greedy/logged agreement.

    Args:
        qf: the Q-function.
        td: tuples in the schema.
        gamma: discount factor.

    Examples:
        >>> residual_stats(result.qnet, test_td, 0.99)["bellman_residual"]   # doctest: +SKIP
    """
    q, q_next = qf.q_and_next(td)
    action = td.get(schema.ACTION).reshape(-1, 1)
    reward = td.get(schema.REWARD).reshape(-1).to(torch.float32)
    not_term = (~td.get(schema.TERMINATED).reshape(-1)).to(torch.float32)
    q_taken = q.gather(-1, action).squeeze(-1)
    target = reward + gamma * not_term * q_next.max(-1).values
    err = (target - q_taken).pow(2)
    return {
        "bellman_residual": float(err.mean()),
        "q_max_mean": float(q.max(-1).values.mean()),
        "q_taken_mean": float(q_taken.mean()),
        "greedy_matches_logged": float((q.argmax(-1) == action.squeeze(-1)).float().mean()),
    }
