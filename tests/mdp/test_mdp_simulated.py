"""Simulated mode: the interactive partner in the loop; actions change what happens next."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dyad.mdp.config import MdpConfig
from dyad.mdp.env import DyadParallelEnv
from dyad.mdp.tuples import MdpError


def _sim(**kw):
    return DyadParallelEnv(mode="simulated", **kw)


def test_simulated_parallel_api_and_seed_tests():
    from pettingzoo.test import parallel_api_test, parallel_seed_test

    parallel_api_test(_sim(max_cycles=60), num_cycles=60)
    parallel_seed_test(lambda: _sim(max_cycles=40), num_cycles=40)


def test_simulated_torchrl_wrapper_check_env_specs():
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = PettingZooWrapper(_sim(max_cycles=30), return_state=False)
    check_env_specs(env)


def test_actions_change_what_happens_next():
    """Same dialog and noise; one run never laughs, the other laughs: the partner reacts."""

    env = _sim()

    def run(action: int, n: int = 100):
        obs, _ = env.reset(seed=0, options={"dialog": 0})  # the same partner, restored to frame 0
        seen = []
        for _ in range(n):
            obs, r, *_ = env.step({"speaker_0": action, "speaker_1": 0})
            seen.append(obs["speaker_1"])  # what speaker_1 hears of speaker_0 (its partner)
        return np.stack(seen)

    quiet, laughing = run(0), run(1)
    # speaker_0's own channel changes once it laughs: speaker_1's observation differs
    assert not np.allclose(quiet, laughing)
    # and identical actions reproduce the run exactly (common random numbers)
    np.testing.assert_array_equal(quiet, run(0))


def test_simulated_start_matches_recording_audio():
    """With the behaviour policy, the simulated stream equals the built-in replay dialog."""
    from dyad.mdp.builtin import BUILTIN_DIALOG_INDEX, builtin_dialog
    from dyad.mdp.simulated import default_simulator

    factory, _, names, _ = default_simulator(MdpConfig())
    backend = factory(BUILTIN_DIALOG_INDEX, np.random.default_rng(0))
    first = backend.reset(0)
    replay = builtin_dialog().arrays
    np.testing.assert_allclose(first[0], replay.features[0][0], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(first[1], replay.features[1][0], rtol=1e-4, atol=1e-4)
    assert backend.recorded(0).tolist() == replay.actions[:, 0].tolist()


def test_simulated_mode_honours_the_callers_action_space():
    names = ("none", "laugh", "nod", "smile")
    env = _sim(action_names=names, max_cycles=30)
    assert env.action_names == names and env.n_actions == 4 and env.action_space("speaker_0").n == 4
    env.reset(seed=0, options={"dialog": 0})
    partner = env._backend.partner
    assert tuple(partner.action_names) == names
    for _ in range(10):
        env.step({"speaker_0": names.index("smile"), "speaker_1": names.index("nod")})
    # index 3 means "smile" to the simulated partner too (and 2 "nod")
    open_types = [{e.type for e in evs} for evs in partner.open_events()]
    assert "smile" in open_types[0] and "nod" in open_types[1]


def test_reset_seed_picks_the_simulated_dialog():
    """The seed reaches the simulator through the dialog draw: the simulator itself is
    deterministic given a dialog (common random numbers), so seeds differ only by dialog."""
    env = _sim(max_cycles=5)
    picked = set()
    for seed in range(12):
        env.reset(seed=seed)
        picked.add(env.dialog_index)
        again = _sim(max_cycles=5)
        again.reset(seed=seed)
        assert again.dialog_index == env.dialog_index
    assert len(picked) > 1  # so parallel_seed_test compares seeded draws, not a constant
    a, b = _sim(), _sim()
    oa, _ = a.reset(seed=0, options={"dialog": 0, "start_frame": 120})
    ob, _ = b.reset(seed=0, options={"dialog": 1, "start_frame": 120})
    assert not np.allclose(oa["speaker_0"], ob["speaker_0"])


def test_simulated_reward_needs_a_causal_window():
    from dyad.mdp.simulated import PaceReward
    from dyad.rewards import RewardConfig

    with pytest.raises(MdpError, match="causal"):
        PaceReward(RewardConfig(alignment="centred"), 0.025)



@pytest.mark.parametrize("dialog_index", [0, 2, 3])
def test_online_reward_equals_offline_reward_of_the_recording(dialog_index):
    """Following the recorded (behaviour) actions, the simulated env's reward is exactly
    ``agent_rewards`` of the recorded dialog minus, at frame ``t`` only, the connection events
    completed exactly at frame ``t``'s end stamp ``(t + 1) * hop``: offline they count from
    frame ``t``, online from ``t + 1`` (only the next frame shows the onset, or that the
    backchannel stopped); both drop them at the same frame when they leave the window. Every
    frame is compared; the difference is bounded (<= 5 % of frames, never a gain)."""
    from dyad.mdp.simulated import FOLLOW_BEHAVIOUR, PaceReward, builtin_partner
    from dyad.rewards import RewardConfig, agent_rewards, connection_events
    from dyad.rewards.pace import counted_events

    hop = 0.025
    cfg = RewardConfig()
    reward = PaceReward(cfg, hop)
    partner = builtin_partner(dialog_index, audio=False)
    T = partner.n_frames
    online = np.zeros((2, T), dtype=np.float32)
    for t in range(T):
        partner.step([FOLLOW_BEHAVIOUR, FOLLOW_BEHAVIOUR])
        online[:, t] = reward(partner, t)
    recorded = partner.recording.to_dialog()
    ces = connection_events(recorded, reward.cfg)
    offline = agent_rewards(recorded, reward.cfg, hop_s=hop, ces=ces)
    # the CEs on each frame's own end stamp, in pace units, per agent (agent i = pace of 1 - i)
    on_stamp = np.zeros((2, T))
    for i in (0, 1):
        times, weights = counted_events(ces, 1 - i, reward.cfg)
        u = times / hop
        exact = np.abs(u - np.round(u)) < 1e-6
        for t, w in zip(np.round(u[exact]).astype(np.int64) - 1, weights[exact]):
            if 0 <= t < T:
                on_stamp[i, t] += w / cfg.window_s
    assert on_stamp.max() > 0  # the dialog has such CEs: the characterisation is not vacuous
    np.testing.assert_allclose(offline - online, on_stamp, atol=1e-5, rtol=0)
    differ = np.flatnonzero(np.abs(online - offline).max(0) > 1e-6)
    assert 0 < len(differ) <= 0.05 * T and (online <= offline + 1e-6).all()


@pytest.mark.slow
def test_partner_reacts_to_a_timed_laugh():
    """A laugh in the window of the partner's laughable cue versus no laugh: the partner's own
    engagement, its later events and the agent's reward differ (not only the agent's own
    channel leaking into the partner's microphone)."""
    env = _sim()
    after = 150  # frames compared after the cue

    def run(laugh_at: int | None):
        env.reset(options={"dialog": 0})
        p = env._backend.partner
        engagement, reward, cue = [], [], laugh_at
        while env.agents and (cue is None or env.steps < cue + after):
            if cue is None:  # speaker 1's first laughable cue whose window is open now
                first, last, used = p.cue_window(1)
                if first <= p.frame <= last and not used and last - p.frame > 10:
                    cue = env.steps
            a0 = 1 if laugh_at is not None and laugh_at <= env.steps < laugh_at + 20 else 0
            _, r, *_ = env.step({"speaker_0": a0, "speaker_1": 0})
            engagement.append(p.engagement()[1])
            reward.append(r["speaker_0"])
        assert cue is not None, "dialog 0 should hold a laughable cue of speaker 1"
        later = [(e.type, e.start) for e in p.history_events()[1] + p.open_events()[1]
                 if e.start > (cue + 1) * env._backend.hop_s]
        return cue, np.array(engagement), np.array(reward), later

    cue, *quiet = run(None)
    _, *laughed = run(cue)
    assert np.array_equal(quiet[0][:cue], laughed[0][:cue])  # identical until the laugh
    assert laughed[0][-1] > quiet[0][-1]                     # a timed laugh engages the partner
    assert quiet[2] != laughed[2]                            # who then behaves differently
    assert laughed[1][cue:].sum() > quiet[1][cue:].sum()     # and the agent is rewarded for it


def test_simulated_env_reports_the_dialog_ids_it_met():
    """Online tuples get real ids in simulated mode: the env knows a dialog's header once it
    has been reset onto it, and grouped_to_schema indexes them into the tables."""
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    from dyad.mdp.collector import grouped_to_schema, online_id_tables
    from dyad.mdp.simulated import builtin_partner, partner_header

    env = _sim(max_cycles=8)
    assert env.dialog_headers() == [None] * env.n_dialogs
    env.reset(options={"dialog": 1})
    h = env.dialog_header(1)
    assert h == partner_header(builtin_partner(1, audio=False)) and env.dialog_header(0) is None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        wrapped = PettingZooWrapper(env, return_state=False)
    roll = wrapped.rollout(8, policy=lambda td: td.set(("speaker", "action"),
                                                       td.get(("speaker", "info", "recorded_action")).long().clamp(min=0)))
    rows = grouped_to_schema(roll, env=env)
    tables = online_id_tables(env)
    met = {env.dialog_header(int(i)).dialog for i in roll["speaker", "info", "dialog"][:, 0].round().long().unique()}
    assert {tables["dialog"][i] for i in rows["dialog"].tolist()} == met
    assert (rows["speaker"] >= 0).all() and (rows["session"] >= 0).all() and (rows["role"] >= 0).all()
    assert abs(float(rows["time"][0]) - (int(rows["frame"][0]) + 1) * env.hop_s) < 1e-6
