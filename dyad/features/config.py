"""Configuration of the 209-dim causal speech state (paper section "Speech Features").

Every threshold, window and default of :mod:`dyad.features` lives here; the YAML twin is
``conf/features/default.yaml`` (same keys). :func:`config_hash` keys the feature cache.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping

import numpy as np

#: Bump when the numbers produced for an unchanged config change (invalidates caches).
FEATURES_VERSION = 1

PITCH_BACKENDS = ("yin", "praat", "pyin")
#: Backends whose frame values depend on later audio (refused unless ``allow_noncausal``).
NONCAUSAL_BACKENDS = ("pyin",)
PITCH_SCALES = ("semitone", "log", "hz")
NONFINITE_POLICIES = ("zero", "error")


@dataclass
class FeatureConfig:
    """How the per-frame speech state is computed.

    Framing (the paper's values):
        sample_rate: audio rate in Hz; input must already be at this rate.
        hop_s: frame period (25 ms, 40 Hz). Frame ``t`` is stamped at ``(t + 1) * hop_s``.
        win_s: analysis window (40 ms Hamming) = the samples *ending* at the frame stamp.
            Before time 0 the signal is zero (causal padding).
        summary_s: the functionals' window: the current frame and the ones before it
            (1 s = 40 frames).

    MFCC:
        n_mfcc: number of cepstral coefficients kept (13).
        include_c0: keep c0 (log energy) as the first coefficient. Default ``False``: the
            13 coefficients are c1..c13, since intensity already carries the frame energy.
        n_mels: mel bands of the filterbank the cepstrum is taken from.
        n_fft: FFT size (>= window samples; the window is zero-padded to it).
        mel_fmin, mel_fmax: filterbank edges in Hz (``mel_fmax <= sample_rate / 2``).
        preemphasis: first-order pre-emphasis coefficient for the MFCC path (0 disables);
            uses the sample just before the window, so it stays causal.
        remove_dc: subtract each window's own mean before analysis (robust to DC offset;
            local, hence causal).
        power_floor_db: floor of every dB value (mel bands, intensity): the ``amin`` of
            ``librosa.power_to_db``. Absolute, never relative to the signal's maximum.

    Pitch:
        pitch_backend: ``"yin"`` (default: vectorised YIN, confidence from the trough of
            the cumulative-mean-normalised difference), ``"praat"`` (Praat autocorrelation
            via parselmouth, confidence = candidate strength) or ``"pyin"`` (librosa.pyin,
            confidence = voiced probability; its Viterbi smoothing looks ahead, so it is
            *not causal*: it needs ``allow_noncausal`` and is refused by the streaming
            extractor).
        allow_noncausal: must be ``True`` to select a backend that looks ahead (``pyin``).
            The state must be causal (an agent cannot see the future); a non-causal state in
            batch or cached features would leak it silently into the tuples. Default ``False``:
            such a config is an error. Set it only for offline comparisons.
        f0_min_hz, f0_max_hz: pitch search range.
        yin_trough_threshold: YIN picks the first trough of the normalised difference
            below this value (else the global minimum).
        yin_voicing_threshold: YIN frames with confidence ``1 - trough`` at or above this
            are voiced.
        praat_voicing_threshold: Praat strength at or above which a frame is voiced.
        praat_octave_cost: Praat's per-frame octave cost (favours higher candidates).
        pyin_voicing_threshold: a pyin frame is voiced when its Viterbi path says so and its
            voiced probability is at least this (the probability is low on 40 ms frames).
        silence_db: frames whose intensity is below this (dBFS) are unvoiced with
            confidence 0, whatever the backend (a trough of near-digital silence is noise).
        pitch_scale: ``"semitone"`` (re ``pitch_ref_hz``, as openSMILE's
            F0semitoneFrom27.5Hz), ``"log"`` (natural log of Hz) or ``"hz"``.
        pitch_ref_hz: reference of the semitone scale.

    Functionals:
        min_valid_frames: a descriptor's 11 functionals need at least this many valid
            frames in the window (pitch and its delta are valid on voiced frames only);
            with fewer, all 11 are ``empty_value``.
        empty_value: the defined value of functionals over too few valid frames.

    Input handling and engineering:
        nonfinite: ``"zero"`` replaces NaN/inf samples by 0 (and warns with their count),
            ``"error"`` raises :class:`ValueError`.
        max_abs_amplitude: samples beyond +-this are clipped to it, with a warning (float
            audio is nominally in [-1, 1]; far larger values are mis-scaled PCM and would
            overflow the float32 signal path).
        block_frames: frames processed per vectorised block (memory knob; results do not
            depend on it).
    """

    sample_rate: int = 16_000
    hop_s: float = 0.025
    win_s: float = 0.040
    summary_s: float = 1.0
    n_mfcc: int = 13
    include_c0: bool = False
    n_mels: int = 40
    n_fft: int = 640
    mel_fmin: float = 20.0
    mel_fmax: float = 8000.0
    preemphasis: float = 0.97
    remove_dc: bool = True
    power_floor_db: float = -100.0
    pitch_backend: str = "yin"
    allow_noncausal: bool = False
    f0_min_hz: float = 75.0
    f0_max_hz: float = 600.0
    yin_trough_threshold: float = 0.15
    yin_voicing_threshold: float = 0.6
    praat_voicing_threshold: float = 0.45
    praat_octave_cost: float = 0.01
    pyin_voicing_threshold: float = 0.05
    silence_db: float = -70.0
    pitch_scale: str = "semitone"
    pitch_ref_hz: float = 27.5
    min_valid_frames: int = 3
    empty_value: float = 0.0
    nonfinite: str = "zero"
    max_abs_amplitude: float = 1e6
    block_frames: int = 4096

    def __post_init__(self) -> None:
        self._cast_to_declared_types()
        if self.pitch_backend not in PITCH_BACKENDS:
            raise ValueError(f"features.pitch_backend must be one of {PITCH_BACKENDS}, got {self.pitch_backend!r}")
        if self.pitch_backend in NONCAUSAL_BACKENDS and not self.allow_noncausal:
            raise ValueError(
                f"features.pitch_backend={self.pitch_backend!r} is not causal (its Viterbi smoothing looks ahead), "
                "so the state of a frame would depend on future audio; set features.allow_noncausal=true "
                "to use it anyway (offline comparisons only), or pick 'yin' or 'praat'"
            )
        if self.pitch_scale not in PITCH_SCALES:
            raise ValueError(f"features.pitch_scale must be one of {PITCH_SCALES}, got {self.pitch_scale!r}")
        if self.nonfinite not in NONFINITE_POLICIES:
            raise ValueError(f"features.nonfinite must be one of {NONFINITE_POLICIES}, got {self.nonfinite!r}")
        if self.hop_samples < 1 or abs(self.hop_samples - self.hop_s * self.sample_rate) > 1e-6:
            raise ValueError(f"features.hop_s={self.hop_s} is not a whole number of samples at {self.sample_rate} Hz")
        if abs(self.win_samples - self.win_s * self.sample_rate) > 1e-6:
            raise ValueError(f"features.win_s={self.win_s} is not a whole number of samples at {self.sample_rate} Hz")
        if self.win_samples < self.hop_samples:
            raise ValueError(f"features.win_s={self.win_s} is shorter than hop_s={self.hop_s}")
        if self.n_fft < self.win_samples:
            raise ValueError(f"features.n_fft={self.n_fft} is smaller than the window ({self.win_samples} samples)")
        if not 0 < self.f0_min_hz < self.f0_max_hz <= self.sample_rate / 2:
            raise ValueError(f"features: need 0 < f0_min_hz < f0_max_hz <= Nyquist, got {self.f0_min_hz}, {self.f0_max_hz}")
        if self.sample_rate / self.f0_min_hz + 1 > self.win_samples / 2:
            raise ValueError(
                f"features.f0_min_hz={self.f0_min_hz}: the longest period ({self.sample_rate / self.f0_min_hz:.0f} samples) "
                f"must fit twice in the {self.win_samples}-sample window (YIN compares a span with the next)"
            )
        if self.pitch_backend == "praat" and self.f0_min_hz < 3.0 / self.win_s - 1e-9:
            raise ValueError(
                f"features: the praat backend needs f0_min_hz >= 3 / win_s = {3.0 / self.win_s:g} Hz "
                f"(Praat's window is 3 periods of its floor), got {self.f0_min_hz}"
            )
        if not 0 <= self.mel_fmin < self.mel_fmax <= self.sample_rate / 2:
            raise ValueError(f"features: need 0 <= mel_fmin < mel_fmax <= Nyquist, got {self.mel_fmin}, {self.mel_fmax}")
        if self.summary_frames < 1 or abs(self.summary_frames - self.summary_s / self.hop_s) > 1e-6:
            raise ValueError(f"features.summary_s={self.summary_s} is not a whole number of hops")
        if self.n_mfcc < 1 or self.n_mfcc + (0 if self.include_c0 else 1) > self.n_mels:
            raise ValueError(f"features.n_mfcc={self.n_mfcc} needs at most n_mels={self.n_mels} bands")
        if not -300.0 <= self.power_floor_db < 0.0:
            raise ValueError(f"features.power_floor_db must be in [-300, 0) dB (float32 range), got {self.power_floor_db}")
        if not 1 <= self.min_valid_frames <= self.summary_frames or self.block_frames < 1:
            raise ValueError(
                f"features: need 1 <= min_valid_frames <= {self.summary_frames} (frames per summary window) "
                f"and block_frames >= 1, got {self.min_valid_frames}, {self.block_frames}"
            )

    def _cast_to_declared_types(self) -> None:
        """Cast each field to its declared type (``75`` -> ``75.0``), so that equal configs hash
        equally whatever their source (Python literals, YAML, CLI overrides) wrote."""
        for f in fields(self):
            kind = _FIELD_TYPES[f.type]
            value = getattr(self, f.name)
            if kind is bool:
                # YAML and OmegaConf give real bools; anything else is a typo, not a truth value.
                if not isinstance(value, (bool, np.bool_)):
                    raise ValueError(f"features.{f.name} must be true or false, got {value!r}")
                value = bool(value)
            elif kind is str:
                if not isinstance(value, str):
                    raise ValueError(f"features.{f.name} must be a string, got {value!r}")
            else:
                if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
                    raise ValueError(f"features.{f.name} must be a number, got {value!r}")
                if kind is int and not float(value).is_integer():  # also NaN and inf
                    raise ValueError(f"features.{f.name} must be a whole number, got {value!r}")
                value = kind(value)
            object.__setattr__(self, f.name, value)

    @property
    def hop_samples(self) -> int:
        return int(round(self.hop_s * self.sample_rate))

    @property
    def win_samples(self) -> int:
        return int(round(self.win_s * self.sample_rate))

    @property
    def summary_frames(self) -> int:
        return int(round(self.summary_s / self.hop_s))

    @classmethod
    def coerce(cls, cfg: "FeatureConfig | Mapping[str, Any] | None") -> "FeatureConfig":
        """``None`` -> defaults; a mapping or OmegaConf node -> validated config; else as is."""
        if cfg is None:
            return cls()
        if isinstance(cfg, cls):
            return cfg
        if hasattr(cfg, "_metadata") and hasattr(cfg, "keys"):  # OmegaConf DictConfig
            from omegaconf import OmegaConf

            cfg = OmegaConf.to_container(cfg, resolve=True)
        if isinstance(cfg, Mapping):
            return cls.from_dict(cfg)
        raise TypeError(f"expected a FeatureConfig or a mapping of its fields, got {type(cfg).__name__}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> "FeatureConfig":
        """Build from a mapping (e.g. a Hydra/OmegaConf node); unknown keys are an error."""
        d = dict(d or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown feature config keys {unknown}; known: {sorted(known)}")
        return cls(**d)


#: Declared field type (``from __future__ import annotations`` makes them strings) -> Python type.
_FIELD_TYPES = {"int": int, "float": float, "bool": bool, "str": str}


def config_hash(cfg: FeatureConfig) -> str:
    """Stable 16-hex-digit hash of everything that changes the numbers.

    ``block_frames`` and ``allow_noncausal`` are excluded (the numbers do not depend on
    them). Fields are cast to their declared types first (:class:`FeatureConfig` does it on
    construction), so ``f0_min_hz=75`` and ``75.0`` hash equally.

    Examples:
        >>> config_hash(FeatureConfig(f0_min_hz=75)) == config_hash(FeatureConfig(f0_min_hz=75.0))
        True
    """
    d = asdict(FeatureConfig.coerce(cfg))
    d.pop("block_frames")
    d.pop("allow_noncausal")
    d["_version"] = FEATURES_VERSION
    blob = json.dumps(d, sort_keys=True, default=str).encode()
    return hashlib.sha1(blob).hexdigest()[:16]
