"""Backchannel action spaces: from a speaker's events to one int64 action label per 40 Hz frame.

An action space is a tuple of action names, index 0 = ``"none"``, plus the rule that turns a
speaker's recorded events into labels. Registered spaces:

============  ==================================  ===============================================
name          actions                             labels
============  ==================================  ===============================================
``laugh``     none, laugh                         the paper's binary laugh / no laugh
``nod``       none, nod                           annotated nods, else detected from head motion
``smile``     none, smile                         annotated smiles
``multi``     none, laugh, nod, smile             overlap: laugh > nod > smile (see below)
============  ==================================  ===============================================

A frame carries an action when the frame's midpoint lies in one of the events
(``dyad.timebase.interval_mask``: a point or sub-frame event still marks the frame holding its
start). **Precedence** in ``multi``, when events of several actions cover one frame: laugh,
then nod, then smile. Smiles are long states (seconds) while nods and laughs are brief,
salient acts; letting the longer, lower-salience state win would erase most nods and laughs
from the labels, so the briefer, rarer, more salient backchannel wins. A smile that
surrounds a laugh therefore resumes after the laugh (the run is split).

**While speaking** (``ActionSpaceConfig.while_speaking``): ``"keep"`` (default, the paper)
labels every event; ``"drop"`` labels only events made while listening: an event whose start
lies in one of the same speaker's own turns (``turn.start <= event.start < turn.end``) gives no
label, e.g. a speech-laugh. :meth:`ActionSpace.events_while_speaking` lists those events and
:func:`while_speaking_counts` counts them over a corpus.

Example:
    >>> from dyad.corpus.model import Dialog, Event, Speaker
    >>> sp = Speaker("a", "F", events=[Event("smile", 0.0, 0.2), Event("laugh", 0.05, 0.1)])
    >>> d = Dialog("d", "s", (sp, Speaker("b", "M")), 0.2)
    >>> space = get_action_space("multi")
    >>> space.action_names, space.labels(d, 0).tolist()
    (('none', 'laugh', 'nod', 'smile'), [3, 3, 1, 1, 3, 3, 3, 3])
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from dyad.actions.config import ActionSpaceConfig, check_while_speaking
from dyad.corpus.model import Dialog, Event, Turn
from dyad.rewards.config import HeadGestureConfig
from dyad.rewards.head_gestures import GESTURE_TYPES, speaker_gestures
from dyad.timebase import DEFAULT_HOP_S, interval_mask, n_frames

NONE = "none"


@dataclass(frozen=True)
class ActionSpaceSpec:
    """The registered defaults of an action space (see :func:`register_action_space`)."""

    name: str
    actions: tuple[str, ...]
    precedence: tuple[str, ...]
    event_types: Mapping[str, tuple[str, ...]]
    description: str = ""


_REGISTRY: dict[str, ActionSpaceSpec] = {}


def register_action_space(
    name: str,
    actions: Sequence[str],
    *,
    precedence: Sequence[str] | None = None,
    event_types: Mapping[str, Sequence[str]] | None = None,
    description: str = "",
    overwrite: bool = False,
) -> ActionSpaceSpec:
    """Register an action space under ``name`` (then ``action_space.name=<name>`` selects it).

    Args:
        name: the space's name.
        actions: backchannel actions in index order 1..N-1 (``"none"`` is index 0, implicit).
        precedence: overlap precedence, highest first (default: ``actions`` order).
        event_types: per action, the event types that produce it (default: its own name).
        description: one line for docs and reports.
        overwrite: replace an existing registration.

    Example:
        >>> spec = register_action_space("laugh_or_smile", ["laugh", "smile"], overwrite=True)
        >>> get_action_space("laugh_or_smile").action_names
        ('none', 'laugh', 'smile')
    """
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"action space {name!r} is already registered")
    spec = ActionSpaceSpec(
        name,
        tuple(actions),
        tuple(precedence if precedence is not None else actions),
        {a: tuple((event_types or {}).get(a, (a,))) for a in actions},
        description,
    )
    _check(spec.name, spec.actions, spec.precedence, spec.event_types)
    _REGISTRY[name] = spec
    return spec


def registered_action_spaces() -> dict[str, ActionSpaceSpec]:
    """The registered spaces by name."""
    return dict(_REGISTRY)


def _check(name: str, actions: Sequence[str], precedence: Sequence[str], event_types: Mapping[str, Sequence[str]]) -> None:
    if not actions:
        raise ValueError(f"action space {name!r}: needs at least one backchannel action")
    if NONE in actions:
        raise ValueError(f"action space {name!r}: {NONE!r} is index 0 implicitly; do not list it")
    if len(set(actions)) != len(actions):
        raise ValueError(f"action space {name!r}: duplicate actions {list(actions)}")
    if sorted(precedence) != sorted(actions):
        raise ValueError(f"action space {name!r}: precedence {list(precedence)} must order exactly the actions {list(actions)}")
    missing = [a for a in actions if not event_types.get(a)]
    if missing:
        raise ValueError(f"action space {name!r}: no event types for {missing}")


def starts_in_turns(events: Sequence[Event], turns: Sequence[Turn]) -> np.ndarray:
    """Which events start inside one of the turns: ``turn.start <= event.start < turn.end``.

    Turns are half-open, like frames: an event starting exactly when a turn ends starts
    outside it, one starting exactly when a turn starts inside it; a zero-length turn holds
    nothing. Overlapping or unsorted turns are fine (their union is used).

    Args:
        events: the events.
        turns: one speaker's turns.

    Returns:
        bool (len(events),).

    Example:
        >>> starts_in_turns([Event("laugh", 1.0, 1.5), Event("laugh", 2.0, 2.5), Event("laugh", 3.0, 3.2)],
        ...                 [Turn(0.5, 2.0), Turn(3.0, 4.0)]).tolist()
        [True, False, True]
    """
    x = np.fromiter((e.start for e in events), dtype=np.float64, count=len(events))
    spans = sorted((t.start, t.end) for t in turns if t.end > t.start)
    if not spans or not x.size:
        return np.zeros(x.shape, dtype=bool)
    # union of the half-open turns as disjoint [start, end) runs, then one searchsorted
    starts, ends = [spans[0][0]], [spans[0][1]]
    for a, b in spans[1:]:
        if a <= ends[-1]:
            ends[-1] = max(ends[-1], b)
        else:
            starts.append(a)
            ends.append(b)
    s, e = np.asarray(starts), np.asarray(ends)
    k = np.searchsorted(s, x, side="right") - 1
    return (k >= 0) & (x < e[np.maximum(k, 0)])


register_action_space("laugh", ["laugh"], description="binary laugh / no laugh (the paper)")
register_action_space("nod", ["nod"], description="binary nod / no nod (annotated or detected from head motion)")
register_action_space("smile", ["smile"], description="binary smile / no smile")
register_action_space(
    "multi",
    ["laugh", "nod", "smile"],
    precedence=["laugh", "nod", "smile"],
    description="none / laugh / nod / smile; overlaps: laugh > nod > smile",
)


@dataclass(frozen=True)
class ActionSpace:
    """A discrete backchannel action space.

    Attributes:
        name: the space's name.
        action_names: ``("none", <backchannels>...)``; an action is an index into it.
        precedence: overlap precedence, highest first.
        event_types: per action, the event types that produce it.
        head_gestures: nod/shake source (``auto`` | ``annotations`` | ``detector``).
        detector: nod/shake detector settings.
        while_speaking: ``"keep"`` labels every event; ``"drop"`` gives no label to an event
            that starts inside one of the same speaker's own turns
            (``ActionSpaceConfig.while_speaking``).
    """

    name: str
    action_names: tuple[str, ...]
    precedence: tuple[str, ...]
    event_types: Mapping[str, tuple[str, ...]]
    head_gestures: str = "auto"
    detector: HeadGestureConfig = field(default_factory=HeadGestureConfig)
    while_speaking: str = "keep"

    def __post_init__(self) -> None:
        check_while_speaking(self.while_speaking)

    @property
    def n(self) -> int:
        """Number of actions, ``none`` included (the Q-network's output size)."""
        return len(self.action_names)

    @property
    def backchannels(self) -> tuple[str, ...]:
        """The action names without ``none``."""
        return self.action_names[1:]

    def index(self, name: str) -> int:
        """Index of an action name."""
        try:
            return self.action_names.index(name)
        except ValueError:
            raise KeyError(f"action space {self.name!r} has no action {name!r} (actions {self.action_names})") from None

    def gym_space(self) -> Any:
        """``gymnasium.spaces.Discrete(n)`` for environments."""
        from gymnasium.spaces import Discrete

        return Discrete(self.n)

    def events(self, dialog: Dialog, speaker_index: int) -> dict[str, list[Event]]:
        """Per backchannel action, the speaker's events that produce it (that :meth:`labels` marks).

        Nods and shakes come from :func:`dyad.rewards.head_gestures.speaker_gestures` (the same
        choice between annotations and detector as the connection events); every other
        event type from the speaker's annotated events. With ``while_speaking="drop"`` the
        events starting inside the speaker's own turns are left out
        (:meth:`events_while_speaking` lists them).

        Example:
            >>> from dyad.corpus.model import Speaker, Turn
            >>> sp = Speaker("a", "F", turns=[Turn(0.0, 1.0)], events=[Event("laugh", 0.5, 0.8), Event("laugh", 1.0, 1.2)])
            >>> d = Dialog("d", "s", (sp, Speaker("b", "M")), 2.0)
            >>> [e.start for e in get_action_space({"name": "laugh", "while_speaking": "drop"}).events(d, 0)["laugh"]]
            [1.0]
        """
        kept, _ = self._split_events(dialog, speaker_index)
        return kept

    def events_while_speaking(self, dialog: Dialog, speaker_index: int) -> dict[str, list[Event]]:
        """Per backchannel action, the speaker's events of it that start inside one of its own
        turns (``turn.start <= event.start < turn.end``), whatever ``while_speaking`` says:
        with ``"drop"`` these are the events :meth:`labels` leaves out, with ``"keep"`` the
        speech-laughs (and nods, smiles ...) it labels."""
        _, speaking = self._split_events(dialog, speaker_index)
        return speaking

    def _split_events(self, dialog: Dialog, speaker_index: int) -> tuple[dict[str, list[Event]], dict[str, list[Event]]]:
        """(labelled, started while speaking) per backchannel action; one event extraction for both."""
        sp = dialog.speakers[speaker_index]
        wanted = {t for a in self.backchannels for t in self.event_types[a]}
        gestures = tuple(t for t in GESTURE_TYPES if t in wanted)
        detected, _ = speaker_gestures(sp, self.head_gestures, self.detector, gestures) if gestures else ([], {})
        pool = [e for e in sp.events if e.type in wanted and e.type not in gestures] + detected
        speaking = starts_in_turns(pool, sp.turns)
        drop = self.while_speaking == "drop"
        kept = {a: [e for e, s in zip(pool, speaking) if e.type in self.event_types[a] and not (drop and s)]
                for a in self.backchannels}
        during = {a: [e for e, s in zip(pool, speaking) if e.type in self.event_types[a] and s] for a in self.backchannels}
        return kept, during

    def label_sources(self, dialog: Dialog, speaker_index: int) -> dict[str, str]:
        """Per backchannel action, where its labels come from: ``annotations``, ``detector`` or ``none``."""
        sp = dialog.speakers[speaker_index]
        out: dict[str, str] = {}
        for a in self.backchannels:
            types = self.event_types[a]
            gestures = tuple(t for t in GESTURE_TYPES if t in types)
            srcs = set(speaker_gestures(sp, self.head_gestures, self.detector, gestures)[1].values()) if gestures else set()
            if any(sp.events_of(t) for t in types if t not in gestures):
                srcs.add("annotations")
            srcs.discard("none")
            out[a] = "+".join(sorted(srcs)) if srcs else "none"
        return out

    def labels_from_masks(self, masks: Mapping[str, np.ndarray]) -> np.ndarray:
        """Action labels from per-action frame masks, resolving overlaps by ``precedence``.

        The one place that applies the overlap precedence (``multi``: laugh > nod > smile);
        :meth:`labels` uses it, and so should any other producer of labels (a simulator that
        knows its backchannels frame by frame), so that all labels follow the same rule.

        Args:
            masks: per backchannel action name, a boolean (or 0/1) array of the frames it
                covers; all the same shape (``(T,)``, or ``(2, T)`` for both speakers). Actions
                missing from ``masks`` cover no frame; names not in the space raise ``KeyError``.

        Returns:
            int64 array of the masks' shape: the index of the highest-precedence action that
            covers each frame, 0 (``none``) where none does.

        Example:
            >>> space = get_action_space("multi")
            >>> space.labels_from_masks({"smile": np.array([1, 1, 1, 0]), "laugh": np.array([0, 1, 0, 0]),
            ...                          "nod": np.array([0, 1, 1, 0])}).tolist()
            [3, 1, 2, 0]
        """
        for a in masks:
            self.index(a)  # unknown names raise
        shapes = {np.shape(m) for m in masks.values()}
        if len(shapes) > 1:
            raise ValueError(f"labels_from_masks: masks differ in shape {sorted(shapes)}")
        out = np.zeros(shapes.pop() if shapes else (0,), dtype=np.int64)
        for a in reversed(self.precedence):  # lowest precedence first, higher ones overwrite
            if a in masks:
                out[np.asarray(masks[a], dtype=bool)] = self.index(a)
        return out

    def labels_from_events(self, events: Mapping[str, Sequence[Event]], n: int, hop_s: float = DEFAULT_HOP_S) -> np.ndarray:
        """int64 (n,) labels from per-action event lists, resolving overlaps by precedence.

        Example:
            >>> get_action_space("multi").labels_from_events({"smile": [Event("smile", 0.0, 0.1)],
            ...                                               "laugh": [Event("laugh", 0.05, 0.075)]}, 4).tolist()
            [3, 3, 1, 3]
        """
        masks = {a: interval_mask([(e.start, e.end) for e in events.get(a, ())], n, hop_s) for a in self.backchannels}
        return self.labels_from_masks(masks)

    def labels(self, dialog: Dialog, speaker_index: int, hop_s: float = DEFAULT_HOP_S) -> np.ndarray:
        """The speaker's action label at every frame of the dialog.

        Args:
            dialog: the dialog.
            speaker_index: 0 or 1.
            hop_s: frame hop (s).

        Returns:
            int64 (T,), T = ``dyad.timebase.n_frames(dialog.duration, hop_s)``, values in
            ``range(self.n)``.
        """
        return self.labels_from_events(self.events(dialog, speaker_index), n_frames(dialog.duration, hop_s), hop_s)

    def segments(self, actions: np.ndarray, hop_s: float = DEFAULT_HOP_S) -> dict[str, np.ndarray]:
        """Contiguous runs of each backchannel in one action sequence (one trajectory).

        Args:
            actions: int (T,) action indices of consecutive frames.
            hop_s: frame hop (s).

        Returns:
            per backchannel name, float64 (k, 2) ``[start, end)`` in seconds from the start of
            the sequence (frame ``t`` covers ``[t*hop, (t+1)*hop)``); ``(0, 2)`` when absent.

        Example:
            >>> get_action_space("multi").segments(np.array([0, 1, 1, 3, 0, 1]), hop_s=0.5)["laugh"].tolist()
            [[0.5, 1.5], [2.5, 3.0]]
        """
        a = np.asarray(actions)
        if a.ndim != 1:
            raise ValueError(f"segments() takes one trajectory (T,), got shape {a.shape}")
        if a.size and (a.min() < 0 or a.max() >= self.n):
            raise ValueError(f"actions must lie in [0, {self.n}) for space {self.name!r}, got [{a.min()}, {a.max()}]")
        out: dict[str, np.ndarray] = {}
        for k, name in enumerate(self.action_names[1:], start=1):
            edges = np.flatnonzero(np.diff(np.r_[0, (a == k).astype(np.int8), 0]))
            runs = np.column_stack([edges[::2], edges[1::2]]).astype(np.float64) * hop_s
            out[name] = np.round(runs, 9) if edges.size else np.zeros((0, 2))  # 48 * 0.025 -> 1.2, not 1.2000000000000002
        return out

    def describe(self) -> dict[str, Any]:
        """Plain-data description for dataset metadata and reports."""
        return {
            "name": self.name,
            "action_names": list(self.action_names),
            "n": self.n,
            "precedence": list(self.precedence),
            "event_types": {a: list(t) for a, t in self.event_types.items()},
            "head_gestures": self.head_gestures,
            "while_speaking": self.while_speaking,
        }


def while_speaking_counts(dialogs: Sequence[Dialog], space: ActionSpace) -> dict[str, dict[str, int]]:
    """Per backchannel action, over every speaker of ``dialogs``: how many events it has
    (``events``), how many of them start inside the producer's own turns (``while_speaking``)
    and how many the space labels (``labelled``: all of them with ``while_speaking="keep"``,
    the listening ones with ``"drop"``).

    Example:
        >>> from dyad.corpus.model import Speaker, Turn
        >>> sp = Speaker("a", "F", turns=[Turn(0.0, 1.0)], events=[Event("laugh", 0.5, 0.8), Event("laugh", 1.0, 1.2)])
        >>> d = Dialog("d", "s", (sp, Speaker("b", "M")), 2.0)
        >>> while_speaking_counts([d], get_action_space({"name": "laugh", "while_speaking": "drop"}))
        {'laugh': {'events': 2, 'while_speaking': 1, 'labelled': 1}}
    """
    out = {a: {"events": 0, "while_speaking": 0, "labelled": 0} for a in space.backchannels}
    for d in dialogs:
        for i in range(len(d.speakers)):
            kept, during = space._split_events(d, i)
            for a in space.backchannels:
                n_during = len(during[a])
                n_kept = len(kept[a])
                out[a]["while_speaking"] += n_during
                out[a]["labelled"] += n_kept
                out[a]["events"] += n_kept + (n_during if space.while_speaking == "drop" else 0)
    return out


def _as_config(cfg: Any) -> ActionSpaceConfig:
    if cfg is None:
        return ActionSpaceConfig()
    if isinstance(cfg, str):
        return ActionSpaceConfig(name=cfg)
    if isinstance(cfg, ActionSpaceConfig):
        return cfg
    try:
        from omegaconf import DictConfig, OmegaConf

        if isinstance(cfg, DictConfig):
            cfg = OmegaConf.to_container(cfg, resolve=True)
    except ImportError:  # pragma: no cover - omegaconf is a dependency
        pass
    if isinstance(cfg, Mapping):
        d = dict(cfg)
        if isinstance(d.get("detector"), Mapping):
            d["detector"] = HeadGestureConfig(**d["detector"])
        return ActionSpaceConfig(**d)
    raise TypeError(f"expected an ActionSpaceConfig, a name, a mapping or None, got {type(cfg).__name__}")


def get_action_space(cfg: ActionSpaceConfig | str | Mapping[str, Any] | None = None) -> ActionSpace:
    """Build the action space a config selects.

    Args:
        cfg: an :class:`ActionSpaceConfig`, a registered name, a mapping / Hydra node of the
            config's fields, or ``None`` (the default ``laugh`` space).

    Returns:
        the :class:`ActionSpace`.

    Example:
        >>> s = get_action_space("multi")
        >>> s.n, s.action_names[0], s.index("nod")
        (4, 'none', 2)
    """
    c = _as_config(cfg)
    if c.name not in _REGISTRY:
        raise ValueError(f"action_space.name={c.name!r}: unknown; registered: {sorted(_REGISTRY)}")
    spec = _REGISTRY[c.name]
    actions = tuple(c.actions) if c.actions else spec.actions
    precedence = tuple(c.precedence) if c.precedence else (spec.precedence if not c.actions else actions)
    event_types = {a: tuple(c.event_types.get(a, spec.event_types.get(a, (a,)))) for a in actions}
    _check(c.name, actions, precedence, event_types)
    return ActionSpace(c.name, (NONE, *actions), precedence, event_types, c.head_gestures, c.detector,
                       while_speaking=c.while_speaking)
