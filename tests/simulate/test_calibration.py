"""Calibration of the default simulator to the paper's human figures (with the platform's reward).

The reward is ``dyad.rewards.agent_rewards`` with its default config (the partner's pace of
connection events over the past 15 s); ground-truth returns come from restore + rollout.
"""

from __future__ import annotations

import numpy as np
import pytest

from dyad.rewards import RewardConfig, agent_rewards
from dyad.simulate import InteractivePartner, SimConfig
from dyad.simulate.behaviour import LaughDurations
from dyad.simulate.calibration import BEHAVIOUR, ConstantPolicy, OraclePolicy, policy_values
from dyad.simulate.recording import EVENT_TYPES, record_dialog
from dyad.simulate.writer import dialog_plan

GAMMA, HORIZON = 0.99, 250
LAUGH = EVENT_TYPES.index("laugh")
RC = RewardConfig(gaze_sides="two")  # both gazes observed; rollouts are dialog prefixes


def reward_fn(dialog):
    return agent_rewards(dialog, RC)


@pytest.fixture(scope="module")
def hour():
    """The default corpus (5 sessions x 2 dialogs x 6 min = 1 h), dynamics only."""
    cfg = SimConfig()
    recs = [record_dialog(cfg, cfg.seed, p.index, p.session_index, dialog_id=p.dialog_id, audio=False)[0]
            for p in dialog_plan(cfg)]
    rewards = [reward_fn(r.to_dialog()) for r in recs]
    return cfg, recs, rewards


def _windows(n_frames: int, every: int = 1) -> np.ndarray:
    # start after a full pace window so that every window's reward history is complete
    return np.arange(1250, n_frames - HORIZON, HORIZON)[::every]


def _discounted(r: np.ndarray, starts: np.ndarray) -> np.ndarray:
    g = GAMMA ** np.arange(HORIZON)
    return np.array([np.sum(r[s : s + HORIZON] * g) for s in starts])


def test_laugh_duration_distribution_matches_the_paper() -> None:
    d = LaughDurations(SimConfig().laugh)
    mean, std = d.mean_std()
    assert mean == pytest.approx(0.95, rel=0.02) and std == pytest.approx(0.89, rel=0.02)
    assert d.seconds(1 - 1e-12) == pytest.approx(9.17)


def _laugh_durations(recs) -> np.ndarray:
    return np.concatenate([(r.events[r.events[:, 1] == LAUGH][:, 3] - r.events[r.events[:, 1] == LAUGH][:, 2]) * 0.025 for r in recs])


def test_corpus_laughs_have_human_mean_std_and_bounded_max(hour) -> None:
    # Behaviour laugh durations come from a corpus-wide stratified quantile sequence, so even
    # the ~200 laughs of one hour meet the paper's mean and std within 15 %. The maximum is an
    # order statistic (~6 s expected at this size); it is capped at the paper's 9.17 s here and
    # checked within 15 % of it on the paper-scale corpus (slow tier).
    _, recs, _ = hour
    dur = _laugh_durations(recs)
    assert len(dur) > 150
    assert dur.mean() == pytest.approx(0.95, rel=0.15)
    assert dur.std() == pytest.approx(0.89, rel=0.15)
    assert 3.0 < dur.max() <= 9.17 + 0.025


def test_turn_gaps_are_mostly_a_few_hundred_ms_with_some_overlaps(hour) -> None:
    """Speaker switches: median gap < 0.5 s, some overlaps, a minority of slow (> 1 s) responses,
    and quick responses (adjacency pairs) more frequent when the responder is more engaged."""
    cfg, recs, _ = hour
    gaps, eng = [], []
    for r in recs:
        turns = r.turns[np.argsort(r.turns[:, 1], kind="stable")]
        for a, b in zip(turns[:-1], turns[1:]):
            if a[0] != b[0]:
                gaps.append((b[1] - a[2]) * cfg.hop_s)
                eng.append(r.engagement[max(0, a[2] - 20), b[0]])  # responder, at onset planning time
    g, e = np.array(gaps), np.array(eng)
    assert len(g) > 400
    assert np.median(g) < 0.5
    assert 0.05 < np.mean(g < 0) < 0.35
    assert 0.1 < np.mean(g > 1.0) < 0.45
    hi, lo = e > np.median(e), e <= np.median(e)
    assert np.mean(g[hi] < 1.0) > np.mean(g[lo] < 1.0) + 0.05


def test_pace_and_behaviour_value_match_the_paper(hour) -> None:
    _, recs, rewards = hour
    pace = np.mean([r.mean() for r in rewards])
    assert 0.2 <= pace <= 0.35
    values = np.concatenate([_discounted(rw[a], _windows(rec.n_frames)) for rec, rw in zip(recs, rewards) for a in (0, 1)])
    assert values.mean() == pytest.approx(23.15, rel=0.15)


@pytest.mark.slow
def test_corpus_laughs_at_paper_scale_have_human_mean_std_and_max() -> None:
    """~10 h (the paper's corpus size): laugh mean 0.95 s, std 0.89 s, max ~9.17 s, each within 15 %."""
    cfg = SimConfig(dialogs_per_session=24, minutes=5.0)
    recs = [record_dialog(cfg, cfg.seed, p.index, p.session_index, audio=False)[0] for p in dialog_plan(cfg)]
    dur = _laugh_durations(recs)
    assert len(dur) > 1800
    assert dur.mean() == pytest.approx(0.95, rel=0.15)
    assert dur.std() == pytest.approx(0.89, rel=0.15)
    assert dur.max() == pytest.approx(9.17, rel=0.15)


@pytest.mark.slow
def test_oracle_beats_behaviour_always_and_never(hour) -> None:
    cfg, recs, rewards = hour
    got = {"behaviour": [], "oracle": [], "always": [], "never": [], "logged": []}
    for rec, rw in zip(recs, rewards):
        p = InteractivePartner(cfg, rec.seed, rec.dialog_index, rec.n_frames * cfg.hop_s,
                               session_index=rec.session_index, audio=False, recording=rec)
        starts = _windows(rec.n_frames, every=3)
        for a in (0, 1):
            got["logged"].append(_discounted(rw[a], starts))
            for name, pol in (("behaviour", BEHAVIOUR), ("oracle", OraclePolicy(cfg)), ("always", ConstantPolicy(1)),
                              ("never", ConstantPolicy(0))):
                got[name].append(policy_values(p, a, pol, starts, HORIZON, GAMMA, reward_fn))
    v = {k: np.concatenate(x) for k, x in got.items()}
    # the behaviour rollout is the recording itself
    np.testing.assert_allclose(v["behaviour"], v["logged"], rtol=1e-6)
    b = v["behaviour"].mean()
    assert v["oracle"].mean() >= 1.10 * b
    assert v["always"].mean() < v["oracle"].mean()
    assert v["never"].mean() < v["oracle"].mean()
