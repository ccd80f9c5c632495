"""batch-DQN's policy-filtered replay buffer (Hussain et al., section "Batch-DQN").

Each step a minibatch is drawn from the batch data and offered to a small replay buffer
(capacity much smaller than the data). The current epsilon-greedy policy acts on every offered
state: with probability epsilon it takes the *logged* action, otherwise the greedy action
``argmax_a Q(s, a)``. A tuple is admitted only if that action equals the logged one, i.e. with
probability ``epsilon + (1 - epsilon) * [greedy(s) == a_logged]``. As epsilon decays the buffer
converges to tuples the greedy policy would itself have produced. The update minibatch is then
sampled uniformly from the buffer.

The buffer is a preallocated tensordict ring (allocated on the first push, shaped like the
tuples) with index sampling: at batch 256 torchrl's ``ReplayBuffer.extend``/``sample`` machinery
cost ~30 ms per step against ~4 ms for plain indexing, which is the whole of the update. Pushes
and samples work on the ring's leaf tensors directly (one ``index_select`` per key, written into
the ring's slots or into a caller's preallocated minibatch), not through tensordict indexing,
which costs more than the copies themselves at this size.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase

from dyad.mdp import schema


def linear_epsilon(step: int, *, start: float, end: float, decay_steps: int) -> float:
    """Linear decay from ``start`` to ``end`` over ``decay_steps`` steps, then ``end``.

    Examples:
        >>> linear_epsilon(5, start=1.0, end=0.0, decay_steps=10)
        0.5
    """
    if decay_steps <= 0:
        return end
    frac = min(max(step, 0) / decay_steps, 1.0)
    return start + (end - start) * frac


class PolicyFilteredReplay:
    """The small replay buffer of batch-DQN and its admission rule.

    Args:
        capacity: buffer capacity (tuples); the oldest are overwritten first.
        generator: torch generator for the admission draws and the buffer's sampling (its state
            is part of :meth:`state_dict`, so a resumed run draws the same numbers).

    Examples:
        >>> rb = PolicyFilteredReplay(1000, generator=torch.Generator().manual_seed(0))
        >>> stats = rb.offer(candidates, greedy_action, epsilon=0.5)     # doctest: +SKIP
        >>> batch = rb.sample(256)                                       # doctest: +SKIP
    """

    def __init__(self, capacity: int, *, generator: torch.Generator) -> None:
        if capacity <= 0:
            raise ValueError(f"PolicyFilteredReplay: capacity must be > 0, got {capacity}")
        self.capacity = int(capacity)
        self.generator = generator
        self.storage: TensorDictBase | None = None     # [capacity], allocated on the first push
        self.cursor = 0                                # next slot to write
        self.size = 0
        self.offered = 0
        self.admitted = 0
        self._leaves: list[tuple[Any, torch.Tensor]] = []   # (key, ring tensor) of storage

    def __len__(self) -> int:
        return self.size

    def stored(self) -> TensorDictBase:
        """The tuples in the buffer, in slot order (a view)."""
        if self.storage is None:
            raise RuntimeError("PolicyFilteredReplay: the buffer is empty")
        return self.storage[:self.size]

    def _allocate(self, like: TensorDictBase) -> None:
        self.storage = like[:1].expand(self.capacity).clone()
        self._leaves = [(key, self.storage.get(key)) for key in self.storage.keys(True, True)]

    def _write_rows(self, data: TensorDictBase, rows: torch.Tensor) -> None:
        """Copy ``data[rows]`` into the ring, key by key, straight into the slots."""
        k = rows.numel()
        if k > self.capacity:                          # only the newest capacity tuples survive
            self.cursor = (self.cursor + k - self.capacity) % self.capacity
            rows, k = rows[k - self.capacity:], self.capacity
        if self.storage is None:
            self._allocate(data[rows[:1]])
        end = self.cursor + k
        first = min(k, self.capacity - self.cursor)
        for key, ring in self._leaves:
            src = data.get(key)
            torch.index_select(src, 0, rows[:first], out=ring[self.cursor:self.cursor + first])
            if first < k:                              # wrap around
                torch.index_select(src, 0, rows[first:], out=ring[:k - first])
        self.cursor = end % self.capacity
        self.size = min(self.size + k, self.capacity)

    @torch.no_grad()
    def admit_mask(self, logged_action: torch.Tensor, greedy_action: torch.Tensor,
                   epsilon: float) -> torch.Tensor:
        """Which offered tuples the epsilon-greedy policy agrees with (bool [B])."""
        take_logged = torch.rand(logged_action.shape, generator=self.generator) < epsilon
        return take_logged | (greedy_action == logged_action)

    @torch.no_grad()
    def offer(self, candidates: TensorDictBase, greedy_action: torch.Tensor,
              epsilon: float) -> dict[str, float]:
        """Push the agreeing ``candidates`` into the buffer.

        Args:
            candidates: tuples drawn from the batch data [B].
            greedy_action: ``argmax_a Q(s, a)`` of the current network on them [B].
            epsilon: probability of taking the logged action.

        Returns:
            ``agreement`` (fraction admitted), ``greedy_agreement`` (fraction whose greedy
            action equals the logged one), ``buffer_size``.
        """
        logged = candidates.get(schema.ACTION)
        mask = self.admit_mask(logged, greedy_action, epsilon)
        return self._push(candidates, torch.nonzero(mask).reshape(-1), logged, greedy_action, mask)

    @torch.no_grad()
    def offer_indices(self, data: TensorDictBase, idx: torch.Tensor, greedy_action: torch.Tensor,
                      epsilon: float) -> dict[str, float]:
        """:meth:`offer` for the rows ``idx`` of ``data``, gathering only the admitted ones
        (the same draws and result as ``offer(data[idx], ...)``, cheaper)."""
        logged = data.get(schema.ACTION)[idx]
        mask = self.admit_mask(logged, greedy_action, epsilon)
        return self._push(data, idx[mask], logged, greedy_action, mask)

    def _push(self, data, rows, logged, greedy_action, mask) -> dict[str, float]:
        n_admit = rows.numel()
        if n_admit:
            self._write_rows(data, rows)
        self.offered += logged.numel()
        self.admitted += n_admit
        return {
            "agreement": n_admit / max(logged.numel(), 1),
            "greedy_agreement": float((greedy_action == logged).sum()) / max(logged.numel(), 1),
            "buffer_size": float(self.size),
        }

    def sample(self, batch_size: int, *, out: TensorDictBase | None = None) -> TensorDictBase:
        """A minibatch drawn uniformly (with replacement) from the buffer.

        Args:
            batch_size: tuples to draw.
            out: a preallocated ``[batch_size]`` tensordict with the buffer's keys (e.g. from
                :meth:`empty_batch`) to write the minibatch into; ``None`` = a new one.
        """
        if self.size == 0:
            raise RuntimeError("PolicyFilteredReplay: cannot sample from an empty buffer")
        idx = torch.randint(self.size, (batch_size,), generator=self.generator)
        if out is None:
            return self.storage[idx]
        for key, ring in self._leaves:
            torch.index_select(ring, 0, idx, out=out.get(key))
        return out

    def empty_batch(self, batch_size: int) -> TensorDictBase:
        """A ``[batch_size]`` tensordict shaped like the stored tuples, for ``sample(out=...)``."""
        if self.storage is None:
            raise RuntimeError("PolicyFilteredReplay: the buffer is empty")
        return self.storage[:1].expand(batch_size).clone()

    def state_dict(self) -> dict[str, Any]:
        return {"storage": self.stored().clone() if self.size else None, "cursor": self.cursor,
                "size": self.size, "offered": self.offered, "admitted": self.admitted,
                "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.storage, self.cursor, self.size, self._leaves = None, 0, 0, []
        if state["storage"] is not None:
            stored = state["storage"]
            self._allocate(stored)
            self.storage[:stored.batch_size[0]] = stored
            self.size = int(state["size"])
        self.cursor = int(state["cursor"])
        self.offered = int(state["offered"])
        self.admitted = int(state["admitted"])
        self.generator.set_state(state["generator"])
