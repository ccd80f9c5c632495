"""DRQN: TD learning of a recurrent Q-network on sequences, with burn-in (R2D2-style).

A minibatch is ``[S, L]``: S slices of ``L = burn_in + seq_len`` consecutive tuples of one
episode (torchrl ``SliceSampler`` on ``episode``). The online network runs from a zero state;
the first ``burn_in`` steps only produce the recurrent state (no gradient, no loss), and the TD
loss is taken on the remaining ``seq_len`` steps. The target network runs over the same slice
with the next observations appended, so ``Q_target(s_{t+1})`` sees the same history.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule
from torchrl.objectives.utils import distance_loss

from algorithms.networks import GroupedQNetwork
from dyad.mdp import schema


class RecurrentTDLoss(LossModule):
    """TD(0) loss of a recurrent :class:`~algorithms.networks.GroupedQNetwork` on slices.

    Args:
        qnet: recurrent Q-network (``recurrent=True``).

    Keyword Args:
        gamma: discount factor.
        burn_in: warm-up steps at the start of every slice.
        loss_function: ``"smooth_l1"``, ``"l2"`` or ``"l1"``.
        double_dqn: pick argmax_a' with the online network.
        group_key: id key routed on by an asymmetric policy, or ``None``.

    The input is a ``[S, L]`` tensordict in the tuple schema; it is not modified.

    Examples:
        >>> loss = RecurrentTDLoss(qnet, burn_in=8)                      # doctest: +SKIP
        >>> loss(slices.reshape(num_slices, 40))["loss"].backward()      # doctest: +SKIP
    """

    out_keys = ["loss"]
    value_network: torch.nn.Module
    value_network_params: torch.nn.Module
    target_value_network_params: torch.nn.Module
    default_value_estimator = None

    def __init__(self, qnet: GroupedQNetwork, *, gamma: float = 0.99, burn_in: int = 0,
                 loss_function: str = "smooth_l1", double_dqn: bool = False,
                 group_key: str | None = None) -> None:
        super().__init__()
        if not qnet.recurrent:
            raise ValueError("RecurrentTDLoss needs a recurrent Q-network")
        self.convert_to_functional(qnet, "value_network", create_target_params=True)
        self.gamma = float(gamma)
        self.burn_in = int(burn_in)
        self.loss_function = loss_function
        self.double_dqn = double_dqn
        self.group_key = group_key

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        if tensordict.batch_dims != 2:
            raise ValueError(f"RecurrentTDLoss expects [slices, time] batches, got {tuple(tensordict.batch_size)}")
        obs = tensordict.get(schema.OBSERVATION)
        nobs = tensordict.get(schema.NEXT_OBSERVATION)
        group = None if self.group_key is None else tensordict.get(self.group_key)[:, 0]
        b = self.burn_in
        # sequence fed to every pass: s_0 .. s_{L-1}, s'_{L-1}; output t+1 is Q(s_{t+1} | history)
        seq = torch.cat([obs, nobs[:, -1:]], dim=1)
        with self.value_network_params.to_module(self.value_network):
            hidden = None
            if b:
                with torch.no_grad():
                    _, hidden = self.value_network(seq[:, :b], group)
                hidden = hidden.detach() if isinstance(hidden, torch.Tensor) else tuple(h.detach() for h in hidden)
            q_online, _ = self.value_network(seq[:, b:], group, hidden)
        with torch.no_grad():
            with self.target_value_network_params.to_module(self.value_network):
                q_target, _ = self.value_network(seq, group)
            q_target_next = q_target[:, b + 1:]
            if self.double_dqn:
                next_action = q_online[:, 1:].detach().argmax(-1, keepdim=True)
                max_next = q_target_next.gather(-1, next_action).squeeze(-1)
            else:
                max_next = q_target_next.max(-1).values
            reward = tensordict.get(schema.REWARD)[:, b:].squeeze(-1)
            not_term = (~tensordict.get(schema.TERMINATED)[:, b:]).squeeze(-1).to(reward.dtype)
            target = reward + self.gamma * not_term * max_next
        action = tensordict.get(schema.ACTION)[:, b:]
        pred = q_online[:, :-1].gather(-1, action.unsqueeze(-1)).squeeze(-1)
        loss = distance_loss(pred, target, self.loss_function).mean()
        return TensorDict({"loss": loss, "chosen_action_value": pred.detach().mean()}, batch_size=[])
