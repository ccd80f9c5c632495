"""Loss modules of the batch RL algorithms (torchrl ``LossModule`` s or torchrl's own).

- :func:`make_dqn_loss`: torchrl ``DQNLoss`` (smooth L1, TD(0), optional double DQN), shared
  by offline DQN and batch-DQN, as :class:`DirectDQNLoss` (the same loss, called without
  torchrl's per-step tensordict plumbing); the target network is refreshed by torchrl's
  ``HardUpdate`` (:class:`PeriodicHardUpdate`: the same, without work on steps with no copy).
- :class:`NFQLoss`: Riedmiller's fitted Q iteration: targets over the whole training set with
  ``Q_k`` frozen, then a regression fit of ``Q_{k+1}``.
- :class:`PolicyFilteredReplay`: batch-DQN's small replay buffer admitting only tuples whose
  logged action agrees with the current epsilon-greedy action.
- :func:`make_cql_loss`: torchrl ``DiscreteCQLLoss``.
- :class:`BCLoss`: behaviour cloning.
- :class:`RecurrentTDLoss`: DRQN on slices with burn-in.
"""

from algorithms.losses.bc import BCLoss
from algorithms.losses.cql import make_cql_loss
from algorithms.losses.dqn import DirectDQNLoss, PeriodicHardUpdate, make_dqn_loss
from algorithms.losses.drqn import RecurrentTDLoss
from algorithms.losses.nfq import NFQ_TARGET, NFQLoss
from algorithms.losses.policy_filter import PolicyFilteredReplay, linear_epsilon

__all__ = ["BCLoss", "make_cql_loss", "make_dqn_loss", "DirectDQNLoss", "PeriodicHardUpdate",
           "RecurrentTDLoss", "NFQLoss", "NFQ_TARGET", "PolicyFilteredReplay", "linear_epsilon"]
