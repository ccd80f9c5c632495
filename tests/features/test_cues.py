"""The state carries the simulator's laughable-turn cue: a final pitch rise and intensity burst."""

import numpy as np

from dyad.features import extract_features, feature_names

NAMES = feature_names()


def at(row: np.ndarray, name: str) -> float:
    return float(row[NAMES.index(name)])


def test_turn_final_rise_and_burst_show_in_the_state(signals):
    sr, n = signals.SR, 3 * signals.SR
    t = np.arange(n) / sr
    tail = t >= 2.5
    flat_f0 = np.full(n, 150.0)
    rise_f0 = np.where(tail, 150.0 * 2 ** ((t - 2.5) / 0.5 * 9.5 / 12), 150.0)  # +9.5 st
    flat = signals.harmonic(flat_f0, amp=0.1, noise_db=-35)
    cue = signals.harmonic(rise_f0, amp=0.1, noise_db=-35)
    cue[tail] *= 3.0  # +9.5 dB burst
    a, b = extract_features(flat)[-1], extract_features(cue)[-1]
    assert at(b, "pitch_st__max") - at(a, "pitch_st__max") > 6.0
    assert at(b, "pitch_st__range") > 6.0 > at(a, "pitch_st__range")
    assert at(b, "d_pitch_st__mean") > 0.15 > abs(at(a, "d_pitch_st__mean"))
    assert at(b, "intensity_db__max") - at(a, "intensity_db__max") > 7.0
    assert at(b, "d_intensity_db__max") > 1.0 > at(a, "d_intensity_db__max")
