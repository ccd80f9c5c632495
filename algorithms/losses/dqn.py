"""DQN loss for offline DQN and batch-DQN: torchrl's ``DQNLoss`` configured as in the paper."""

from __future__ import annotations

from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss, ValueEstimators


def make_dqn_loss(actor: QValueActor, *, gamma: float = 0.99, loss_function: str = "smooth_l1",
                  double_dqn: bool = False) -> DQNLoss:
    """torchrl ``DQNLoss`` with a separate target network and a TD(0) target.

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
    loss = DQNLoss(actor, loss_function=loss_function, delay_value=True, double_dqn=double_dqn,
                   action_space="categorical")
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss
