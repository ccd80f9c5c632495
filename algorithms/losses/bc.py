"""Behaviour cloning: the imitation baseline (the network's outputs read as action logits)."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from algorithms.networks import GroupedQNetwork
from dyad.mdp import schema


class BCLoss(LossModule):
    """Cross-entropy of the logged action under ``softmax(network(s))``.

    The trained network is used like a Q-function (``q_values`` returns the logits), so the
    greedy policy ``argmax`` is the most likely logged action in each state.

    Examples:
        >>> loss = BCLoss(qnet)                                         # doctest: +SKIP
        >>> loss(batch)["loss"].backward()                               # doctest: +SKIP
    """

    out_keys = ["loss"]
    value_network: torch.nn.Module
    value_network_params: torch.nn.Module
    default_value_estimator = None

    def __init__(self, value_network: GroupedQNetwork, *, group_key: str | None = None) -> None:
        super().__init__()
        self.convert_to_functional(value_network, "value_network", create_target_params=False)
        self.group_key = group_key

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        # the online parameters are the module's own Parameter objects: call it directly
        group = None if self.group_key is None else tensordict.get(self.group_key)
        logits = self.value_network(tensordict.get(schema.OBSERVATION), group)
        loss = torch.nn.functional.cross_entropy(logits, tensordict.get(schema.ACTION))
        return TensorDict({"loss": loss}, batch_size=[])
