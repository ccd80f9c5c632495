"""Backchannel action spaces (``laugh``, ``nod``, ``smile``, ``multi``): names, count, labels, segments.

Every later stage reads the action names and count from the space, so switching the space is a
pure config change (``action_space=multi``).
"""

from dyad.actions.config import ActionSpaceConfig
from dyad.actions.spaces import (
    NONE,
    ActionSpace,
    ActionSpaceSpec,
    get_action_space,
    register_action_space,
    registered_action_spaces,
    starts_in_turns,
    while_speaking_counts,
)

__all__ = [
    "NONE",
    "ActionSpace",
    "ActionSpaceConfig",
    "ActionSpaceSpec",
    "get_action_space",
    "register_action_space",
    "registered_action_spaces",
    "starts_in_turns",
    "while_speaking_counts",
]
