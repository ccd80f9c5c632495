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
        # Quiet = both speakers silent: the partner's voice leaks into this channel through
        # crosstalk, so a frame where only this speaker is silent can still be voiced.
        both = np.maximum(amp, controls[:, 1 - spk, C["voicing"]])
        quiet = (both == 0) & (np.roll(both, 1) == 0) & (np.roll(both, 2) == 0)
        assert np.median(base[voiced, cfg.n_mfcc + 2]) > np.median(base[quiet, cfg.n_mfcc + 2]) + 0.5


@pytest.mark.slow
def test_state_carries_the_laughable_turn_cue():
    """Laughable turns end with a pitch rise and an intensity burst (the simulator's cue):
    the rows at their last frame differ from the rows at plain turn ends."""
    from dyad.features import extract_features, feature_names

    recording_mod = pytest.importorskip("dyad.simulate.recording")
    # The default corpus makes most turns laughable (docs/simulator.md, calibration); this test
    # compares cue and plain turn ends, so it asks for enough of both.
    # (and turns as long as before the simulator's 2026-12-13 recalibration, without speech-laughs,
    # which replace the voice, so each turn end has speech and a body before it)
    sim = config_mod.SimConfig(turns={"p_laughable": 0.4, "p_question": 0.2, "median_s": 3.0},
                               backchannels={"speaking_laugh_rate_hz": 0.0})
    # 8 min: on the simulator of 2026-12-13 (3b371db) 5 min gave speaker 0 only 8 laughable
    # turns of 34 (a low draw at p 0.4); 8 min gives 14 laughable and 33 plain ones.
    rec, audio, _ = recording_mod.record_dialog(sim, 0, 0, 0, n_frames=40 * 480)
    names = feature_names()
    margins = {"d_pitch_st__q3": 0.1, "pitch_st__q3": 1.5, "intensity_db__q3": 1.0, "d_intensity_db__mean": 0.05}
    for spk in (0, 1):
        feats = extract_features(audio[spk])
        turns = rec.turns[rec.turns[:, 0] == spk]  # (speaker, start, end, laughable, question)
        laughable = turns[turns[:, 3] == 1][:, 2] - 1  # the turn's last frame
        plain = turns[(turns[:, 3] == 0) & (turns[:, 4] == 0)][:, 2] - 1
        laughable, plain = laughable[laughable < len(feats)], plain[plain < len(feats)]
        assert len(laughable) >= 10 and len(plain) >= 10
        for name, margin in margins.items():
            col = names.index(name)
            assert np.median(feats[laughable, col]) > np.median(feats[plain, col]) + margin, (spk, name)
