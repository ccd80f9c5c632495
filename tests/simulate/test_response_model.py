"""The reshaped response model, mechanism by mechanism, on tiny hand-driven dialogs.

Each test restores one recorded frame and drives the agent by hand, or runs two configs that
differ in one response parameter; the exogenous noise is the same in every run (common random
numbers), so a difference is the mechanism's, frame for frame (docs/simulator.md, "Response to
the partner's backchannels").
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dyad.simulate import InteractivePartner, SimConfig
from dyad.simulate.calibration import OraclePolicy, TurnEndPolicy
from dyad.simulate.model import DyadModel
from dyad.simulate.recording import EVENT_TYPES, record_dialog

LAUGH = EVENT_TYPES.index("laugh")
GAZE = EVENT_TYPES.index("gaze_at_partner")
CFG = SimConfig(minutes=2.0)
HOP = CFG.hop_s


def frames(seconds: float) -> int:
    return int(round(seconds / HOP))


def _with(cfg: SimConfig, group: str = "engagement", **kw) -> SimConfig:
    return dataclasses.replace(cfg, **{group: dataclasses.replace(getattr(cfg, group), **kw)})


def _partner(cfg: SimConfig, rec) -> InteractivePartner:
    return InteractivePartner(cfg, rec.seed, rec.dialog_index, rec.n_frames * cfg.hop_s,
                              session_index=rec.session_index, audio=False, recording=rec)


def _events(rec, speaker: int, code: int) -> np.ndarray:
    return rec.events[(rec.events[:, 0] == speaker) & (rec.events[:, 1] == code)][:, 2:4]


def _busy(iv: np.ndarray, a: int, b: int) -> bool:
    return bool(np.any((iv[:, 0] < b) & (iv[:, 1] > a)))


def _reacting(rec, listener: int, t: int) -> bool:
    """A laugh of ``listener`` at ``t`` reacts to its partner: the partner speaks, the listener does not."""
    own, other = rec.turns[rec.turns[:, 0] == listener], rec.turns[rec.turns[:, 0] == 1 - listener]
    return bool(not np.any((own[:, 1] <= t) & (t < own[:, 2])) and np.any((other[:, 1] <= t) & (t < other[:, 2])))


def _far_from_cues(rec, speaker: int, t: int, margin: int = 100) -> bool:
    pre, post = frames(CFG.engagement.cue_pre_s), frames(CFG.engagement.cue_post_s)
    c = rec.laughable_cues(speaker)
    return bool(np.all((t < c - pre - margin) | (t > c + post + margin)))


def _drive(p: InteractivePartner, start: int, agent: int, actions, n: int):
    """Restore ``start``; the agent plays ``actions`` (then 0) for ``n`` frames. Returns the
    partner's engagement after each frame and the steps."""
    p.restore(start)
    e, steps = [], []
    for k in range(n):
        a = [-1, -1]
        a[agent] = actions[k] if k < len(actions) else 0
        s = p.step(a)
        e.append(s.engagement[1 - agent])
        steps.append(s)
    return np.array(e), steps


def _clean_cue(cfg: SimConfig, n_dialogs: int = 20):
    """Yield (recording, partner speaker, cue frame) for laughable cues nobody laughs near and
    with no other cue of either speaker close by."""
    pre, post = frames(cfg.engagement.cue_pre_s), frames(cfg.engagement.cue_post_s)
    for d in range(n_dialogs):
        rec = record_dialog(cfg, cfg.seed, d, d // cfg.dialogs_per_session, audio=False)[0]
        for pi in (0, 1):
            agent = 1 - pi
            cues = rec.laughable_cues(pi)
            for c in cues.tolist():
                if c < 400 or c + post + 80 >= rec.n_frames:
                    continue
                if np.any((np.abs(cues - c) < 2 * post + 40) & (cues != c)) or not _far_from_cues(rec, agent, c, 40):
                    continue
                if _busy(_events(rec, agent, LAUGH), c - pre - 40, c + post + 40) or _busy(_events(rec, pi, LAUGH), c - pre - 40, c + post + 40):
                    continue
                yield rec, pi, c


# ------------------------------------------------------------------ timed laugh
def test_timed_laugh_closes_good_laugh_gain_of_the_gap_and_is_answered() -> None:
    """A laugh at the start of the partner's cue window, once it has lasted
    ``min_timed_laugh_s``, moves the partner's engagement ``good_laugh_gain`` of the way to 1
    (0.85 of the gap by default); before that it is neutral. In that same frame the
    laugher glances at the partner (``gaze.laugh_glance_s``); with the reply probabilities at 1
    the partner laughs along and looks back within the laugher's glance, a mutual-gaze moment."""
    e = CFG.engagement
    assert 0 < e.good_laugh_gain < 1
    m = frames(e.min_timed_laugh_s)
    assert m == frames(CFG.laugh.duration_min_s) >= 2  # the default: the shortest natural laugh
    cfg = _with(CFG, p_shared_laugh=100.0, p_return_gaze=100.0)  # replies always (capped at 1)
    for rec, pi, c in _clean_cue(cfg):
        agent = 1 - pi
        t0 = c - frames(e.cue_pre_s)
        gz = _events(rec, agent, GAZE)
        if _busy(gz, t0 - 2, t0 + 40) or _busy(_events(rec, pi, GAZE), t0 - 2, t0 + 40):
            continue  # nobody looks already: the mutual gaze is the laugh's
        p = _partner(cfg, rec)
        quiet, _ = _drive(p, t0, agent, [0], m + 2)
        laugh, steps = _drive(p, t0, agent, [1] * 40, 40)
        np.testing.assert_array_equal(laugh[: m - 1], quiet[: m - 1])  # neutral until it has lasted
        x = quiet[m - 2]  # before the frame the laugh reaches min_timed_laugh_s
        decay = 1 - HOP / e.tau_s  # the jump, then the frame's mean reversion (same noise)
        assert laugh[m - 1] - quiet[m - 1] == pytest.approx(e.good_laugh_gain * (1 - x) * decay, rel=1e-9)
        assert p.cue_window(pi)[2] or p.cue_windows(pi)[-1][2]  # the window is used
        started = [(k, i, ev.type) for k, s in enumerate(steps) for i, ev in s.started]
        glance = next(k for k, i, ty in started if i == agent and ty == "gaze_at_partner")
        back = next(k for k, i, ty in started if i == pi and ty == "gaze_at_partner")
        reply = next(k for k, i, ty in started if i == pi and ty == "laugh")
        assert glance == m - 1  # the glance waits for the laugh's verdict, its m-th frame
        assert glance < back < glance + frames(cfg.gaze.laugh_glance_s)  # looked back inside the glance
        assert m - 1 < reply <= m + frames(e.shared_laugh_delay_max_s)  # replies to the credited laugh
        return
    raise AssertionError("no clean laughable cue with nobody looking found")


def test_laugh_shorter_than_min_timed_laugh_s_at_a_cue_is_neutral_and_leaves_the_window_open() -> None:
    """A one-frame laugh (and one frame short of ``min_timed_laugh_s``) at the start of the
    partner's cue window: no gain, no reply, no glance, the window stays unused, and when it
    closes the cue is missed (the partner's engagement and the laugher's looks are the no-laugh
    run's, frame for frame). A laugh of
    exactly ``min_timed_laugh_s`` gets the gain; a laugh started less than that before the
    window closes does not. With ``min_timed_laugh_s=0`` the one-frame laugh is credited at
    its onset (the earlier model)."""
    e = CFG.engagement
    m = frames(e.min_timed_laugh_s)
    pre, post = frames(e.cue_pre_s), frames(e.cue_post_s)
    n = pre + post + 10  # past the window's close (the missed-cue loss)
    rec, pi, c = next(_clean_cue(CFG))
    agent = 1 - pi
    t0 = c - pre
    p = _partner(CFG, rec)
    quiet, q_steps = _drive(p, t0, agent, [0], n)

    def looks(steps) -> list[tuple[int, float]]:
        return [(k, ev.start) for k, s in enumerate(steps) for i, ev in s.started if i == agent and ev.type == "gaze_at_partner"]

    for length in (1, m - 1):
        short, steps = _drive(p, t0, agent, [1] * length, n)
        np.testing.assert_array_equal(short, quiet)  # neutral all along, the miss included
        assert not any(i == pi and ev.type == "laugh" for s in steps for i, ev in s.started)  # no reply
        assert looks(steps) == looks(q_steps)  # no glance
        assert short[pre + post + 1] < quiet[pre + post - 1]  # the cue was missed: the loss
        p.restore(t0)
        _drive(p, t0, agent, [1] * length, pre + post)
        assert p.cue_window(pi) == (c - pre, c + post, False)  # still open, unused
    exact, steps = _drive(p, t0, agent, [1] * m, m)
    assert exact[m - 1] > quiet[m - 1] and np.array_equal(exact[: m - 1], quiet[: m - 1])
    assert looks(q_steps[:m]) == [] and [k for k, _ in looks(steps)] == [m - 1]  # the laugh that has lasted glances
    assert (c - pre, c + post, True) in p.cue_windows(pi)  # the window is used
    # the window's last frame is the latest a laugh can reach min_timed_laugh_s in
    last_in, _ = _drive(p, t0, agent, [0] * (pre + post + 1 - m) + [1] * 40, n)
    k = pre + post  # index of the frame c + post
    assert np.array_equal(last_in[:k], quiet[:k]) and last_in[k] > quiet[k]
    late, _ = _drive(p, t0, agent, [0] * (pre + post + 2 - m) + [1] * 40, n)
    np.testing.assert_array_equal(late, quiet)  # started too late: neutral, and the cue was missed
    p0 = _partner(_with(CFG, min_timed_laugh_s=0.0), rec)
    q0, _ = _drive(p0, t0, agent, [0], 3)
    one0, _ = _drive(p0, t0, agent, [1], 3)
    assert one0[0] > q0[0]  # credited at the onset


def _reacting_unwatched_frame(rec) -> int:
    """A frame at which a laugh of speaker 0 reacts to speaker 1's speech, far from speaker 1's
    cues, with speaker 0 not looking at speaker 1 from 2 frames before to 300 after."""
    gz = _events(rec, 0, GAZE)
    return next(t for t in range(400, rec.n_frames - 300)
                if not _busy(gz, t - 2, t + 300) and _far_from_cues(rec, 1, t, 50) and _reacting(rec, 0, t))


def test_laugh_glance_lasts_laugh_glance_s_whatever_the_laugh_length() -> None:
    """The laugher looks at the partner for ``gaze.laugh_glance_s`` from the laugh's ``m``-th
    frame (once it has lasted ``min_timed_laugh_s``), not for the whole laugh: a 6 s laugh and
    a 1 s laugh give the same glance (here a reaction to the partner's speech); a laugh that
    reacts to nothing (in a silence) draws no look."""
    rec = record_dialog(CFG, 0, 3, 1, audio=False)[0]
    m = frames(CFG.engagement.min_timed_laugh_s)
    gz = _events(rec, 0, GAZE)
    t0 = _reacting_unwatched_frame(rec)
    p = _partner(CFG, rec)
    lengths = []
    for n in (40, 240):
        _, steps = _drive(p, t0, 0, [1] * n, n + 5)
        looks = [ev for s in steps for i, ev in s.ended if i == 0 and ev.type == "gaze_at_partner"]
        assert looks and looks[0].start == pytest.approx((t0 + m - 1) * HOP)
        lengths.append(round((looks[0].end - looks[0].start) / HOP))
    assert lengths == [frames(CFG.gaze.laugh_glance_s)] * 2
    both = rec.turns
    react = frames(CFG.engagement.mistimed_after_turn_s)
    silent = next(t for t in range(400, rec.n_frames - 60) if not _busy(gz, t - 2, t + 60) and not np.any(
        (both[:, 1] <= t + 1) & (t - react - 5 < both[:, 2])) and _far_from_cues(rec, 1, t, 50))
    _, steps = _drive(p, silent, 0, [1] * 20, m + 20)  # past the laugh's verdict and its end
    assert not [ev for s in steps for i, ev in s.started if i == 0 and ev.type == "gaze_at_partner"]


def test_a_reacting_laugh_shorter_than_min_timed_laugh_s_draws_no_glance() -> None:
    """A laugh at the partner's speech that ends one frame before it has lasted
    ``min_timed_laugh_s`` draws no glance (nor does a one-frame laugh): the laugher's looks are
    the no-laugh run's, while the same laugh held ``m`` frames glances in its ``m``-th frame.
    With ``min_timed_laugh_s=0`` a one-frame laugh glances at its onset (the earlier model)."""
    rec = record_dialog(CFG, 0, 3, 1, audio=False)[0]
    m = frames(CFG.engagement.min_timed_laugh_s)
    assert m >= 2
    t0 = _reacting_unwatched_frame(rec)
    n = m + frames(CFG.gaze.laugh_glance_s) + 20

    def looks(cfg: SimConfig, length: int) -> list[tuple[int, str]]:
        _, steps = _drive(_partner(cfg, rec), t0, 0, [1] * length, n)
        return [(k, ev.type) for k, s in enumerate(steps) for i, ev in s.started if i == 0 and ev.type == "gaze_at_partner"]

    assert looks(CFG, 0) == []  # nobody looks in the no-laugh run
    for length in (1, m - 1):
        assert looks(CFG, length) == [], length
    assert looks(CFG, m) == [(m - 1, "gaze_at_partner")]
    assert looks(_with(CFG, min_timed_laugh_s=0.0), 1) == [(0, "gaze_at_partner")]


# ------------------------------------------------------------------ laughing along
def _partner_laugh_outside_cues(rec, pi: int, m: int):
    """Onsets ``a`` of laughs of speaker ``pi`` lasting at least ``m + 3`` frames, far from both
    speakers' cues, with the other speaker not laughing around them."""
    for a, b in _events(rec, pi, LAUGH).tolist():
        if b - a < m + 3 or a < 400 or b + 40 > rec.n_frames:
            continue
        if _far_from_cues(rec, pi, a, 40) and _far_from_cues(rec, 1 - pi, a, 40) and not _busy(
                _events(rec, 1 - pi, LAUGH), a - 40, b + 10):
            yield a


def test_laughing_along_gains_shared_laugh_gain_once_it_has_lasted() -> None:
    """A laugh that joins the partner's laugh (outside every cue window) moves the partner's
    engagement ``shared_laugh_gain`` of the way to 1 in the laugh's ``m``-th frame (once it has
    lasted ``min_timed_laugh_s``) and is neutral before; one frame shorter, it never gains.
    ``shared_laugh_gain`` is 0 by default: switched on here."""
    cfg = _with(CFG, shared_laugh_gain=0.3)
    e = cfg.engagement
    m = frames(e.min_timed_laugh_s)
    assert m >= 2
    decay = 1 - HOP / e.tau_s
    checked = 0
    for d in range(10):
        rec = record_dialog(cfg, cfg.seed, d, d // cfg.dialogs_per_session, audio=False)[0]
        for pi in (0, 1):
            for a in _partner_laugh_outside_cues(rec, pi, m):
                agent = 1 - pi
                p = _partner(cfg, rec)
                quiet, _ = _drive(p, a + 1, agent, [0], m + 5)
                along, _ = _drive(p, a + 1, agent, [1] * (m + 5), m + 5)
                short, _ = _drive(p, a + 1, agent, [1] * (m - 1), m + 5)
                np.testing.assert_array_equal(along[: m - 1], quiet[: m - 1])  # neutral until it has lasted
                x = quiet[m - 2]
                assert along[m - 1] - quiet[m - 1] == pytest.approx(e.shared_laugh_gain * (1 - x) * decay, rel=1e-9)
                np.testing.assert_array_equal(short, quiet)
                checked += 1
                if checked >= 2:
                    return
    raise AssertionError(f"only {checked} partner laughs far from every cue found in 10 dialogs")


# ------------------------------------------------------------------ mistimed laugh: put off
def _gazing_partner_frame(rec, pi: int) -> int:
    """A frame inside a long look of speaker ``pi`` at its partner, far from every cue, with
    nobody laughing around it."""
    agent = 1 - pi
    for a, b in _events(rec, pi, GAZE).tolist():
        t = a + 5
        if b - a < 30 or t < 400 or t + 200 > rec.n_frames:
            continue
        if _far_from_cues(rec, pi, t, 60) and _far_from_cues(rec, agent, t, 60) and not (
                _busy(_events(rec, pi, LAUGH), t - 30, t + 10) or _busy(_events(rec, agent, LAUGH), t - 30, t + 10)):
            return t
    raise AssertionError("no long partner gaze far from cues")


def test_mistimed_laugh_costs_engagement_and_puts_the_partner_off() -> None:
    """A laugh outside every cue window, once it has lasted ``min_timed_laugh_s`` (its ``m``-th
    frame; neutral before): the partner loses ``mistimed_laugh_loss`` of its engagement, looks
    away at once (its gaze ends in that frame) and is put off for ``put_off_s`` from that frame:
    with ``put_off_factor`` 0 it starts no look and no backchannel meanwhile."""
    e = CFG.engagement
    assert e.mistimed_laugh_loss > 0 and 0 < e.put_off_factor < 1
    m = frames(e.min_timed_laugh_s)
    assert m >= 2
    rec = record_dialog(CFG, 0, 3, 1, audio=False)[0]
    pi, agent = 1, 0
    t0 = _gazing_partner_frame(rec, pi)
    p = _partner(CFG, rec)
    quiet, q_steps = _drive(p, t0, agent, [0], m + 2)
    laugh, l_steps = _drive(p, t0, agent, [1] * (m + 2), m + 2)
    np.testing.assert_array_equal(laugh[: m - 1], quiet[: m - 1])  # neutral until it has lasted
    x = quiet[m - 2]  # before the frame the laugh reaches min_timed_laugh_s
    assert laugh[m - 1] - quiet[m - 1] == pytest.approx(-e.mistimed_laugh_loss * x * (1 - HOP / e.tau_s), rel=1e-9)

    def gaze_ends(steps) -> list[tuple[int, float]]:
        return [(k, ev.end) for k, s in enumerate(steps) for i, ev in s.ended if i == pi and ev.type == "gaze_at_partner"]

    ended = gaze_ends(l_steps)
    assert ended and ended[0][0] == m - 1 and ended[0][1] == pytest.approx((t0 + m - 1) * HOP)  # looked away at the verdict
    assert not gaze_ends(q_steps)
    assert p.model.sp[pi].put_off_until == t0 + m - 1 + frames(e.put_off_s)
    # fully put off: no look at the laugher and no backchannel of the partner for put_off_s
    off = _with(CFG, put_off_factor=0.0)
    _, steps = _drive(_partner(off, rec), t0, agent, [1] * 20, m - 1 + frames(e.put_off_s))
    assert not [ev for s in steps[m:] for i, ev in s.started if i == pi]


def test_put_off_speaker_answers_slower() -> None:
    """A responder who is put off plans a quick answer with probability ``p_quick *
    put_off_factor`` (floored at ``p_quick_min``): with speaker 1 put off for a whole dialog
    far fewer of its answers are quick (a quick gap is at most ``quick_gap_max_s``, a slow one
    at least ``slow_gap_min_s``)."""
    tc = CFG.turns
    cfg = SimConfig(minutes=10.0)  # enough answers (about 80) that the 5 % floor is not lost in the draw

    def quick_share(put_off: bool) -> float:
        m = DyadModel(cfg, 0, 2, 1, controls=False)
        if put_off:
            m.sp[1].put_off_until = 10**9
        starts, ends = {0: [], 1: []}, {0: [], 1: []}
        for _ in range(cfg.frames_per_dialog):
            out = m.step((-1, -1))
            for i, tu in out.turn_started:
                starts[i].append(round(tu.start / HOP))
            for i, tu in out.turn_ended:
                ends[i].append(round(tu.end / HOP))
        gaps = []
        for s in starts[1]:  # speaker 1's onsets after speaker 0's turn ends
            prev = [e for e in ends[0] if e <= s + frames(-tc.quick_gap_min_s)]
            if prev and not [e for e in ends[1] if prev[-1] <= e <= s]:
                gaps.append((s - prev[-1]) * HOP)
        g = np.array(gaps)
        assert len(g) > 50 and np.all((g <= tc.quick_gap_max_s + 1e-9) | (g >= tc.slow_gap_min_s - 1e-9))
        return float(np.mean(g <= tc.quick_gap_max_s + 1e-9))

    normal, off = quick_share(False), quick_share(True)
    assert normal > 0.4 and off < 0.2 and off < normal / 3


# ------------------------------------------------------------------ overlong laugh, missed cue
def test_overlong_laugh_puts_the_partner_off_from_long_laugh_s_on() -> None:
    """While a laugh runs beyond ``long_laugh_s`` the partner is put off at every frame (its
    put-off time runs ``put_off_s`` ahead of the laugh) and loses ``long_laugh_loss_per_s``."""
    e = CFG.engagement
    rec = record_dialog(CFG, 0, 3, 1, audio=False)[0]
    t0 = next(t for t in range(400, rec.n_frames - 400) if _far_from_cues(rec, 1, t, 300) and _reacting(rec, 0, t))
    p = _partner(CFG, rec)
    n_long = frames(e.long_laugh_s)
    m = frames(e.min_timed_laugh_s)
    _drive(p, t0, 0, [1] * (n_long + 40), n_long - 1)
    before = p.model.sp[1].put_off_until
    assert before <= t0 + m - 1 + frames(e.put_off_s)  # at most from its verdict (if it was mistimed)
    _drive(p, t0, 0, [1] * (n_long + 40), n_long + 20)
    assert p.model.sp[1].put_off_until == t0 + n_long + 19 + frames(e.put_off_s)


def test_missed_cue_costs_missed_cue_loss_one_frame_after_the_window() -> None:
    """A laughable cue whose window closes without a laugh costs the speaker exactly
    ``missed_cue_loss`` of its engagement (at most 15 % by default)."""
    e = CFG.engagement
    assert 0 < e.missed_cue_loss <= 0.15
    rec, pi, c = next(_clean_cue(_with(CFG, missed_cue_loss=0.0)))
    close = c + frames(e.cue_post_s)
    no_loss = _with(CFG, missed_cue_loss=0.0)
    a, _ = _drive(_partner(CFG, rec), close - 2, 1 - pi, [], 5)
    b, _ = _drive(_partner(no_loss, rec), close - 2, 1 - pi, [], 5)
    np.testing.assert_array_equal(a[:3], b[:3])  # up to the window's last frame
    # the loss hits in frame close + 1, before that frame's mean reversion and noise
    x = b[2]
    assert a[3] - b[3] == pytest.approx(-e.missed_cue_loss * x * (1 - HOP / e.tau_s), rel=1e-9)


# ------------------------------------------------------------------ turn-end reference policy
def test_turn_end_policy_laughs_at_every_partner_turn_end_like_the_oracle_at_cues() -> None:
    """The cue-blind turn-end policy starts one laugh in the window of every partner turn end
    (laughable or not), the oracle only in laughable ones; at the same frame both draw the same
    natural duration."""
    rec = record_dialog(CFG, 0, 1, 0, audio=False)[0]
    pre, post = frames(CFG.engagement.cue_pre_s), frames(CFG.engagement.cue_post_s)
    for name, pol in (("turn_end", TurnEndPolicy(CFG)), ("oracle", OraclePolicy(CFG))):
        p = _partner(CFG, rec)
        p.restore(0)
        acts, ends = [], {}
        for _ in range(rec.n_frames):
            sp = p.model.sp[1]
            if sp.turn_end >= 0:
                ends[int(sp.turn_end)] = bool(sp.laughable)
            acts.append(pol(p, 0))
            p.step([acts[-1], -1])
        a = np.array(acts)
        onsets = np.flatnonzero(np.diff(np.r_[0, a]) == 1)
        windows = {end: [t for t in onsets if end - pre <= t <= end + post] for end in ends if end + post < rec.n_frames}
        hit = [end for end, ts in windows.items() if ts]
        assert all(any(end - pre <= t <= end + post for end in ends) for t in onsets)  # only at turn ends
        if name == "turn_end":
            assert len(hit) >= 0.8 * len(windows) and sum(not ends[e] for e in hit) >= 5  # plain ends too
            assert all(len(ts) <= 2 for ts in windows.values())  # one per end (two when windows overlap)
        else:
            assert len(hit) >= 3 and all(any(ends[e] and e - pre <= t <= e + post for e in ends) for t in onsets)  # cues only
    # same frame, same duration draw
    p = _partner(CFG, rec)
    checked = 0
    for c in rec.laughable_cues(1).tolist():
        t = int(c) - pre
        p.restore(t)
        if t < 400 or c + post >= rec.n_frames or p.cue_window(1)[2] or p.model.sp[0].a_start0 >= 0:
            continue  # the window is used already (the oracle would not laugh) or the agent laughs
        te, orc = TurnEndPolicy(CFG), OraclePolicy(CFG)
        assert te(p, 0) == orc(p, 0) == 1 and te._end == orc._end > t
        checked += 1
    assert checked >= 3
