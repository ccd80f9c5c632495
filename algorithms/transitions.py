"""The training tuples as the algorithms see them: validated, compact, never modified.

Any TensorDict in the tuple schema (``dyad.mdp.schema``) is accepted, a dyad dataset or a toy
MDP. Only the keys the algorithm reads are kept (a shallow selection: memmapped tensors stay on
disk), and the routing id is mirrored under ``("next", group_key)`` because torchrl's losses
evaluate the Q-network on the ``"next"`` sub-tensordict with the same in_keys (an agent's
role/speaker does not change between t and t + 1).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

from dyad.mdp import schema

#: keys every algorithm reads
REQUIRED_KEYS = (schema.OBSERVATION, schema.ACTION, schema.NEXT_OBSERVATION, schema.REWARD,
                 schema.TERMINATED)


def validate_transitions(td: TensorDictBase, n_actions: int, *, name: str = "train_td",
                         extra_keys: tuple[str, ...] = ()) -> None:
    """Raise a ``ValueError``/``KeyError`` naming the tensordict, the key and what was expected.

    Args:
        td: tuples in the schema, batch size [N].
        n_actions: size of the action space; actions must lie in ``[0, n_actions)``.
        name: how to call ``td`` in messages.
        extra_keys: further required keys (the policy's group key, episode/frame for DRQN).
    """
    if td.batch_dims != 1:
        raise ValueError(f"{name}: expected a tensordict with batch size [N], got {tuple(td.batch_size)}")
    keys = set(td.keys(include_nested=True, leaves_only=True))
    for key in (*REQUIRED_KEYS, *extra_keys):
        if key not in keys:
            raise KeyError(f"{name}: missing key {key!r} (tuple schema: dyad/mdp/schema.py)")
    n = td.batch_size[0]
    if n == 0:
        raise ValueError(f"{name}: no tuples")
    obs, nobs = td.get(schema.OBSERVATION), td.get(schema.NEXT_OBSERVATION)
    if obs.ndim != 2 or obs.dtype != torch.float32:
        raise ValueError(f"{name}: {schema.OBSERVATION!r} must be float32 [N, F], got {obs.dtype} {tuple(obs.shape)}")
    if nobs.shape != obs.shape or nobs.dtype != torch.float32:
        raise ValueError(f"{name}: {schema.NEXT_OBSERVATION!r} must be float32 {tuple(obs.shape)}, "
                         f"got {nobs.dtype} {tuple(nobs.shape)}")
    action = td.get(schema.ACTION)
    if action.shape != (n,) or action.dtype != torch.int64:
        raise ValueError(f"{name}: {schema.ACTION!r} must be int64 [N] (categorical), got "
                         f"{action.dtype} {tuple(action.shape)}")
    if int(action.min()) < 0 or int(action.max()) >= n_actions:
        raise ValueError(f"{name}: {schema.ACTION!r} values must lie in [0, {n_actions}), got range "
                         f"[{int(action.min())}, {int(action.max())}]")
    reward = td.get(schema.REWARD)
    if reward.shape != (n, 1) or not reward.dtype.is_floating_point:
        raise ValueError(f"{name}: {schema.REWARD!r} must be float [N, 1], got {reward.dtype} {tuple(reward.shape)}")
    if not bool(torch.isfinite(reward).all()):
        raise ValueError(f"{name}: {schema.REWARD!r} has non-finite values")
    term = td.get(schema.TERMINATED)
    if term.shape != (n, 1) or term.dtype != torch.bool:
        raise ValueError(f"{name}: {schema.TERMINATED!r} must be bool [N, 1], got {term.dtype} {tuple(term.shape)}")
    for key in extra_keys:
        v = td.get(key)
        if v.shape != (n,) or v.dtype != torch.int64:
            raise ValueError(f"{name}: {key!r} must be int64 [N], got {v.dtype} {tuple(v.shape)}")


def compact_transitions(td: TensorDictBase, *, group_key: str | None = None,
                        extra_keys: tuple[str, ...] = ()) -> TensorDict:
    """The keys the losses read, as a new tensordict sharing storage with ``td``.

    ``("next","done")`` is set to ``("next","terminated")``: for one-step TD targets torchrl
    bootstraps unless *terminated*; a truncated recording still bootstraps (TED convention).
    """
    n = td.batch_size[0]
    out = TensorDict({
        schema.OBSERVATION: td.get(schema.OBSERVATION),
        schema.ACTION: td.get(schema.ACTION),
        schema.NEXT: TensorDict({
            schema.OBSERVATION: td.get(schema.NEXT_OBSERVATION),
            schema.REWARD_LEAF: td.get(schema.REWARD).to(torch.float32),
            schema.TERMINATED_LEAF: td.get(schema.TERMINATED),
            schema.DONE_LEAF: td.get(schema.TERMINATED),
        }, [n]),
    }, [n])
    if group_key is not None:
        group = td.get(group_key)
        out.set(group_key, group)
        out.set((schema.NEXT, group_key), group)
    for key in extra_keys:
        if key not in out.keys():
            out.set(key, td.get(key))
    return out

