"""Connection events (CEs, Rich et al. 2010) from a dialog's turns, events and head motion.

Four CE types (``dyad.rewards.config.CE_TYPES``):

- ``adjacency_pair``: a turn of one speaker answered by a turn of the other that starts at
  most ``adjacency_max_gap_s`` after it ends, or overlaps its end by at most
  ``adjacency_max_overlap_s``. Completes when both parts exist: ``max(response start,
  first part end)``. Party: the responder.
- ``mutual_gaze``: from ``gaze_at_partner`` intervals. With both speakers' gaze known, one
  CE at each onset of mutual gaze (the later of the two looks); party: the one who looked
  last (who "looked back"; on an exact tie the lower speaker index). With one speaker's gaze
  only (the head-pose proxy of ``dyad.rewards.gaze``), one *one-sided* CE when that speaker
  starts facing the partner during the partner's turn or within ``gaze_response_s`` after it,
  completed once the facing held ``gaze_proxy.hold_s``; party: that speaker.
- ``backchannel``: an event of a type in ``backchannel_types`` (laugh, smile, nod, shake)
  that overlaps a turn of the partner or starts within ``backchannel_after_turn_s`` after
  one. Completes at its end (a detected nod/shake: when the detector knows it, see
  :func:`dyad.rewards.head_gestures.detect_gestures`). Events of one type and speaker that
  overlap or touch are one backchannel, counted when the first of them completes
  (:func:`first_of_overlapping`). Party: the speaker who produced it.
- ``directed_gaze``: both speakers' ``directed_gaze_event_type`` intervals overlap (joint
  attention to a shared object; the corpus model has no object identity). Zero unless
  annotated. Party: the one who looked last.

Each CE is counted once, at its completion time. Failed CEs (``success=False``: an unanswered
turn, an unreturned gaze) are returned only with ``include_failed=True`` and never enter the
pace.

Example:
    >>> from dyad.corpus.model import Dialog, Speaker, Turn, Event
    >>> a = Speaker("a", "F", turns=[Turn(0.0, 2.0)])
    >>> b = Speaker("b", "M", turns=[Turn(2.3, 4.0)], events=[Event("laugh", 1.0, 1.5)])
    >>> d = Dialog("d", "s", (a, b), 5.0)
    >>> [(c.type, c.time, c.party) for c in connection_events(d)]
    [('backchannel', 1.5, 1), ('adjacency_pair', 2.3, 1)]
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import Any, Sequence

import numpy as np

from dyad.corpus.model import Dialog, Event, HeadMotion, Speaker, Turn
from dyad.rewards.config import CE_TYPES, GazeProxyConfig, HeadGestureConfig, RewardConfig, validate
from dyad.rewards.gaze import facing_partner, in_intervals
from dyad.rewards.head_gestures import GESTURE_TYPES, speaker_gesture_times


@dataclass(frozen=True, slots=True)
class ConnectionEvent:
    """One connection event.

    Attributes:
        type: one of ``CE_TYPES``.
        time: completion time in seconds (when the CE is counted).
        party: speaker index whose engagement the CE evidences (the producer of a
            backchannel, the responder of an adjacency pair, the one who looked back).
        source: what it was derived from: ``"turns"``, ``"annotations"``, the ``Event.source``
            of a backchannel (``"forced_alignment"``, ``"head_motion"``, ...),
            ``"head_pose_proxy"``.
        kind: the backchannel's event type (``"laugh"``, ...); ``"turn"``/``"gaze"`` otherwise.
        success: ``False`` for a failed CE (time-out); failed CEs never count in the pace.
        delay: response delay in seconds where defined (negative = overlap).
        one_sided: derived from one speaker's observation only (the head-pose gaze proxy).
    """

    type: str
    time: float
    party: int
    source: str
    kind: str = ""
    success: bool = True
    delay: float = 0.0
    one_sided: bool = False


def as_reward_config(cfg: Any = None) -> RewardConfig:
    """A :class:`RewardConfig` from ``None`` (defaults), a ``RewardConfig``, or a mapping / DictConfig."""
    if cfg is None:
        return RewardConfig()
    if isinstance(cfg, RewardConfig):
        return validate(cfg)
    try:  # an OmegaConf node (Hydra) or a plain dict
        from omegaconf import DictConfig, OmegaConf

        if isinstance(cfg, DictConfig):
            cfg = OmegaConf.to_container(cfg, resolve=True)
    except ImportError:  # pragma: no cover - omegaconf is a dependency
        pass
    if isinstance(cfg, dict):
        d = dict(cfg)
        if isinstance(d.get("detector"), dict):
            d["detector"] = HeadGestureConfig(**d["detector"])
        if isinstance(d.get("gaze_proxy"), dict):
            d["gaze_proxy"] = GazeProxyConfig(**d["gaze_proxy"])
        return RewardConfig(**d)
    raise TypeError(f"expected a RewardConfig, a mapping or None, got {type(cfg).__name__}")


# --- adjacency pairs -----------------------------------------------------------------------

def _floor_turns(speaker: Speaker, nonverbal: str) -> np.ndarray:
    """The speaker's turns that take the floor (not only non-verbal tags), (n, 2) sorted by start."""
    skip = re.compile(nonverbal).match if nonverbal else None
    iv = np.asarray([(t.start, t.end) for t in speaker.turns if not (skip and t.text and skip(t.text))],
                    dtype=np.float64).reshape(-1, 2)
    return iv[np.argsort(iv[:, 0], kind="stable")]


def adjacency_pairs(dialog: Dialog, cfg: RewardConfig, *, include_failed: bool = False) -> list[ConnectionEvent]:
    """Adjacency-pair CEs of both directions (see the module docstring).

    A responder turn answers the initiator turn that ended last before it started (plus the
    allowed overlap), so each turn answers at most one turn and is answered at most once.
    A turn whose speaker resumes within ``adjacency_max_gap_s`` (pauses inside one speaker's
    talk) or whose partner is still speaking is no transition and yields no CE; nor is a
    response that starts after the initiator has resumed talking (an interjection). Failed
    (``include_failed``): the partner takes the floor later than the gap allows, or never,
    while the speaker does not resume; counted at ``end + adjacency_max_gap_s``. Turns whose
    text is only non-verbal tags (``nonverbal_turn_pattern``, e.g. ``[LAUGHTER]``) take no part.
    """
    gap, overlap = cfg.adjacency_max_gap_s, cfg.adjacency_max_overlap_s
    turns = [_floor_turns(s, cfg.nonverbal_turn_pattern) for s in dialog.speakers]
    out: list[ConnectionEvent] = []
    for responder in (0, 1):
        init, resp = turns[1 - responder], turns[responder]
        if len(init) == 0:
            continue
        answered = np.zeros(len(init), dtype=bool)
        if len(resp):
            by_end = np.argsort(init[:, 1], kind="stable")
            ends = init[by_end, 1]
            # the initiator turn that ended last before the response start (+ allowed overlap),
            # among those that started before the response: a short initiator turn that starts
            # after the response and ends within the overlap allowance (an interjection, or the
            # initiator's open turn cut at "now" online) must not hide the turn it answers
            j = np.searchsorted(ends, resp[:, 0] + overlap, side="right") - 1
            for k in np.flatnonzero(j >= 0):
                s, e = resp[k]
                jj = int(j[k])
                while jj >= 0 and init[by_end[jj], 0] >= s:
                    jj -= 1
                if jj < 0:
                    continue
                ji = by_end[jj]
                i_start, i_end = init[ji]
                if answered[ji] or not (i_start < s and s >= i_end - overlap and s <= i_end + gap and e > i_end):
                    continue
                # the responder was already talking when the initiator stopped: no transition
                if k > 0 and np.any((resp[:k, 0] < i_end) & (resp[:k, 1] > i_end)):
                    continue
                # the initiator resumed before the response began: an interjection, not an answer
                if np.any((init[:, 0] > i_end) & (init[:, 0] <= s)):
                    continue
                answered[ji] = True
                out.append(ConnectionEvent("adjacency_pair", float(max(s, i_end)), responder, "turns", "turn", True, float(s - i_end)))
        if include_failed:
            for ji in np.flatnonzero(~answered):
                i_end = init[ji, 1]
                deadline = i_end + gap
                if deadline > dialog.duration:
                    continue
                own = turns[1 - responder]
                resumes = np.any((own[:, 0] >= i_end) & (own[:, 0] <= deadline))
                busy = len(resp) and np.any((resp[:, 0] < i_end - overlap) & (resp[:, 1] > i_end))
                if not resumes and not busy:
                    out.append(ConnectionEvent("adjacency_pair", float(deadline), responder, "turns", "turn", False, float("nan")))
    return out


# --- gaze ----------------------------------------------------------------------------------

def gaze_intervals(dialog: Dialog, cfg: RewardConfig) -> list[tuple[list[Event], str]]:
    """Per speaker: the ``gaze_at_partner`` intervals and where they came from.

    The source is ``"annotations"``, ``"head_pose_proxy"`` or ``"none"`` (see ``gaze_source``).
    """
    out: list[tuple[list[Event], str]] = []
    for i, sp in enumerate(dialog.speakers):
        annotated = sp.events_of(cfg.gaze_event_type)
        if cfg.gaze_source in ("auto", "annotations") and annotated:
            out.append((_union(annotated), "annotations"))
        elif cfg.gaze_source in ("auto", "head_pose") and sp.head is not None:
            proxy = facing_partner(sp.head, dialog.partner(i).turns, cfg.gaze_proxy)
            out.append((proxy, cfg.gaze_proxy.source if proxy else "none"))
        else:
            out.append(([], "none"))
    return out


def _union(events: Sequence[Event]) -> list[Event]:
    """Merge overlapping intervals of one speaker, so a doubly annotated look counts once."""
    out: list[Event] = []
    for e in sorted(events, key=lambda e: e.start):
        if out and e.start < out[-1].end:
            last = out[-1]
            out[-1] = Event(last.type, last.start, max(last.end, e.end), last.source, last.precision)
        else:
            out.append(e)
    return out


def _joint_onsets(a: Sequence[Event], b: Sequence[Event], hold_a: float = 0.0, hold_b: float = 0.0) -> list[tuple[float, int, float]]:
    """Onsets of mutual state between two speakers' interval lists.

    ``hold_a``/``hold_b``: how long after its start an interval is known to exist (the
    proxy's hold time; 0 for annotations), so the CE is counted once both sides are known.

    Returns ``(time, party, delay)``: party = the speaker whose interval started last (the
    one who completed the mutual state; exact tie: 0), delay = the difference of the starts.
    """
    if not a or not b:
        return []
    A = np.asarray([(e.start, e.end) for e in a]).reshape(-1, 2)
    B = np.asarray([(e.start, e.end) for e in b]).reshape(-1, 2)
    # all overlapping pairs (interval lists are short: tens to hundreds per dialog)
    ov = (A[:, None, 0] < B[None, :, 1]) & (B[None, :, 0] < A[:, None, 1])
    ov |= (A[:, None, 0] == B[None, :, 0])  # zero-length looks at the same instant
    ia, ib = np.nonzero(ov)
    sa, sb = A[ia, 0], B[ib, 0]
    times = np.maximum(sa + hold_a, sb + hold_b)
    party = np.where(sb > sa, 1, 0)
    delay = np.abs(sb - sa)
    order = np.argsort(times, kind="stable")
    return [(float(times[k]), int(party[k]), float(delay[k])) for k in order]


def resolve_gaze_sides(dialog: Dialog, cfg: RewardConfig) -> RewardConfig:
    """``cfg`` with ``gaze_sides="auto"`` decided on this whole dialog: ``"two"`` when both
    speakers have gaze intervals in it, else ``"one"`` (other values are returned unchanged).

    ``"auto"`` looks at the dialog it is given. A prefix of a recording (a simulator rollout,
    a live dialog so far) can lack a speaker's first gaze that the whole recording has, or
    gain one the recording lacks (a partner looking back at a laugh), and would then be
    scored by another rule than the recording's rewards. Resolving on the recording first
    keeps one rule for both.

    Examples:
        >>> from dyad.corpus.model import Dialog, Speaker
        >>> d = Dialog("d", "S1", (Speaker("a", "F", None, (), ()), Speaker("b", "M", None, (), ())), 10.0)
        >>> resolve_gaze_sides(d, RewardConfig()).gaze_sides
        'one'
    """
    if cfg.gaze_sides != "auto":
        return cfg
    (g0, _), (g1, _) = gaze_intervals(dialog, cfg)
    return replace(cfg, gaze_sides="two" if (g0 and g1) else "one")


def mutual_gaze(dialog: Dialog, cfg: RewardConfig, *, include_failed: bool = False) -> list[ConnectionEvent]:
    """Mutual facial gaze CEs (see the module docstring)."""
    (g0, src0), (g1, src1) = gaze_intervals(dialog, cfg)
    out: list[ConnectionEvent] = []
    two_sided = {"auto": bool(g0 and g1), "two": True, "one": False}[cfg.gaze_sides]
    if two_sided:
        source = src0 if src0 == src1 else f"{src0}+{src1}"
        h0, h1 = (cfg.gaze_proxy.hold_s if src == cfg.gaze_proxy.source else 0.0 for src in (src0, src1))
        for t, party, delay in _joint_onsets(g0, g1, h0, h1):
            out.append(ConnectionEvent("mutual_gaze", t, party, source, "gaze", True, delay, False))
        if include_failed:
            for looker, (mine, theirs) in enumerate(((g0, g1), (g1, g0))):
                T = np.asarray([(e.start, e.end) for e in theirs]).reshape(-1, 2)
                for e in mine:
                    deadline = e.start + cfg.gaze_response_s
                    returned = np.any((T[:, 0] <= deadline) & (T[:, 1] > e.start))
                    if not returned and deadline <= dialog.duration:
                        out.append(ConnectionEvent("mutual_gaze", float(deadline), 1 - looker, source, "gaze", False, float("nan")))
        return out
    for i, (gaze, src) in enumerate(((g0, src0), (g1, src1))):
        if not gaze:
            continue
        partner_turns = [(t.start, t.end + cfg.gaze_response_s) for t in dialog.partner(i).turns]
        starts = np.asarray([e.start for e in gaze])
        ok = in_intervals(starts, partner_turns)
        hold = cfg.gaze_proxy.hold_s if src == cfg.gaze_proxy.source else 0.0
        for e, good in zip(gaze, ok):
            if good:
                out.append(ConnectionEvent("mutual_gaze", float(e.start + hold), i, src, "gaze", True, 0.0, True))
    return out


def directed_gaze(dialog: Dialog, cfg: RewardConfig) -> list[ConnectionEvent]:
    """Directed (joint-attention) gaze CEs from annotations; none without them."""
    a, b = (_union(s.events_of(cfg.directed_gaze_event_type)) for s in dialog.speakers)
    return [ConnectionEvent("directed_gaze", t, p, "annotations", "gaze", True, d) for t, p, d in _joint_onsets(a, b)]


# --- backchannels --------------------------------------------------------------------------

def backchannel_events(dialog: Dialog, speaker_index: int, cfg: RewardConfig) -> list[Event]:
    """The events of a speaker that can be backchannels: annotated ones of ``backchannel_types``,
    with nods/shakes from annotations or the detector as ``cfg.head_gestures`` says."""
    return [e for e, _ in _backchannel_candidates(dialog, speaker_index, cfg)]


def _backchannel_candidates(dialog: Dialog, speaker_index: int, cfg: RewardConfig) -> list[tuple[Event, float]]:
    """``(event, completion time)`` of a speaker's possible backchannels, by completion time.

    An annotated event completes at its end; a detected nod/shake when the detector has
    confirmed it (:func:`dyad.rewards.head_gestures.detect_gestures`: the last extremum offline,
    later with the causal detector).
    """
    sp = dialog.speakers[speaker_index]
    gestures = tuple(t for t in GESTURE_TYPES if t in cfg.backchannel_types)
    out = [(e, float(e.end)) for e in sp.events if e.type in cfg.backchannel_types and e.type not in gestures]
    if gestures:
        out += speaker_gesture_times(sp, cfg.head_gestures, cfg.detector, gestures)
    return sorted(out, key=lambda ec: (ec[1], ec[0].type, ec[0].start))


def first_of_overlapping(events: Sequence[Event], completions: Sequence[float]) -> np.ndarray:
    """Mask of the events that are not duplicates or continuations of an earlier-completed one.

    ``events`` are of one type and one speaker, sorted by ``completions``. An event is dropped
    when it overlaps or touches (``start <= end``) an event that completed no later than it: a
    laugh annotated on two tiers, or a nod annotated in two overlapping pieces, is one
    backchannel, counted when the first of its pieces completes. Deciding from the events that
    completed earlier only (not from the union's end, which lies in the future while a piece
    is still going on) keeps the count computable online (``observed_until``). A piece nested
    inside a longer one that completes later, without touching any earlier-completed piece, is
    counted on its own.

    Example:
        >>> first_of_overlapping([Event("laugh", 1.0, 1.6), Event("laugh", 1.0, 1.6), Event("laugh", 3.0, 3.5)], [1.6, 1.6, 3.5]).tolist()
        [True, False, True]
    """
    starts = np.asarray([e.start for e in events], dtype=np.float64)
    ends = np.asarray([e.end for e in events], dtype=np.float64)
    if np.any(np.diff(np.asarray(completions, dtype=np.float64)) < 0):
        raise ValueError("first_of_overlapping: events must be sorted by completion time")
    # the latest end among the events completed before each one (they all completed earlier)
    reach = np.maximum.accumulate(np.r_[-np.inf, ends[:-1]]) if len(ends) else ends
    return starts > reach


def backchannels(dialog: Dialog, cfg: RewardConfig) -> list[ConnectionEvent]:
    """Backchannel CEs of both speakers (see the module docstring)."""
    out: list[ConnectionEvent] = []
    for i in (0, 1):
        cands = _backchannel_candidates(dialog, i, cfg)
        if not cands:
            continue
        events = [e for e, _ in cands]
        if cfg.backchannel_requires_partner_turn:
            partner = dialog.partner(i).turns
            starts = np.asarray([e.start for e in events])
            ends = np.asarray([e.end for e in events])
            P = np.asarray([(t.start, t.end) for t in partner], dtype=np.float64).reshape(-1, 2)
            if len(P) == 0:
                continue
            # [start, end) meets [turn start, turn end + after); a point event counts at its instant
            reaches = (ends[:, None] > P[None, :, 0]) | ((ends == starts)[:, None] & (starts[:, None] >= P[None, :, 0]))
            ok = np.any((starts[:, None] < P[None, :, 1] + cfg.backchannel_after_turn_s) & reaches, axis=1)
        else:
            ok = np.ones(len(events), dtype=bool)
        kept = [c for c, good in zip(cands, ok) if good]
        for kind in sorted({e.type for e, _ in kept}):
            mine = [(e, t) for e, t in kept if e.type == kind]
            first = first_of_overlapping([e for e, _ in mine], [t for _, t in mine])
            out += [ConnectionEvent("backchannel", t, i, e.source, e.type) for (e, t), f in zip(mine, first) if f]
    out.sort(key=lambda c: (c.time, c.party, c.kind))
    return out


def connection_events(dialog: Dialog, cfg: RewardConfig | Any = None, *, include_failed: bool = False) -> list[ConnectionEvent]:
    """All connection events of a dialog, sorted by completion time.

    Args:
        dialog: the dialog (corpus model only).
        cfg: a :class:`RewardConfig` (or a mapping / Hydra node of its fields; ``None`` = defaults).
        include_failed: also return failed CEs (``success=False``).

    Returns:
        list of :class:`ConnectionEvent`.

    Example:
        >>> from dyad.corpus.model import Dialog, Speaker, Turn
        >>> d = Dialog("d", "s", (Speaker("a", "F", turns=[Turn(0, 2)]), Speaker("b", "M", turns=[Turn(2.2, 3)])), 4.0)
        >>> connection_events(d)[0]
        ConnectionEvent(type='adjacency_pair', time=2.2, party=1, source='turns', kind='turn', success=True, delay=0.20000000000000018, one_sided=False)
    """
    c = as_reward_config(cfg)
    ces = adjacency_pairs(dialog, c, include_failed=include_failed)
    ces += mutual_gaze(dialog, c, include_failed=include_failed)
    ces += backchannels(dialog, c)
    ces += directed_gaze(dialog, c)
    ces.sort(key=lambda e: (e.time, CE_TYPES.index(e.type), e.party))
    return ces


def summarize_connection_events(ces: Sequence[ConnectionEvent], duration: float | None = None) -> dict[str, dict[str, float]]:
    """Counts per CE type (and backchannel kind) and party, successes and failures.

    Args:
        ces: connection events (e.g. ``connection_events(d, include_failed=True)``).
        duration: total seconds they cover; adds ``per_min`` rates when given.

    Returns:
        ``{"adjacency_pair": {"count": .., "party0": .., "party1": .., "failed": .., "one_sided": ..,
        "per_min": ..}, "backchannel:laugh": {...}, ...}`` (successful CEs in ``count``).

    Example:
        >>> summarize_connection_events([ConnectionEvent("backchannel", 1.0, 1, "x", "laugh")], 60.0)
        {'backchannel:laugh': {'count': 1, 'party0': 0, 'party1': 1, 'failed': 0, 'one_sided': 0, 'per_min': 1.0}}
    """
    out: dict[str, dict[str, float]] = {}
    for ce in ces:
        key = f"backchannel:{ce.kind}" if ce.type == "backchannel" else ce.type
        row = out.setdefault(key, {"count": 0, "party0": 0, "party1": 0, "failed": 0, "one_sided": 0})
        if not ce.success:
            row["failed"] += 1
            continue
        row["count"] += 1
        row[f"party{ce.party}"] += 1
        row["one_sided"] += int(ce.one_sided)
    if duration:
        for row in out.values():
            row["per_min"] = row["count"] * 60.0 / duration
    return dict(sorted(out.items()))


def observed_until(dialog: Dialog, now: float, cfg: RewardConfig | Any = None) -> Dialog:
    """The dialog as an online observer knows it at ``now`` (for the reward of a dialog so far).

    Turns and looks (``gaze_event_type``, ``directed_gaze_event_type``: states whose CEs count
    at their onset) that have started are kept, the ongoing ones closed at ``now``; every other
    event (backchannels: counted at their end) is kept only once it has ended. With
    ``alignment="past"`` and ``gaze_sides="two"``, ``agent_rewards(observed_until(d, now))``
    equals ``agent_rewards(d)`` on every frame up to ``now`` (tested). Head motion is cut at
    ``now`` too.

    Example:
        >>> from dyad.corpus.model import Dialog, Speaker, Turn
        >>> a = Speaker("a", "F", turns=[Turn(0, 4)], events=[Event("laugh", 1, 3), Event("gaze_at_partner", 1, 3)])
        >>> d = observed_until(Dialog("d", "s", (a, Speaker("b", "M")), 10.0), 2.0)
        >>> d.duration, d.speakers[0].turns[0].end, [(e.type, e.end) for e in d.speakers[0].events]
        (2.0, 2.0, [('gaze_at_partner', 2.0)])
    """
    c = as_reward_config(cfg)
    states = {c.gaze_event_type, c.directed_gaze_event_type}
    if not now > 0:
        raise ValueError(f"observed_until: now must be positive, got {now}")

    def events(evs: Sequence[Event]) -> list[Event]:
        out = []
        for e in evs:
            if e.type in states and e.start < now:
                out.append(e if e.end <= now else Event(e.type, e.start, now, e.source, e.precision))
            elif e.type not in states and e.end <= now:
                out.append(e)
        return out

    def head(h: HeadMotion | None) -> HeadMotion | None:
        if h is None:
            return None
        keep = h.times <= now
        return HeadMotion(h.times[keep], h.angles[keep], h.names, h.rate, h.source)

    speakers = tuple(
        replace(s, events=events(s.events), head=head(s.head),
                turns=[t if t.end <= now else Turn(t.start, now, t.text, t.utterance_id) for t in s.turns if t.start < now])
        for s in dialog.speakers
    )
    return replace(dialog, speakers=speakers, duration=min(now, dialog.duration))
