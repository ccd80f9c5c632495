"""Connection events and the agents' rewards on hand-built dialogs with exact expected values."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dyad.corpus.model import Dialog, Event, HeadMotion, Speaker, Turn
from dyad.rewards import HeadGestureConfig, RewardConfig, agent_rewards, connection_events, mtbce, pace
from dyad.rewards.connection_events import as_reward_config, observed_until

HOP = 0.025


def frame_at(stamp: float) -> int:
    return int(round(stamp / HOP)) - 1


def two_party_dialog() -> Dialog:
    """A: 0, B: 1. Expected CEs (time, type, party):

    1.5 backchannel B (laugh during A's turn), 4.0 adjacency pair B (overlap 0.2 s),
    5.5 backchannel A (laugh during B's turn), 14.5 adjacency pair B (gap 0.5 s),
    16.2 adjacency pair A (gap 0.2 s), 17.2 backchannel A (nod 0.8 s after B's turn ended).
    Not CEs: A's [10,14) after a 2 s gap, B's [23,30) overlapping A's [20,25) by 2 s, A's laugh
    in its own turn at 20 s, B's smile starting exactly 1 s after A's turn [16.2, 18) ended
    (the after-turn window is half-open).
    """
    a = Speaker(
        "a", "F",
        turns=[Turn(0, 4), Turn(10, 14), Turn(16.2, 18), Turn(20, 25)],
        events=[Event("laugh", 5.0, 5.5), Event("laugh", 20.0, 20.5), Event("nod", 16.8, 17.2)],
    )
    b = Speaker(
        "b", "M",
        turns=[Turn(3.8, 8), Turn(14.5, 16), Turn(23, 30)],
        events=[Event("laugh", 1.0, 1.5), Event("smile", 19.0, 19.4)],
    )
    return Dialog("d", "s", (a, b), 40.0)


def test_connection_events_of_the_two_party_dialog():
    ces = connection_events(two_party_dialog())
    got = [(c.time, c.type, c.party) for c in ces]
    assert got == [
        (1.5, "backchannel", 1),
        (4.0, "adjacency_pair", 1),
        (5.5, "backchannel", 0),
        (14.5, "adjacency_pair", 1),
        (16.2, "adjacency_pair", 0),
        (17.2, "backchannel", 0),
    ]
    ap = [c for c in ces if c.type == "adjacency_pair"]
    assert [round(c.delay, 3) for c in ap] == [-0.2, 0.5, 0.2]
    assert [c.kind for c in ces if c.type == "backchannel"] == ["laugh", "laugh", "nod"]


def test_whose_reward_and_party_filter():
    d = two_party_dialog()
    t19, t18975, t162, t16175 = frame_at(19.0), frame_at(18.975), frame_at(16.2), frame_at(16.175)
    r = agent_rewards(d)
    assert r.shape == (2, 1600) and r.dtype == np.float32
    # agent A (row 0) is rewarded with B's pace: B's backchannels + all joint CEs (default)
    # = {1.5, 4.0, 14.5, 16.2}
    assert r[0, t162] == pytest.approx(4 / 15)  # (1.2, 16.2]
    assert r[0, t16175] == pytest.approx(3 / 15)
    assert r[0, t18975] == pytest.approx(3 / 15)  # (3.975, 18.975]: 4.0 inside
    assert r[0, t19] == pytest.approx(2 / 15)  # (4.0, 19.0]: 4.0 exactly at the edge, out
    np.testing.assert_array_equal(r[0], pace(d, 1))
    np.testing.assert_array_equal(r[1], pace(d, 0))
    # agent B (row 1): A's backchannels {5.5, 17.2} + joint CEs {4.0, 14.5, 16.2}
    assert r[1, t19] == pytest.approx(4 / 15)
    # "both": B's pace, i.e. A's reward, also counts A's own backchannels (5.5, 17.2)
    both = agent_rewards(d, RewardConfig(backchannel_parties="both"))
    assert both[0, t19] == pytest.approx(4 / 15)  # {5.5, 14.5, 16.2, 17.2}
    # joint CEs restricted to the partner: only the pairs B completed count for B
    jp = agent_rewards(d, RewardConfig(joint_parties="partner"))
    assert jp[0, t19] == pytest.approx(1 / 15)  # {14.5}
    assert jp[1, t19] == pytest.approx(3 / 15)  # A: {5.5, 16.2, 17.2}


def test_weights_and_type_selection():
    d = two_party_dialog()
    cfg = RewardConfig(weights={"adjacency_pair": 0.5, "mutual_gaze": 1.0, "backchannel": 1.0, "directed_gaze": 1.0},
                       backchannel_types={"laugh": 2.0, "smile": 1.0, "shake": 1.0})
    r = agent_rewards(d, cfg)
    # B's pace at 19.0: APs 14.5, 16.2 at weight 0.5 each
    assert r[0, frame_at(19.0)] == pytest.approx(1.0 / 15)
    # A's pace at 19.0: laugh 5.5 at weight 2, the nod no longer counts, APs 0.5 + 0.5
    assert r[1, frame_at(19.0)] == pytest.approx(3.0 / 15)


def test_alignment_modes_on_a_dialog():
    d = two_party_dialog()
    fut = pace(d, 1, RewardConfig(alignment="future"))
    assert fut[frame_at(1.5)] == pytest.approx(3 / 15)  # (1.5, 16.5]: 4.0, 14.5, 16.2
    cen = pace(d, 1, RewardConfig(alignment="centred"))
    assert cen[frame_at(9.0)] == pytest.approx(3 / 15)  # (1.5, 16.5]: 1.5 at the edge is out
    assert cen[frame_at(8.975)] == pytest.approx(4 / 15)  # (1.475, 16.475]: 1.5, 4.0, 14.5, 16.2
    assert cen[frame_at(1.7)] == pytest.approx(2 / 15)  # (-5.8, 9.2]: 1.5, 4.0
    m = mtbce(d, 1)
    assert m[frame_at(16.2)] == pytest.approx(15 / 4)
    assert np.isinf(m[frame_at(1.475)])


def test_adjacency_pair_rules():
    def ap(a_turns, b_turns, **kw):
        d = Dialog("d", "s", (Speaker("a", "F", turns=a_turns), Speaker("b", "M", turns=b_turns)), 60.0)
        # B's responses to A only (A never answering B's last turn is a failure of A's)
        return [(round(c.time, 3), c.party, c.success) for c in connection_events(d, RewardConfig(**kw), include_failed=True)
                if c.type == "adjacency_pair" and c.party == 1]

    # gap exactly max_gap counts; just above it is a failure at end + max_gap
    assert ap([Turn(0, 2)], [Turn(3.0, 4)]) == [(3.0, 1, True)]
    assert ap([Turn(0, 2)], [Turn(3.01, 4)]) == [(3.0, 1, False)]
    # overlap exactly max_overlap counts at the first part's end; more is an interruption
    assert ap([Turn(0, 2)], [Turn(1.5, 4)]) == [(2.0, 1, True)]
    assert ap([Turn(0, 2)], [Turn(1.4, 4)]) == []
    # a turn is answered once: B's "yes" then B's next utterance are one transition
    assert ap([Turn(0, 2)], [Turn(2.2, 2.5), Turn(2.9, 5)]) == [(2.2, 1, True)]
    # A pausing inside its own talk is no transition and no failure
    assert ap([Turn(0, 2), Turn(2.5, 4)], [Turn(4.3, 6)]) == [(4.3, 1, True)]
    # B starting after A resumed (A paused 0.5 s): an interjection, not an answer; A's resumed
    # turn then goes unanswered
    assert ap([Turn(0, 5), Turn(5.5, 12)], [Turn(5.8, 7)]) == [(13.0, 1, False)]
    # B speaking through A's short turn: no transition
    assert ap([Turn(2, 3)], [Turn(0, 10)]) == []
    assert ap([Turn(0, 2)], [Turn(2.5, 4)], adjacency_max_gap_s=0.3) == [(2.3, 1, False)]
    # a short A turn that starts after B's answer and ends within the overlap allowance (A's
    # open turn cut at "now" online looks like this) does not hide the turn B answers (before
    # the fix it did: no pair at all); the short turn itself goes unanswered (a failure, which
    # never enters the pace)
    assert ap([Turn(0, 2), Turn(2.8, 2.9)], [Turn(2.5, 4)]) == [(2.5, 1, True), (3.9, 1, False)]


def test_backchannel_context():
    a = Speaker("a", "F", turns=[Turn(0, 5)])
    b = Speaker("b", "M", events=[Event("laugh", 5.9, 6.2), Event("laugh", 6.0, 6.3), Event("smile", 4.0, 4.0)])
    d = Dialog("d", "s", (a, b), 20.0)
    got = [(c.time, c.kind) for c in connection_events(d) if c.type == "backchannel"]
    # 5.9 starts within 1 s after the turn (counted at its end); 6.0 = end + 1 s exactly is out;
    # a point event inside the turn counts
    assert got == [(4.0, "smile"), (6.2, "laugh")]
    loose = [c.time for c in connection_events(d, RewardConfig(backchannel_requires_partner_turn=False)) if c.type == "backchannel"]
    # without the turn rule both laughs qualify, but they overlap: one laugh, counted at 6.2
    assert loose == [4.0, 6.2]


def test_mutual_gaze_from_annotations():
    a = Speaker("a", "F", events=[Event("gaze_at_partner", 1.0, 3.0), Event("gaze_at_partner", 10.0, 11.0)])
    b = Speaker("b", "M", events=[Event("gaze_at_partner", 1.5, 2.0), Event("gaze_at_partner", 2.5, 4.0),
                                  Event("gaze_at_partner", 20.0, 21.0)])
    d = Dialog("d", "s", (a, b), 30.0)
    ces = [c for c in connection_events(d, include_failed=True) if c.type == "mutual_gaze"]
    ok = [(c.time, c.party, round(c.delay, 3)) for c in ces if c.success]
    # B looks back at 1.5 (delay 0.5) and again at 2.5 (A still looking: delay 1.5 from A's look)
    assert ok == [(1.5, 1, 0.5), (2.5, 1, 1.5)]
    assert not any(c.one_sided for c in ces)
    failed = sorted((c.time, c.party) for c in ces if not c.success)
    # A's look at 10 and B's look at 20 are not returned within 2 s (party = who failed to return)
    assert failed == [(12.0, 1), (22.0, 0)]
    # failed CEs never count in the pace
    assert pace(d, 1, RewardConfig(joint_parties="partner"))[frame_at(23.0)] == 0.0


def test_directed_gaze_is_zero_unless_annotated():
    d = two_party_dialog()
    assert not [c for c in connection_events(d) if c.type == "directed_gaze"]
    a = Speaker("a", "F", events=[Event("directed_gaze", 1.0, 2.0)])
    b = Speaker("b", "M", events=[Event("directed_gaze", 1.2, 3.0)])
    ces = connection_events(Dialog("d", "s", (a, b), 5.0))
    assert [(c.type, c.time, c.party) for c in ces] == [("directed_gaze", 1.2, 1)]


def test_one_sided_gaze_proxy_from_head_motion():
    rate = 120.0
    t = np.arange(0, 60, 1 / rate)
    # A looks at B (yaw 0) except while away (yaw 30) in [20, 30) and [40, 50)
    yaw = np.where(((t >= 20) & (t < 30)) | ((t >= 40) & (t < 50)), 30.0, 0.0)
    head = HeadMotion(t, np.c_[np.zeros_like(t), np.zeros_like(t), yaw], rate=rate)
    a = Speaker("a", "F", head=head)
    # B speaks 0-20 (the reference direction) and 31-35; not around 50
    b = Speaker("b", "M", turns=[Turn(0, 20), Turn(29, 35)])
    d = Dialog("d", "s", (a, b), 60.0)
    ces = [c for c in connection_events(d) if c.type == "mutual_gaze"]
    # facing onsets at 0 (during B's turn), 30 (during B's turn), 50 (no partner turn: no CE);
    # counted once the facing held 0.3 s
    assert [(round(c.time, 3), c.party, c.one_sided, c.source) for c in ces] == [
        (0.3, 0, True, "head_pose_proxy"),
        (30.3, 0, True, "head_pose_proxy"),
    ]
    assert not [c for c in connection_events(d, RewardConfig(gaze_source="annotations")) if c.type == "mutual_gaze"]


def test_config_from_mapping_and_errors():
    cfg = as_reward_config({"window_s": 10.0, "detector": {"causal": True}})
    assert cfg.window_s == 10.0 and cfg.detector.causal
    with pytest.raises(ValueError, match="backchannel_parties"):
        RewardConfig(backchannel_parties="self")
    with pytest.raises(ValueError, match="unknown CE types"):
        RewardConfig(weights={"eye_roll": 1.0})
    with pytest.raises(ValueError, match="whole number of frames"):
        pace(two_party_dialog(), 0, RewardConfig(window_s=1.01))


def test_pace_components_sum_to_the_pace_and_summary():
    from dyad.rewards import pace_components, summarize_connection_events

    d = two_party_dialog()
    for cfg in (RewardConfig(), RewardConfig(backchannel_parties="both", joint_parties="partner")):
        for i in (0, 1):
            parts = pace_components(d, i, cfg)
            np.testing.assert_allclose(sum(parts.values()), pace(d, i, cfg), atol=1e-6)
    parts = pace_components(d, 0)
    assert parts["backchannel:nod"][frame_at(17.2)] == pytest.approx(1 / 15)
    assert parts["backchannel:smile"].max() == 0.0
    summary = summarize_connection_events(connection_events(d, include_failed=True), d.duration)
    assert summary["adjacency_pair"]["count"] == 3
    assert summary["adjacency_pair"]["party1"] == 2 and summary["adjacency_pair"]["party0"] == 1
    assert summary["backchannel:laugh"] == {"count": 2, "party0": 1, "party1": 1, "failed": 0, "one_sided": 0, "per_min": 3.0}


def test_two_sided_head_pose_gaze_counts_once_both_facings_held():
    rate = 120.0
    t = np.arange(0, 40, 1 / rate)
    zeros = np.zeros_like(t)
    yaw_a = np.where((t >= 20) & (t < 30), 30.0, 0.0)  # A looks away 20-30 s
    yaw_b = np.where((t >= 20) & (t < 31), 30.0, 0.0)  # B looks away 20-31 s
    a = Speaker("a", "F", turns=[Turn(0, 10)], head=HeadMotion(t, np.c_[zeros, zeros, yaw_a], rate=rate))
    b = Speaker("b", "M", turns=[Turn(10, 20)], head=HeadMotion(t, np.c_[zeros, zeros, yaw_b], rate=rate))
    ces = [c for c in connection_events(Dialog("d", "s", (a, b), 40.0)) if c.type == "mutual_gaze"]
    # both face each other from 0 (known at 0.3 s); A returns at 30, B at 31: mutual from 31,
    # known once B's facing held 0.3 s; B completed it
    assert [(round(c.time, 3), c.party, c.one_sided, c.source) for c in ces] == [
        (0.3, 0, False, "head_pose_proxy"),
        (31.3, 1, False, "head_pose_proxy"),
    ]


def test_backchannel_ending_at_the_partner_turn_start_is_not_inside_it():
    a = Speaker("a", "F", turns=[Turn(5, 8)])
    b = Speaker("b", "M", events=[Event("smile", 4.0, 5.0), Event("nod", 5.0, 5.0)])
    ces = connection_events(Dialog("d", "s", (a, b), 10.0))
    assert [(c.kind, c.time) for c in ces if c.type == "backchannel"] == [("nod", 5.0)]


def test_a_laugh_only_turn_is_one_backchannel_not_also_an_adjacency_pair():
    a = Speaker("a", "F", turns=[Turn(0, 3, "So I told him no.")])
    b = Speaker("b", "M", turns=[Turn(3.2, 4.0, "[LAUGHTER]"), Turn(6.0, 8.0, "Really? [LAUGHTER]")],
                events=[Event("laugh", 3.2, 4.0, "transcription")])
    d = Dialog("d", "s", (a, b), 10.0)
    got = [(c.type, c.time) for c in connection_events(d)]
    assert got == [("backchannel", 4.0)]  # B's 6.0 turn: 3 s after A's turn, no pair
    keep_all = [(c.type, c.time) for c in connection_events(d, RewardConfig(nonverbal_turn_pattern=""))]
    assert keep_all == [("adjacency_pair", 3.2), ("backchannel", 4.0)]
    with pytest.raises(ValueError, match="nonverbal_turn_pattern"):
        RewardConfig(nonverbal_turn_pattern="[")


def _random_dialog(rng, duration=120.0):
    turns, events, t, who = [[], []], [[], []], 0.0, 0
    while t < duration - 3:
        length = rng.uniform(0.5, 6.0)
        turns[who].append(Turn(t, min(t + length, duration)))
        for sp in (0, 1):
            for _ in range(rng.poisson(1.0)):
                s = min(t + rng.uniform(0, length), duration - 0.05)
                kind = str(rng.choice(["laugh", "smile", "nod", "shake", "gaze_at_partner"]))
                events[sp].append(Event(kind, s, min(s + rng.uniform(0.1, 2.5), duration)))
        t = max(t + length + rng.uniform(-0.7, 1.8), turns[who][-1].start + 0.2)
        who = 1 - who if rng.random() < 0.8 else who
    return Dialog("r", "s", tuple(Speaker(n, n, turns=turns[i], events=events[i]) for i, n in enumerate("ab")), duration)


def _with_head_motion(d: Dialog, seed: int) -> Dialog:
    """Both speakers get synthetic head motion with nods and shakes (and a few dropouts)."""
    from dyad.rewards.synthetic import synthetic_head

    speakers = []
    for i, sp in enumerate(d.speakers):
        head, _ = synthetic_head(seed * 2 + i, minutes=d.duration / 60.0, envelope="sqrt_sine", wobble_deg=0.3)
        angles = head.angles.copy()
        for start in np.random.default_rng(seed * 2 + i).uniform(0, d.duration - 1, size=3):
            angles[(head.times >= start) & (head.times < start + 0.15), :] = np.nan  # bridged dropouts
        speakers.append(replace(sp, head=HeadMotion(head.times, angles, head.names, head.rate)))
    return replace(d, speakers=tuple(speakers))


@pytest.mark.parametrize("source", ["annotations", "causal_detector"])
def test_past_pace_is_causal(source):
    """With alignment=past, the reward up to frame t only depends on what was observable at t.

    ``causal_detector``: nods and shakes come from the causal detector on head motion, and
    each is counted when the detector could know it, so cutting the head motion at ``now``
    changes nothing before ``now``.
    """
    # both speakers' gaze is observed: say so, or a dialog cut before one speaker's first look
    # would be scored one-sided (gaze_sides="auto" decides from the whole dialog)
    cfg = RewardConfig(gaze_sides="two", backchannel_parties="both")
    if source == "causal_detector":
        cfg = RewardConfig(gaze_sides="two", backchannel_parties="both", gaze_source="annotations",
                           head_gestures="detector", detector=HeadGestureConfig(causal=True))
    rng = np.random.default_rng(3)
    n_gestures = 0
    for k in range(10 if source == "annotations" else 4):
        d = _random_dialog(rng)
        if source == "causal_detector":
            d = _with_head_motion(d, k)
        ces = connection_events(d, cfg)
        n_gestures += sum(c.source == "head_motion" for c in ces)
        full = agent_rewards(d, cfg)
        for now in rng.uniform(5, 115, size=8):
            now = round(float(now) / HOP) * HOP
            part = agent_rewards(observed_until(d, now, cfg), cfg)
            np.testing.assert_array_equal(part, full[:, : part.shape[1]], err_msg=f"now={now}")
    if source == "causal_detector":
        assert n_gestures >= 20  # the detected nods and shakes were in play


def test_gaze_sides():
    a = Speaker("a", "F", turns=[Turn(0, 5)])
    b = Speaker("b", "M", events=[Event("gaze_at_partner", 1.0, 2.0)])
    d = Dialog("d", "s", (a, b), 10.0)
    auto = [(c.time, c.one_sided) for c in connection_events(d) if c.type == "mutual_gaze"]
    assert auto == [(1.0, True)]  # only B's gaze is known: one-sided
    assert not [c for c in connection_events(d, RewardConfig(gaze_sides="two")) if c.type == "mutual_gaze"]
    with pytest.raises(ValueError, match="gaze_sides"):
        RewardConfig(gaze_sides="three")


def test_agent_rewards_match_a_direct_count_on_random_dialogs():
    """Row i at frame t = weighted count of the partner's counted CEs in (tau - 15, tau], / 15."""
    from dyad.rewards import counted_events

    rng = np.random.default_rng(11)
    for cfg in (RewardConfig(), RewardConfig(backchannel_parties="both"), RewardConfig(alignment="future")):
        for _ in range(3):
            d = _random_dialog(rng)
            r = agent_rewards(d, cfg)
            ces = connection_events(d, cfg)
            tau = (np.arange(r.shape[1]) + 1) * HOP
            for agent in (0, 1):
                times, weights = counted_events(ces, 1 - agent, cfg)
                lo, hi = (tau - 15.0, tau) if cfg.alignment == "past" else (tau, tau + 15.0)
                direct = np.array([weights[(times > a) & (times <= b)].sum() for a, b in zip(lo, hi)]) / 15.0
                np.testing.assert_allclose(r[agent], direct, atol=1e-6)


def test_a_doubly_annotated_laugh_is_one_backchannel():
    """The same laugh on two tiers, a nod in two overlapping pieces, a smile in two touching
    pieces: one CE each, counted when the first piece completes (the labels show one run each)."""
    a = Speaker("a", "F", turns=[Turn(0, 8)])
    b = Speaker("b", "M", events=[
        Event("laugh", 1.0, 1.6, "elan:Laugh"), Event("laugh", 1.0, 1.6, "transcription"),
        Event("nod", 2.0, 2.5), Event("nod", 2.2, 2.8),
        Event("smile", 4.0, 4.5), Event("smile", 4.5, 5.0),
        Event("laugh", 6.0, 6.4),  # a second, separate laugh
    ])
    d = Dialog("d", "s", (a, b), 20.0)
    got = [(c.kind, c.time) for c in connection_events(d) if c.type == "backchannel"]
    assert got == [("laugh", 1.6), ("nod", 2.5), ("smile", 4.5), ("laugh", 6.4)]
    assert agent_rewards(d)[0, frame_at(10.0)] == pytest.approx(4 / 15)
    # a nod and a laugh that overlap are two different backchannels
    c = Speaker("b", "M", events=[Event("nod", 1.0, 1.5), Event("laugh", 1.2, 1.8)])
    assert len(connection_events(Dialog("d", "s", (a, c), 20.0))) == 2


def test_an_unaccepted_piece_does_not_hide_its_duplicate():
    """Only pieces that are backchannels (in the partner's turn or just after) absorb others."""
    a = Speaker("a", "F", turns=[Turn(0, 5)])
    # [6.1, 6.2) starts 1.1 s after the turn: not a backchannel; [5.95, 6.3) is one
    b = Speaker("b", "M", events=[Event("laugh", 6.1, 6.2), Event("laugh", 5.95, 6.3)])
    got = [(c.kind, c.time) for c in connection_events(Dialog("d", "s", (a, b), 20.0))]
    assert got == [("laugh", 6.3)]


def test_one_sided_proxy_accepts_a_look_within_the_response_window_after_the_turn():
    rate = 120.0
    t = np.arange(0, 60, 1 / rate)
    # A faces B (yaw 0) except in [18, 21) and [26, 35.5)
    away = ((t >= 18) & (t < 21)) | ((t >= 26) & (t < 35.5))
    head = HeadMotion(t, np.c_[np.zeros_like(t), np.zeros_like(t), np.where(away, 30.0, 0.0)], rate=rate)
    a = Speaker("a", "F", head=head)
    # B's turns end at 20 and 33: A turns back 1 s after the first (within gaze_response_s = 2),
    # 2.5 s after the second (too late)
    b = Speaker("b", "M", turns=[Turn(0, 20), Turn(30, 33)])
    d = Dialog("d", "s", (a, b), 60.0)
    got = [round(c.time, 3) for c in connection_events(d) if c.type == "mutual_gaze"]
    assert got == [0.3, 21.3]
    late = [round(c.time, 3) for c in connection_events(d, RewardConfig(gaze_response_s=3.0)) if c.type == "mutual_gaze"]
    assert late == [0.3, 21.3, 35.8]


def test_a_doubly_annotated_look_is_one_gaze():
    g = Speaker("g", "M", events=[Event("gaze_at_partner", 1, 2), Event("gaze_at_partner", 1, 2)])
    h = Speaker("h", "F", events=[Event("gaze_at_partner", 1.5, 3)])
    got = [(c.type, c.time) for c in connection_events(Dialog("d", "s", (h, g), 10.0))]
    assert got == [("mutual_gaze", 1.5)]
    # one-sided (only g has gaze): the duplicated look is one CE, and so are overlapping pieces
    f = Speaker("f", "F", turns=[Turn(0, 5)])
    g2 = Speaker("g", "M", events=[Event("gaze_at_partner", 1, 2), Event("gaze_at_partner", 1, 2),
                                   Event("gaze_at_partner", 1.5, 2.5)])
    got = [(c.type, c.time, c.one_sided) for c in connection_events(Dialog("d", "s", (f, g2), 10.0))]
    assert got == [("mutual_gaze", 1.0, True)]


def test_backchannel_weight_scales_every_backchannel_type():
    d = two_party_dialog()
    cfg = RewardConfig(weights={"adjacency_pair": 1.0, "mutual_gaze": 1.0, "backchannel": 0.5, "directed_gaze": 1.0},
                       backchannel_types={"laugh": 2.0, "smile": 1.0, "nod": 1.0, "shake": 1.0})
    r = agent_rewards(d, cfg)
    # A's pace at 19.0: laugh 5.5 at 0.5 * 2, nod 17.2 at 0.5 * 1, APs 4.0 (edge: out), 14.5, 16.2 at 1
    assert r[1, frame_at(19.0)] == pytest.approx(3.5 / 15)
    # B's pace at 16.2: laugh 1.5 at 0.5 * 2, APs 4.0, 14.5, 16.2
    assert r[0, frame_at(16.2)] == pytest.approx(4.0 / 15)


# --- an independent, deliberately naive implementation of the counted CEs ------------------

def _naive_merge(intervals):
    """Union of overlapping [start, end) looks, one speaker (touching looks stay apart)."""
    out = []
    for s, e in sorted(intervals):
        if out and s < out[-1][1]:
            out[-1][1] = max(out[-1][1], e)
        else:
            out.append([s, e])
    return out


def _naive_ces(d, cfg):
    """(time, type, party, kind) of the successful CEs, rule by rule, with plain loops."""
    gap, ovl = cfg.adjacency_max_gap_s, cfg.adjacency_max_overlap_s
    turns = [sorted((t.start, t.end) for t in sp.turns) for sp in d.speakers]
    out = []
    # adjacency pairs: a response answers the initiator turn that ended last before it started
    for r in (0, 1):
        init, resp = turns[1 - r], turns[r]
        answered = set()
        for k, (s, e) in enumerate(resp):
            best = None
            for j, (i_s, i_e) in enumerate(init):
                if i_e <= s + ovl and (best is None or i_e >= init[best][1]):
                    best = j
            if best is None or best in answered:
                continue
            i_s, i_e = init[best]
            if not (i_s < s and i_e - ovl <= s <= i_e + gap and e > i_e):
                continue
            if any(s2 < i_e < e2 for s2, e2 in resp[:k]):
                continue  # the responder was already talking
            if any(i_e < s2 <= s for s2, _ in init):
                continue  # the initiator resumed first
            answered.add(best)
            out.append((max(s, i_e), "adjacency_pair", r, "turn"))
    # backchannels: in the partner's turn or starting within 1 s after; duplicates counted once
    for i in (0, 1):
        ok = []
        for e in d.speakers[i].events:
            if e.type not in cfg.backchannel_types:
                continue
            for ps, pe in turns[1 - i]:
                reaches = e.end > ps or (e.end == e.start and e.start >= ps)
                if e.start < pe + cfg.backchannel_after_turn_s and reaches:
                    ok.append(e)
                    break
        for kind in {e.type for e in ok}:
            mine = sorted((e for e in ok if e.type == kind), key=lambda e: (e.end, e.start))
            for k, e in enumerate(mine):
                if all(p.end < e.start for p in mine[:k]):
                    out.append((e.end, "backchannel", i, kind))
    # mutual gaze from annotations
    looks = [_naive_merge([(e.start, e.end) for e in sp.events if e.type == "gaze_at_partner"]) for sp in d.speakers]
    if looks[0] and looks[1]:
        for sa, ea in looks[0]:
            for sb, eb in looks[1]:
                if (sa < eb and sb < ea) or sa == sb:
                    out.append((max(sa, sb), "mutual_gaze", 1 if sb > sa else 0, "gaze"))
    else:
        for i in (0, 1):
            for s, _ in looks[i]:
                if any(ps <= s < pe + cfg.gaze_response_s for ps, pe in turns[1 - i]):
                    out.append((s, "mutual_gaze", i, "gaze"))
    return out


def _naive_pace(ces, who, cfg, n, hop):
    wt = []
    for t, typ, party, kind in ces:
        rule = cfg.backchannel_parties if typ == "backchannel" else cfg.joint_parties
        if rule == "partner" and party != who:
            continue
        w = cfg.weights[typ] * (cfg.backchannel_types[kind] if typ == "backchannel" else 1.0)
        wt.append((t, w))
    W = cfg.window_s
    ahead = {"past": 0.0, "centred": (round(W / hop) // 2) * hop, "future": W}[cfg.alignment]
    out = np.zeros(n)
    for f in range(n):
        tau = (f + 1) * hop
        out[f] = sum(w for t, w in wt if tau - W + ahead < t <= tau + ahead) / W
    return out


@pytest.mark.parametrize("alignment", ["past", "centred", "future"])
def test_agent_rewards_match_a_naive_reimplementation(alignment):
    """Event extraction, party filter, weights and window, against loops written from the docs."""
    rng = np.random.default_rng(23)
    cfgs = [
        RewardConfig(alignment=alignment),
        RewardConfig(alignment=alignment, backchannel_parties="both", joint_parties="partner",
                     weights={"adjacency_pair": 0.5, "mutual_gaze": 2.0, "backchannel": 1.5, "directed_gaze": 1.0},
                     backchannel_types={"laugh": 2.0, "smile": 0.5, "nod": 1.0}),
    ]
    for cfg in cfgs:
        for k in range(4):
            d = _random_dialog(rng, duration=60.0)
            if k >= 2:  # one speaker without gaze: the one-sided rule
                sp = list(d.speakers)
                sp[k - 2] = replace(sp[k - 2], events=[e for e in sp[k - 2].events if e.type != "gaze_at_partner"])
                d = replace(d, speakers=tuple(sp))
            r = agent_rewards(d, cfg)
            ces = _naive_ces(d, cfg)
            assert len(ces) > 5
            for agent in (0, 1):
                slow = _naive_pace(ces, 1 - agent, cfg, r.shape[1], HOP)
                np.testing.assert_allclose(r[agent], slow, atol=1e-6, err_msg=f"{alignment} agent {agent} dialog {k}")
