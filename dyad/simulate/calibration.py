"""Reference policies and ground-truth returns on the simulator (restore + rollout).

The simulator's response model is known, so the true value of a policy can be measured:
restore a recorded dialog at a window start, let the agent speaker follow the policy while
its partner follows the behaviour policy, and sum the discounted rewards of the rollout with
the platform's reward definition (``dyad.rewards.agent_rewards``: the partner's pace).

Reference policies: :class:`OraclePolicy` (laughs at each of the partner's laughable cues, with
natural durations), :class:`ConstantPolicy` (always / never laugh) and :data:`BEHAVIOUR`
(the recorded behaviour policy; its rollout reproduces the recording).

Examples:
    >>> from dyad.simulate.partner import InteractivePartner
    >>> p = InteractivePartner(seed=0, dialog_index=0, duration_s=60.0, audio=False)
    >>> v = policy_values(p, 0, OraclePolicy(p.cfg), [0, 800], horizon=250, reward_fn=my_rewards)  # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, Sequence

import numpy as np

from dyad.corpus.model import Dialog
from dyad.simulate.behaviour import LaughDurations
from dyad.simulate.config import SimConfig
from dyad.simulate.rng import FrameStream, Stream

__all__ = ["Policy", "OraclePolicy", "ConstantPolicy", "BEHAVIOUR", "rollout_return", "policy_values", "default_reward_fn"]

RewardFn = Callable[[Dialog], np.ndarray]


class Policy(Protocol):
    """``policy(partner, agent) -> action index`` for the frame ``partner.frame``; ``reset()`` between rollouts."""

    def __call__(self, partner: Any, agent: int) -> int: ...

    def reset(self) -> None: ...


class _Behaviour:
    """The recorded behaviour policy (action ``-1``)."""

    def __call__(self, partner: Any, agent: int) -> int:
        return -1

    def reset(self) -> None:
        pass


#: The behaviour policy of the recording.
BEHAVIOUR = _Behaviour()


class ConstantPolicy:
    """Always the same action (``ConstantPolicy(1)``: always laugh; ``ConstantPolicy(0)``: never)."""

    def __init__(self, action: int) -> None:
        self.action = int(action)

    def __call__(self, partner: Any, agent: int) -> int:
        return self.action

    def reset(self) -> None:
        pass


class OraclePolicy:
    """Laughs at each laughable cue of the partner, with a natural (behaviour-distributed) duration.

    It reads the latent cue window (``partner.cue_window``), starts a laugh at the first frame
    of the window (``engagement.cue_pre_s`` before the end of the partner's laughable turn),
    and never laughs otherwise.

    Args:
        cfg: simulator config (laugh durations).
        laugh_action: the action index of ``"laugh"``.
        seed: seed of the oracle's own duration draws (counter-based, keyed by frame).
    """

    def __init__(self, cfg: SimConfig, laugh_action: int = 1, seed: int = 0) -> None:
        self.durations = LaughDurations(cfg.laugh)
        self.hop = cfg.hop_s
        self.laugh_action = int(laugh_action)
        self.seed = int(seed)
        self.reset()

    def reset(self) -> None:
        self._end = -1
        self._cue = None

    def __call__(self, partner: Any, agent: int) -> int:
        t = partner.frame
        if t < self._end:
            return self.laugh_action
        first, last, used = partner.cue_window(1 - agent)
        if not used and first <= t <= last and self._cue != first:
            u = FrameStream(self.seed, partner.dialog_index, agent, Stream.ORACLE, 4).block(t, 1)[0, 0]
            self._end = t + max(1, int(round(self.durations.seconds(float(u)) / self.hop)))
            self._cue = first
            return self.laugh_action
        return 0


def default_reward_fn() -> RewardFn:
    """``dyad.rewards.agent_rewards`` with its default config, mutual gaze always two-sided.

    Both simulated speakers' gaze is observed, but a rollout's dialog is cut short: with
    ``gaze_sides="auto"`` a speaker who has not completed a gaze yet would make the other's
    mutual gaze one-sided in the rollout and not in the full recording. ``"two"`` gives the
    full recording's rewards on every prefix.
    """
    from dyad.rewards import RewardConfig, agent_rewards

    cfg = RewardConfig(gaze_sides="two")
    return lambda dialog: agent_rewards(dialog, cfg)


def rollout_return(
    partner: Any,
    agent: int,
    policy: Policy,
    start: int,
    horizon: int = 250,
    gamma: float = 0.99,
    reward_fn: RewardFn | None = None,
    max_lookahead: int = 800,
) -> float:
    """Ground-truth discounted return of ``policy`` for ``agent`` from frame ``start``.

    ``sum_{k < horizon} gamma**k * r[agent, start + k]`` where ``r`` is ``reward_fn`` on the
    rolled-out dialog (the recording before ``start``, the rollout after it).

    Args:
        partner: an :class:`~dyad.simulate.partner.InteractivePartner`.
        agent: the speaker the policy controls; the other follows the behaviour policy.
        policy: the policy.
        start: window start frame.
        horizon: window length in frames.
        gamma: discount.
        reward_fn: ``dialog -> (2, T)`` rewards; default :func:`default_reward_fn`.
        max_lookahead: at most this many frames are simulated past the window so that turns
            and gaze open at its end complete (their CEs may date from inside the window).
    """
    reward_fn = reward_fn or default_reward_fn()
    partner.restore(start)
    policy.reset()
    actions = [-1, -1]
    end = start + horizon
    for _ in range(horizon):
        actions[agent] = policy(partner, agent)
        partner.step(actions)
    # Turns and gaze still open at the window end can complete CEs dated inside the window
    # (an adjacency pair dates from the response onset): run on until they are complete.
    for _ in range(max_lookahead):
        if not partner.open_before(end):
            break
        actions[agent] = policy(partner, agent)
        partner.step(actions)
    r = np.asarray(reward_fn(partner.dialog_so_far()))[agent, start:end]
    return float(np.sum(r * gamma ** np.arange(len(r))))


def policy_values(
    partner: Any,
    agent: int,
    policy: Policy,
    starts: Sequence[int],
    horizon: int = 250,
    gamma: float = 0.99,
    reward_fn: RewardFn | None = None,
) -> np.ndarray:
    """:func:`rollout_return` for each window start, float64 (len(starts),)."""
    reward_fn = reward_fn or default_reward_fn()
    return np.array([rollout_return(partner, agent, policy, s, horizon, gamma, reward_fn) for s in starts])
