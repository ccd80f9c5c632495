"""Discrete conservative Q-learning via torchrl's ``DiscreteCQLLoss``.

torchrl 0.15's ``DiscreteCQLLoss.value_loss`` asks its TD(0) estimator for the target with
``value_estimate(td, params=target_params)``, but ``TD0Estimator.value_estimate`` takes the
target parameters as ``target_params=`` and silently swallows ``params`` in ``**kwargs``: the
bootstrap then comes from the *online* network, so ``target_update_interval`` has no effect and
the TD target moves with every step (measured: with ``cql_alpha = 0`` it did not reach Q* of the
5-state chain in 100 epochs where ``DQNLoss`` with the same settings was within 0.002).
:class:`TargetDiscreteCQLLoss` is ``DiscreteCQLLoss`` with that one call corrected; everything
else (keys, outputs, ``cql_loss``, ``td_error``/``pred_val`` written into the input) is torchrl's.
"""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.nn import dispatch
from torchrl.modules import QValueActor
from torchrl.objectives import DiscreteCQLLoss, ValueEstimators
from torchrl.objectives.utils import _select_action_value, distance_loss


class TargetDiscreteCQLLoss(DiscreteCQLLoss):
    """torchrl ``DiscreteCQLLoss`` whose TD target really uses the target network.

    Same constructor, keys and outputs as ``DiscreteCQLLoss``; only ``value_loss`` differs: the
    TD(0) estimator gets the target parameters as ``target_params`` (see the module docstring).

    Examples:
        >>> loss = make_cql_loss(actor, gamma=0.99)                      # doctest: +SKIP
        >>> out = loss(batch)                                            # doctest: +SKIP
        >>> (out["loss_qvalue"] + out["loss_cql"]).backward()            # doctest: +SKIP
    """

    @dispatch
    def value_loss(self, tensordict: TensorDictBase):
        td_copy = tensordict.clone(False)
        with self.value_network_params.to_module(self.value_network, preserve_module_state=False):
            self.value_network(td_copy)
        action = tensordict.get(self.tensor_keys.action)
        pred_val = td_copy.get(self.tensor_keys.action_value)
        pred_val_index = _select_action_value(self.action_space, action, pred_val)
        target_value = self.value_estimator.value_estimate(
            td_copy, target_params=self._cached_detached_target_value_params).squeeze(-1)
        td_error = (pred_val_index - target_value).pow(2).unsqueeze(-1)
        tensordict.set(self.tensor_keys.priority, td_error, inplace=True)
        tensordict.set(self.tensor_keys.pred_val, pred_val, inplace=True)
        loss = 0.5 * distance_loss(pred_val_index, target_value, self.loss_function)
        loss = self._reduce_loss(loss, tensordict=tensordict,
                                 weights=self._maybe_get_priority_weight(tensordict))
        metadata = {"td_error": td_error.mean(0).detach(), "pred_value": pred_val.mean().detach(),
                    "target_value": target_value.mean().detach()}
        return loss, metadata


def make_cql_loss(actor: QValueActor, *, gamma: float = 0.99,
                  loss_function: str = "smooth_l1") -> TargetDiscreteCQLLoss:
    """torchrl ``DiscreteCQLLoss`` (Kumar et al. 2020, CQL(H) for discrete actions), with the
    target-network fix of :class:`TargetDiscreteCQLLoss`.

    Its output holds ``loss_qvalue`` (half the TD loss against the target network) and
    ``loss_cql`` = ``E[logsumexp_a Q(s, a) - Q(s, a_logged)]``; the training loop minimises
    ``loss_qvalue + cql_alpha * loss_cql`` (torchrl's offline example uses alpha = 1).

    Examples:
        >>> out = make_cql_loss(actor)(batch)                            # doctest: +SKIP
        >>> (out["loss_qvalue"] + out["loss_cql"]).backward()            # doctest: +SKIP
    """
    loss = TargetDiscreteCQLLoss(actor, loss_function=loss_function, delay_value=True,
                                 action_space="categorical")
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss
