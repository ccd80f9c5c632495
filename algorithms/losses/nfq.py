"""Neural fitted Q iteration (Riedmiller 2005), as a torchrl ``LossModule``.

NFQ alternates two steps, for k = 0 .. K-1:

1. **targets**: ``y_i = r_i + gamma * (1 - terminated_i) * max_a' Q_k(s'_i, a')`` for *every*
   tuple of the training set, with ``Q_k`` frozen (:meth:`NFQLoss.compute_targets`);
2. **fit**: ``Q_{k+1} = argmin sum_i loss(Q(s_i, a_i), y_i)``, trained for E epochs
   (:meth:`NFQLoss.forward` is that regression loss on a minibatch or a chunk of the full batch).

The frozen ``Q_k`` is the loss module's target parameters; :meth:`NFQLoss.freeze` copies the
current network into them at the start of an iteration. This is *not* d3rlpy's "NFQ" (a DQN
whose target is synchronised every step): here the targets do not move while Q_{k+1} is fitted.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule
from torchrl.objectives.utils import distance_loss

from algorithms.networks import GroupedQNetwork
from dyad.mdp import schema

#: key of the precomputed regression target y_i in a minibatch
NFQ_TARGET = "nfq_target"


class NFQLoss(LossModule):
    """Regression of Q(s, a) on NFQ's frozen targets.

    Args:
        value_network: the Q-network (``GroupedQNetwork``: ``(observation, group) -> [B, A]``).

    Keyword Args:
        gamma: discount factor.
        loss_function: ``"smooth_l1"``, ``"l2"`` or ``"l1"``.
        group_key: the id key an asymmetric network routes on, or ``None``.

    Examples:
        >>> loss = NFQLoss(qnet, gamma=0.99)                            # doctest: +SKIP
        >>> loss.freeze()                                                # doctest: +SKIP
        >>> y = loss.compute_targets(train)                              # doctest: +SKIP
        >>> batch.set(NFQ_TARGET, y[idx]); loss(batch)["loss"].backward()   # doctest: +SKIP
    """

    out_keys = ["loss"]
    value_network: torch.nn.Module
    value_network_params: torch.nn.Module
    target_value_network_params: torch.nn.Module
    default_value_estimator = None

    def __init__(self, value_network: GroupedQNetwork, *, gamma: float = 0.99,
                 loss_function: str = "smooth_l1", group_key: str | None = None) -> None:
        super().__init__()
        self.convert_to_functional(value_network, "value_network", create_target_params=True)
        self.gamma = float(gamma)
        self.loss_function = loss_function
        self.group_key = group_key

    def _q(self, td: TensorDictBase, obs_key) -> torch.Tensor:
        group = None if self.group_key is None else td.get(self.group_key)
        return self.value_network(td.get(obs_key), group)

    def _forward_value_estimator_keys(self, **kwargs) -> None:  # no value estimator: targets are explicit
        pass

    @torch.no_grad()
    def freeze(self) -> None:
        """Q_k := the current network (copy online parameters into the frozen target)."""
        for (_, src), (_, dst) in zip(self.value_network_params.items(True, True),
                                      self.target_value_network_params.items(True, True)):
            dst.data.copy_(src.data)

    @torch.no_grad()
    def compute_targets(self, data: TensorDictBase, chunk_size: int = 65_536) -> torch.Tensor:
        """``r + gamma * (1 - terminated) * max_a' Q_k(s', a')`` for all rows of ``data`` [N].

        Uses the frozen parameters only; ``data`` is not modified.
        """
        out = []
        with self.target_value_network_params.to_module(self.value_network):
            for start in range(0, data.batch_size[0], chunk_size):
                chunk = data[start:start + chunk_size]
                max_next = self._q(chunk, schema.NEXT_OBSERVATION).max(-1).values
                reward = chunk.get(schema.REWARD).squeeze(-1)
                not_term = (~chunk.get(schema.TERMINATED)).squeeze(-1).to(reward.dtype)
                out.append(reward + self.gamma * not_term * max_next)
        return torch.cat(out)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Mean regression loss of ``Q(s, a_logged)`` on ``tensordict[NFQ_TARGET]``."""
        # the online parameters are the module's own Parameter objects (convert_to_functional
        # keeps them), so the module is called directly: no per-step parameter swap
        q = self._q(tensordict, schema.OBSERVATION)
        pred = q.gather(-1, tensordict.get(schema.ACTION).unsqueeze(-1)).squeeze(-1)
        target = tensordict.get(NFQ_TARGET).detach()
        fused = _MEAN_LOSSES.get(self.loss_function)       # = distance_loss(...).mean(), one op
        if fused is not None:
            loss = fused(pred, target)
        else:
            loss = distance_loss(pred, target, self.loss_function).mean()
        return TensorDict({"loss": loss}, batch_size=[])


_MEAN_LOSSES = {"smooth_l1": torch.nn.functional.smooth_l1_loss, "l2": torch.nn.functional.mse_loss,
                "l1": torch.nn.functional.l1_loss}
