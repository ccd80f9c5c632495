"""The generative model of the simulated dyad: latent dynamics advanced one 25 ms frame at a time.

:class:`DyadModel` holds the latent state of both speakers (turn taking, prosody plan,
engagement, backchannels, gaze, head posture) and advances it with :meth:`DyadModel.step`.
Each step consumes one row of counter-based uniforms per speaker (``dyad.simulate.rng``),
so a frame's exogenous noise is the same whatever happened before. The step returns the
frame's synthesis controls (``CONTROL_FIELDS``: voicing, noise, f0, vowel, laugh clock,
head angles and gesture clocks) and the events and turns that started or ended.

The corpus writer and the interactive partner run this same code, so a recorded dialog and
an interactive rollout with the recorded actions are the same trajectory. The equations are
in ``docs/simulator.md``.

Examples:
    >>> from dyad.simulate.config import SimConfig
    >>> m = DyadModel(SimConfig(), seed=0, dialog_index=0, session_index=0)
    >>> out = m.step((-1, -1))
    >>> out.controls.shape
    (2, 11)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Sequence

import numpy as np

from dyad.corpus.model import Event, Turn
from dyad.simulate.behaviour import BehaviourPolicy, lognormal_from_mean_std
from dyad.simulate.config import BACKCHANNEL_TYPES, SimConfig
from dyad.simulate.rng import FrameStream, Stream

__all__ = [
    "DyadModel", "FrameOutput", "SpeakerTraits", "speaker_traits", "CONTROL_FIELDS", "STATE_FIELDS",
    "N_VOWELS", "FRICATIVE", "pseudo_text", "CONTROL_WIDTH", "frame_time",
]

#: Synthesis controls per speaker and frame (values at the frame end; see ``synthesis.py``).
CONTROL_FIELDS: tuple[str, ...] = (
    "voicing", "noise", "f0", "vowel", "laugh_t", "pitch", "roll", "yaw", "nod_t", "nod_amp", "shake_t",
)
C = {name: i for i, name in enumerate(CONTROL_FIELDS)}

#: Number of vowel filters; index ``FRICATIVE`` is the noise filter of unvoiced consonants.
N_VOWELS = 5
FRICATIVE = N_VOWELS

#: Uniform slots of one frame's CONTROL row (one purpose each, so decisions never share draws).
U = {name: i for i, name in enumerate((
    "turn_dur", "switch", "gap_kind", "gap", "turn_kind", "syl_len", "syl_vowel", "syl_onset",
    "syl_accent", "pause", "cue_laugh", "laugh_delay", "laugh_dur", "rand_laugh", "nod", "smile",
    "shake", "gaze", "gaze_end_turn", "away", "eng_1", "eng_2", "head_1", "head_2", "head_3",
    "head_4", "jitter", "shared_laugh", "shared_delay", "return_gaze", "return_delay", "stall",
))}
CONTROL_WIDTH = 32

_NORMAL = NormalDist()
_BC = {name: k for k, name in enumerate(BACKCHANNEL_TYPES)}
LAUGH, NOD, SMILE, SHAKE = (_BC[n] for n in ("laugh", "nod", "smile", "shake"))
#: Where a laugh started (``laugh_untimed``, set at its onset): inside a cue window (the timed
#: credit decides), outside every window reacting to nothing, or outside reacting to the partner.
_IN_WINDOW, _UNTIMED, _UNTIMED_REACTING = 0, 1, 2

#: Latent state of one speaker, in serialisation order (all stored as float64).
STATE_FIELDS: tuple[str, ...] = (
    "e", "in_turn", "turn_start", "turn_end", "laughable", "question", "planned", "onset",
    "last_turn_end", "cue_frame", "cue_used", "syl_kind", "syl_start", "syl_end", "syl_onset",
    "syl_vowel", "syl_accent", "pending_laugh",
    "b_start0", "b_start1", "b_start2", "b_start3", "b_end0", "b_end1", "b_end2", "b_end3",
    "a_start0", "a_start1", "a_start2", "a_start3",
    "g_start", "g_end", "pending_gaze", "away_yaw", "yaw", "pitch", "roll", "last_f0", "last_vowel", "n_turns",
    "prev_cue_frame", "prev_cue_used", "n_laughs", "last_laugh_start", "put_off_until", "pending_glance",
    "laugh_reacts", "laugh_untimed",
)

#: Fields per speaker of the earlier state formats, each a prefix of ``STATE_FIELDS``: the first
#: (before the previous cue, the laugh count and the last laugh onset were kept), the second
#: (before the last laugh onset), the third (before the put-off time and the pending laugh
#: glance), the fourth (before a laugh's reaction was deferred to its ``min_timed_laugh_s``);
#: ``load_state`` reads all of them, the missing fields take :data:`_MISSING` values.
_OLD_FORMATS = (len(STATE_FIELDS) - 8, len(STATE_FIELDS) - 5, len(STATE_FIELDS) - 4, len(STATE_FIELDS) - 2)
#: Values of fields an earlier format does not have: no previous cue, no laughs, no recent
#: laugh, not put off, no pending glance, no laugh awaiting its verdict.
_MISSING = {
    "prev_cue_frame": -(10**9), "prev_cue_used": 1, "n_laughs": 0, "last_laugh_start": -(10**9),
    "put_off_until": -(10**9), "pending_glance": 0, "laugh_reacts": 0, "laugh_untimed": 0,
}


@dataclass(frozen=True)
class SpeakerTraits:
    """Fixed per-speaker parameters, drawn once per (seed, session, speaker).

    Attributes:
        role: ``"F"`` (speaker 0) or ``"M"`` (speaker 1).
        f0_hz: base f0.
        level: speech source amplitude (``voice.speech_level`` times a level offset).
        baseline: engagement baseline (mean-reversion target).
        nod_amp_deg: amplitude of this speaker's nods.
        formant_scale: formant frequency scale of the voice.
    """

    role: str
    f0_hz: float
    level: float
    baseline: float
    nod_amp_deg: float
    formant_scale: float


def speaker_traits(cfg: SimConfig, seed: int, session_index: int, speaker: int) -> SpeakerTraits:
    """The traits of speaker 0 (female) or 1 (male) of a session (same in all its dialogs)."""
    u = FrameStream(seed, session_index, speaker, Stream.TRAIT, width=8).block(0, 1)[0]
    v, e, hd = cfg.voice, cfg.engagement, cfg.head
    if speaker == 0:
        f0 = v.f0_female_min_hz + (v.f0_female_max_hz - v.f0_female_min_hz) * u[0]
        role, scale = "F", v.formant_scale_female
    else:
        f0 = v.f0_male_min_hz + (v.f0_male_max_hz - v.f0_male_min_hz) * u[0]
        role, scale = "M", 1.0
    level = v.speech_level * 10.0 ** ((u[1] - 0.5) * v.level_spread_db / 20.0)
    q = u[2]
    if e.stratified_baselines:
        # all speakers of the corpus on one golden-ratio sequence: an even spread of temperaments
        offset = FrameStream(seed, 0, 0, Stream.LAUGH_ORDER, 4).block(0, 1)[0, 1]
        q = BehaviourPolicy.laugh_quantile(float(offset), 2, speaker, session_index)
    baseline = e.baseline_min + (e.baseline_max - e.baseline_min) * q
    nod = hd.nod_amp_min_deg + (hd.nod_amp_max_deg - hd.nod_amp_min_deg) * u[3]
    return SpeakerTraits(role, float(f0), float(level), float(baseline), float(nod), float(scale))


class SpeakerState:
    """Mutable latent state of one speaker (fields: :data:`STATE_FIELDS`)."""

    __slots__ = STATE_FIELDS

    def __init__(self, traits: SpeakerTraits) -> None:
        for name in STATE_FIELDS:
            setattr(self, name, -1)
        self.e = traits.baseline
        self.in_turn = 0
        self.laughable = self.question = self.planned = self.cue_used = 0
        self.syl_kind = self.syl_onset = self.syl_vowel = self.syl_accent = 0
        self.syl_start = self.syl_end = 0
        self.last_turn_end = -(10**9)
        self.cue_frame = self.prev_cue_frame = -(10**9)
        self.prev_cue_used = 1
        self.g_end = -1
        self.away_yaw = 20.0 if traits.role == "F" else -20.0
        self.yaw = self.away_yaw
        self.pitch = self.roll = 0.0
        self.last_f0 = traits.f0_hz
        self.last_vowel = 0
        self.n_turns = 0
        self.n_laughs = 0
        self.last_laugh_start = -(10**9)
        self.put_off_until = -(10**9)
        self.pending_glance = 0
        self.laugh_reacts = self.laugh_untimed = 0

    def to_list(self) -> list[float]:
        return [float(getattr(self, n)) for n in STATE_FIELDS]

    def load(self, values: Sequence[float]) -> None:
        for n in STATE_FIELDS[len(values):]:  # an earlier format: fields it did not keep
            setattr(self, n, _MISSING[n])
        for n, v in zip(STATE_FIELDS, values):
            fv = float(v)
            setattr(self, n, int(fv) if (n not in _FLOAT_FIELDS) else fv)


_FLOAT_FIELDS = frozenset({"e", "away_yaw", "yaw", "pitch", "roll", "last_f0"})


@dataclass
class FrameOutput:
    """What one frame of the model produced.

    Attributes:
        frame: the frame index.
        controls: float64 (2, len(CONTROL_FIELDS)) synthesis controls at the frame end.
        started: ``(speaker, Event)`` for events that start in this frame (``end == start``:
            the end is not known yet).
        ended: ``(speaker, Event)`` for events whose last frame was the previous one.
        turn_started: ``(speaker, Turn)`` turns starting in this frame (``end`` = planned end).
        turn_ended: ``(speaker, Turn)`` turns whose last frame was the previous one.
        engagement: (2,) latent engagement after the frame.
    """

    frame: int
    controls: np.ndarray
    started: list[tuple[int, Event]] = field(default_factory=list)
    ended: list[tuple[int, Event]] = field(default_factory=list)
    turn_started: list[tuple[int, Turn]] = field(default_factory=list)
    turn_ended: list[tuple[int, Turn]] = field(default_factory=list)
    engagement: np.ndarray | None = None


def frame_time(frame: int, hop: float) -> float:
    """The time in seconds of a frame boundary, ``frame * hop`` rounded to 1e-9 s.

    ``101 * 0.025`` is ``2.5250000000000004`` in floating point; rounding gives the double
    nearest to the decimal value (``2.525``), the same a reader gets from a text file, so event
    times of the step API, the recording and a read-back corpus agree exactly.

    Examples:
        >>> frame_time(101, 0.025)
        2.525
    """
    return round(frame * hop, 9)


_CONSONANTS = "ptkmnslrdgbvhfwj"
_VOWELS = "aeiou"


def pseudo_text(seed: int, dialog_index: int, speaker: int, start_frame: int, duration_s: float, rate_hz: float) -> str:
    """Deterministic pseudo-words for a turn (two syllables per word), for transcripts."""
    n_syl = max(1, int(round(duration_s * rate_hz)))
    h = (seed * 1_000_003 + dialog_index * 7919 + speaker * 104_729 + start_frame * 2_654_435_761) & 0xFFFFFFFFFFFF
    words: list[str] = []
    syl: list[str] = []
    for k in range(n_syl):
        h = (h * 6364136223846793005 + 1442695040888963407) & 0xFFFFFFFFFFFFFFFF
        syl.append(_CONSONANTS[(h >> 33) % len(_CONSONANTS)] + _VOWELS[(h >> 45) % len(_VOWELS)])
        if len(syl) == 2 or k == n_syl - 1:
            words.append("".join(syl))
            syl = []
    return " ".join(words)


class DyadModel:
    """Latent dynamics of both speakers of one dialog.

    Args:
        cfg: the simulator config.
        seed: corpus seed.
        dialog_index: global index of the dialog (keys its noise streams).
        session_index: index of the session (keys the speakers' traits).
        action_names: names of the agent's action indices (index 0 = ``"none"``); default
            ``cfg.action_names``.
        controls: compute the synthesis controls (prosody, head angles). ``False`` is the
            latent-only path (about a quarter faster): turns, events and engagement are the
            same, ``FrameOutput.controls`` is zeros and the state's synthesis fields
            (syllable plan, f0, head angles) are not advanced, so such a run cannot feed the
            synthesiser.

    Examples:
        >>> from dyad.simulate.config import SimConfig
        >>> m = DyadModel(SimConfig(), 0, 0, 0)
        >>> for _ in range(400):
        ...     out = m.step((-1, -1))
        >>> m.frame
        400
    """

    def __init__(
        self,
        cfg: SimConfig,
        seed: int,
        dialog_index: int,
        session_index: int,
        action_names: Sequence[str] | None = None,
        controls: bool = True,
    ) -> None:
        self.cfg = cfg
        self.with_controls = bool(controls)
        self.seed = int(seed)
        self.dialog_index = int(dialog_index)
        self.session_index = int(session_index)
        self.action_names = tuple(cfg.action_names if action_names is None else action_names)
        if not self.action_names or self.action_names[0] != "none":
            raise ValueError(f"action_names must start with 'none', got {self.action_names}")
        bad = [n for n in self.action_names[1:] if n not in _BC]
        if bad:
            raise ValueError(f"action names {bad} are not simulated backchannels {list(BACKCHANNEL_TYPES)}")
        #: index of the backchannel type each action index turns on (-1 for "none")
        self._action_type = [-1] + [_BC[n] for n in self.action_names[1:]]
        self._controlled = frozenset(self._action_type[1:])
        self.traits = (speaker_traits(cfg, seed, session_index, 0), speaker_traits(cfg, seed, session_index, 1))
        self.noise = (
            FrameStream(seed, dialog_index, 0, Stream.CONTROL, CONTROL_WIDTH),
            FrameStream(seed, dialog_index, 1, Stream.CONTROL, CONTROL_WIDTH),
        )
        self.behaviour = BehaviourPolicy(cfg)
        #: per speaker, (offset, stride, slot) of the stratified laugh-duration quantiles
        #: (used only with ``laugh.duration_sampling="stratified"``)
        #: (``BehaviourPolicy.laugh_quantile``): the corpus's laughs interleave in one sequence
        self.laugh_order = tuple(
            (float(FrameStream(seed, 0, 0, Stream.LAUGH_ORDER, 4).block(0, 1)[0, 0]),
             2 * cfg.sessions * cfg.dialogs_per_session, 2 * self.dialog_index + i)
            for i in (0, 1)
        )
        self._precompute()
        self.reset()

    # ------------------------------------------------------------------ setup
    def _precompute(self) -> None:
        cfg, hop = self.cfg, self.cfg.hop_s
        self.hop = hop
        f = lambda s: int(round(s / hop))  # noqa: E731 - seconds -> frames
        t = cfg.turns
        self._lead = max(1, f(t.plan_lead_s))
        self._first = f(t.first_turn_s)
        self._turn_mu = math.log(t.median_s)
        self._min_turn, self._max_turn = max(1, f(t.min_s)), max(1, f(t.max_s))
        self._syl_frames = 1.0 / (t.syllable_rate_hz * hop)
        self._pause_max = max(1, f(t.pause_max_s))
        v = cfg.voice
        self._cue = max(1, f(v.cue_s))
        e = cfg.engagement
        self._cue_pre, self._cue_post = f(e.cue_pre_s), f(e.cue_post_s)
        self._long = f(e.long_laugh_s)
        #: a laugh is credited as timed at its ``_min_timed``-th frame (1: at its onset)
        self._min_timed = max(1, f(e.min_timed_laugh_s))
        self._put_off = max(1, f(e.put_off_s))
        self._stall = f(e.stall_extra_s)
        self._react = f(e.mistimed_after_turn_s)
        self._glance = max(1, f(cfg.gaze.laugh_glance_s))
        self._shared_delay = e.shared_laugh_delay_max_s / hop
        #: a laugh starting at most this many frames after the partner's laugh onset laughs
        #: along (the latest frame a shared-laugh reply can start: the reply is drawn when the
        #: laugh is credited, ``min_timed_laugh_s`` after its onset, to start at
        #: ``credit + 1 + int(u * delay)``)
        self._along = self._min_timed + int(math.ceil(self._shared_delay))
        self._return_delay = e.return_gaze_delay_max_s / hop
        self._decay = hop / e.tau_s
        self._diff = e.noise_std * math.sqrt(hop)
        self._listen = f(cfg.backchannels.listen_window_s)
        g = cfg.gaze
        self._yaw_alpha = 1.0 - math.exp(-hop / g.turn_time_s)
        hd = cfg.head
        self._drift_a = hop / hd.drift_tau_s
        self._drift_s = hd.drift_std_deg * math.sqrt(2.0 * hop / hd.drift_tau_s)

    def reset(self) -> None:
        """Back to the first frame of the dialog."""
        self.t = 0
        self.sp = [SpeakerState(self.traits[0]), SpeakerState(self.traits[1])]

    @property
    def frame(self) -> int:
        """Index of the next frame to be simulated."""
        return self.t

    def engagement(self) -> np.ndarray:
        return np.array([self.sp[0].e, self.sp[1].e], dtype=np.float64)

    # -------------------------------------------------------------- state I/O
    def state_vector(self) -> np.ndarray:
        """The full latent state at the start of the next frame, as float64 (1 + 2 * len(STATE_FIELDS),)."""
        return np.array([float(self.t)] + self.sp[0].to_list() + self.sp[1].to_list(), dtype=np.float64)

    def load_state(self, vec: np.ndarray) -> None:
        n = len(STATE_FIELDS)
        if len(vec) in tuple(1 + 2 * k for k in _OLD_FORMATS):
            n = (len(vec) - 1) // 2  # a state of an earlier format: still readable
        elif len(vec) != 1 + 2 * n:
            raise ValueError(f"state vector has {len(vec)} values, expected {1 + 2 * n}")
        self.t = int(vec[0])
        self.sp[0].load(vec[1 : 1 + n])
        self.sp[1].load(vec[1 + n :])

    # -------------------------------------------------------------- dynamics
    def _rate(self, s: SpeakerState) -> float:
        """Engagement factor multiplying all rates of a speaker (times ``put_off_factor`` while put off)."""
        e = self.cfg.engagement
        f = min(e.max_rate_factor, (s.e / e.reference) ** e.rate_exponent)
        return f * e.put_off_factor if self.t < s.put_off_until else f

    def _put_off_now(self, p: SpeakerState, t: int, u: tuple[list[float], list[float]]) -> None:
        """A mistimed or overlong laugh puts ``p`` off: it looks away now (a gaze at the laugher
        ends with this frame, a pending one is dropped), its rates are damped for ``put_off_s``
        and, if it was not put off already, a planned turn exchange stalls (the next onset
        already planned, by either speaker, comes no sooner than a slow gap after the
        current turn's end, plus ``stall_extra_s``)."""
        if t >= p.put_off_until and self.cfg.engagement.put_off_stalls_exchange:
            for r in (0, 1):
                sr = self.sp[r]
                if not sr.in_turn and sr.onset > t:
                    holder = self.sp[1 - r]
                    end = holder.turn_end if holder.in_turn else t
                    sr.onset = max(sr.onset, end + self._stall + self._slow_gap(u[r][U["stall"]]))
        p.put_off_until = max(p.put_off_until, t + self._put_off)
        if p.g_start >= 0 and p.g_end > t:
            p.g_end = t  # ``_gaze`` closes it in this frame: the look's last frame was t - 1
        p.pending_gaze = -1
        p.pending_glance = 0

    def _lognormal_frames(self, median_s: float, sigma: float, u: float) -> int:
        u = min(max(u, 1e-12), 1.0 - 1e-12)
        return int(round(median_s * math.exp(sigma * _NORMAL.inv_cdf(u)) / self.hop))

    def step(self, actions: Sequence[int] = (-1, -1)) -> FrameOutput:
        """Advance one frame.

        Args:
            actions: per speaker, the action index (``0`` = none, else the backchannel
                ``action_names[a]`` is on during this frame) or ``-1`` to follow the
                behaviour policy.

        Returns:
            The frame's :class:`FrameOutput`.
        """
        if len(actions) != 2:
            raise ValueError(f"actions must have one entry per speaker (2), got {len(actions)}")
        t = self.t
        cfg = self.cfg
        sp = self.sp
        u = (self.noise[0].frame(t).tolist(), self.noise[1].frame(t).tolist())
        out = FrameOutput(t, (np.empty if self.with_controls else np.zeros)((2, len(CONTROL_FIELDS)), dtype=np.float64))
        hop = self.hop

        # 1. turns whose last frame was t-1 end now
        ended_turn = [False, False]
        for i in (0, 1):
            s = sp[i]
            if s.in_turn and t >= s.turn_end:
                s.in_turn = 0
                s.last_turn_end = t
                ended_turn[i] = True
                out.turn_ended.append((i, self._turn(i, s.turn_start, s.turn_end)))

        # a laughable cue nobody laughed at: the joke fell flat (the current and the previous
        # cue each get their own window)
        for i in (0, 1):
            s = sp[i]
            if t == s.cue_frame + self._cue_post + 1 and not s.cue_used:
                s.cue_used = 1
                s.e = s.e - cfg.engagement.missed_cue_loss * s.e
            if t == s.prev_cue_frame + self._cue_post + 1 and not s.prev_cue_used:
                s.prev_cue_used = 1
                s.e = s.e - cfg.engagement.missed_cue_loss * s.e

        # 2. planned turn onsets; a speaker still laughing beyond long_laugh_s does not take
        # the floor: the partner goes on instead, after a slow gap (no adjacency pair)
        for i in (0, 1):
            s = sp[i]
            if not s.in_turn and s.onset >= 0 and t >= s.onset:
                q = sp[1 - i]
                if s.a_start0 >= 0 and t - s.a_start0 >= self._long and cfg.engagement.long_laugh_yields_floor:
                    s.onset = -1
                    if not q.in_turn and q.onset < 0:
                        q.onset = t + 1 + self._slow_gap(u[1 - i][U["stall"]])
                else:
                    self._start_turn(i, t, u[i], out)

        # 3. backchannels: behaviour proposals, the agent's override, engagement response.
        for i in (0, 1):
            self._backchannels(i, t, u, int(actions[i]), ended_turn[1 - i], out)
        # a laugh's reaction to the partner (the glance, laughing along, the faux pas) takes
        # effect once it has lasted min_timed_laugh_s, like the timed credit: a shorter flick
        # is no laugh the partner reacts to. After both speakers' backchannels, so that two
        # laughs starting in the same frame are treated alike.
        for i in (0, 1):
            s = sp[i]
            if s.a_start0 >= 0 and t - s.a_start0 == self._min_timed - 1:
                self._laugh_verdict(i, t, s, sp[1 - i], u)

        # 4. plan who speaks next, plan_lead before a turn ends
        for i in (0, 1):
            s = sp[i]
            if s.in_turn and not s.planned and t >= s.turn_end - self._lead:
                s.planned = 1
                self._plan_next(i, t, u)
        if not sp[0].in_turn and not sp[1].in_turn and sp[0].onset < 0 and sp[1].onset < 0:
            k = 0 if u[0][U["switch"]] < 0.5 else 1
            if t == 0:
                sp[k].onset = self._first
            else:
                sp[k].onset = t + 1 + self._slow_gap(u[k][U["gap"]])

        # 5. gaze, engagement diffusion, synthesis controls
        for i in (0, 1):
            self._gaze(i, t, u[i], ended_turn[i], out)
        for i in (0, 1):
            s = sp[i]
            z = math.sqrt(-2.0 * math.log(1.0 - u[i][U["eng_1"]])) * math.cos(2.0 * math.pi * u[i][U["eng_2"]])
            e = s.e + (self.traits[i].baseline - s.e) * self._decay + self._diff * z
            s.e = 0.0 if e < 0.0 else (1.0 if e > 1.0 else e)
            if self.with_controls:
                self._controls(i, t, u[i], out.controls[i])
        out.engagement = self.engagement()
        self.t = t + 1
        return out

    # ------------------------------------------------------------------ turns
    def _turn(self, i: int, start: int, end: int) -> Turn:
        hop = self.hop
        text = pseudo_text(self.seed, self.dialog_index, i, start, (end - start) * hop, self.cfg.turns.syllable_rate_hz)
        return Turn(frame_time(start, hop), frame_time(end, hop), text, "")

    def _start_turn(self, i: int, t: int, u: list[float], out: FrameOutput) -> None:
        s, tc = self.sp[i], self.cfg.turns
        d = self._lognormal_frames(tc.median_s, tc.sigma, u[U["turn_dur"]])
        d = min(max(d, self._min_turn), self._max_turn)
        s.in_turn, s.turn_start, s.turn_end, s.planned, s.onset = 1, t, t + d, 0, -1
        k = u[U["turn_kind"]]
        s.laughable = int(k < tc.p_laughable)
        s.question = int((not s.laughable) and (k - tc.p_laughable) / (1.0 - tc.p_laughable) < tc.p_question)
        if s.laughable:
            # the previous cue's window may still be open (a quick laughable turn after a hold):
            # keep it, so a laugh at it is still timed and a miss still costs
            s.prev_cue_frame, s.prev_cue_used = s.cue_frame, s.cue_used
            s.cue_frame, s.cue_used = s.turn_end, 0
        s.syl_end = t  # a new syllable starts now
        s.n_turns += 1
        out.turn_started.append((i, Turn(frame_time(t, self.hop), frame_time(t + d, self.hop), "", "")))

    def _slow_gap(self, u: float) -> int:
        tc = self.cfg.turns
        return int(round(tc.slow_gap_min_s / self.hop)) + self._lognormal_frames(tc.slow_gap_median_s, tc.slow_gap_sigma, u)

    def _plan_next(self, h: int, t: int, u: tuple[list[float], list[float]]) -> None:
        tc = self.cfg.turns
        s = self.sp[h]
        r = 1 - h
        sr = self.sp[r]
        if u[h][U["switch"]] < tc.p_switch:
            if sr.in_turn or sr.onset >= 0:
                return
            ur = u[r]
            # smooth turn exchange is joint work: the current speaker's engagement counts too
            e_joint = (1.0 - tc.p_quick_holder_weight) * sr.e + tc.p_quick_holder_weight * s.e
            p = tc.p_quick + tc.p_quick_slope * (e_joint - self.cfg.engagement.reference)
            p = min(tc.p_quick_max, max(tc.p_quick_min, p))
            if t < sr.put_off_until or t < s.put_off_until:
                # put off: the answer comes slowly (a put-off speaker yields the turn poorly too)
                p = max(tc.p_quick_min, p * self.cfg.engagement.put_off_factor)
            if ur[U["gap_kind"]] < p:
                gap = int(round((tc.quick_gap_min_s + (tc.quick_gap_max_s - tc.quick_gap_min_s) * ur[U["gap"]]) / self.hop))
            else:
                gap = self._slow_gap(ur[U["gap"]])
            sr.onset = max(t + 1, s.turn_end + gap)
        else:
            pause = self._lognormal_frames(tc.hold_pause_median_s, tc.slow_gap_sigma, u[h][U["gap"]])
            s.onset = s.turn_end + max(1, pause)

    # ------------------------------------------------------------ backchannels
    def _backchannels(
        self, i: int, t: int, uu: tuple[list[float], list[float]], action: int, partner_turn_ended: bool, out: FrameOutput
    ) -> None:
        s, p = self.sp[i], self.sp[1 - i]
        rate = self._rate(s)
        listening = (not s.in_turn) and (p.in_turn or t < p.last_turn_end + self._listen)
        proposed = self.behaviour.propose(self, s, p, t, uu[i], rate, listening, partner_turn_ended)
        if action >= len(self._action_type) or action < -1:
            raise ValueError(f"speaker {i}: action {action} out of range for actions {self.action_names}")
        on_type = self._action_type[action] if action >= 0 else -1
        hop = self.hop
        for k in (LAUGH, NOD, SMILE, SHAKE):
            if action >= 0 and k in self._controlled:
                active = on_type == k
            else:
                active = proposed[k]
            a_name = f"a_start{k}"
            a_start = getattr(s, a_name)
            if active and a_start < 0:
                setattr(s, a_name, t)
                out.started.append((i, Event(BACKCHANNEL_TYPES[k], frame_time(t, hop), frame_time(t, hop), "simulator", 0.0)))
                self._respond(i, k, t, s, p, uu[1 - i])
            elif not active and a_start >= 0:
                setattr(s, a_name, -1)
                out.ended.append((i, Event(BACKCHANNEL_TYPES[k], frame_time(a_start, hop), frame_time(t, hop), "simulator", 0.0)))
            if k == LAUGH and s.a_start0 >= 0 and t - s.a_start0 == self._min_timed - 1:
                self._credit_timed(t, s, p, uu[1 - i])
        # an overlong laugh wears the partner's engagement down and puts it off while it lasts
        if s.a_start0 >= 0 and t - s.a_start0 >= self._long:
            p.e = max(0.0, p.e - self.cfg.engagement.long_laugh_loss_per_s * hop)
            self._put_off_now(p, t, uu)

    def _respond(self, i: int, k: int, t: int, s: SpeakerState, p: SpeakerState, up: list[float]) -> None:
        """The partner's response to a backchannel of speaker ``i`` starting at ``t``.

        ``up`` is the partner's row of uniforms for this frame.
        """
        e = self.cfg.engagement
        if k == LAUGH:
            in_prev = p.prev_cue_frame - self._cue_pre <= t <= p.prev_cue_frame + self._cue_post
            in_cur = p.cue_frame - self._cue_pre <= t <= p.cue_frame + self._cue_post
            # a listener's laugh while the partner speaks or just after its turn reacts to it
            reacting = (not s.in_turn) and (bool(p.in_turn) or t < p.last_turn_end + self._react)
            # one glances at the person whose words one laughs at (not for the laugh's whole
            # length); a laugh in a silence or at one's own words is no reaction to the partner
            # and draws no look. The glance waits for the laugh's verdict (``_laugh_verdict``).
            s.laugh_reacts = int(in_prev or in_cur or reacting)
            # a laugh that starts inside a cue window earns the timed credit once it has
            # lasted min_timed_laugh_s (``_credit_timed``); one outside every window laughs
            # along or is mistimed (``_laugh_verdict``)
            s.laugh_untimed = _IN_WINDOW if (in_prev or in_cur) else (_UNTIMED_REACTING if reacting else _UNTIMED)
        elif k in (NOD, SMILE) and p.in_turn:
            p.e = p.e + e.backchannel_gain * (1.0 - p.e)

    def _laugh_verdict(self, i: int, t: int, s: SpeakerState, p: SpeakerState, u: tuple[list[float], list[float]]) -> None:
        """The partner's reaction to a laugh of ``s`` that has lasted ``min_timed_laugh_s`` at ``t``.

        Where the laugh started was recorded at its onset (``laugh_reacts``, ``laugh_untimed``,
        by ``_respond``); a laugh that ends sooner has none of these effects and is no laugh
        for the partner's laughing along either (``last_laugh_start`` is set here).

        A laugh outside every cue window *laughs along* when the partner's laugh it joins
        counts: the partner is laughing now with a laugh that started no later (so it has
        lasted ``min_timed_laugh_s`` too; two laughs starting in the same frame laugh along
        with each other), or the partner's last such laugh started at most ``_along`` frames
        before this one (the reply window of a timed laugh). Otherwise, if it reacts to the
        partner, it is mistimed.
        """
        e = self.cfg.engagement
        t0 = s.a_start0
        if s.laugh_reacts and s.g_start < 0 and s.pending_gaze < 0:
            s.pending_gaze = t
            s.pending_glance = 1
        if s.laugh_untimed != _IN_WINDOW:
            if (0 <= p.a_start0 <= t0) or t0 - p.last_laugh_start <= self._along:
                # no faux pas, and shared laughter engages the one who laughed first
                p.e = p.e + e.shared_laugh_gain * (1.0 - p.e)
            elif s.laugh_untimed == _UNTIMED_REACTING:
                p.e = p.e - e.mistimed_laugh_loss * p.e
                self._put_off_now(p, t, u)
        s.last_laugh_start = t0
        s.laugh_reacts = s.laugh_untimed = 0

    def _credit_timed(self, t: int, s: SpeakerState, p: SpeakerState, up: list[float]) -> None:
        """The timed-laugh credit of a laugh of ``s`` that has lasted ``min_timed_laugh_s`` at frame ``t``.

        The laugh earns it when its first ``min_timed_laugh_s`` all lie inside one of the
        partner's unused cue windows: it started inside the window and the window is still
        open at ``t`` (a laugh started in a window's last frames, or a shorter one, earns
        nothing and leaves the window unused; if it closes unused, the cue was missed). The
        window's state and the laugh's onset (``a_start0``) are in the state vector, so this
        needs no state of its own. ``up`` is the partner's row of uniforms for frame ``t``.
        """
        e = self.cfg.engagement
        t0 = s.a_start0
        # the older open cue is credited first: it has happened, the newer one may not have yet
        if not p.prev_cue_used and p.prev_cue_frame - self._cue_pre <= t0 and t <= p.prev_cue_frame + self._cue_post:
            p.prev_cue_used = 1
        elif not p.cue_used and p.cue_frame - self._cue_pre <= t0 and t <= p.cue_frame + self._cue_post:
            p.cue_used = 1
        else:
            return
        p.e = p.e + e.good_laugh_gain * (1.0 - p.e)
        rate = self._rate(p)
        # shared laughter and a returned gaze: the partner's immediate reply to a timed laugh
        if up[U["shared_laugh"]] < min(1.0, e.p_shared_laugh * rate) and p.b_end0 < t and p.pending_laugh < 0:
            p.pending_laugh = t + 1 + int(up[U["shared_delay"]] * self._shared_delay)
        if up[U["return_gaze"]] < min(1.0, e.p_return_gaze * rate) and p.g_start < 0 and p.pending_gaze < 0:
            p.pending_gaze = t + 1 + int(up[U["return_delay"]] * self._return_delay)

    # ------------------------------------------------------------------- gaze
    def _gaze(self, i: int, t: int, u: list[float], own_turn_ended: bool, out: FrameOutput) -> None:
        s, g = self.sp[i], self.cfg.gaze
        hop = self.hop
        if s.g_start >= 0 and s.pending_gaze >= 0:
            s.pending_gaze = -1  # already looking
            s.pending_glance = 0
        if s.g_start >= 0 and t >= s.g_end:
            out.ended.append((i, Event("gaze_at_partner", frame_time(s.g_start, hop), frame_time(t, hop), "simulator", 0.0)))
            s.g_start = -1
            a = u[U["away"]]
            side = 1.0 if a < 0.5 else -1.0
            s.away_yaw = side * (g.away_min_deg + (g.away_max_deg - g.away_min_deg) * (2.0 * a - (0.0 if a < 0.5 else 1.0)))
        if s.g_start < 0:
            rate = self._rate(s)
            p_on = g.on_rate_hz * rate * (1.0 if s.in_turn else g.listener_factor) * hop
            x = u[U["gaze"]]
            v = -1.0
            glance = False
            if 0 <= s.pending_gaze <= t:
                v = u[U["gaze_end_turn"]]
                glance = bool(s.pending_glance)
            elif x < p_on:
                v = x / p_on
            elif own_turn_ended:
                p_end = min(1.0, g.p_turn_end * rate)
                y = u[U["gaze_end_turn"]]
                if y < p_end:
                    v = y / p_end
            if v >= 0.0:
                s.pending_gaze = -1
                s.pending_glance = 0
                s.g_start = t
                s.g_end = t + (self._glance if glance else max(1, self._lognormal_frames(g.median_s, g.sigma, v)))
                out.started.append((i, Event("gaze_at_partner", frame_time(t, hop), frame_time(t, hop), "simulator", 0.0)))

    # --------------------------------------------------------------- controls
    def _controls(self, i: int, t: int, u: list[float], c: np.ndarray) -> None:
        s, tr, cfg = self.sp[i], self.traits[i], self.cfg
        v = cfg.voice
        voicing = noise = 0.0
        f0 = s.last_f0
        vowel = s.last_vowel
        laugh_t = -1.0
        if s.a_start0 >= 0:
            lg = cfg.laugh
            laugh_t = (t - s.a_start0) * self.hop
            voicing = lg.level
            noise = lg.level * lg.breathiness
            f0 = tr.f0_hz * lg.pitch_factor * (1.0 - lg.pitch_decline * min(1.0, laugh_t))
            vowel = 0
        elif s.in_turn:
            tc = cfg.turns
            in_cue = t >= s.turn_end - self._cue
            if t >= s.syl_end:
                s.syl_start = t
                x = u[U["pause"]]
                if x < tc.p_pause and t > s.turn_start and not in_cue:
                    s.syl_kind = 0
                    s.syl_end = t + 1 + int(x / tc.p_pause * self._pause_max)
                else:
                    s.syl_kind = 1
                    n = max(3, int(round(self._syl_frames * (0.6 + 0.8 * u[U["syl_len"]]))))
                    y = u[U["syl_onset"]]
                    s.syl_onset = (1 + int(2.0 * y / tc.p_unvoiced_onset)) if y < tc.p_unvoiced_onset else 0
                    s.syl_onset = min(s.syl_onset, n - 2)
                    s.syl_end = t + n
                    s.syl_vowel = min(N_VOWELS - 1, int(u[U["syl_vowel"]] * N_VOWELS))
                    s.syl_accent = int(u[U["syl_accent"]] < tc.p_accent)
            if s.syl_kind == 1:
                k = t - s.syl_start
                tau = (t - s.turn_start) / max(1, s.turn_end - s.turn_start)
                f0 = tr.f0_hz * (1.0 - v.declination * tau) * (1.0 + v.jitter * (u[U["jitter"]] - 0.5))
                if k < s.syl_onset:
                    noise = tr.level * v.frication
                    vowel = FRICATIVE
                else:
                    nv = (s.syl_end - s.syl_start) - s.syl_onset
                    env = math.sin(math.pi * (k - s.syl_onset + 0.5) / nv)
                    voicing = tr.level * env
                    if s.syl_accent:
                        voicing *= 10.0 ** (v.accent_db / 20.0)
                        f0 *= 1.0 + v.accent_rise * env
                    noise = v.aspiration * voicing
                    vowel = s.syl_vowel
                if in_cue and (s.laughable or s.question):
                    r = (t - (s.turn_end - self._cue) + 1) / self._cue
                    if s.laughable:
                        f0 *= 1.0 + v.cue_pitch_rise * r
                        g = 10.0 ** (v.cue_intensity_db * r / 20.0)
                        voicing *= g
                        noise *= g
                    else:
                        f0 *= 1.0 + v.question_pitch_rise * r
        s.last_f0 = f0
        s.last_vowel = vowel
        # head: gaze target, slow posture drift, gesture clocks
        hd = cfg.head
        target = 0.0 if s.g_start >= 0 else s.away_yaw
        s.yaw = s.yaw + (target - s.yaw) * self._yaw_alpha
        z1 = math.sqrt(-2.0 * math.log(1.0 - u[U["head_1"]])) * math.cos(2.0 * math.pi * u[U["head_2"]])
        z2 = math.sqrt(-2.0 * math.log(1.0 - u[U["head_3"]])) * math.cos(2.0 * math.pi * u[U["head_4"]])
        s.pitch = s.pitch - s.pitch * self._drift_a + self._drift_s * z1
        s.roll = s.roll - s.roll * self._drift_a + 0.5 * self._drift_s * z2
        c[0] = voicing
        c[1] = noise
        c[2] = f0
        c[3] = vowel
        c[4] = laugh_t
        c[5] = s.pitch
        c[6] = s.roll
        c[7] = s.yaw
        c[8] = (t - s.a_start1) * self.hop if s.a_start1 >= 0 else -1.0
        c[9] = tr.nod_amp_deg
        c[10] = (t - s.a_start3) * self.hop if s.a_start3 >= 0 else -1.0
