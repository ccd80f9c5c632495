"""Configuration of the simulated dyad (``conf/simulate.yaml`` and ``conf/corpus/simulated.yaml``).

Every rate, window, gain and default of the generative model is a field here; the equations
that use them are in ``docs/simulator.md``. Rates named ``*_rate_hz`` are hazards in events
per second at the reference engagement ``engagement.reference``; they are multiplied by the
speaker's engagement factor ``min(max_rate_factor, (e / reference) ** rate_exponent)`` (quartic
and capped at 4 by default; see :class:`EngagementConfig`), not scaled linearly.

Examples:
    >>> cfg = SimConfig(sessions=2, dialogs_per_session=1, minutes=0.5, seed=7)
    >>> cfg.frames_per_dialog
    1200
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any, Mapping

__all__ = [
    "TurnConfig", "VoiceConfig", "LaughConfig", "BackchannelConfig", "GazeConfig",
    "EngagementConfig", "HeadConfig", "AudioConfig", "SimConfig", "SimulatedCorpusConfig",
    "SimulateAppConfig", "sim_config_from", "config_hash", "BACKCHANNEL_TYPES",
]

#: Backchannel event types the simulator produces (and an action space can control).
BACKCHANNEL_TYPES: tuple[str, ...] = ("laugh", "nod", "smile", "shake")


@dataclass
class TurnConfig:
    """Turn taking: alternating turns with log-normal durations and engagement-dependent gaps.

    Attributes:
        median_s: median turn duration (log-normal).
        sigma: log-normal shape of turn durations.
        min_s: shortest turn.
        max_s: longest turn.
        p_switch: probability that the next turn is the other speaker's (else the same
            speaker goes on after a pause: no adjacency pair).
        p_laughable: probability that a turn is laughable (ends with the laughable cue).
        p_question: probability that a non-laughable turn ends with a question rise (a pitch
            rise without the intensity burst: a distractor for the cue detector).
        plan_lead_s: the next speaker plans its onset this long before the turn ends
            (bounds the overlap).
        quick_gap_min_s: a quick response starts between this (negative = overlap) ...
        quick_gap_max_s: ... and this many seconds after the turn end (uniform).
        slow_gap_min_s: a slow response waits at least this long ...
        slow_gap_median_s: ... plus a log-normal extra with this median ...
        slow_gap_sigma: ... and this shape.
        p_quick: probability of a quick response at the reference engagement; it changes by
            ``p_quick_slope`` per unit of the joint engagement above the reference.
        p_quick_slope: see ``p_quick``.
        p_quick_holder_weight: the joint engagement is ``(1 - w) * e_responder + w *
            e_current_speaker`` (a smooth exchange needs both: a disengaged speaker gives
            weak turn-yielding cues).
        p_quick_min: lower clip of the quick-response probability.
        p_quick_max: upper clip of the quick-response probability.
        hold_pause_median_s: median pause before the same speaker's next turn (log-normal,
            shape ``slow_gap_sigma``).
        first_turn_s: onset of the first turn of a dialog.
        syllable_rate_hz: mean syllable rate inside turns.
        p_unvoiced_onset: probability that a syllable starts with an unvoiced consonant.
        p_accent: probability that a syllable carries a pitch accent.
        p_pause: probability of a short pause instead of a syllable inside a turn.
        pause_max_s: longest pause inside a turn (uniform from one frame).
    """

    median_s: float = 1.4
    sigma: float = 0.6
    min_s: float = 0.6
    max_s: float = 10.0
    p_switch: float = 0.7
    p_laughable: float = 0.34
    p_question: float = 0.3
    plan_lead_s: float = 0.5
    quick_gap_min_s: float = -0.25
    quick_gap_max_s: float = 0.55
    slow_gap_min_s: float = 0.6
    slow_gap_median_s: float = 0.55
    slow_gap_sigma: float = 0.5
    p_quick: float = 0.97
    p_quick_slope: float = 1.5
    p_quick_holder_weight: float = 0.5
    p_quick_min: float = 0.05
    p_quick_max: float = 0.97
    hold_pause_median_s: float = 0.7
    first_turn_s: float = 0.5
    syllable_rate_hz: float = 4.5
    p_unvoiced_onset: float = 0.55
    p_accent: float = 0.25
    p_pause: float = 0.05
    pause_max_s: float = 0.3


@dataclass
class VoiceConfig:
    """Voice and prosody of each speaker (source-filter synthesis).

    Attributes:
        f0_female_min_hz: a female speaker's base f0 is uniform between this ...
        f0_female_max_hz: ... and this (drawn once per speaker).
        f0_male_min_hz: the same for a male speaker ...
        f0_male_max_hz: ... (speaker index 0 is female, 1 is male, as in IEMOCAP sessions).
        formant_scale_female: female formants are the male table times this.
        declination: relative f0 drop from the start to the end of a turn.
        accent_rise: relative f0 rise on an accented syllable.
        accent_db: intensity boost of an accented syllable.
        jitter: relative f0 perturbation per frame (uniform, +-jitter/2).
        cue_s: length of the laughable cue at the end of a laughable turn.
        cue_pitch_rise: relative f0 rise reached at the end of the cue (linear ramp).
        cue_intensity_db: intensity burst reached at the end of the cue (linear ramp in dB).
        question_pitch_rise: relative f0 rise at the end of a question turn (no burst).
        speech_level: peak linear amplitude of the voice source of a syllable.
        level_spread_db: per-speaker level offset, uniform in +-this/2.
        aspiration: breath noise mixed into voiced frames, relative to the voicing amplitude.
        frication: noise amplitude of unvoiced consonants, relative to ``speech_level``.
    """

    f0_female_min_hz: float = 175.0
    f0_female_max_hz: float = 235.0
    f0_male_min_hz: float = 95.0
    f0_male_max_hz: float = 135.0
    formant_scale_female: float = 1.17
    declination: float = 0.15
    accent_rise: float = 0.18
    accent_db: float = 3.0
    jitter: float = 0.02
    cue_s: float = 0.5
    cue_pitch_rise: float = 0.5
    cue_intensity_db: float = 8.0
    question_pitch_rise: float = 0.25
    speech_level: float = 0.08
    level_spread_db: float = 4.0
    aspiration: float = 0.04
    frication: float = 0.35


@dataclass
class LaughConfig:
    """Laughs: durations (log-normal, calibrated to the paper's human figures) and their sound.

    Attributes:
        duration_mean_s: mean laugh duration (paper: 0.95 s).
        duration_std_s: standard deviation of laugh durations (paper: 0.89 s).
        duration_min_s: laughs are at least this long.
        duration_max_s: laughs are truncated here (paper: longest human laugh 9.17 s).
        burst_rate_hz: rate of the voiced "ha" bursts inside a laugh.
        burst_duty: voiced fraction of each burst cycle.
        pitch_factor: laugh f0 relative to the speaker's base f0.
        pitch_decline: relative f0 fall over the first second of a laugh.
        level: peak linear amplitude of the laugh source.
        breathiness: noise amplitude of laugh bursts relative to ``level``.
        duration_sampling: how the behaviour policy draws a laugh's duration quantile.
            ``"frame"`` (default): the onset frame's own uniform (``laugh_dur`` slot of the
            speaker's CONTROL stream), a pure function of (seed, dialog, speaker, frame), so
            common random numbers hold for durations too: a laugh starting at the same frame
            of two rollouts lasts the same, whatever the agent did before. ``"stratified"``:
            the speaker's ``k``-th laugh takes the ``k``-th point of a corpus-wide golden-ratio
            sequence (tighter 1 h moments, but ``k`` depends on the agent's past actions, so
            two rollouts can give a laugh at the same frame different durations).
    """

    duration_mean_s: float = 0.95
    duration_std_s: float = 0.89
    duration_min_s: float = 0.1
    duration_max_s: float = 9.17
    burst_rate_hz: float = 4.5
    burst_duty: float = 0.55
    pitch_factor: float = 1.6
    pitch_decline: float = 0.2
    level: float = 0.1
    breathiness: float = 0.5
    duration_sampling: str = "frame"

    def __post_init__(self) -> None:
        if self.duration_sampling not in ("frame", "stratified"):
            raise ValueError(f"laugh.duration_sampling must be 'frame' or 'stratified', got {self.duration_sampling!r}")


@dataclass
class BackchannelConfig:
    """The behaviour policy of the recorded corpus: when each speaker laughs, nods, smiles, shakes.

    Human-like and imperfect: it laughs at some laughable cues (not all), sometimes at random
    moments, with log-normal durations. All probabilities and rates scale with the
    producer's engagement (``EngagementConfig``).

    Attributes:
        p_laugh_at_cue: probability of laughing at a partner's laughable cue.
        laugh_delay_max_s: the laugh at a cue starts uniformly within this delay after the cue.
        random_laugh_rate_hz: hazard of a laugh at an arbitrary moment while not speaking (a
            listener's laugh outside the partner's cue windows is mistimed if it comes while the
            partner speaks or just after its turn).
        speaking_laugh_rate_hz: hazard of a laugh during one's own turn (a speech-laugh,
            laughing at what one says: no reaction to the partner, so never mistimed).
        nod_rate_hz: hazard of a nod while the partner speaks (or just stopped).
        nod_min_s: nod durations are uniform between this ...
        nod_max_s: ... and this.
        smile_rate_hz: hazard of a smile while the partner speaks (or just stopped).
        smile_median_s: median smile duration (log-normal, shape 0.5).
        shake_rate_hz: hazard of a head shake while the partner speaks.
        shake_min_s: shake durations are uniform between this ...
        shake_max_s: ... and this.
        listen_window_s: nods, smiles and shakes happen while the partner speaks or within
            this long after the partner's turn.
    """

    p_laugh_at_cue: float = 0.1
    laugh_delay_max_s: float = 0.8
    random_laugh_rate_hz: float = 0.005
    speaking_laugh_rate_hz: float = 0.3
    nod_rate_hz: float = 0.18
    nod_min_s: float = 0.5
    nod_max_s: float = 1.1
    smile_rate_hz: float = 0.11
    smile_median_s: float = 1.5
    shake_rate_hz: float = 0.01
    shake_min_s: float = 0.5
    shake_max_s: float = 1.1
    listen_window_s: float = 1.0


@dataclass
class GazeConfig:
    """Gaze at the partner: alternating on/off episodes, more while listening and at turn ends.

    Attributes:
        on_rate_hz: hazard of starting to look at the partner while speaking.
        listener_factor: the hazard is multiplied by this while not speaking.
        p_turn_end: probability of looking at the partner at the end of one's own turn
            (turn-yielding gaze).
        median_s: median gaze duration (log-normal).
        sigma: log-normal shape of gaze durations.
        away_min_deg: when not looking at the partner the head is turned away by at least ...
        away_max_deg: ... and at most this many degrees of yaw (random side).
        turn_time_s: time constant of the head turning toward its gaze target.
        laugh_glance_s: a speaker whose laugh reacts to the partner (or starts in its cue
            window) and lasts ``engagement.min_timed_laugh_s``, while not looking at the
            partner, glances at it for this long from that frame (a glance, not a look for the
            whole laugh); the partner's returned gaze after a timed laugh
            (``engagement.return_gaze_delay_max_s``) falls inside it.
    """

    on_rate_hz: float = 0.04
    listener_factor: float = 1.5
    p_turn_end: float = 0.3
    median_s: float = 1.2
    sigma: float = 0.5
    away_min_deg: float = 15.0
    away_max_deg: float = 35.0
    turn_time_s: float = 0.15
    laugh_glance_s: float = 0.6


@dataclass
class EngagementConfig:
    """Latent engagement ``e`` in [0, 1] per speaker and its response to the partner's backchannels.

    ``e`` follows a mean-reverting process towards the speaker's baseline, plus jumps caused
    by the partner's backchannels (``docs/simulator.md`` has the equations). Every event rate
    and probability of a speaker is multiplied by ``min(max_rate_factor, (e / reference) ** rate_exponent)``.

    Attributes:
        reference: engagement at which the configured rates hold.
        baseline_min: a speaker's baseline is uniform between this ...
        baseline_max: ... and this (drawn once per speaker).
        stratified_baselines: draw the baselines of a corpus's speakers at stratified
            quantiles of that range (one golden-ratio sequence over all speakers, like the
            laugh durations), so every corpus has about the same spread and mean of
            temperaments and its figures (pace, value, oracle margin) vary little from seed to
            seed; ``False`` draws each speaker independently.
        tau_s: time constant of the mean reversion.
        noise_std: diffusion of ``e`` per square root of a second.
        cue_pre_s: a partner laugh is *timed* when it starts at most this long before ...
        cue_post_s: ... or at most this long after the end of a laughable turn.
        min_timed_laugh_s: a laugh affects the partner only once it has lasted this long (its
            *verdict frame*): the timed credit (``good_laugh_gain``, the shared-laugh and
            returned-gaze replies, the window marked used; only if the laugh started inside an
            unused cue window that is still open then), the laugher's glance, laughing along
            and the faux pas (``mistimed_laugh_loss``, the put-off). A shorter laugh is neutral
            in every respect and leaves a cue window unused. Default: ``laugh.duration_min_s``,
            the shortest natural laugh (every natural laugh started early enough is credited;
            a one-frame flick is not). Rounded to whole frames, at least one (0: every effect
            at the onset).
        good_laugh_gain: a timed laugh (the first per cue) moves ``e`` this fraction of the
            way to 1.
        mistimed_laugh_loss: a partner laugh outside every cue window that starts while one
            speaks or within ``mistimed_after_turn_s`` after one's turn (it reads as a reaction
            to what one said) moves ``e`` this fraction of the way to 0 and puts one off
            (``put_off_s``), once it has lasted ``min_timed_laugh_s``; not when it joins a laugh
            of one's own that lasted (laughing along). A laugh during the laugher's own turn or
            in a silence is neutral.
        mistimed_after_turn_s: see ``mistimed_laugh_loss``.
        missed_cue_loss: a laughable cue whose window closes without a partner laugh (the
            joke fell flat) moves the speaker's ``e`` this fraction of the way to 0.
        long_laugh_s: a partner laugh longer than this ...
        long_laugh_loss_per_s: ... lowers ``e`` by this much per further second, and puts the
            speaker off (``put_off_s``) at every further frame.
        long_laugh_yields_floor: a speaker still laughing beyond ``long_laugh_s`` when its
            planned turn is due does not take the floor: the turn is dropped and the partner
            goes on after a slow gap (no adjacency pair).
        put_off_s: a mistimed partner laugh (and every frame of an overlong one) puts the
            speaker off for this long: it looks away at once (its gaze at the laugher ends,
            a pending look is dropped), all its rates and probabilities are multiplied by
            ``put_off_factor``, and a turn response it plans meanwhile is quick with
            probability ``p_quick`` times ``put_off_factor`` (it answers slower).
        put_off_factor: see ``put_off_s`` (0: no gaze or backchannel onsets at all while put
            off; 1: no put-off effect).
        put_off_stalls_exchange: when a speaker becomes put off, a turn onset already planned
            (by either speaker, not yet started) is moved to no sooner than a slow gap
            (``turns.slow_gap_*``) plus ``stall_extra_s`` after the current turn's end: the faux
            pas stalls the turn exchange it interrupts (an awkward pause).
        stall_extra_s: see ``put_off_stalls_exchange``.
        backchannel_gain: a partner nod or smile during one's own turn moves ``e`` this
            fraction of the way to 1.
        shared_laugh_gain: a partner laugh that joins one's own laugh (starts while one
            laughs, or within the reply window ``shared_laugh_delay_max_s`` of its onset;
            outside every cue window of one's own) moves ``e`` this fraction of the way to 1:
            shared laughter engages the one who laughed first too.
        p_shared_laugh: after a timed laugh of the partner, probability (times the new
            engagement factor) of laughing along ...
        shared_laugh_delay_max_s: ... starting within this delay.
        p_return_gaze: after a timed laugh of the partner, probability (times the engagement
            factor) of looking back at the partner ...
        return_gaze_delay_max_s: ... within this delay.
        rate_exponent: rates and probabilities scale with ``(e / reference) ** rate_exponent``.
        max_rate_factor: upper clip of that factor.
    """

    reference: float = 0.5
    baseline_min: float = 0.2
    baseline_max: float = 0.34
    stratified_baselines: bool = True
    tau_s: float = 12.0
    noise_std: float = 0.03
    cue_pre_s: float = 0.25
    cue_post_s: float = 1.5
    min_timed_laugh_s: float = 0.1
    good_laugh_gain: float = 0.85
    mistimed_laugh_loss: float = 0.35
    mistimed_after_turn_s: float = 1.0
    missed_cue_loss: float = 0.15
    long_laugh_s: float = 1.5
    long_laugh_loss_per_s: float = 0.1
    long_laugh_yields_floor: bool = True
    put_off_s: float = 5.0
    put_off_factor: float = 0.05
    put_off_stalls_exchange: bool = True
    stall_extra_s: float = 1.5
    backchannel_gain: float = 0.03
    shared_laugh_gain: float = 0.0
    p_shared_laugh: float = 0.8
    shared_laugh_delay_max_s: float = 0.5
    p_return_gaze: float = 1.0
    return_gaze_delay_max_s: float = 0.5
    rate_exponent: float = 4.0
    max_rate_factor: float = 4.0


@dataclass
class HeadConfig:
    """Head rotation (pitch, roll, yaw in degrees) at the motion-capture rate.

    Attributes:
        rate_hz: sample rate; must be a whole multiple of the 40 Hz frame rate.
        nod_hz: oscillation frequency of a nod (pitch).
        nod_amp_min_deg: nod amplitude is uniform between this ...
        nod_amp_max_deg: ... and this (drawn once per speaker).
        shake_hz: oscillation frequency of a shake (yaw).
        shake_amp_deg: shake amplitude.
        attack_s: onset ramp of a nod or shake.
        drift_tau_s: time constant of the slow posture drift of pitch and roll.
        drift_std_deg: stationary standard deviation of that drift.
        jitter_deg: white measurement noise added to every sample.
        wearer: who wears the motion-capture markers: ``"alternate"`` (dialog k: speaker
            k mod 2, as IEMOCAP alternates F and M recordings), ``"both"``, ``"0"`` or ``"1"``.
            ``"both"`` needs the generic layout (the IEMOCAP tree holds one wearer per dialog;
            the writer refuses it there).
    """

    rate_hz: float = 120.0
    nod_hz: float = 2.5
    nod_amp_min_deg: float = 5.0
    nod_amp_max_deg: float = 9.0
    shake_hz: float = 2.2
    shake_amp_deg: float = 9.0
    attack_s: float = 0.08
    drift_tau_s: float = 3.0
    drift_std_deg: float = 2.0
    jitter_deg: float = 0.15
    wearer: str = "alternate"


@dataclass
class AudioConfig:
    """Audio rendering.

    Attributes:
        sample_rate: samples per second of each speaker channel (the corpus model's 16 kHz).
        crosstalk: linear gain of the other speaker's voice in each channel (both
            microphones hear both voices, as in IEMOCAP); 0 disables it.
        noise_floor: amplitude of the white noise floor of each channel.
        chunk_frames: frames synthesised at a time by the corpus writer (memory bound; the
            output does not depend on it).
    """

    sample_rate: int = 16000
    crosstalk: float = 0.05
    noise_floor: float = 3e-4
    chunk_frames: int = 2400


@dataclass
class SimConfig:
    """The simulated dyad: corpus shape, seed and the generative model.

    Attributes:
        seed: all randomness derives from it (counter-based, see ``dyad.simulate.rng``).
        sessions: number of sessions (one female and one male speaker each).
        dialogs_per_session: dialogs per session.
        minutes: duration of each dialog in minutes.
        hop_s: frame length (the 40 Hz clock of ``dyad.timebase``).
        checkpoint_every: latent state is stored every this many frames (``restore`` replays
            at most this many frames).
        action_names: backchannel names an agent can control through
            ``InteractivePartner.step`` (index 0 must be ``"none"``), as in the action-space
            config.
        turns, voice, laugh, backchannels, gaze, engagement, head, audio: see the classes.
    """

    seed: int = 0
    sessions: int = 5
    dialogs_per_session: int = 2
    minutes: float = 6.0
    hop_s: float = 0.025
    checkpoint_every: int = 40
    action_names: list[str] = field(default_factory=lambda: ["none", "laugh"])
    turns: TurnConfig = field(default_factory=TurnConfig)
    voice: VoiceConfig = field(default_factory=VoiceConfig)
    laugh: LaughConfig = field(default_factory=LaughConfig)
    backchannels: BackchannelConfig = field(default_factory=BackchannelConfig)
    gaze: GazeConfig = field(default_factory=GazeConfig)
    engagement: EngagementConfig = field(default_factory=EngagementConfig)
    head: HeadConfig = field(default_factory=HeadConfig)
    audio: AudioConfig = field(default_factory=AudioConfig)

    def __post_init__(self) -> None:
        for name, cls in _NESTED.items():  # accept plain mappings for the nested groups
            value = getattr(self, name)
            if isinstance(value, Mapping):
                setattr(self, name, _nested(cls, name, value))
        validate(self)

    @property
    def frames_per_dialog(self) -> int:
        from dyad.timebase import n_frames

        return n_frames(self.minutes * 60.0, self.hop_s)

    @property
    def samples_per_frame(self) -> int:
        return int(round(self.audio.sample_rate * self.hop_s))

    @property
    def head_per_frame(self) -> int:
        return int(round(self.head.rate_hz * self.hop_s))


def validate(cfg: SimConfig) -> SimConfig:
    """Check a config; raise ``ValueError`` naming the field."""
    if cfg.sessions < 1 or cfg.dialogs_per_session < 1:
        raise ValueError(f"simulate: sessions and dialogs_per_session must be >= 1, got {cfg.sessions}, {cfg.dialogs_per_session}")
    if not cfg.minutes > 0:
        raise ValueError(f"simulate.minutes must be positive, got {cfg.minutes}")
    spf = cfg.audio.sample_rate * cfg.hop_s
    if abs(spf - round(spf)) > 1e-9 or round(spf) % 4:
        raise ValueError(f"simulate: audio.sample_rate * hop_s must be a whole multiple of 4 samples, got {spf}")
    hpf = cfg.head.rate_hz * cfg.hop_s
    if abs(hpf - round(hpf)) > 1e-9 or round(hpf) < 1:
        raise ValueError(f"simulate.head.rate_hz * hop_s must be a whole number >= 1, got {hpf}")
    if cfg.checkpoint_every < 1:
        raise ValueError(f"simulate.checkpoint_every must be >= 1, got {cfg.checkpoint_every}")
    names = list(cfg.action_names)
    if not names or names[0] != "none":
        raise ValueError(f"simulate.action_names must start with 'none', got {names}")
    unknown = [n for n in names[1:] if n not in BACKCHANNEL_TYPES]
    if unknown:
        raise ValueError(f"simulate.action_names: unknown backchannels {unknown}; known: {list(BACKCHANNEL_TYPES)}")
    if cfg.head.wearer not in ("alternate", "both", "0", "1"):
        raise ValueError(f"simulate.head.wearer must be alternate|both|0|1, got {cfg.head.wearer!r}")
    lg = cfg.laugh
    if not (0 < lg.duration_min_s < lg.duration_mean_s < lg.duration_max_s) or lg.duration_std_s <= 0:
        raise ValueError("simulate.laugh: need 0 < duration_min_s < duration_mean_s < duration_max_s and duration_std_s > 0")
    e = cfg.engagement
    if not (0 <= e.baseline_min <= e.baseline_max <= 1) or not (0 < e.reference <= 1):
        raise ValueError("simulate.engagement: need 0 <= baseline_min <= baseline_max <= 1 and 0 < reference <= 1")
    if not (0 <= e.min_timed_laugh_s <= e.cue_pre_s + e.cue_post_s):
        raise ValueError(
            f"simulate.engagement.min_timed_laugh_s must be in [0, cue_pre_s + cue_post_s], got {e.min_timed_laugh_s}")
    if cfg.turns.quick_gap_min_s < -cfg.turns.plan_lead_s:
        raise ValueError("simulate.turns.quick_gap_min_s must be >= -plan_lead_s (onsets are planned plan_lead_s ahead)")
    for group in _NESTED:
        for f in fields(getattr(cfg, group)):
            v = getattr(getattr(cfg, group), f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"simulate.{group}.{f.name} must be a finite number, got {v}")
    # plain probabilities (the p_* that are multiplied by the engagement factor are rates at the
    # reference engagement and capped at 1 where they are used, so they may exceed 1)
    for name in _TURN_PROBABILITIES:
        v = getattr(cfg.turns, name)
        if not 0.0 <= v <= 1.0:
            raise ValueError(f"simulate.turns.{name} must be a probability in [0, 1], got {v}")
    return cfg


_TURN_PROBABILITIES = ("p_switch", "p_laughable", "p_question", "p_quick", "p_quick_holder_weight", "p_quick_min",
                         "p_quick_max", "p_unvoiced_onset", "p_accent", "p_pause")


_NESTED = {
    "turns": TurnConfig, "voice": VoiceConfig, "laugh": LaughConfig, "backchannels": BackchannelConfig,
    "gaze": GazeConfig, "engagement": EngagementConfig, "head": HeadConfig, "audio": AudioConfig,
}


#: Keys of the app and corpus configs that are not simulator parameters.
NON_SIM_KEYS: tuple[str, ...] = ("out", "layout", "progress", "overwrite", "reader", "root", "cache_dir", "generate")


def sim_config_from(options: Mapping[str, Any] | Any | None) -> SimConfig:
    """Build a :class:`SimConfig` from a mapping, an OmegaConf node, JSON text or an instance.

    Unknown keys raise ``TypeError`` listing the valid ones; the extra keys of the app and
    corpus configs (:data:`NON_SIM_KEYS`) are ignored.

    Examples:
        >>> sim_config_from({"seed": 3, "laugh": {"duration_mean_s": 1.0}}).laugh.duration_mean_s
        1.0
    """
    if type(options) is SimConfig:
        return options
    if options is None:
        return SimConfig()
    if isinstance(options, str):
        options = json.loads(options)
    if is_dataclass(options):
        options = asdict(options)
    if not isinstance(options, Mapping):
        from omegaconf import OmegaConf

        options = OmegaConf.to_container(options, resolve=True)
    opts = dict(options)
    for k in NON_SIM_KEYS:
        opts.pop(k, None)
    valid = {f.name for f in fields(SimConfig)}
    unknown = sorted(set(opts) - valid)
    if unknown:
        raise TypeError(f"SimConfig: unknown option(s) {unknown}; valid: {sorted(valid)}")
    for name, cls in _NESTED.items():
        if name in opts and not isinstance(opts[name], cls):
            opts[name] = _nested(cls, name, dict(opts[name] or {}))
    if "action_names" in opts:
        opts["action_names"] = list(opts["action_names"])
    return SimConfig(**opts)


def _nested(cls: type, name: str, value: Mapping[str, Any]) -> Any:
    valid = {f.name for f in fields(cls)}
    bad = sorted(set(value) - valid)
    if bad:
        raise TypeError(f"SimConfig.{name}: unknown option(s) {bad}; valid: {sorted(valid)}")
    return cls(**dict(value))


def config_hash(cfg: SimConfig) -> str:
    """A short stable hash of a config (names the cached corpus of ``read_corpus("simulated")``)."""
    text = json.dumps(asdict(cfg), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


@dataclass
class SimulatedCorpusConfig(SimConfig):
    """The ``simulated`` corpus option of the main job (``conf/corpus/simulated.yaml``).

    All :class:`SimConfig` fields (``corpus.seed``, ``corpus.minutes``, ...) plus:

    Attributes:
        reader: registry name, ``"simulated"``.
        root: an existing simulated corpus folder; ``None`` uses (and on first use writes)
            ``cache_dir/simulated-<layout>-<config hash>``.
        cache_dir: where generated corpora are cached.
        layout: ``"generic"`` or ``"iemocap"`` (the IEMOCAP tree, read by the iemocap reader).
        generate: write the corpus when it is missing (else a missing root is an error).
        progress: show a progress bar while generating.
    """

    reader: str = "simulated"
    root: str | None = None
    cache_dir: str = ".dyad_cache/corpora"
    layout: str = "generic"
    generate: bool = True
    progress: bool = True


@dataclass
class SimulateAppConfig(SimConfig):
    """``dyad simulate``: the simulator config plus where and how to write the corpus.

    Attributes:
        out: output folder (must not exist unless ``overwrite``).
        layout: ``"generic"`` or ``"iemocap"``.
        progress: show a progress bar.
        overwrite: replace an existing output folder.
    """

    out: str = "???"
    layout: str = "generic"
    progress: bool = True
    overwrite: bool = False
