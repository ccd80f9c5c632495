"""Pitch backends: accuracy on known f0 contours, voicing on silence and noise."""

import numpy as np
import pytest

from dyad.features import FeatureConfig
from dyad.features.descriptors import FrameDescriptors
from dyad.features.pitch import get_pitch_backend

CONTOURS = ["glide", "vibrato", "low", "risefall"]


def run_backend(name: str, x: np.ndarray, cfg: FeatureConfig | None = None):
    cfg = cfg or FeatureConfig(pitch_backend=name, allow_noncausal=name == "pyin")
    fn, _ = get_pitch_backend(name)
    n = len(x) // cfg.hop_samples
    seg = np.concatenate([np.zeros(cfg.win_samples - cfg.hop_samples), x[: n * cfg.hop_samples]]).astype(np.float64)
    return fn(seg, n, cfg)


def truth_at_window_centres(f0_samples: np.ndarray, n: int, cfg: FeatureConfig) -> np.ndarray:
    centre = (np.arange(n) + 1) * cfg.hop_samples - cfg.win_samples // 2
    truth = np.full(n, np.nan)
    ok = centre >= 0
    truth[ok] = f0_samples[centre[ok]]
    # Frames whose window still reaches before time 0 are not fully voiced.
    truth[(np.arange(n) + 1) * cfg.hop_samples < cfg.win_samples] = np.nan
    return truth


@pytest.mark.parametrize("backend", ["yin", "praat", "pyin"])
@pytest.mark.parametrize("kind", CONTOURS)
def test_median_error_at_most_2_percent(signals, backend, kind):
    f0_true = signals.contour(kind, 2.0)
    x = signals.harmonic(f0_true, noise_db=-25.0)
    f0, conf = run_backend(backend, x)
    truth = truth_at_window_centres(f0_true, len(f0), FeatureConfig())
    both = np.isfinite(truth) & np.isfinite(f0)
    assert both.sum() >= 0.9 * np.isfinite(truth).sum(), "voiced frames detected as unvoiced"
    rel = np.abs(f0[both] - truth[both]) / truth[both]
    assert np.median(rel) <= 0.02
    assert np.all((conf >= 0) & (conf <= 1))


@pytest.mark.parametrize("backend", ["yin", "praat", "pyin"])
def test_silence_and_noise_are_unvoiced(signals, backend):
    cfg = FeatureConfig(pitch_backend=backend, allow_noncausal=backend == "pyin")
    silence = np.zeros(16000, np.float32)
    f0, conf = run_backend(backend, silence, cfg)
    assert np.isnan(f0).all() and np.all(conf <= 0.1)
    noise = (np.random.default_rng(1).standard_normal(32000) * 0.1).astype(np.float32)
    f0, conf = run_backend(backend, noise, cfg)
    assert np.isnan(f0).mean() >= 0.95
    voiced = signals.harmonic(signals.contour("vibrato", 2.0))
    _, conf_voiced = run_backend(backend, voiced, cfg)
    # The confidence separates voice from noise.
    assert np.median(conf_voiced) > np.median(conf) + 0.2


def test_frame_descriptors_gate_quiet_frames():
    cfg = FeatureConfig()
    t = np.arange(1000 + 640) / 16000
    faint = 1e-5 * np.sin(2 * np.pi * 200 * t)  # about -100 dBFS: below silence_db
    base = FrameDescriptors(cfg).base(np.concatenate([[0.0], faint]), 3)
    assert np.all(base[:, cfg.n_mfcc + 2] == 0.0) and np.isnan(base[:, cfg.n_mfcc + 1]).all()


def test_praat_refuses_a_floor_below_its_window():
    with pytest.raises(ValueError, match="praat backend needs f0_min_hz"):
        FeatureConfig(pitch_backend="praat", f0_min_hz=60.0)


def test_unknown_backend_is_a_config_error():
    with pytest.raises(ValueError, match="pitch_backend"):
        FeatureConfig(pitch_backend="crepe")
