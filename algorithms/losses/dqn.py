"""DQN loss for offline DQN and batch-DQN: torchrl's ``DQNLoss`` configured as in the paper.

:class:`DirectDQNLoss` is torchrl's ``DQNLoss`` (same constructor, parameters, target
parameters, value estimator, ``HardUpdate`` and accepted keys) whose ``forward`` calls the
Q-network directly in the common case. Why: on the paper's network (209-100-25-2, batch 256) the
network maths of one DQN step costs well under a millisecond on one core, and torchrl's generic
``forward`` adds about as much again per step in tensordict plumbing: a ``clone`` of the input,
three functional parameter swaps (``to_module``) of the online and target parameters into the
``QValueActor``, the ``QValueActor``/``QValueModule`` pair on ``s`` and ``s'``, ``step_mdp`` and
the TD(0) estimator through tensordicts. The direct path computes the very same numbers
(bit-identical loss, gradients and ``td_error``; ``tests/algorithms/test_alg_losses.py``) from
the same tensors:

- the online network is the actor's own module (``convert_to_functional`` keeps its
  ``Parameter`` objects), so it is called as it is;
- the target network is a copy of the actor whose tensors *are* the loss module's
  ``target_value_network_params`` (aliased once; ``HardUpdate`` and ``load_state_dict`` write
  those tensors in place, and both re-alias defensively), so no swap is needed;
- the TD(0) target is ``r + gamma * (1 - terminated) * max_a' Q_target(s', a')`` (double DQN:
  ``Q_target(s', argmax_a' Q(s', a'))``), the same expression and operation order as torchrl's
  ``td0_return_estimate``.

Anything the direct path does not cover falls back to ``DQNLoss.forward`` unchanged: another
value estimator or action space, ``reduction != "mean"``, a tensordict carrying priority weights,
``steps_to_next_obs`` or a loss mask.
"""

from __future__ import annotations

import copy
import warnings

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import dispatch
from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, ValueEstimators
from torchrl.objectives.utils import distance_loss
from torchrl.objectives.value import TD0Estimator


class DirectDQNLoss(DQNLoss):
    """torchrl ``DQNLoss`` whose ``forward`` calls the online and target networks directly.

    Constructor, keys (``DQNLoss._AcceptedKeys``: ``action``, ``reward``, ``done``,
    ``terminated``, ``priority`` = ``"td_error"``, ...), outputs (``"loss"``) and side effects
    (``td_error`` written into the input) are those of ``DQNLoss``; only the call path differs
    (see the module docstring). Build it with :func:`make_dqn_loss`.

    Examples:
        >>> loss = make_dqn_loss(actor, gamma=0.99)                     # doctest: +SKIP
        >>> loss(batch)["loss"].backward()                               # doctest: +SKIP
    """

    def __init__(self, value_network: QValueActor, **kwargs) -> None:
        super().__init__(value_network, **kwargs)
        # kept outside the module tree (not a submodule): its tensors are the target params
        self.__dict__["_target_actor"] = None
        self._alias_target()

    # ---- the target network, aliased to target_value_network_params ---------------------------
    def _alias_target(self) -> None:
        if not self.delay_value:
            return
        target = self.__dict__["_target_actor"]
        if target is None:
            target = copy.deepcopy(self.value_network)
            for p in target.parameters():
                p.requires_grad_(False)
            self.__dict__["_target_actor"] = target
        # permanent swap (not a context manager): the copy now holds the very same tensors.
        # torchrl warns on any read of the target params before an updater is attached; this
        # read is the alias made at construction, before the trainer can attach one.
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="No target network updater", category=UserWarning)
            target_params = self.target_value_network_params
        target_params.to_module(target, preserve_module_state=False)

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        out = super().load_state_dict(state_dict, strict=strict, assign=assign)
        self._alias_target()
        return out

    def _apply(self, fn, *args, **kwargs):
        out = super()._apply(fn, *args, **kwargs)
        if self.__dict__.get("_target_actor") is not None:
            self._alias_target()
        return out

    # ---- when the direct path applies ----------------------------------------------------------
    def _forward_value_estimator_keys(self, **kwargs) -> None:
        super()._forward_value_estimator_keys(**kwargs)
        self.__dict__["_direct_setup"] = None         # keys or estimator changed: check again

    def _direct_setup_keys(self):
        """``None`` if this loss's setup needs ``DQNLoss.forward``, else the input keys whose
        presence in a minibatch does (priority weights, multi-step gaps, loss masks)."""
        actor = self.value_network
        est = self._value_estimator
        if not (self.delay_value and self.action_space == "categorical" and self.reduction == "mean"
                and isinstance(actor, QValueActor) and len(actor) == 2
                and getattr(actor[1], "action_space", None) == "categorical"
                and type(est) is TD0Estimator and not est.average_rewards):
            return None
        special = [est.tensor_keys.steps_to_next_obs, *self._loss_mask_keys()]
        if self.use_prioritized_weights in (True, "auto"):
            special.append(self.tensor_keys.priority_weight)
        return tuple(special)

    def _direct_path(self, tensordict: TensorDictBase) -> bool:
        setup = self.__dict__.get("_direct_setup")
        if setup is None or setup[0] is not self._value_estimator or setup[1] != self.reduction:
            setup = (self._value_estimator, self.reduction, self._direct_setup_keys())
            self.__dict__["_direct_setup"] = setup
        special = setup[2]
        if special is None:
            return False
        keys = tensordict.keys(True)
        return not any(key in keys for key in special)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """The DQN loss of a minibatch (the same numbers as ``DQNLoss.forward``).

        ``@dispatch`` (as on ``DQNLoss.forward``) also accepts the input as keyword tensors,
        ``loss(observation=..., action=..., next_observation=..., next_reward=...,
        next_done=..., next_terminated=...)``, and then returns the loss tensor.

        Writes ``td_error`` (the per-sample squared TD error, ``[B, 1]``) into ``tensordict``,
        as ``DQNLoss`` does; nothing else of the input is modified.
        """
        if not self._direct_path(tensordict):
            return super().forward(tensordict)
        keys = self.tensor_keys
        online = self.value_network[0]
        target = self.__dict__["_target_actor"][0]
        in_keys = online.in_keys
        action = tensordict.get(keys.action)
        q = online.module(*(tensordict.get(k) for k in in_keys))
        pred = torch.gather(q, -1, action.unsqueeze(-1) if action.ndim != q.ndim else action).squeeze(-1)
        with torch.no_grad():
            next_in = [tensordict.get(_next(k)) for k in in_keys]
            q_next = target.module(*next_in)
            if self.double_dqn:
                next_action = online.module(*next_in).argmax(-1, keepdim=True)
                next_value = torch.gather(q_next, -1, next_action)
            else:                                      # = gather at the argmax, in one kernel
                next_value = q_next.max(-1, keepdim=True).values
            reward = tensordict.get(("next", keys.reward))
            done = tensordict.get(("next", keys.done), None)
            terminated = tensordict.get(("next", keys.terminated), done)
            # td0_return_estimate, same operation order
            value_target = reward + self._value_estimator.gamma * (~terminated).int() * next_value
            value_target = value_target.squeeze(-1)
            priority = (pred - value_target).pow(2).unsqueeze(-1)
        tensordict.set(keys.priority, priority, inplace=True)
        # the fused mean-reduced loss: the same value and gradient as distance_loss(...).mean()
        fused = _MEAN_LOSSES.get(self.loss_function)
        if fused is not None:
            loss = fused(pred, value_target)
        else:
            loss = distance_loss(pred, value_target, self.loss_function).mean()
        return TensorDict(loss=loss)


_MEAN_LOSSES = {"smooth_l1": torch.nn.functional.smooth_l1_loss, "l2": torch.nn.functional.mse_loss,
                "l1": torch.nn.functional.l1_loss}


class PeriodicHardUpdate(HardUpdate):
    """torchrl ``HardUpdate`` (copy the online parameters into the target ones every
    ``value_network_update_interval`` calls of :meth:`step`) that returns at once on the calls
    where no copy is due: ``HardUpdate.step`` walks and checks every parameter pair on every
    call (about a tenth of a DQN step on the paper's network). Same counter, same copies.

    Examples:
        >>> updater = PeriodicHardUpdate(loss, value_network_update_interval=1000)  # doctest: +SKIP
        >>> updater.step()                                                          # doctest: +SKIP
    """

    def step(self) -> None:
        if not self._copy_due:
            self.counter += 1
            return
        super().step()


def _next(key):
    return ("next", *key) if isinstance(key, tuple) else ("next", key)


def make_dqn_loss(actor: QValueActor, *, gamma: float = 0.99, loss_function: str = "smooth_l1",
                  double_dqn: bool = False) -> DirectDQNLoss:
    """torchrl ``DQNLoss`` (as :class:`DirectDQNLoss`) with a separate target network and TD(0).

    The target is ``r + gamma * (1 - terminated) * max_a' Q_target(s', a')`` (or, with
    ``double_dqn``, ``Q_target(s', argmax_a' Q(s', a'))``). Refresh the target with
    ``torchrl.objectives.HardUpdate(loss, value_network_update_interval=N)``.

    Note: like every torchrl value loss, ``forward`` writes the per-sample squared TD error
    under ``"td_error"`` into the tensordict it is given (for prioritized replay); no other
    entry is modified.

    Args:
        actor: the Q-value actor (``algorithms.networks.make_qvalue_actor``).
        gamma: discount factor.
        loss_function: ``"smooth_l1"`` (paper), ``"l2"`` or ``"l1"``.
        double_dqn: double DQN target.

    Examples:
        >>> loss = make_dqn_loss(actor)                                  # doctest: +SKIP
        >>> loss(batch)["loss"].backward()                               # doctest: +SKIP
    """
    loss = DirectDQNLoss(actor, loss_function=loss_function, delay_value=True, double_dqn=double_dqn,
                         action_space="categorical")
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss
