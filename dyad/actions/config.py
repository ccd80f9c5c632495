"""Configuration of the backchannel action space (config group ``action_space``).

``conf/action_space/{laugh,nod,smile,multi}.yaml`` hold these keys. Switching the space is a
pure config change (``action_space=multi``): every later stage reads the action names and
count from :func:`dyad.actions.get_action_space`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from dyad.rewards.config import HeadGestureConfig


@dataclass
class ActionSpaceConfig:
    """Which backchannels the agent chooses between, and how recorded events become labels.

    Attributes:
        name: registered space (``laugh``, ``nod``, ``smile``, ``multi``, or one added with
            :func:`dyad.actions.register_action_space`).
        actions: the backchannel actions in index order (index 0 is always ``"none"`` and is
            not listed). Empty = the registered default of ``name``.
        precedence: when a speaker's events of several actions cover one frame, the action
            listed first wins. Empty = the registered default (``multi``: laugh, nod, smile).
        event_types: per action, the corpus event types that produce it. Empty = the
            registered default (each action from the event type of the same name).
        head_gestures: where nod/shake events come from, as ``RewardConfig.head_gestures``
            (``auto``: annotations when the speaker has that type annotated, else the
            detector on head motion). The YAML files interpolate ``${reward.head_gestures}``
            so labels and rewards use the same gestures.
        detector: nod/shake detector settings (YAML: ``${reward.detector}``).
        while_speaking: what to do with a backchannel event that starts while its producer
            holds the floor, i.e. inside one of the same speaker's own turns
            (``turn.start <= event.start < turn.end``, turns from ``Dialog.speakers[i].turns``):
            ``"keep"`` (default, the paper: every laugh of the speaker is labelled, speech-laughs
            included) or ``"drop"`` (such an event produces no label, so only backchannels made
            while *listening* are actions). Applies to every action of the space (a nod made
            while speaking is not a backchannel either). An event starting exactly at a turn's
            end is a listening one; one starting exactly at a turn's start a speaking one.
            ``"drop"`` matches the simulated partner, whose response model credits only
            listener laughs, but leaves few laugh actions on the default 1 h corpus (26 of 156
            laughs on seed 0; docs/rewards.md); keep the default to reproduce the paper.
    """

    name: str = "laugh"
    actions: list[str] = field(default_factory=list)
    precedence: list[str] = field(default_factory=list)
    event_types: dict[str, list[str]] = field(default_factory=dict)
    head_gestures: str = "auto"
    detector: HeadGestureConfig = field(default_factory=HeadGestureConfig)
    while_speaking: str = "keep"

    def __post_init__(self) -> None:
        if self.head_gestures not in ("auto", "annotations", "detector"):
            raise ValueError(f"action_space.head_gestures={self.head_gestures!r}: expected auto, annotations or detector")
        check_while_speaking(self.while_speaking)


#: The values of ``ActionSpaceConfig.while_speaking``.
WHILE_SPEAKING_MODES: tuple[str, ...] = ("keep", "drop")


def check_while_speaking(value: object) -> str:
    """``value`` if it is a valid ``action_space.while_speaking``, else a ``ValueError`` naming the field."""
    if value not in WHILE_SPEAKING_MODES:
        raise ValueError(
            f"action_space.while_speaking={value!r}: expected one of {', '.join(WHILE_SPEAKING_MODES)} "
            "(keep: label every event; drop: no label for an event starting inside the speaker's own turn)"
        )
    return str(value)
