"""End to end: pitch functionals are taken over voiced frames only (as openSMILE).

Voiced 150 Hz stretches alternate with digital silence, so most 1-s windows hold both. If an
unvoiced frame entered the pitch statistics as 0 (or any placeholder), the minimum would fall to
0 and the mean far below the 150 Hz voice.
"""

import numpy as np
import pytest

from dyad.features import FeatureConfig, extract_features, feature_names
from dyad.features.descriptors import FrameDescriptors

NAMES = feature_names()
F0 = 150.0


def col(name: str) -> int:
    return NAMES.index(name)


def voiced_and_silent(signals, voiced_s=(0.3, 0.5, 0.2, 0.4), silent_s=(0.4, 0.3, 0.6, 0.25)):
    """The signal and a per-sample truth mask (True = voice)."""
    parts, truth = [], []
    for k, (v, s) in enumerate(zip(voiced_s, silent_s)):
        parts.append(signals.harmonic(np.full(int(v * signals.SR), F0), noise_db=-40.0, seed=k))
        parts.append(np.zeros(int(s * signals.SR), np.float32))
        truth += [np.ones(int(v * signals.SR), bool), np.zeros(int(s * signals.SR), bool)]
    return np.concatenate(parts), np.concatenate(truth)


def frame_pitch(x: np.ndarray, cfg: FeatureConfig) -> np.ndarray:
    """Per-frame pitch (NaN = unvoiced) from the descriptor layer, frames as in the batch path."""
    n = len(x) // cfg.hop_samples
    padded = np.concatenate([np.zeros(cfg.win_samples - cfg.hop_samples + 1, np.float32), x[: n * cfg.hop_samples]])
    return FrameDescriptors(cfg).base(padded, n)[:, cfg.n_mfcc + 1]


@pytest.mark.parametrize("scale", ["semitone", "hz"])
def test_pitch_functionals_use_voiced_frames_only(signals, scale):
    cfg = FeatureConfig(pitch_scale=scale)
    names = feature_names(cfg)
    unit = {"semitone": "st", "hz": "Hz"}[scale]
    x, is_voice = voiced_and_silent(signals)
    out = extract_features(x, cfg)
    pitch = frame_pitch(x, cfg)
    voiced = np.isfinite(pitch)
    # Frames whose window lies wholly in voice are voiced, wholly in silence unvoiced.
    ends = (np.arange(len(pitch)) + 1) * cfg.hop_samples
    in_voice = np.array([is_voice[max(0, e - cfg.win_samples) : e].all() and e >= cfg.win_samples for e in ends])
    in_silence = np.array([not is_voice[max(0, e - cfg.win_samples) : e].any() for e in ends])
    assert voiced[in_voice].all(), "voiced frames reported unvoiced"
    assert not voiced[in_silence].any(), "silent frames reported voiced"
    L = cfg.summary_frames
    counts = np.array([voiced[max(0, t - L + 1) : t + 1].sum() for t in range(len(pitch))])
    mixed = (counts >= cfg.min_valid_frames) & (counts < np.minimum(np.arange(len(pitch)) + 1, L))
    assert mixed.sum() > 0.5 * len(pitch)

    mean = out[:, names.index(f"pitch_{unit}__mean")]
    lo = out[:, names.index(f"pitch_{unit}__min")]
    med = out[:, names.index(f"pitch_{unit}__median")]
    std = out[:, names.index(f"pitch_{unit}__std")]
    defined = counts >= cfg.min_valid_frames
    # Too few voiced frames: the defined empty value, never NaN.
    assert (out[~defined, names.index(f"pitch_{unit}__mean") : names.index(f"pitch_{unit}__iqr") + 1] == 0.0).all()
    # Every defined window: no placeholder among the values (75 Hz is the search floor).
    floor = 12 * np.log2(75 / 27.5) if scale == "semitone" else 75.0
    assert (lo[defined] >= floor).all()
    truth = 12 * np.log2(F0 / 27.5) if scale == "semitone" else F0
    tol = 0.2 if scale == "semitone" else 2.0  # 0.2 st = 1.2 %
    np.testing.assert_allclose(mean[mixed], truth, atol=tol)
    np.testing.assert_allclose(med[mixed], truth, atol=tol)
    assert (std[mixed] < tol).all()  # a flat voice: zeros mixed in would give a std ~ truth / 2

    # The functionals equal statistics computed independently over the voiced frames.
    ref_mean = np.array(
        [np.mean(w[np.isfinite(w)]) if c >= cfg.min_valid_frames else 0.0
         for w, c in ((pitch[max(0, t - L + 1) : t + 1], counts[t]) for t in range(len(pitch)))]
    )
    np.testing.assert_allclose(mean, ref_mean, rtol=1e-5, atol=1e-4)

    # Confidence, in contrast, is summarised over every frame: silent frames bring its min to 0.
    assert (out[mixed, names.index("pitch_conf__min")] == 0.0).all()
    # The pitch delta exists only between two voiced frames: onsets never give a jump from 0.
    d_max = np.abs(out[:, names.index(f"d_pitch_{unit}__max")])
    d_min = np.abs(out[:, names.index(f"d_pitch_{unit}__min")])
    assert max(d_max.max(), d_min.max()) < tol
