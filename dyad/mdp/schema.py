"""The one tuple schema. Every key the platform reads or writes is named here and only here.

The layout follows torchrl's offline ("TED") convention: root keys describe step ``t``, the
``"next"`` sub-tensordict describes ``t + 1``, and reward/done/terminated/truncated live under
``"next"`` with a trailing dimension of 1. For agent A at frame t:

============================  =========  ======================================================
key                           dtype      meaning
============================  =========  ======================================================
``observation``               float32    partner's state features at t, shape [F] (F=209 default;
                                         + A + 1 own-action columns with mdp.own_action_state)
``action``                    int64      agent's backchannel label at t, shape [] (categorical)
``("next","observation")``    float32    partner's state features at t + 1
``("next","reward")``         float32    partner's engagement (pace) at t + 1, shape [1]
``("next","done")``           bool       terminated | truncated, shape [1]
``("next","terminated")``     bool       always False: a conversation has no terminal state
``("next","truncated")``      bool       True on the last transition of a recording
``agent``                     int64      0 or 1: which speaker of the dialog acts
``speaker``                   int64      index into the dataset's speaker table
``role``                      int64      index into the dataset's role table (F/M in IEMOCAP)
``dialog``                    int64      index into the dataset's dialog table
``session``                   int64      index into the dataset's session table
``episode``                   int64      one id per (dialog, agent) trajectory
``frame``                     int64      frame index t within the dialog
``time``                      float32    frame end time in seconds, (t + 1) * hop
============================  =========  ======================================================

Evaluators write their outputs under the ``"eval"`` sub-tensordict (see ``EVAL_*``).
"""

from __future__ import annotations

from typing import NamedTuple

OBSERVATION = "observation"
ACTION = "action"
NEXT = "next"
#: Leaf names of the ``"next"`` entries (also the leaves of torchrl's grouped env keys).
REWARD_LEAF = "reward"
DONE_LEAF = "done"
TERMINATED_LEAF = "terminated"
TRUNCATED_LEAF = "truncated"
NEXT_OBSERVATION = (NEXT, OBSERVATION)
REWARD = (NEXT, REWARD_LEAF)
DONE = (NEXT, DONE_LEAF)
TERMINATED = (NEXT, TERMINATED_LEAF)
TRUNCATED = (NEXT, TRUNCATED_LEAF)

AGENT = "agent"
SPEAKER = "speaker"
ROLE = "role"
DIALOG = "dialog"
SESSION = "session"
EPISODE = "episode"
FRAME = "frame"
TIME = "time"

ID_KEYS = (AGENT, SPEAKER, ROLE, DIALOG, SESSION, EPISODE, FRAME)

#: The one definition of the per-agent groupings: each learning view (``mdp.view``) and the id
#: column whose values are its groups. The MDP's views select rows by this column and an
#: asymmetric policy (``policy.kind=asymmetric``) routes each row to the network of the id in
#: this column (``policy.group_key``), so "role" and "speaker" mean the same groups to both.
#: ``"pooled"`` has no group column: every row belongs to one symmetric policy.
VIEW_GROUP_KEYS: dict[str, str | None] = {"pooled": None, "role": ROLE, "speaker": SPEAKER}

#: Optional (off by default): the agent's own recent actions. With
#: ``mdp.own_action_state=true`` they are appended to ``observation`` (and to the next
#: observation), which is what learners read, exactly as the env appends them; these keys
#: hold the same columns separately, for analyses. Off, ``observation`` is the paper's state.
OWN_ACTION_STATE = "own_action_state"
NEXT_OWN_ACTION_STATE = (NEXT, OWN_ACTION_STATE)

# --- the two-agent env (dyad/Backchannel-v0) ---------------------------------------------
#: PettingZoo agent names are ``f"{ENV_AGENT_PREFIX}_{i}"``; torchrl's PettingZooWrapper
#: groups them under ``ENV_AGENT_PREFIX`` (``td["speaker", "observation"]`` is [2, F]).
ENV_AGENT_PREFIX = "speaker"
#: ``infos[agent]`` keys (numeric; torchrl reports them as ``(group, "info", key)``).
INFO_RECORDED_ACTION = "recorded_action"  # the recorded (behaviour) action at the current frame, -1 at the end
INFO_FRAME = "frame"                      # the current frame index
INFO_DIALOG = "dialog"                    # index of the dialog being played

# --- the env through torchrl's PettingZooWrapper (grouped keys) ---------------------------
#: Sub-key under which torchrl's ``PettingZooWrapper`` puts a group's numeric ``infos``.
ENV_INFO = "info"


class GroupKeys(NamedTuple):
    """The nested keys torchrl's ``PettingZooWrapper`` uses for one agent group."""

    observation: tuple[str, ...]
    action: tuple[str, ...]
    next_observation: tuple[str, ...]
    reward: tuple[str, ...]
    done: tuple[str, ...]
    terminated: tuple[str, ...]
    truncated: tuple[str, ...]
    recorded_action: tuple[str, ...]
    frame: tuple[str, ...]
    dialog: tuple[str, ...]


def group_keys(group: str = ENV_AGENT_PREFIX) -> GroupKeys:
    """The wrapper's keys of one agent group (``"speaker"``, or ``"speaker_1"`` with one
    group per agent).

    Examples:
        >>> group_keys().reward
        ('next', 'speaker', 'reward')
        >>> group_keys("speaker_1").recorded_action
        ('speaker_1', 'info', 'recorded_action')
    """
    return GroupKeys(
        observation=(group, OBSERVATION),
        action=(group, ACTION),
        next_observation=(NEXT, group, OBSERVATION),
        reward=(NEXT, group, REWARD_LEAF),
        done=(NEXT, group, DONE_LEAF),
        terminated=(NEXT, group, TERMINATED_LEAF),
        truncated=(NEXT, group, TRUNCATED_LEAF),
        recorded_action=(group, ENV_INFO, INFO_RECORDED_ACTION),
        frame=(group, ENV_INFO, INFO_FRAME),
        dialog=(group, ENV_INFO, INFO_DIALOG),
    )


#: The same keys for the default group (both agents under ``"speaker"``).
GROUP_OBSERVATION = (ENV_AGENT_PREFIX, OBSERVATION)
GROUP_ACTION = (ENV_AGENT_PREFIX, ACTION)
GROUP_NEXT_OBSERVATION = (NEXT, ENV_AGENT_PREFIX, OBSERVATION)
GROUP_REWARD = (NEXT, ENV_AGENT_PREFIX, REWARD_LEAF)
GROUP_DONE = (NEXT, ENV_AGENT_PREFIX, DONE_LEAF)
GROUP_TERMINATED = (NEXT, ENV_AGENT_PREFIX, TERMINATED_LEAF)
GROUP_TRUNCATED = (NEXT, ENV_AGENT_PREFIX, TRUNCATED_LEAF)
GROUP_RECORDED_ACTION = (ENV_AGENT_PREFIX, ENV_INFO, INFO_RECORDED_ACTION)
GROUP_FRAME = (ENV_AGENT_PREFIX, ENV_INFO, INFO_FRAME)
GROUP_DIALOG = (ENV_AGENT_PREFIX, ENV_INFO, INFO_DIALOG)

# --- evaluator outputs -------------------------------------------------------------------
EVAL = "eval"
EVAL_Q = (EVAL, "q")                      # [N, A] Q(s, .)
EVAL_Q_TAKEN = (EVAL, "q_taken")          # [N, 1] Q(s, a)
EVAL_TD_TARGET = (EVAL, "td_target")      # [N, 1] r + gamma * max_a' Q(s', a')
EVAL_BELLMAN_ERROR = (EVAL, "bellman_error")  # [N, 1] squared residual (paper eq. 2 summand)
EVAL_GREEDY_ACTION = (EVAL, "greedy_action")  # [N] argmax_a Q(s, a)
EVAL_PI_E = (EVAL, "pi_e")                # [N, A] evaluation-policy probabilities
EVAL_PI_B = (EVAL, "pi_b")                # [N, A] estimated behaviour-policy probabilities
EVAL_PI_E_TAKEN = (EVAL, "pi_e_taken")    # [N, 1] pi_e(a_t | s_t) of the logged action
EVAL_PI_B_TAKEN = (EVAL, "pi_b_taken")    # [N, 1] pi_b(a_t | s_t) of the logged action
EVAL_POLICY_ACTION = (EVAL, "policy_action")  # [N] the greedy policy's action on test states
