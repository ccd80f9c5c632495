"""Discrete conservative Q-learning via torchrl's ``DiscreteCQLLoss``."""

from __future__ import annotations

from torchrl.modules import QValueActor
from torchrl.objectives import DiscreteCQLLoss, ValueEstimators


def make_cql_loss(actor: QValueActor, *, gamma: float = 0.99,
                  loss_function: str = "smooth_l1") -> DiscreteCQLLoss:
    """torchrl ``DiscreteCQLLoss`` (Kumar et al. 2020, CQL(H) for discrete actions).

    Its output holds ``loss_qvalue`` (half the TD loss against the target network) and
    ``loss_cql`` = ``E[logsumexp_a Q(s, a) - Q(s, a_logged)]``; the training loop minimises
    ``loss_qvalue + cql_alpha * loss_cql`` (torchrl's offline example uses alpha = 1).

    Examples:
        >>> out = make_cql_loss(actor)(batch)                            # doctest: +SKIP
        >>> (out["loss_qvalue"] + out["loss_cql"]).backward()            # doctest: +SKIP
    """
    loss = DiscreteCQLLoss(actor, loss_function=loss_function, delay_value=True,
                           action_space="categorical")
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss
