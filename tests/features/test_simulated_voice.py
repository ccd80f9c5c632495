"""Pitch on the simulator's source-filter voice (engineer B's synthesis), against its f0 controls."""

import numpy as np
import pytest

from dyad.features import FeatureConfig
from dyad.features.descriptors import FrameDescriptors

synthesis = pytest.importorskip("dyad.simulate.synthesis")
model_mod = pytest.importorskip("dyad.simulate.model")
config_mod = pytest.importorskip("dyad.simulate.config")


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["yin", "praat"])
def test_pitch_tracks_the_simulated_voice(backend):
    sim = config_mod.SimConfig()
    model = model_mod.DyadModel(sim, 0, 0, 0)
    synth = synthesis.Synthesizer(sim, model.traits, seed=0, dialog_index=0)
    n = 40 * 60
    controls = np.stack([model.step((-1, -1)).controls for _ in range(n)])
    audio, _, _ = synth.render(0, controls, synth.initial_carry())
    cfg = FeatureConfig(pitch_backend=backend)
    C = model_mod.C
    for spk in (0, 1):
        seg = np.concatenate([np.zeros(cfg.win_samples - cfg.hop_samples + 1, np.float32), audio[spk]])
        base = FrameDescriptors(cfg).base(seg, n)
        f0 = cfg.pitch_ref_hz * 2 ** (base[:, cfg.n_mfcc + 1] / 12)
        truth = controls[:, spk, C["f0"]]
        amp = controls[:, spk, C["voicing"]]
        laughing = controls[:, spk, C["laugh_t"]] >= 0
        laughing = laughing | np.roll(laughing, 1)
        # The whole window is voiced speech (laughs are gated by a burst envelope inside the
        # frame, so their voicing control is not the audible voicing).
        voiced = (amp > 0.03) & (np.roll(amp, 1) > 0.03) & ~laughing
        found = voiced & np.isfinite(f0)
        assert found.sum() >= 0.85 * voiced.sum()
        assert np.median(np.abs(f0[found] - truth[found]) / truth[found]) <= 0.02
        quiet = (amp == 0) & (np.roll(amp, 1) == 0) & (np.roll(amp, 2) == 0)
        assert np.median(base[voiced, cfg.n_mfcc + 2]) > np.median(base[quiet, cfg.n_mfcc + 2]) + 0.5
