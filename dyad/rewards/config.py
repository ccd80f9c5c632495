"""Configuration of the engagement reward: connection events, nod/shake detection, gaze proxy, pace.

Every threshold and window of ``dyad.rewards`` is a field here; ``conf/reward/default.yaml``
holds the same keys with the same defaults. The reasoning behind each default is in
``docs/rewards.md``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

#: The four connection-event types of Rich et al. (2010).
CE_TYPES: tuple[str, ...] = ("adjacency_pair", "mutual_gaze", "backchannel", "directed_gaze")

#: Window alignments of the pace measure.
ALIGNMENTS: tuple[str, ...] = ("past", "centred", "future")

#: Pace normalisation at the start/end of a dialog (see :func:`dyad.rewards.pace.pace_from_events`).
EDGE_MODES: tuple[str, ...] = ("full_window", "covered")

#: Values of the party filters.
PARTY_FILTERS: tuple[str, ...] = ("partner", "both")


@dataclass
class HeadGestureConfig:
    """Nod/shake detector over a head rotation series (see ``dyad.rewards.head_gestures``).

    Attributes:
        lowpass_hz: cut-off of the Butterworth low-pass applied to the angles. Head nods and
            shakes live below about 5 Hz; 8 Hz keeps them intact and removes marker jitter.
        filter_order: order of the Butterworth filter (2 = gentle roll-off, little ringing).
        causal: ``True`` filters with a one-sided (causal) filter and a trailing moving
            median, so the detector only uses the past, as a robot would online, and each
            gesture's connection event is counted when the detector could first know it
            (``DetectedGesture.confirmed_at``: the reversal after its ``min_extrema``-th
            extremum, or the end of the dominance window). ``False`` (default) uses a
            zero-phase filter and a centred median and counts the CE at the gesture's last
            extremum: offline, more accurate timing, the information an annotator has.
        median_window_s: length of the (centred) moving median subtracted from each angle to
            remove posture and slow drift.
        causal_median_window_s: length of the trailing moving median used with ``causal``. A
            trailing median flips to a new head position once it has lasted half the window,
            and a glance away that outlasts that half makes the return look like a swing the
            other way; a longer window keeps common 1-2 s glances from flipping it.
        median_rate_hz: the moving median is computed on the angles decimated to about this
            rate (then interpolated; held in causal mode); 0 = at the full rate. The baseline
            is slow, so 20 Hz loses nothing and is about 6x cheaper at 120 Hz.
        min_swing_deg: minimum peak-to-peak amplitude between two consecutive extrema.
        min_prominence_deg: minimum prominence of an extremum within ``2 * max_interval_s``
            (how far the angle moves away from it on both sides); rejects the end of a
            one-way head turn and noise wiggles.
        min_relative_prominence: the first extremum of a gesture must stand out on its left
            (its prominence from the past) by at least this fraction of the gesture's median
            swing before it is confirmed (a sine gesture has 0.5); when a gesture closes, an
            end extremum with less prominence than this fraction of the rest's median swing,
            or closer to the gesture's centre line than this fraction of half a swing, is
            trimmed: a posture wiggle or speech wobble chained to the start or end of a gesture.
        min_interval_s: minimum time between consecutive extrema of a gesture.
        max_interval_s: maximum time between consecutive extrema of a gesture.
        max_interval_ratio: a gesture's rhythm is regular: a chain of extrema is split where an
            interval exceeds this multiple of the chain's median interval (two nods in a row,
            or a nod chained to a slower head movement, become separate candidates).
        weak_swing_ratio: hysteresis on the swing: a gesture needs ``min_swing_deg`` swings to
            be confirmed, but once confirmed it continues (and extends backwards) through
            links that swing by at least this fraction of its median swing, so the smaller
            first and last swings of a gesture that builds up and dies down stay part of it.
        weak_rhythm_tolerance: ... provided such a weak link keeps the gesture's rhythm: its
            interval lies within this fraction of the gesture's median interval.
        min_extrema: minimum number of alternating extrema in a gesture.
        max_duration_s: maximum gesture length (first to last extremum); longer runs of
            alternating extrema are split into consecutive gestures.
        dominance_ratio: the gesture axis (pitch for nods, yaw for shakes) must oscillate at
            the gesture's rhythm with at least this many times the amplitude of the other axis
            (a local lock-in fit: quadratic trend plus a sine at the gesture's frequency, so a
            head turn during a nod does not count against it).
        max_gap_interp_s: marker dropouts (NaN) up to this length are linearly interpolated;
            longer gaps split the series and no gesture spans them.
        nod_axis: angle column used for nods.
        shake_axis: angle column used for shakes.
        source: ``Event.source`` of the detected events.
    """

    lowpass_hz: float = 8.0
    filter_order: int = 2
    causal: bool = False
    median_window_s: float = 2.0
    causal_median_window_s: float = 4.0
    median_rate_hz: float = 20.0
    min_swing_deg: float = 4.0
    min_prominence_deg: float = 1.5
    min_relative_prominence: float = 0.3
    min_interval_s: float = 0.1
    max_interval_s: float = 0.75
    max_interval_ratio: float = 2.0
    weak_swing_ratio: float = 0.5
    weak_rhythm_tolerance: float = 0.5
    min_extrema: int = 2
    max_duration_s: float = 1.5
    dominance_ratio: float = 2.0
    max_gap_interp_s: float = 0.25
    nod_axis: str = "pitch"
    shake_axis: str = "yaw"
    source: str = "head_motion"


@dataclass
class GazeProxyConfig:
    """One-sided head-pose proxy for gaze at the partner (see ``dyad.rewards.gaze``).

    Attributes:
        enter_deg: the head counts as facing the partner when its angular distance to the
            estimated partner direction falls to this value or below.
        exit_deg: ... and stops facing only when it exceeds this value (hysteresis, so
            jitter around one threshold does not produce a flicker of gaze events).
        hold_s: the facing state must hold this long to become a gaze event.
        min_reference_s: minimum partner speaking time (with valid head samples) needed to
            estimate the partner direction; below it no proxy is produced.
        axes: the two angle columns that span the head direction (pitch = up/down,
            yaw = left/right); roll does not move the gaze direction.
        source: ``Event.source`` of the proxy gaze events.
    """

    enter_deg: float = 10.0
    exit_deg: float = 15.0
    hold_s: float = 0.3
    min_reference_s: float = 5.0
    axes: list[str] = field(default_factory=lambda: ["pitch", "yaw"])
    source: str = "head_pose_proxy"


@dataclass
class RewardConfig:
    """Engagement reward: pace of connection events (CEs) of the agent's partner.

    Attributes:
        window_s: pace window length in seconds (the paper's 15 s). Must be a whole number
            of frames.
        alignment: where the window sits relative to the frame stamp ``tau = (t+1)*hop``:
            ``"past"`` = ``(tau - W, tau]`` (causal: computable online by a robot; default),
            ``"centred"`` = ``(tau - W/2, tau + W/2]``, ``"future"`` = ``(tau, tau + W]``.
        edge: ``"full_window"`` divides the count by ``window_s`` everywhere (the pace is
            low while the window is still filling); ``"covered"`` divides by the part of the
            window inside the dialog.
        weights: per CE type weight (a CE contributes its weight instead of 1).
        backchannel_types: event types that count as backchannels, each with its weight
            (multiplied with ``weights["backchannel"]``).
        backchannel_parties: whose backchannels count in the reward of agent A (= the pace
            of its partner B): ``"partner"`` counts only B's, ``"both"`` also A's own. The
            default ``"partner"`` keeps the agent's own actions out of its reward (reward
            hacking: an agent that is rewarded for its own laughs learns to laugh).
        joint_parties: the same choice for the joint CEs (adjacency pairs, mutual and
            directed gaze), attributed to the party that completed them. Default ``"both"``:
            they are events of the interaction, and the agent cannot produce them by its
            backchannel actions.
        adjacency_max_gap_s: a turn transition counts when the next speaker starts within
            this many seconds after the previous turn ends ...
        adjacency_max_overlap_s: ... or at most this many seconds before it ends.
        nonverbal_turn_pattern: regular expression; turns whose text matches it (only
            non-verbal tags such as ``[LAUGHTER]`` or ``[BREATHING]``, as in IEMOCAP
            transcriptions) take no part in adjacency pairs: a laugh does not take the floor,
            and it is counted once, as a backchannel. Empty = every turn takes part.
        backchannel_after_turn_s: a backchannel counts when it overlaps the partner's turn
            or starts within this many seconds after the turn ends.
        backchannel_requires_partner_turn: ``False`` counts every backchannel event
            regardless of turns (for corpora without turn annotation).
        gaze_response_s: a gaze at the partner that is not returned within this time is a
            failed mutual-gaze CE (failures are reported, never in the pace).
        gaze_source: ``"auto"``: annotated ``gaze_at_partner`` events where present, the
            head-pose proxy for a speaker with head motion but no gaze annotation;
            ``"annotations"``; ``"head_pose"`` (proxy only); ``"none"``.
        gaze_sides: ``"auto"``: mutual gaze is two-sided when both speakers have gaze in the
            dialog (annotated or proxy), else one-sided for the speaker who has it;
            ``"two"``: always two-sided (a speaker without gaze events never looked); use it
            when both speakers' gaze is observed but a dialog may be cut short (the online
            reward on a dialog so far), so the choice cannot depend on later events;
            ``"one"``: always one-sided, per speaker.
        gaze_event_type: event type of gaze-at-partner annotations.
        directed_gaze_event_type: event type of gaze at a shared object; directed gaze CEs
            are the onsets of overlaps of both speakers' such events (zero unless annotated).
        head_gestures: ``"auto"``: detect nods/shakes from head motion for a speaker with
            head motion and no annotated nod/shake; ``"annotations"``: never detect;
            ``"detector"``: always detect (annotated nods/shakes are ignored).
        detector: nod/shake detector settings.
        gaze_proxy: head-pose gaze proxy settings.
    """

    window_s: float = 15.0
    alignment: str = "past"
    edge: str = "full_window"
    weights: dict[str, float] = field(
        default_factory=lambda: {"adjacency_pair": 1.0, "mutual_gaze": 1.0, "backchannel": 1.0, "directed_gaze": 1.0}
    )
    backchannel_types: dict[str, float] = field(
        default_factory=lambda: {"laugh": 1.0, "smile": 1.0, "nod": 1.0, "shake": 1.0}
    )
    backchannel_parties: str = "partner"
    joint_parties: str = "both"
    adjacency_max_gap_s: float = 1.0
    adjacency_max_overlap_s: float = 0.5
    nonverbal_turn_pattern: str = r"^\s*(\[[^\]]+\]\s*)+$"
    backchannel_after_turn_s: float = 1.0
    backchannel_requires_partner_turn: bool = True
    gaze_response_s: float = 2.0
    gaze_source: str = "auto"
    gaze_sides: str = "auto"
    gaze_event_type: str = "gaze_at_partner"
    directed_gaze_event_type: str = "directed_gaze"
    head_gestures: str = "auto"
    detector: HeadGestureConfig = field(default_factory=HeadGestureConfig)
    gaze_proxy: GazeProxyConfig = field(default_factory=GazeProxyConfig)

    def __post_init__(self) -> None:
        validate(self)


def _choice(value: str, allowed: tuple[str, ...], name: str) -> None:
    if value not in allowed:
        raise ValueError(f"reward.{name}={value!r}: expected one of {list(allowed)}")


def validate(cfg: RewardConfig) -> RewardConfig:
    """Check a config (also one built by OmegaConf) and return it; raise ``ValueError`` naming the field."""
    _choice(cfg.alignment, ALIGNMENTS, "alignment")
    _choice(cfg.edge, EDGE_MODES, "edge")
    _choice(cfg.backchannel_parties, PARTY_FILTERS, "backchannel_parties")
    _choice(cfg.joint_parties, PARTY_FILTERS, "joint_parties")
    _choice(cfg.gaze_source, ("auto", "annotations", "head_pose", "none"), "gaze_source")
    _choice(cfg.gaze_sides, ("auto", "two", "one"), "gaze_sides")
    _choice(cfg.head_gestures, ("auto", "annotations", "detector"), "head_gestures")
    if not cfg.window_s > 0:
        raise ValueError(f"reward.window_s={cfg.window_s}: must be positive")
    unknown = set(cfg.weights) - set(CE_TYPES)
    if unknown:
        raise ValueError(f"reward.weights: unknown CE types {sorted(unknown)}; known: {list(CE_TYPES)}")
    for name in ("adjacency_max_gap_s", "adjacency_max_overlap_s", "backchannel_after_turn_s", "gaze_response_s"):
        if getattr(cfg, name) < 0:
            raise ValueError(f"reward.{name}={getattr(cfg, name)}: must be >= 0")
    try:
        re.compile(cfg.nonverbal_turn_pattern)
    except re.error as exc:
        raise ValueError(f"reward.nonverbal_turn_pattern={cfg.nonverbal_turn_pattern!r}: not a regular expression ({exc})") from None
    d = cfg.detector
    if d.min_interval_s >= d.max_interval_s:
        raise ValueError("reward.detector: min_interval_s must be < max_interval_s")
    if d.min_extrema < 2:
        raise ValueError("reward.detector.min_extrema must be >= 2 (a gesture alternates)")
    g = cfg.gaze_proxy
    if g.exit_deg < g.enter_deg:
        raise ValueError("reward.gaze_proxy: exit_deg must be >= enter_deg (hysteresis)")
    return cfg
