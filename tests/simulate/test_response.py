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
    """A laugh 1 s after a cue counts as timed even though the speaker has already started its
    next laughable turn (whose own window has not opened yet)."""
    cfg = SimConfig(minutes=2.0)
    delay = int(round(1.0 / cfg.hop_s))
    rec, i, c1 = _quick_laughable_hold(cfg, delay)
    p = _partner(cfg, rec)
    agent, laugh_at = 1 - i, c1 + delay
    quiet = _run(p, laugh_at, agent, [0], 5)
    laugh = _run(p, laugh_at, agent, [1], 5)
    e0 = quiet[0]
    # timed: +good_laugh_gain * (1 - e); mistimed would be -mistimed_laugh_loss * e
    assert laugh[0] - e0 == pytest.approx(cfg.engagement.good_laugh_gain * (1 - e0) * (1 - cfg.hop_s / cfg.engagement.tau_s),
                                          rel=0.05, abs=0.01)
    p.restore(laugh_at)
    assert p.cue_window(i) == (c1 - 10, c1 + 60, False)  # the oracle sees the open window, not the next cue's
    p.restore(laugh_at)
    a = [-1, -1]
    a[agent] = 1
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
