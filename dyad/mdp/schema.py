"""The one tuple schema. Every key the platform reads or writes is named here and only here.

The layout follows torchrl's offline ("TED") convention: root keys describe step ``t``, the
``"next"`` sub-tensordict describes ``t + 1``, and reward/done/terminated/truncated live under
``"next"`` with a trailing dimension of 1. For agent A at frame t:

============================  =========  ======================================================
key                           dtype      meaning
============================  =========  ======================================================
``observation``               float32    partner's state features at t, shape [F] (F=209 default)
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

OBSERVATION = "observation"
ACTION = "action"
NEXT = "next"
NEXT_OBSERVATION = (NEXT, OBSERVATION)
REWARD = (NEXT, "reward")
DONE = (NEXT, "done")
TERMINATED = (NEXT, "terminated")
TRUNCATED = (NEXT, "truncated")

AGENT = "agent"
SPEAKER = "speaker"
ROLE = "role"
DIALOG = "dialog"
SESSION = "session"
EPISODE = "episode"
FRAME = "frame"
TIME = "time"

ID_KEYS = (AGENT, SPEAKER, ROLE, DIALOG, SESSION, EPISODE, FRAME)

#: Optional (off by default): the agent's own recent actions, appended to the state when
#: ``mdp.own_action_state=true``. Kept under its own key so the paper-faithful observation
#: is never silently changed.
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
