"""Nod/shake detector on synthetic head motion with known gestures, noise and drift."""

from __future__ import annotations

import numpy as np
import pytest

from dyad.corpus.model import Event, HeadMotion, Speaker
from dyad.rewards import HeadGestureConfig, detect_head_gestures, speaker_gestures
from dyad.rewards.head_gestures import detrended_angles

from dyad.rewards.synthetic import match, synthetic_head

RATE = 120.0


# Variants of the synthetic motion (dyad.rewards.synthetic). The detector's defaults were tuned on
# seeds 0-5; the tests use other seeds. "sqrt_sine": gestures that build up and die down, so
# their first and last swings are smaller; "wobble": plus 0.5 deg of speech-related head motion
# in the nods' own band (0.5-4 Hz) on every axis.
VARIANTS = {
    "rect": {},
    "sqrt_sine": {"envelope": "sqrt_sine"},
    "sqrt_sine_wobble": {"envelope": "sqrt_sine", "wobble_deg": 0.5},
}


@pytest.mark.parametrize("causal", [False, True], ids=["zero_phase", "causal"])
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_finds_95_percent_of_gestures_within_150_ms(variant, causal):
    """Found = an event of the right type whose end is within 150 ms of the gesture's true time.

    The true time is the gesture's last significant extremum (>= 30 % of its peak): an event
    ends at its last extremum, and that is where its connection event is marked offline (for
    the minimal two-extremum gesture it is the second extremum, as the reference marks it).
    The start must match the first extremum as well for most gestures, and events that match
    no gesture stay rare.
    """
    cfg = HeadGestureConfig(causal=causal)
    found = starts = total = false = 0
    for seed in (10, 11):
        head, truth = synthetic_head(seed, minutes=10.0, **VARIANTS[variant])
        events = detect_head_gestures(head, cfg)
        f, fp, _, _ = match(events, truth, tol_s=0.150, on="end")
        found, total, false = found + f, total + len(truth), false + fp
        starts += match(events, truth, tol_s=0.150, on="start")[0]
    assert total > 200
    assert found / total >= 0.95, f"found {found}/{total}"
    assert starts / total >= 0.90, f"starts {starts}/{total}"
    assert false / 20.0 <= 1.0, f"{false} unmatched events in 20 min"


@pytest.mark.parametrize("causal", [False, True], ids=["zero_phase", "causal"])
@pytest.mark.parametrize("wobble", [0.0, 0.5], ids=["still", "wobble"])
def test_at_most_one_false_event_per_minute_without_gestures(wobble, causal):
    cfg = HeadGestureConfig(causal=causal)
    n = 0
    for seed in (110, 111):
        head, truth = synthetic_head(seed, minutes=10.0, gestures=False, wobble_deg=wobble)
        assert truth == []
        n += len(detect_head_gestures(head, cfg))
    assert n / 20.0 <= 1.0, f"{n} false events in 20 minutes"


def test_match_checks_the_requested_time():
    ev = [Event("nod", 1.0, 1.5)]
    assert match(ev, [("nod", 1.0, 1.9)], 0.15, on="start")[0] == 1
    assert match(ev, [("nod", 1.0, 1.9)], 0.15, on="end")[0] == 0
    assert match(ev, [("nod", 1.2, 1.5)], 0.15, on="both")[0] == 0
    assert match(ev, [("shake", 1.0, 1.5)], 0.15)[:2] == (0, 1)


@pytest.mark.parametrize("causal", [False, True], ids=["zero_phase", "causal"])
def test_harsher_motion_still_meets_the_target(causal):
    """More head wander (2 deg) and three posture shifts a minute."""
    cfg = HeadGestureConfig(causal=causal)
    head, truth = synthetic_head(15, minutes=10.0, wander_deg=2.0, posture_shifts_per_min=3.0)
    found, _, _, _ = match(detect_head_gestures(head, cfg), truth, tol_s=0.150)
    assert found / len(truth) >= 0.95
    quiet, _ = synthetic_head(16, minutes=10.0, gestures=False, wander_deg=2.0, posture_shifts_per_min=3.0)
    assert len(detect_head_gestures(quiet, cfg)) <= 10


def _head(pitch, yaw, t):
    return HeadMotion(t, np.c_[pitch, np.zeros_like(t), yaw], rate=RATE)


def test_event_spans_first_to_last_extremum_and_types():
    t = np.arange(0, 12, 1 / RATE)
    burst = lambda t0, f, cycles: np.where((t >= t0) & (t < t0 + cycles / f), 6 * np.sin(2 * np.pi * f * (t - t0)), 0.0)
    head = _head(burst(2.0, 2.0, 2), burst(7.0, 2.5, 1), t)
    ev = detect_head_gestures(head)
    assert [e.type for e in ev] == ["nod", "shake"]
    # 2 Hz, 2 cycles from 2.0 s: extrema at 2.125 ... 2.875; 2.5 Hz, 1 cycle from 7.0: 7.1, 7.3
    assert ev[0].start == pytest.approx(2.125, abs=0.02) and ev[0].end == pytest.approx(2.875, abs=0.02)
    assert ev[1].start == pytest.approx(7.1, abs=0.02) and ev[1].end == pytest.approx(7.3, abs=0.02)
    assert ev[0].source == "head_motion"


def test_not_gestures():
    t = np.arange(0, 20, 1 / RATE)
    zeros = np.zeros_like(t)
    # a glance away and back: one extremum only
    glance = 20 * np.exp(-0.5 * ((t - 5) / 0.15) ** 2)
    # a slow oscillation: extrema 1 s apart (> max_interval_s)
    slow = np.where((t > 10) & (t < 14), 6 * np.sin(2 * np.pi * 0.5 * (t - 10)), 0.0)
    # a diagonal (circular) oscillation: neither axis dominates
    circ_p = np.where((t > 16) & (t < 17), 6 * np.sin(2 * np.pi * 2 * (t - 16)), 0.0)
    circ_y = np.where((t > 16) & (t < 17), 6 * np.cos(2 * np.pi * 2 * (t - 16)), 0.0)
    assert detect_head_gestures(_head(zeros, glance, t)) == []
    assert detect_head_gestures(_head(slow, zeros, t)) == []
    assert detect_head_gestures(_head(circ_p, circ_y, t)) == []
    # too small: 2 deg peak-to-peak
    small = np.where((t > 3) & (t < 4), 1.0 * np.sin(2 * np.pi * 2 * (t - 3)), 0.0)
    assert detect_head_gestures(_head(small, zeros, t)) == []


def test_dropouts():
    t = np.arange(0, 12, 1 / RATE)
    pitch = np.where((t >= 2) & (t < 3), 6 * np.sin(2 * np.pi * 2 * (t - 2)), 0.0)
    pitch = np.where((t >= 7) & (t < 8), 6 * np.sin(2 * np.pi * 2 * (t - 7)), pitch)
    short = pitch.copy()
    short[(t > 2.3) & (t < 2.4)] = np.nan  # 0.1 s dropout: interpolated
    short[(t > 7.2) & (t < 8.5)] = np.nan  # 1.3 s dropout: splits the series
    ev = detect_head_gestures(_head(short, np.zeros_like(t), t))
    assert [(e.type, round(e.start)) for e in ev] == [("nod", 2)]
    assert detect_head_gestures(HeadMotion(np.zeros(0), np.zeros((0, 3)))) == []


def test_causal_detrending_uses_only_the_past():
    head, _ = synthetic_head(3, minutes=0.5)
    x = head.angles[:, [0, 2]]
    cfg = HeadGestureConfig(causal=True)
    full = detrended_angles(x, RATE, cfg)
    cut = 1500
    np.testing.assert_allclose(detrended_angles(x[:cut], RATE, cfg), full[:cut], atol=1e-9)
    offline = detrended_angles(x, RATE, HeadGestureConfig(causal=False))
    assert not np.allclose(detrended_angles(x[:cut], RATE, HeadGestureConfig(causal=False)), offline[:cut], atol=1e-6)


def test_bad_head_motion_names_the_file():
    t = np.array([0.0, 0.1, 0.1, 0.2])
    head = HeadMotion(t, np.zeros((4, 3)), source="Ses01F/head.txt")
    with pytest.raises(ValueError, match=r"Ses01F/head.txt.*increase strictly"):
        detect_head_gestures(head)


def test_speaker_gestures_sources():
    t = np.arange(0, 8, 1 / RATE)
    pitch = np.where((t >= 2) & (t < 3), 6 * np.sin(2 * np.pi * 2 * (t - 2)), 0.0)
    head = _head(pitch, np.zeros_like(t), t)
    annotated = Event("nod", 5.0, 5.5, "elan:Nod")
    both = Speaker("a", "F", events=[annotated], head=head)
    only_head = Speaker("b", "M", head=head)
    nothing = Speaker("c", "M")
    ev, src = speaker_gestures(both, "auto")
    assert ev == [annotated] and src == {"nod": "annotations", "shake": "detector"}
    ev, src = speaker_gestures(only_head, "auto")
    assert [e.type for e in ev] == ["nod"] and src["nod"] == "detector"
    assert speaker_gestures(only_head, "annotations") == ([], {"nod": "none", "shake": "none"})
    ev, src = speaker_gestures(both, "detector")
    assert annotated not in ev and [e.type for e in ev] == ["nod"]
    assert speaker_gestures(nothing, "auto")[1] == {"nod": "none", "shake": "none"}
    with pytest.raises(ValueError, match="head_gestures"):
        speaker_gestures(both, "sometimes")


def from_extrema(t, times, values, lead=0.125):
    """A smooth angle series through the given extrema (half-cosine between them), 0 elsewhere."""
    times = np.r_[times[0] - lead, times, times[-1] + lead]
    values = np.r_[0.0, values, 0.0]
    out = np.zeros_like(t)
    for (t0, t1), (v0, v1) in zip(zip(times[:-1], times[1:]), zip(values[:-1], values[1:])):
        m = (t >= t0) & (t < t1)
        out[m] = v0 + (v1 - v0) * (1 - np.cos(np.pi * (t[m] - t0) / (t1 - t0))) / 2
    return out


@pytest.mark.parametrize("causal", [False, True], ids=["zero_phase", "causal"])
def test_two_nods_in_a_row_are_two_gestures(causal):
    """Two quick nods joined by one slow swing (0.6 s, within max_interval_s) are split there."""
    t = np.arange(0, 8, 1 / RATE)
    ext = [2.0, 2.125, 2.25, 2.85, 2.975, 3.1]
    pitch = from_extrema(t, ext, [5.0, -5.0, 5.0, -5.0, 5.0, -5.0])
    ev = detect_head_gestures(_head(pitch, np.zeros_like(t), t), HeadGestureConfig(causal=causal))
    assert [e.type for e in ev] == ["nod", "nod"]
    np.testing.assert_allclose([(e.start, e.end) for e in ev], [(2.0, 2.25), (2.85, 3.1)], atol=0.06)  # causal: filter lag
    # without the rhythm rule they chain into one 1.1 s gesture
    loose = detect_head_gestures(_head(pitch, np.zeros_like(t), t), HeadGestureConfig(causal=causal, max_interval_ratio=10.0))
    assert len(loose) == 1


def test_causal_gestures_are_known_at_their_confirmation_time():
    """Cut the head motion at a gesture's ``confirmed_at``: the causal detector already reports
    it, with the same start and time, and a sample earlier it does not (also across dropouts)."""
    from dyad.rewards import detect_gestures

    head, _ = synthetic_head(12, minutes=1.5, envelope="sqrt_sine", wobble_deg=0.3)
    angles = head.angles.copy()
    cfg = HeadGestureConfig(causal=True)
    full = detect_gestures(HeadMotion(head.times, angles, head.names, head.rate), cfg)
    # put a bridged dropout (0.2 s < max_gap_interp_s) right over some confirmation times
    for g in full[::3]:
        angles[(head.times > g.confirmed_at - 0.1) & (head.times < g.confirmed_at + 0.1)] = np.nan
    h = HeadMotion(head.times, angles, head.names, head.rate)
    full = detect_gestures(h, cfg)
    assert len(full) >= 15
    for g in full:
        keep = h.times <= g.confirmed_at
        cut = detect_gestures(HeadMotion(h.times[keep], h.angles[keep], h.names, h.rate), cfg)
        same = [x for x in cut if x.event.start == g.event.start and x.event.type == g.event.type]
        assert same and same[0].confirmed_at == g.confirmed_at, f"gesture at {g.event.start}"
        keep = h.times < g.confirmed_at
        earlier = detect_gestures(HeadMotion(h.times[keep], h.angles[keep], h.names, h.rate), cfg)
        assert not [x for x in earlier if x.confirmed_at >= g.confirmed_at - 1e-9 or x.event.start == g.event.start]
