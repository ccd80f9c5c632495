"""Calibration of the default simulator to the paper's human figures (with the platform's reward).

The reward is ``dyad.rewards.agent_rewards`` with mutual gaze two-sided (the partner's pace of
connection events over the past 15 s); ground-truth returns come from restore + rollout. All
corpora here are generated latent-only (``record_corpus``: no audio synthesis), which gives
the same turns, events and engagement as the written corpus. ``python -m
dyad.simulate.calibration`` prints the same figures as a table (``docs/simulator.md``).
"""

from __future__ import annotations

import numpy as np
import pytest

from dyad.rewards import RewardConfig, agent_rewards
from dyad.simulate import SimConfig, record_corpus
from dyad.simulate.behaviour import LaughDurations
from dyad.simulate.calibration import PAPER_FIGURES, corpus_figures, laugh_durations, policy_margins, switch_gaps

RC = RewardConfig(gaze_sides="two")  # both gazes observed; rollouts are dialog prefixes
PAPER = PAPER_FIGURES
#: the seeds on which the policy comparison must hold (each a separate slow test)
SEEDS = (0, 1, 2, 3, 4)


def reward_fn(dialog):
    return agent_rewards(dialog, RC)


@pytest.fixture(scope="module")
def hour():
    """The default corpus (5 sessions x 2 dialogs x 6 min = 1 h), latent-only."""
    cfg = SimConfig()
    recs = record_corpus(cfg)
    return cfg, recs, corpus_figures(recs, reward_fn)


def test_laugh_duration_distribution_matches_the_paper() -> None:
    d = LaughDurations(SimConfig().laugh)
    mean, std = d.mean_std()
    assert mean == pytest.approx(PAPER["laugh_mean_s"], rel=0.02) and std == pytest.approx(PAPER["laugh_std_s"], rel=0.02)
    assert d.seconds(1 - 1e-12) == pytest.approx(PAPER["laugh_max_s"])


def test_corpus_laughs_follow_the_calibrated_distribution(hour) -> None:
    # Default (``laugh.duration_sampling="frame"``): each behaviour laugh's duration is the onset
    # frame's own draw (common random numbers). At 1 h (94-156 laughs on seeds 0-4) these are
    # independent draws: the std's sampling error is ~15 %, so the moments are not pinned within
    # 15 % here (seed 0: mean 0.95 s, std 0.94 s); the 10 h slow test checks them within 15 %. Here: the
    # durations are drawn from the calibrated clipped log-normal (Kolmogorov-Smirnov), the mean
    # is within 15 % and the std within 30 % (about 2.3 standard errors).
    from scipy import stats

    cfg, recs, fig = hour
    dur = laugh_durations(recs)
    assert fig["n_laughs"] == len(dur) > 100
    d = LaughDurations(cfg.laugh)
    lo, hi = cfg.laugh.duration_min_s, cfg.laugh.duration_max_s

    def cdf(x):
        c = stats.norm.cdf((np.log(np.maximum(x, 1e-12)) - d.mu) / d.sigma)
        return np.where(x < lo, 0.0, np.where(x >= hi, 1.0, c))

    full = dur[dur < hi]  # a laugh cut by the dialog end is shorter than drawn: few, ignored by KS
    assert stats.kstest(full, cdf).pvalue > 0.01
    assert fig["laugh_mean_s"] == pytest.approx(PAPER["laugh_mean_s"], rel=0.15)
    assert fig["laugh_std_s"] == pytest.approx(PAPER["laugh_std_s"], rel=0.30)
    assert 3.0 < fig["laugh_max_s"] <= PAPER["laugh_max_s"] + 0.025


def test_stratified_laughs_meet_mean_and_std_at_one_hour() -> None:
    # ``duration_sampling="stratified"``: the k-th laugh of a speaker takes the k-th point of a
    # corpus-wide golden-ratio sequence, so even ~130 laughs meet the paper's mean and std
    # within 15 % (at the price of common random numbers for durations).
    import dataclasses

    cfg = SimConfig()
    cfg = dataclasses.replace(cfg, laugh=dataclasses.replace(cfg.laugh, duration_sampling="stratified"))
    dur = laugh_durations(record_corpus(cfg))
    assert len(dur) > 100
    assert dur.mean() == pytest.approx(PAPER["laugh_mean_s"], rel=0.15)
    assert dur.std() == pytest.approx(PAPER["laugh_std_s"], rel=0.15)


@pytest.mark.slow  # about 25 s of one core
def test_corpus_laughs_at_paper_scale_have_human_mean_std_and_max() -> None:
    """~10 h (the paper's corpus size, 1.44 M frames per role), latent-only: laugh mean 0.95 s,
    std 0.89 s and max ~9.17 s, each within 15 % (the durations are a property of the latent
    model and the behaviour policy, not of the audio)."""
    cfg = SimConfig(dialogs_per_session=24, minutes=5.0)
    dur = laugh_durations(record_corpus(cfg))
    assert len(dur) > 1000  # 1376 laughs on seed 0 since the 2026-12-13 (session 4) recalibration
    assert dur.mean() == pytest.approx(PAPER["laugh_mean_s"], rel=0.15)
    assert dur.std() == pytest.approx(PAPER["laugh_std_s"], rel=0.15)
    assert dur.max() == pytest.approx(PAPER["laugh_max_s"], rel=0.15)


def test_turn_gaps_are_mostly_a_few_hundred_ms_with_some_overlaps(hour) -> None:
    """Speaker switches: median gap < 0.5 s, some overlaps, a minority of slow (> 1 s) responses,
    and quick responses (adjacency pairs) more frequent when the pair is more engaged (the joint
    engagement ``(e_responder + e_holder) / 2`` that drives ``p_quick``; by the responder's alone
    the effect is confounded since 2026-12-13: an engaged holder's overlong speech-laughs put the
    responder off, which slows its answer)."""
    cfg, recs, fig = hour
    gaps, eng = [], []
    for r in recs:
        turns = r.turns[np.argsort(r.turns[:, 1], kind="stable")]
        for a, b in zip(turns[:-1], turns[1:]):
            if a[0] != b[0]:
                gaps.append((b[1] - a[2]) * cfg.hop_s)
                eng.append(r.engagement[max(0, a[2] - 20)].mean())  # the pair's, at onset planning time
    g, e = np.array(gaps), np.array(eng)
    np.testing.assert_array_equal(g, switch_gaps(recs))
    assert len(g) > 400
    assert fig["gap_median_s"] == np.median(g) < 0.5
    assert 0.05 < fig["gap_overlap"] < 0.35
    assert 0.1 < fig["gap_over_1s"] < 0.45
    hi, lo = e > np.median(e), e <= np.median(e)
    assert np.mean(g[hi] < 1.0) > np.mean(g[lo] < 1.0) + 0.05


def test_pace_and_behaviour_value_match_the_paper(hour) -> None:
    _, recs, fig = hour
    assert PAPER["pace_min"] <= fig["pace_mean"] <= PAPER["pace_max"]
    assert fig["behaviour_value"] == pytest.approx(PAPER["behaviour_value"], rel=0.15)
    # the value is the discounted pace: about sum(gamma^k, k < 250) = 91.9 times the mean pace
    assert fig["behaviour_value"] == pytest.approx(91.9 * fig["pace_mean"], rel=0.1)


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_oracle_beats_behaviour_always_and_never(seed: int) -> None:
    """On every seed's 1 h corpus: pace and behaviour value in range; the oracle (laughs at
    every cue with natural durations) earns >= 10 % more ground-truth return than the behaviour
    policy; always-laugh earns less than the behaviour policy on the return *and* leaves the
    partner less engaged; never-laugh earns less than the oracle; the reward ranks the natural reference
    policies as the partner's latent engagement does; one frame of laugh at each cue earns
    no timed credit (360 windows, common random numbers)."""
    recs = record_corpus(SimConfig(seed=seed))
    fig = corpus_figures(recs, reward_fn)
    assert PAPER["pace_min"] <= fig["pace_mean"] <= PAPER["pace_max"]
    assert fig["behaviour_value"] == pytest.approx(PAPER["behaviour_value"], rel=0.15)
    m = policy_margins(recs, reward_fn, every=3, check_behaviour=seed == SEEDS[0])
    assert m["n_windows"] == 360
    if seed == SEEDS[0]:
        assert m["behaviour_rollout_error"] < 1e-6  # the behaviour rollout is the recording itself
    assert m["oracle_margin"] >= PAPER["oracle_margin_min"]
    assert m["always"] < m["behaviour"] and m["always_engagement"] < m["behaviour_engagement"]
    assert m["always"] < m["oracle"]
    assert m["never"] < m["oracle"] and m["never_engagement"] < m["oracle_engagement"]
    # the reward ranks the natural policies as the latent engagement does, wherever their returns
    # differ by more than 0.5 % of the behaviour's (never-laugh and the behaviour policy, which
    # laughs at about 1 % of cues, are within +-0.3 % of each other on the return: no ranking)
    natural = ["behaviour", "oracle", "turn_end", "always", "never"]
    for a in natural:
        for b in natural:
            if m[a] - m[b] > 0.005 * m["behaviour"]:
                assert m[f"{a}_engagement"] > m[f"{b}_engagement"], (a, b)
    # a laugh shorter than engagement.min_timed_laugh_s is no laugh for the partner: one frame
    # at each cue leaves the latent dynamics as never-laugh's (every cue missed). Not to the
    # last bit: a window that starts while the agent's recorded laugh is going on sees that
    # laugh prolonged by one frame (seed 4: rel. 2e-5), which can reach its verdict frame
    assert m["one_frame_engagement"] == pytest.approx(m["never_engagement"], rel=1e-4)
    assert m["one_frame"] == pytest.approx(m["never"], rel=2e-3)
    assert m["one_frame_engagement"] < m["behaviour_engagement"]
    # the cue-blind turn-end policy gets part of the oracle's margin without reading the cue;
    # it stays below the oracle on both measures, at well under the oracle's margin on every
    # seed (pooled over the seeds: test_turn_end_policy_earns_about_half_the_oracles_margin)
    assert m["turn_end"] < m["oracle"] and m["turn_end_engagement"] < m["oracle_engagement"]
    assert m["turn_end_margin"] < 0.65 * m["oracle_margin"]
    _MARGINS[seed] = m


#: policy_margins of each seed, filled by the per-seed test (pooled below)
_MARGINS: dict[int, dict] = {}


@pytest.mark.slow
def test_turn_end_policy_earns_about_half_the_oracles_margin() -> None:
    """Pooled over the five seeds, the cue-blind turn-end policy earns at most 0.55 of the
    oracle's margin over the behaviour policy (measured 0.51; 0.64 before the 2026-12-13
    session-4 recalibration): reading the cue is worth about half the oracle's gain."""
    for seed in SEEDS:
        if seed not in _MARGINS:  # run alone: compute what the per-seed tests would have
            _MARGINS[seed] = policy_margins(record_corpus(SimConfig(seed=seed)), reward_fn, every=3)
    ratio = sum(_MARGINS[s]["turn_end_margin"] for s in SEEDS) / sum(_MARGINS[s]["oracle_margin"] for s in SEEDS)
    assert 0.0 < ratio <= 0.55


def test_listening_laugh_share_counts_laughs_that_start_outside_the_laughers_own_turns(hour) -> None:
    """The share of backchannel laughs, recomputed from the dialogs' turns and events (the
    reader's view), equals ``listening_laugh_share``; both kinds of laugh occur."""
    from dyad.simulate.calibration import listening_laugh_share

    _, recs, fig = hour
    n = listening = 0
    for r in recs:
        for sp in r.to_dialog().speakers:
            for ev in sp.events_of("laugh"):
                n += 1
                listening += not any(t.start <= ev.start < t.end for t in sp.turns)
    assert 0 < listening < n
    assert fig["listening_laugh_share"] == pytest.approx(listening / n, abs=1e-12)
    assert listening_laugh_share(recs) == fig["listening_laugh_share"]


def test_with_overrides_replaces_one_field_and_leaves_the_rest() -> None:
    from dyad.simulate.calibration import with_overrides

    cfg = with_overrides(SimConfig(), ["turns.p_laughable=0.3", "minutes=2", "engagement.stratified_baselines=false"])
    assert cfg.turns.p_laughable == 0.3 and cfg.minutes == 2.0 and cfg.engagement.stratified_baselines is False
    assert cfg.turns.median_s == SimConfig().turns.median_s  # the rest untouched


@pytest.mark.parametrize("item, match", [
    ("turns.no_such_field=1", "turns.no_such_field"),
    ("turns.p_laughable=abc", "is not a float"),
    ("turns.p_laughable", "GROUP.FIELD=VALUE"),
    ("action_names=none,laugh,nod", "only scalar fields"),
    ("seed=7", "--seeds"),
    ("turns.median_s=nan", "finite"),
    ("turns.p_laughable=1.5", "p_laughable"),  # SimConfig's own validation still runs
])
def test_with_overrides_rejects_bad_overrides_naming_them(item: str, match: str) -> None:
    from dyad.simulate.calibration import with_overrides

    with pytest.raises(ValueError, match=match):
        with_overrides(SimConfig(), [item])


def test_calibration_cli_names_its_overrides_and_rejects_bad_ones(capsys: pytest.CaptureFixture) -> None:
    from dyad.simulate.calibration import main

    main(["--seeds", "0", "--no-policies", "--set", "turns.p_laughable=0.3"])
    out = capsys.readouterr().out
    assert "overrides: turns.p_laughable=0.3" in out and "| figure | seed 0 |" in out
    assert "laughs starting outside the laugher's own turns" in out
    with pytest.raises(SystemExit) as exc:
        main(["--seeds", "0", "--set", "turns.nope=1"])
    assert exc.value.code == 2 and "turns.nope" in capsys.readouterr().err
