"""Engagement rewards: connection events, nod/shake detection, head-pose gaze proxy, pace.

The reward of agent A at frame t is the engagement of its partner B: the pace of B's
connection events over a window (default: the past 15 s). See ``docs/rewards.md``.
"""

from dyad.rewards.config import (
    ALIGNMENTS,
    CE_TYPES,
    GazeProxyConfig,
    HeadGestureConfig,
    RewardConfig,
)
from dyad.rewards.connection_events import (
    ConnectionEvent,
    as_reward_config,
    connection_events,
    observed_until,
    resolve_gaze_sides,
    summarize_connection_events,
)
from dyad.rewards.gaze import facing_partner, partner_direction
from dyad.rewards.head_gestures import DetectedGesture, detect_gestures, detect_head_gestures, speaker_gesture_times, speaker_gestures
from dyad.rewards.pace import (
    agent_rewards,
    counted_events,
    mtbce,
    mtbce_from_events,
    pace,
    pace_components,
    pace_from_events,
    window_frames,
)

__all__ = [
    "ALIGNMENTS",
    "CE_TYPES",
    "ConnectionEvent",
    "DetectedGesture",
    "GazeProxyConfig",
    "HeadGestureConfig",
    "RewardConfig",
    "agent_rewards",
    "as_reward_config",
    "connection_events",
    "counted_events",
    "detect_gestures",
    "detect_head_gestures",
    "facing_partner",
    "mtbce",
    "mtbce_from_events",
    "observed_until",
    "resolve_gaze_sides",
    "pace",
    "pace_components",
    "pace_from_events",
    "partner_direction",
    "speaker_gesture_times",
    "speaker_gestures",
    "summarize_connection_events",
    "window_frames",
]
