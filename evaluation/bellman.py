"""Bellman residual of a Q-network on a batch of tuples (paper eq. 2).

    B_r = 1/|B| sum_B ( Q(s_t, a_t) - [ r_t + gamma * max_a Q(s_{t+1}, a) ] )^2

computed with the network itself (no target network), over the whole fold, as in the paper.
The bootstrap term is multiplied by ``1 - terminated``; in a conversation ``terminated`` is
always False (the end of a recording is truncation), so this is exactly eq. 2 there.
"""

from __future__ import annotations

from typing import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor

from dyad.mdp import schema

__all__ = ["QFunction", "q_values_batched", "bellman_errors", "bellman_residual"]

#: A Q-function reads ``observation`` (plus the id keys it needs) and returns ``[N, A]``.
QFunction = Callable[[TensorDictBase], Tensor]

#: Keys copied from step t to the next-state view (the acting agent does not change).
_CARRY_KEYS = (schema.AGENT, schema.SPEAKER, schema.ROLE, schema.DIALOG, schema.SESSION, schema.EPISODE)


def _next_view(td: TensorDictBase) -> TensorDict:
    """A TensorDict that looks like step t + 1 to a Q-function."""
    out = TensorDict({schema.OBSERVATION: td.get(schema.NEXT_OBSERVATION)}, batch_size=td.batch_size)
    for key in _CARRY_KEYS:
        if key in td.keys():
            out.set(key, td.get(key))
    if schema.FRAME in td.keys():
        out.set(schema.FRAME, td.get(schema.FRAME) + 1)
    if schema.NEXT_OWN_ACTION_STATE in td.keys(include_nested=True):
        out.set(schema.OWN_ACTION_STATE, td.get(schema.NEXT_OWN_ACTION_STATE))
    return out


@torch.no_grad()
def q_values_batched(q_fn: QFunction, td: TensorDictBase, batch_size: int = 65536) -> Tensor:
    """``q_fn`` over ``td`` in row blocks of ``batch_size``; returns ``[N, A]`` float32."""
    n = td.batch_size[0]
    parts = [q_fn(td[i : i + batch_size]).detach().float().cpu() for i in range(0, n, batch_size)]
    if not parts:
        raise ValueError("empty TensorDict: no rows to evaluate")
    q = torch.cat(parts)
    if q.ndim != 2 or q.shape[0] != n:
        raise ValueError(f"q_fn must return [N, A]; got {tuple(q.shape)} for {n} rows")
    return q


@torch.no_grad()
def bellman_errors(q_fn: QFunction, td: TensorDictBase, gamma: float, *, batch_size: int = 65536) -> TensorDict:
    """Per-sample Bellman quantities under the ``EVAL_*`` keys of the schema.

    Args:
        q_fn: Q-function ``q_values(td) -> [N, A]``; if it has ``q_and_next(td)`` (the
            ``algorithms`` QFunction, recurrent or not) that is used for both sides.
        td: tuples in the schema (``observation``, ``action``, ``("next", ...)``).
        gamma: discount factor.
        batch_size: rows per forward pass.

    Returns:
        TensorDict [N] with ``EVAL_Q`` [N, A], ``EVAL_Q_TAKEN`` [N, 1], ``EVAL_TD_TARGET`` [N, 1],
        ``EVAL_BELLMAN_ERROR`` [N, 1] and ``EVAL_GREEDY_ACTION`` [N].
    """
    owner = getattr(q_fn, "__self__", q_fn)  # a bound ``QFunction.q_values`` counts too
    if hasattr(owner, "q_and_next"):
        # algorithms.QFunction: handles recurrent networks (episodes run in frame order).
        q, q_next = (x.detach().float().cpu() for x in owner.q_and_next(td))
    else:
        q = q_values_batched(q_fn, td, batch_size)
        q_next = q_values_batched(q_fn, _next_view(td), batch_size)
    a = td.get(schema.ACTION).reshape(-1, 1).long()
    r = td.get(schema.REWARD).reshape(-1, 1).float()
    term = td.get(schema.TERMINATED).reshape(-1, 1).float() if schema.TERMINATED in td.keys(True) else torch.zeros_like(r)
    q_taken = q.gather(1, a)
    target = r + gamma * (1.0 - term) * q_next.max(1, keepdim=True).values
    out = TensorDict(batch_size=td.batch_size)
    out.set(schema.EVAL_Q, q)
    out.set(schema.EVAL_Q_TAKEN, q_taken)
    out.set(schema.EVAL_TD_TARGET, target)
    out.set(schema.EVAL_BELLMAN_ERROR, (q_taken - target) ** 2)
    out.set(schema.EVAL_GREEDY_ACTION, q.argmax(1))
    return out


def bellman_residual(
    q_fn: QFunction, td: TensorDictBase, gamma: float, *, batch_size: int = 65536, out: TensorDictBase | None = None
) -> float:
    """Paper eq. 2: the mean squared Bellman residual of ``q_fn`` over all rows of ``td``.

    Args:
        q_fn: Q-function ``q_values(td) -> [N, A]``.
        td: tuples in the schema.
        gamma: discount factor (paper: 0.99).
        batch_size: rows per forward pass.
        out: if given, the per-sample outputs of :func:`bellman_errors` are written into it
            (``EVAL_*`` keys, e.g. ``out = td`` for a writable TensorDict).

    Returns:
        B_r as a Python float.

    Examples:
        >>> td = TensorDict({"observation": torch.zeros(2, 1), "action": torch.tensor([0, 1]),
        ...     "next": {"observation": torch.zeros(2, 1), "reward": torch.tensor([[1.0], [0.0]]),
        ...              "terminated": torch.zeros(2, 1, dtype=torch.bool)}}, batch_size=[2])
        >>> q = lambda t: torch.tensor([[1.0, 2.0]]).expand(t.batch_size[0], 2)
        >>> bellman_residual(q, td, 0.5)  # ((1 - (1 + 1))^2 + (2 - (0 + 1))^2) / 2
        1.0
    """
    errs = bellman_errors(q_fn, td, gamma, batch_size=batch_size)
    if out is not None:
        out.update(errs)
    return float(errs.get(schema.EVAL_BELLMAN_ERROR).double().mean())
