"""The partner's known response to backchannels, measured exactly with common random numbers.

Every test restores the same recorded frame twice (or runs two configs that differ in one
response parameter): the exogenous noise of both runs is identical, so any difference in the
partner's engagement is the response model's, frame for frame.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dyad.simulate import InteractivePartner, SimConfig
from dyad.simulate.recording import EVENT_TYPES, record_dialog
from dyad.simulate.rng import FrameStream, Stream

LAUGH = EVENT_TYPES.index("laugh")


def _with(cfg: SimConfig, **engagement: float) -> SimConfig:
    return dataclasses.replace(cfg, engagement=dataclasses.replace(cfg.engagement, **engagement))


def _laughs_near(rec, speaker: int, a: int, b: int) -> bool:
    ev = rec.events[(rec.events[:, 0] == speaker) & (rec.events[:, 1] == LAUGH)]
    return bool(np.any((ev[:, 2] < b) & (ev[:, 3] > a)))


def _quick_laughable_hold(cfg: SimConfig, delay: int):
    """A dialog and a laughable cue ``c1`` of speaker ``i`` after which ``i`` holds the floor with a
    new laughable turn starting before ``c1 + delay``, whose own window opens after ``c1 + delay``;
    its partner does not laugh around ``c1``."""
    post, pre = int(round(cfg.engagement.cue_post_s / cfg.hop_s)), int(round(cfg.engagement.cue_pre_s / cfg.hop_s))
    for d in range(40):
        rec = record_dialog(cfg, cfg.seed, d, d // cfg.dialogs_per_session, audio=False)[0]
        for i in (0, 1):
            mine = rec.turns[rec.turns[:, 0] == i]
            for a, b in zip(mine[:-1], mine[1:]):
                c1, s2, c2 = int(a[2]), int(b[1]), int(b[2])
                others = rec.turns[(rec.turns[:, 1] > c1) & (rec.turns[:, 1] < s2)]
                if (a[3] and b[3] and len(others) == 0 and s2 <= c1 + delay and c2 - pre > c1 + delay
                        and c1 + post + 5 < rec.n_frames and c1 > 400
                        and not _laughs_near(rec, 1 - i, c1 - pre, c1 + post + 2)):
                    return rec, i, c1
    raise AssertionError("no quick laughable hold turn found in 40 dialogs")


def _reacting(rec, listener: int, t: int, after: int = 40) -> bool:
    """Whether a laugh of ``listener`` at frame ``t`` reacts to its partner: the partner speaks at
    ``t`` or ended a turn at most ``after`` frames before, and the listener does not speak."""
    own = rec.turns[rec.turns[:, 0] == listener]
    other = rec.turns[rec.turns[:, 0] == 1 - listener]
    speaking = np.any((own[:, 1] <= t) & (t < own[:, 2]))
    return bool(not speaking and np.any((other[:, 1] <= t) & (t < other[:, 2] + after)))


def _no_put_off(cfg: SimConfig) -> SimConfig:
    """The response model without the put-off's side effects on turn taking and rates (the
    mistimed and overlong engagement losses stay): the partner's engagement is then changed by
    the agent's laughs alone, so two rollouts differ by exactly the losses."""
    return _with(cfg, put_off_factor=1.0, put_off_stalls_exchange=False, long_laugh_yields_floor=False)


def _partner(cfg: SimConfig, rec) -> InteractivePartner:
    return InteractivePartner(cfg, rec.seed, rec.dialog_index, rec.n_frames * cfg.hop_s,
                              session_index=rec.session_index, audio=False, recording=rec)


def _run(p: InteractivePartner, start: int, agent: int, actions: list[int], n: int) -> np.ndarray:
    """Partner engagement after each of ``n`` frames from ``start``; the agent plays ``actions`` then 0."""
    p.restore(start)
    out = []
    for k in range(n):
        a = [-1, -1]
        a[agent] = actions[k] if k < len(actions) else 0
        out.append(p.step(a).engagement[1 - agent])
    return np.array(out)


# ---------------------------------------------------------------- overlapping cue windows
def test_laugh_at_a_cue_followed_by_a_quick_laughable_hold_turn_is_timed() -> None:
    """A laugh 1 s after a cue counts as timed (once it has lasted ``min_timed_laugh_s``) even
    though the speaker has already started its next laughable turn (whose own window has not
    opened yet)."""
    cfg = SimConfig(minutes=2.0)
    delay = int(round(1.0 / cfg.hop_s))
    rec, i, c1 = _quick_laughable_hold(cfg, delay)
    p = _partner(cfg, rec)
    agent, laugh_at = 1 - i, c1 + delay
    m = int(round(cfg.engagement.min_timed_laugh_s / cfg.hop_s))
    quiet = _run(p, laugh_at, agent, [0], m + 2)
    laugh = _run(p, laugh_at, agent, [1] * m, m + 2)
    e0 = quiet[m - 1]
    # timed: +good_laugh_gain * (1 - e); mistimed would be -mistimed_laugh_loss * e
    assert laugh[m - 1] - e0 == pytest.approx(cfg.engagement.good_laugh_gain * (1 - e0) * (1 - cfg.hop_s / cfg.engagement.tau_s),
                                          rel=0.05, abs=0.01)
    p.restore(laugh_at)
    assert p.cue_window(i) == (c1 - 10, c1 + 60, False)  # the oracle sees the open window, not the next cue's
    p.restore(laugh_at)
    a = [-1, -1]
    a[agent] = 1
    for _ in range(m):
        p.step(a)
    assert p.cue_window(i)[0] > c1 - 10  # the used cue is no longer offered: the next one is


def test_missed_cue_loss_applies_to_a_cue_overtaken_by_a_new_laughable_turn() -> None:
    """The old cue's window closes without a laugh: its missed-cue loss hits exactly one frame
    after the window (same noise, only ``missed_cue_loss`` differs between the runs)."""
    cfg = SimConfig(minutes=2.0)
    rec, i, c1 = _quick_laughable_hold(cfg, int(round(1.0 / cfg.hop_s)))
    close = c1 + int(round(cfg.engagement.cue_post_s / cfg.hop_s))
    agent, start = 1 - i, close - 3
    with_loss = _run(_partner(cfg, rec), start, agent, [], 6)
    no_loss = _run(_partner(_with(cfg, missed_cue_loss=0.0), rec), start, agent, [], 6)
    np.testing.assert_array_equal(with_loss[:4], no_loss[:4])  # frames up to the window's last one
    e = no_loss[4]
    assert with_loss[4] < no_loss[4] - 0.5 * cfg.engagement.missed_cue_loss * e


# ------------------------------------------------------------------- common random numbers
def _quiet_frame(p: InteractivePartner, ahead: int = 300, reacting: bool = False) -> int:
    """A frame with no laughable cue of speaker 1 from 100 frames before to ``ahead`` frames after
    (and, with ``reacting``, at which a laugh of speaker 0 reacts to speaker 1's speech)."""
    cues = p.recording.laughable_cues(1)
    labels = p.recorded_actions()
    return int(next(t for t in range(400, p.n_frames - ahead)
                    if not np.any((cues > t - 100) & (cues < t + ahead)) and labels[0, t - 100 : t].max() == 0
                    and (not reacting or _reacting(p.recording, 0, t, 0))))


def test_common_random_numbers_one_laugh_changes_engagement_deterministically() -> None:
    """Restore the same frame twice: one rollout with a single mistimed laugh, one without. The
    exogenous draws are identical, so the partner's engagement difference is the laugh's jump,
    then decays by exactly ``(1 - hop / tau)`` per frame (no noise difference at all). The laugh
    comes while the partner speaks (a reaction, so mistimed); the put-off's effects on turn
    taking are switched off so that nothing but the jump differs."""
    cfg = _no_put_off(SimConfig(minutes=2.0))
    p = InteractivePartner(cfg, seed=0, dialog_index=3, audio=False)
    t0 = _quiet_frame(p, reacting=True)
    noise = [FrameStream(p.seed, p.dialog_index, i, Stream.CONTROL, 32).block(t0, 60) for i in (0, 1)]
    m = int(round(cfg.engagement.min_timed_laugh_s / cfg.hop_s))  # the faux pas counts once the laugh lasted m frames
    assert m > 1
    quiet = _run(p, t0, 0, [0], 60)
    laugh = _run(p, t0, 0, [1] * m, 60)
    d = quiet - laugh
    np.testing.assert_array_equal(d[: m - 1], 0.0)  # no reaction before the laugh has lasted
    assert d[m - 1] > 0.02  # the mistimed laugh's loss
    k = np.arange(len(d) - (m - 1))
    # clipping at 0/1 never happens at this engagement, so the decay is exact to rounding
    np.testing.assert_allclose(d[m - 1 :], d[m - 1] * (1.0 - cfg.hop_s / cfg.engagement.tau_s) ** k, rtol=1e-9, atol=1e-12)
    # the noise of those frames is a function of (seed, dialog, speaker, frame) alone
    for i in (0, 1):
        np.testing.assert_array_equal(np.stack([p.model.noise[i].frame(t0 + j) for j in range(60)]), noise[i])


def test_a_mistimed_flick_shorter_than_min_timed_laugh_s_is_neutral() -> None:
    """A laugh that ends before ``min_timed_laugh_s`` while the partner speaks is no faux pas:
    the partner's engagement, events and turns are exactly those of no laugh at all (put-off
    and stall on), while the same laugh held for ``min_timed_laugh_s`` does change them."""
    cfg = SimConfig(minutes=2.0)
    p = InteractivePartner(cfg, seed=0, dialog_index=3, audio=False)
    t0 = _quiet_frame(p, reacting=True)
    m = int(round(cfg.engagement.min_timed_laugh_s / cfg.hop_s))

    def run(actions: list[int]) -> tuple[np.ndarray, list]:
        e = _run(p, t0, 0, actions, 200)
        # the partner's events and turns after t0 (the agent's own laugh events differ, of course)
        sp = p.dialog_so_far().speakers[1]
        return e, [(x.type, x.start, x.end) for x in sp.events if x.start >= t0 * cfg.hop_s] + [
            (tr.start, tr.end) for tr in sp.turns if tr.start >= t0 * cfg.hop_s]

    quiet_e, quiet_ev = run([0])
    flick_e, flick_ev = run([1] * (m - 1))
    held_e, _ = run([1] * m)
    np.testing.assert_array_equal(flick_e, quiet_e)
    assert flick_ev == quiet_ev
    assert held_e[m - 1] < quiet_e[m - 1] - 0.02


# --------------------------------------------------------------------- losses and gains
def test_overlong_laugh_costs_engagement_beyond_long_laugh_s() -> None:
    """A 5 s laugh vs a 1 s laugh from the same frame: identical until ``long_laugh_s``, then the
    partner loses ``long_laugh_loss_per_s * hop`` per frame (same noise in both runs; the
    put-off's effects on turn taking are off, ``test_response_model`` checks them)."""
    cfg = _no_put_off(SimConfig(minutes=2.0))
    p = InteractivePartner(cfg, seed=0, dialog_index=3, audio=False)
    t0 = _quiet_frame(p)
    short = _run(p, t0, 0, [1] * 40, 240)
    long = _run(p, t0, 0, [1] * 200, 240)
    n_long = int(round(cfg.engagement.long_laugh_s / cfg.hop_s))
    np.testing.assert_allclose(short[:n_long], long[:n_long], rtol=0, atol=1e-12)
    per_frame = cfg.engagement.long_laugh_loss_per_s * cfg.hop_s
    assert short[n_long + 20] - long[n_long + 20] > 0.5 * per_frame * 20
    assert long[199] < short[199] - 0.1
    # with the loss switched off the two laughs are indistinguishable to the partner
    q = InteractivePartner(_with(cfg, long_laugh_loss_per_s=0.0), seed=0, dialog_index=3, audio=False)
    np.testing.assert_allclose(_run(q, t0, 0, [1] * 40, 240), _run(q, t0, 0, [1] * 200, 240), rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["nod", "smile"])
def test_nod_and_smile_during_the_partners_turn_raise_engagement(name: str) -> None:
    """A nod or smile (through the step API) while the partner speaks moves its engagement
    ``backchannel_gain`` of the way to 1; the same backchannel while the partner is silent does not."""
    names = ("none", "laugh", "nod", "smile")
    cfg = SimConfig(minutes=2.0)
    p = InteractivePartner(cfg, seed=0, dialog_index=3, action_names=names, audio=False)
    a = names.index(name)
    rec = p.recording
    turn = next(row for row in rec.turns.tolist() if row[0] == 1 and row[1] > 400 and row[2] - row[1] > 60)
    t = turn[1] + 20  # inside speaker 1's turn
    p.restore(t)
    s = p.step([a, -1])
    assert (0, name) in [(i, e.type) for i, e in s.started] and s.actions[0] == a
    base = _run(p, t, 0, [0], 3)
    bc = _run(p, t, 0, [a], 3)
    e0 = base[0]
    assert bc[0] - e0 == pytest.approx(cfg.engagement.backchannel_gain * (1 - e0) * (1 - cfg.hop_s / cfg.engagement.tau_s),
                                       rel=0.05)
    # silent partner: no gain
    gap = next(g for g in range(400, rec.n_frames - 10)
               if not np.any((rec.turns[:, 0] == 1) & (rec.turns[:, 1] <= g + 2) & (rec.turns[:, 2] > g - 2)))
    np.testing.assert_allclose(_run(p, gap, 0, [a], 3), _run(p, gap, 0, [0], 3), rtol=0, atol=1e-12)


def test_higher_engagement_produces_more_connection_events() -> None:
    """Raising both speakers' engagement baselines raises every engagement-driven CE count
    (gaze, nods, smiles, laughs, quick responses) on the same noise. Overlong laughs do not
    yield the floor here (``long_laugh_yields_floor=False``): the more engaged pair laughs far
    more, and the turns its overlong laughs drop are the laughs' cost, not engagement's (with
    the default, on these 4 dialogs: 157 adjacency pairs at the low baselines, 154 at the high;
    without it 157 and 165, seeds 1 and 2: 145 / 157, 142 / 158)."""
    from dyad.rewards import RewardConfig, connection_events

    def counts(lo: float, hi: float) -> dict[str, int]:
        cfg = _with(SimConfig(minutes=3.0), baseline_min=lo, baseline_max=hi, long_laugh_yields_floor=False)
        out: dict[str, int] = {}
        for d in range(4):
            rec = record_dialog(cfg, 0, d, d // 2, audio=False)[0]
            for ce in connection_events(rec.to_dialog(), RewardConfig(gaze_sides="two")):
                key = ce.kind if ce.type == "backchannel" else ce.type
                out[key] = out.get(key, 0) + 1
        return out

    low, high = counts(0.3, 0.4), counts(0.6, 0.7)
    assert sum(high.values()) > 1.5 * sum(low.values())
    for key in ("adjacency_pair", "mutual_gaze", "nod"):
        assert high.get(key, 0) > low.get(key, 0), key


#: The trailing state fields per speaker that earlier formats lack, newest last, with the values
#: they must load as: no previous cue, no laughs, no recent laugh, not put off, no pending
#: glance, no laugh awaiting its verdict. The values written before loading differ from these,
#: so a field that is read from the vector (or left over from an earlier state) shows.
_LATE_FIELDS = {
    "prev_cue_frame": (250, -(10**9)), "prev_cue_used": (0, 1), "n_laughs": (3, 0),
    "last_laugh_start": (280, -(10**9)), "put_off_until": (320, -(10**9)), "pending_glance": (1, 0),
    "laugh_reacts": (1, 0), "laugh_untimed": (2, 0),
}


@pytest.mark.parametrize("dropped", [8, 5, 4, 2])
def test_state_vectors_of_earlier_formats_still_load(dropped: int) -> None:
    """State files of the first format (no previous cue, laugh count, last laugh onset, put-off
    time, pending glance, laugh verdict: 8 fields fewer per speaker), of the second (no last
    laugh onset: 5 fewer), of the third (no put-off time and pending glance: 4 fewer) and of the
    fourth (no ``laugh_reacts``, ``laugh_untimed``: 2 fewer) still restore; the missing fields
    start as 'no previous cue, no laughs, no recent laugh, not put off, no laugh awaiting its
    verdict' (0 for the two verdict fields), the others are the vector's."""
    from dyad.simulate.model import STATE_FIELDS, DyadModel

    assert STATE_FIELDS[-len(_LATE_FIELDS):] == tuple(_LATE_FIELDS)
    cfg = SimConfig(minutes=0.5)
    m = DyadModel(cfg, 0, 0, 0)
    for _ in range(300):
        m.step((-1, -1))
    for s in m.sp:
        for name, (value, _) in _LATE_FIELDS.items():
            setattr(s, name, value)
    v = m.state_vector()
    n = len(STATE_FIELDS)
    old = np.concatenate([v[:1], v[1 : 1 + n - dropped], v[1 + n : 1 + 2 * n - dropped]])
    m2 = DyadModel(cfg, 0, 0, 0)
    m2.load_state(v)  # the current format: every field round-trips
    assert [m2.sp[i].to_list() for i in (0, 1)] == [m.sp[i].to_list() for i in (0, 1)]
    m2.load_state(old)  # over the full state: a missing field must be set, not left over
    assert m2.frame == 300 and m2.sp[1].e == m.sp[1].e
    missing = tuple(_LATE_FIELDS)[len(_LATE_FIELDS) - dropped :]
    for i in (0, 1):
        for name, (value, default) in _LATE_FIELDS.items():
            assert getattr(m2.sp[i], name) == (default if name in missing else value), (i, name)
        kept = STATE_FIELDS[: n - dropped]
        assert m2.sp[i].to_list()[: len(kept)] == m.sp[i].to_list()[: len(kept)]
    with pytest.raises(ValueError, match="state vector has"):
        m2.load_state(v[:-3])


# ---------------------------------------------------------------- laughing along
def test_laughing_along_is_not_mistimed_but_a_lone_laugh_is() -> None:
    """A laugh that starts while the partner laughs, outside the partner's cue windows, leaves the
    partner's engagement exactly as no laugh would (with ``shared_laugh_gain`` 0; the gain:
    ``test_response_model.test_laughing_along_gains_shared_laugh_gain_once_it_has_lasted``);
    once the partner's laugh has ended and its reply window has passed the same laugh,
    reacting to the partner's speech, is mistimed
    (common random numbers: the only difference is the action). Each laugh is held for
    ``min_timed_laugh_s`` (``m`` frames): its reaction takes effect in its ``m``-th frame, and
    until then the lone laugh is neutral too."""
    cfg = _with(SimConfig(minutes=3.0), shared_laugh_gain=0.0)
    e = cfg.engagement
    pre, post = int(round(e.cue_pre_s / cfg.hop_s)), int(round(e.cue_post_s / cfg.hop_s))
    m = max(1, int(round(e.min_timed_laugh_s / cfg.hop_s)))
    # a laugh starting later than this after the partner's laugh onset no longer laughs along
    along = m + int(np.ceil(e.shared_laugh_delay_max_s / cfg.hop_s))
    for d in range(20):
        rec = record_dialog(cfg, cfg.seed, d, d // cfg.dialogs_per_session, audio=False)[0]
        for pi in (0, 1):
            cues = rec.laughable_cues(pi)
            outside = lambda t: bool(np.all((t < cues - pre - 2) | (t > cues + post + 2)))  # noqa: E731
            for _, _, a, b in rec.events[(rec.events[:, 0] == pi) & (rec.events[:, 1] == LAUGH)].tolist():
                if b - a < 4 or a < 400 or b + m + 2 >= rec.n_frames or not (outside(a + 2) and outside(b + 1)):
                    continue
                if _laughs_near(rec, 1 - pi, a - 2, b + m + 3):
                    continue
                p = _partner(cfg, rec)
                agent = 1 - pi
                along_d = _run(p, a + 2, agent, [1] * m, m) - _run(p, a + 2, agent, [0], m)
                # past the partner's laugh and its reply window (``shared_laugh_delay_max_s``
                # after the credit, ``min_timed_laugh_s`` after its onset)
                late = max(b, a + along) + 1
                if not outside(late) or _laughs_near(rec, 1 - pi, a - 2, late + m + 3) or not _reacting(rec, agent, late):
                    continue
                quiet = _run(p, late, agent, [0], m)
                lone = _run(p, late, agent, [1] * m, m) - quiet
                np.testing.assert_array_equal(along_d, 0.0)
                np.testing.assert_array_equal(lone[: m - 1], 0.0)  # no reaction before it has lasted
                assert lone[m - 1] < -0.5 * e.mistimed_laugh_loss * quiet[m - 1]
                return
    raise AssertionError("no partner laugh outside every cue window found in 20 dialogs")


# ---------------------------------------------------------------- latent-only path and traits
def test_latent_only_path_has_the_recorded_events_turns_and_engagement() -> None:
    from dyad.simulate import record_corpus

    cfg = SimConfig(sessions=1, dialogs_per_session=2, minutes=1.0)
    latent = record_corpus(cfg)
    full = record_corpus(cfg, audio=True)
    for a, b in zip(latent, full):
        assert a.dialog_id == b.dialog_id and len(a.events) > 0
        np.testing.assert_array_equal(a.events, b.events)
        np.testing.assert_array_equal(a.turns, b.turns)
        np.testing.assert_array_equal(a.engagement, b.engagement)


def test_speaker_baselines_are_stratified_across_the_corpus() -> None:
    """The ten speakers' baselines spread evenly over the range on every seed (over seeds 0-19
    their mean stays within 0.016 of the middle, 0.006 on average); independent draws wander
    about 2.6 times as far (0.047 at most, 0.016 on average)."""
    from dyad.simulate.model import speaker_traits

    e = SimConfig().engagement
    mid, span = (e.baseline_min + e.baseline_max) / 2, e.baseline_max - e.baseline_min

    def spread(cfg: SimConfig, seed: int) -> tuple[float, float]:
        b = np.sort([speaker_traits(cfg, seed, s, i).baseline for s in range(5) for i in (0, 1)])
        return abs(b.mean() - mid), float(np.max(np.diff(np.r_[e.baseline_min, b, e.baseline_max])))

    strat = [spread(SimConfig(), s) for s in range(20)]
    indep = [spread(SimConfig(engagement={"stratified_baselines": False}), s) for s in range(20)]
    assert max(m for m, _ in strat) < 0.02 and max(g for _, g in strat) < 0.25 * span
    assert np.mean([m for m, _ in indep]) > 2 * np.mean([m for m, _ in strat])


def _partner_laughs(cfg: SimConfig, dialog: int, agent_laughs: bool, n_frames: int):
    """Speaker 1's laughs ``{onset: (duration frames, laughs before)}`` while speaker 0 is the
    agent: it never laughs, or laughs for 1 s at each of speaker 1's cue windows."""
    from dyad.simulate.model import DyadModel

    m = DyadModel(cfg, cfg.seed, dialog, dialog // cfg.dialogs_per_session, controls=False)
    pre = int(round(cfg.engagement.cue_pre_s / cfg.hop_s))
    laughs, count, start = {}, 0, -1
    for t in range(n_frames):
        p = m.sp[1]
        a = 1 if agent_laughs and p.in_turn and p.laughable and p.turn_end - pre <= t < p.turn_end - pre + 40 else 0
        out = m.step((a, -1))
        for i, ev in out.started:
            if i == 1 and ev.type == "laugh":
                start = t
        for i, ev in out.ended:
            if i == 1 and ev.type == "laugh":
                laughs[start] = (t - start, count)
                count += 1
    return laughs


@pytest.mark.parametrize("sampling", ["frame", "stratified"])
def test_common_random_numbers_hold_for_laugh_durations(sampling: str) -> None:
    """The agent's timed laughs earn shared laughs from the partner, so the partner's laugh count
    differs between the two rollouts. With frame-keyed durations (the default) every later
    partner laugh starting at the same frame lasts the same; the count-indexed stratified
    scheme (the old default) breaks this, which shows the check can fail."""
    cfg = SimConfig()
    cfg = dataclasses.replace(cfg, laugh=dataclasses.replace(cfg.laugh, duration_sampling=sampling))
    n = cfg.frames_per_dialog
    shifted = same = differ = 0
    for d in range(4):
        a = _partner_laughs(cfg, d, False, n)
        b = _partner_laughs(cfg, d, True, n)
        for onset in sorted(set(a) & set(b)):
            if a[onset][1] != b[onset][1]:  # the partner's count diverged before this laugh
                shifted += 1
                same += a[onset][0] == b[onset][0]
                differ += a[onset][0] != b[onset][0]
    assert shifted >= 3
    if sampling == "frame":
        assert differ == 0 and same == shifted
    else:
        assert differ > 0


def test_latent_only_recording_is_marked_and_refuses_audio(tmp_path) -> None:
    """A latent-only recording has no synthesis state: rendering audio from it raises, naming the
    problem; the mark survives save/load; an audio recording and a latent-only partner still work."""
    cfg = SimConfig(minutes=0.2)
    latent = record_dialog(cfg, 0, 0, 0, audio=False)[0]
    full, audio, _ = record_dialog(cfg, 0, 0, 0, audio=True)
    assert latent.has_controls is False and full.has_controls is True
    back = type(latent).load(latent.save(tmp_path / "latent.npz"))
    assert back.has_controls is False
    assert type(full).load(full.save(tmp_path / "full.npz")).has_controls is True
    with pytest.raises(ValueError, match="latent-only"):
        InteractivePartner(cfg, 0, 0, recording=back, audio=True)
    p = InteractivePartner(cfg, 0, 0, recording=back, audio=False)
    p.restore(100)
    assert p.frame == 100
    q = InteractivePartner(cfg, 0, 0, recording=full, audio=True)
    q.restore(100)
    spf = cfg.samples_per_frame
    assert np.array_equal(q.step((-1, -1)).audio, audio[:, 100 * spf : 101 * spf])


def test_reply_to_a_short_timed_laugh_is_laughing_along() -> None:
    """The agent's timed laugh lasts ``min_timed_laugh_s`` (the shortest that is credited); the
    partner's shared-laugh reply, drawn when it is credited, starts after it has ended (within
    ``shared_laugh_delay_max_s`` of the credit). The reply joins the agent's laugh: the agent's
    engagement is exactly what it is when the partner never replies (``p_shared_laugh`` 0)."""
    cfg = SimConfig(minutes=3.0)
    pre, post = int(round(cfg.engagement.cue_pre_s / cfg.hop_s)), int(round(cfg.engagement.cue_post_s / cfg.hop_s))
    m = int(round(cfg.engagement.min_timed_laugh_s / cfg.hop_s))
    cfg = _with(cfg, shared_laugh_gain=0.0)  # the reply is no faux pas (its gain: test_response_model)
    replies = _with(cfg, p_shared_laugh=100.0)  # always replies (probability capped at 1)
    silent = _with(cfg, p_shared_laugh=0.0)
    checked = 0
    for d in range(10):
        rec = record_dialog(cfg, cfg.seed, d, d // cfg.dialogs_per_session, audio=False)[0]
        for pi in (0, 1):
            agent = 1 - pi
            own = rec.laughable_cues(agent)
            for c in rec.laughable_cues(pi).tolist():
                t0 = c - pre + 1
                if t0 < 400 or c + post + 40 >= rec.n_frames or _laughs_near(rec, agent, t0 - 30, c + post + 2):
                    continue
                if _laughs_near(rec, pi, t0 - 30, t0 + 40) or np.any(np.abs(own - t0) < post + 60):
                    continue
                runs = {}
                for name, c2 in (("replies", replies), ("silent", silent)):
                    p = _partner(c2, rec)
                    p.restore(t0)
                    e_agent, reply = [], -1
                    for k in range(40):
                        a = [-1, -1]
                        a[agent] = 1 if k < m else 0
                        o = p.step(a)
                        e_agent.append(o.engagement[agent])
                        if reply < 0 and any(i == pi and ev.type == "laugh" for i, ev in o.started):
                            reply = k
                    runs[name] = (np.array(e_agent), reply)
                if not (m < runs["replies"][1] < 25 + m) or runs["silent"][1] >= 0:
                    continue  # the reply must start after the agent's m-frame laugh has ended
                np.testing.assert_array_equal(runs["replies"][0], runs["silent"][0])
                checked += 1
                if checked >= 3:
                    return
    raise AssertionError(f"only {checked} timed laughs with a late shared reply found in 10 dialogs")


def test_two_laughs_starting_in_the_same_frame_are_treated_alike() -> None:
    """Both speakers (both agent-controlled) start a laugh in the same frame, outside every cue
    window, while one of them speaks, and hold it for ``min_timed_laugh_s`` (``m`` frames):
    they laugh together (no faux pas: each gains ``shared_laugh_gain`` in the laughs' ``m``-th
    frame), whatever the order the model processes the speakers in; the listener's lone laugh
    costs the speaker ``mistimed_laugh_loss`` in that frame. Before it nothing differs. Checked
    with speaker 1 speaking (speaker 0 is processed first and must see speaker 1's laugh) and
    with speaker 0 speaking."""
    cfg = _with(_no_put_off(SimConfig(minutes=2.0)), shared_laugh_gain=0.3)  # default 0: switched on here
    e = cfg.engagement
    m = max(1, int(round(e.min_timed_laugh_s / cfg.hop_s)))
    p = InteractivePartner(cfg, seed=0, dialog_index=3, audio=False)
    rec = p.recording
    pre, post = int(round(e.cue_pre_s / cfg.hop_s)), int(round(e.cue_post_s / cfg.hop_s))
    cues = [rec.laughable_cues(i) for i in (0, 1)]

    def quiet(t: int) -> bool:
        return all(np.all((t < c - pre - 40) | (t > c + post + 40)) for c in cues) and not (
            _laughs_near(rec, 0, t - 30, t + m + 2) or _laughs_near(rec, 1, t - 30, t + m + 2))

    def held(t: int, actions) -> np.ndarray:
        """Both speakers' engagement after each of the m frames with ``actions`` held from ``t``."""
        p.restore(t)
        return np.stack([p.step(list(actions)).engagement for _ in range(m)])

    checked = set()
    for t in range(400, rec.n_frames - 10 - m):
        for listener in (0, 1):
            if listener in checked or not quiet(t) or not _reacting(rec, listener, t, 0):
                continue
            speaker = 1 - listener
            both, none = held(t, (1, 1)), held(t, (0, 0))
            lone = held(t, tuple(1 if i == listener else 0 for i in (0, 1)))
            np.testing.assert_array_equal(both[: m - 1], none[: m - 1])  # no reaction before the laughs have lasted
            np.testing.assert_array_equal(lone[: m - 1], none[: m - 1])
            both, none, lone = both[m - 1], none[m - 1], lone[m - 1]
            decay = 1 - cfg.hop_s / e.tau_s
            # laughing together: each is joined by the other, nobody is offended
            for i in (0, 1):
                assert both[i] - none[i] == pytest.approx(e.shared_laugh_gain * (1 - none[i]) * decay, rel=0.05, abs=1e-9)
            assert lone[speaker] < none[speaker] * (1 - 0.9 * e.mistimed_laugh_loss) and lone[listener] == none[listener]
            checked.add(listener)
        if len(checked) == 2:
            return
    raise AssertionError(f"reacting quiet frames found only for listeners {sorted(checked)}")
