"""dyad/Backchannel-v0: PettingZoo API and seed tests, torchrl wrapper specs, replay semantics."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dyad.mdp.config import MdpConfig
from dyad.mdp.env import ENV_ID, NO_ACTION, DyadParallelEnv
from dyad.mdp.synthetic import synthetic_corpus_arrays, synthetic_dialog
from dyad.mdp.tuples import MdpError

ACTIONS = ("none", "laugh", "smile")


@pytest.fixture(scope="module")
def dialogs():
    return synthetic_corpus_arrays(2, 2, n_frames=120, n_features=6, n_actions=3, seed=3)


def _env(dialogs, **kw):
    return DyadParallelEnv(dialogs, action_names=ACTIONS, **kw)


def test_parallel_api_test(dialogs):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(_env(dialogs), num_cycles=1000)
    parallel_api_test(_env(dialogs, mdp=MdpConfig(own_action_state=True)), num_cycles=1000)


def test_parallel_seed_test(dialogs):
    from pettingzoo.test import parallel_seed_test

    parallel_seed_test(lambda: _env(dialogs))


def test_torchrl_wrapper_check_env_specs(dialogs):
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torchrl warns that it was tested with PettingZoo 1.24
        env = PettingZooWrapper(_env(dialogs), return_state=False)
    check_env_specs(env)
    assert env.group_map == {"speaker": ["speaker_0", "speaker_1"]}
    td = env.rollout(500, break_when_any_done=True)
    n = td.shape[0]
    assert n in {d.n_frames - 1 for d in dialogs}
    assert td["next", "speaker", "truncated"][-1].all() and not td["next", "speaker", "terminated"].any()


def test_registered_and_made():
    import pettingzoo

    assert ENV_ID in pettingzoo.parallel_registry
    env = pettingzoo.make("parallel", ENV_ID, dialogs=[synthetic_dialog("x", "s", n_frames=30, n_features=4)])
    obs, _ = env.reset(seed=0)
    assert obs["speaker_0"].shape == (4,)


def test_no_argument_env_runs():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = DyadParallelEnv()
    obs, infos = env.reset(seed=0)
    # the built-in dialog is chosen so that both recorded speakers laugh (something to see)
    assert (env.dialogs[0].actions > 0).any(axis=1).all()
    assert set(obs) == {"speaker_0", "speaker_1"}
    assert obs["speaker_0"].shape == (env.n_features,) and env.n_actions == len(env.action_names)
    steps = 0
    while env.agents:
        env.step({a: infos[a]["recorded_action"] for a in env.agents} if steps == 0 else {a: 0 for a in env.agents})
        steps += 1
    assert steps == env.n_frames - 1


def test_builtin_dialog_index_follows_its_rule():
    """BUILTIN_DIALOG_INDEX is the lowest dialog index of the built-in seed in which both
    speakers laugh within the built-in duration under the behaviour policy (dyad/mdp/builtin.py):
    it meets the rule and no lower index does, so a simulator change that moves it fails here
    rather than leaving a one-sided built-in replay."""
    from dyad.mdp.builtin import BUILTIN_DIALOG_INDEX
    from dyad.mdp.simulated import FOLLOW_BEHAVIOUR, builtin_partner

    def laughing_speakers(index: int) -> int:
        partner = builtin_partner(index, audio=False)  # the behaviour does not depend on the audio
        for _ in range(partner.n_frames):
            partner.step([FOLLOW_BEHAVIOUR, FOLLOW_BEHAVIOUR])
        speakers = partner.dialog_so_far(dialog_id="builtin", session="builtin").speakers
        return sum(any(e.type == "laugh" for e in s.events) for s in speakers)

    assert laughing_speakers(BUILTIN_DIALOG_INDEX) == 2
    assert all(laughing_speakers(i) < 2 for i in range(BUILTIN_DIALOG_INDEX))


def test_replay_semantics_and_role_swap(dialogs):
    env = _env(dialogs)
    d = dialogs[1]
    obs, infos = env.reset(options={"dialog": d.dialog})
    np.testing.assert_array_equal(obs["speaker_0"], d.features[1][0])
    np.testing.assert_array_equal(obs["speaker_1"], d.features[0][0])
    assert infos["speaker_0"]["recorded_action"] == d.actions[0, 0]
    # recorded partners do not react: whatever the agents do, the next frame is the recording's
    obs_a, rew_a, *_ = env.step({"speaker_0": 0, "speaker_1": 0})
    env.reset(options={"dialog": d.dialog})
    obs_b, rew_b, *_ = env.step({"speaker_0": 2, "speaker_1": 1})
    for a in ("speaker_0", "speaker_1"):
        np.testing.assert_array_equal(obs_a[a], obs_b[a])
        assert rew_a[a] == rew_b[a]
    assert rew_a["speaker_0"] == pytest.approx(d.rewards[0, 1]) and rew_a["speaker_1"] == pytest.approx(d.rewards[1, 1])
    # run to the end: only the last step is truncated, with no recorded action after it
    t = 1
    while True:
        _, _, term, trunc, infos = env.step({"speaker_0": 0, "speaker_1": 0})
        t += 1
        assert not any(term.values())
        if any(trunc.values()):
            break
    assert t == d.n_frames - 1 and env.agents == []
    assert infos["speaker_0"]["recorded_action"] == NO_ACTION
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"speaker_0": 0, "speaker_1": 0})


def test_spaces_are_cached_and_actions_checked(dialogs):
    env = _env(dialogs)
    assert env.observation_space("speaker_0") is env.observation_space("speaker_0")
    assert env.action_space("speaker_1") is env.action_space("speaker_1")
    assert env.action_space("speaker_0").n == 3
    env.reset(seed=1)
    with pytest.raises(ValueError, match="outside"):
        env.step({"speaker_0": 3, "speaker_1": 0})
    with pytest.raises(KeyError, match="speaker_1"):
        env.step({"speaker_0": 0})


def test_max_cycles_truncates(dialogs):
    env = _env(dialogs, max_cycles=5)
    env.reset(seed=0)
    for i in range(5):
        _, _, _, trunc, _ = env.step({"speaker_0": 0, "speaker_1": 0})
    assert all(trunc.values()) and env.agents == []


def test_own_action_state_in_env(dialogs):
    env = _env(dialogs, mdp=MdpConfig(own_action_state=True, own_action_max_run_s=0.1))
    obs, _ = env.reset(seed=0)
    F = env.n_features
    assert obs["speaker_0"].shape == (F + 4,)
    assert obs["speaker_0"][F:].tolist() == [1, 0, 0, 0]
    obs, *_ = env.step({"speaker_0": 1, "speaker_1": 0})
    np.testing.assert_allclose(obs["speaker_0"][F:], [0, 1, 0, 0.25])
    obs, *_ = env.step({"speaker_0": 1, "speaker_1": 2})
    np.testing.assert_allclose(obs["speaker_0"][F:], [0, 1, 0, 0.5])
    np.testing.assert_allclose(obs["speaker_1"][F:], [0, 0, 1, 0.25])


def test_bad_env_input():
    d = synthetic_dialog("d", "s", n_frames=30, n_features=4)
    d.actions[1, 7] = 2
    with pytest.raises(MdpError, match="outside the 2-action space"):
        DyadParallelEnv([d], action_names=("none", "laugh"))
    with pytest.raises(MdpError, match="at least one dialog"):
        DyadParallelEnv([], action_names=ACTIONS)


def test_torchrl_wrapper_asymmetric_groups_and_state(dialogs):
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import MarlGroupMapType, check_env_specs

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = PettingZooWrapper(_env(dialogs), group_map=MarlGroupMapType.ONE_GROUP_PER_AGENT, return_state=True)
    check_env_specs(env)
    td = env.reset()
    assert td["state"].shape == (2 * 6,) and td["speaker_1", "observation"].shape == (1, 6)


@pytest.mark.parametrize("start", [0, 1, 37, 70])
def test_own_action_env_equals_dataset_row_for_row(dialogs, tmp_path, start):
    """With the option on, the env's observations are the dataset's rows, also from a start frame."""
    from dyad.mdp import schema
    from dyad.mdp.dataset import build_dataset_from_arrays

    mdp = MdpConfig(own_action_state=True, own_action_max_run_s=0.2)
    ds = build_dataset_from_arrays(dialogs, feature_names=[f"f{i}" for i in range(6)], action_names=ACTIONS,
                                   cache_dir=tmp_path, mdp=mdp)
    env = DyadParallelEnv.from_dataset(ds)
    assert env.observation_names == ds.feature_names
    for d in dialogs:
        # a dialog whose agents are mid-backchannel at the start frame makes the test bite
        obs, infos = env.reset(options={"dialog": d.dialog, "start_frame": start})
        rows = {ep["agent"]: ds.td[ep["start"] : ep["stop"]] for ep in ds.episodes() if ep["dialog"] == d.dialog}
        t = start
        while env.agents:
            for i, name in enumerate(env.possible_agents):
                np.testing.assert_array_equal(obs[name], rows[i][schema.OBSERVATION][t].numpy())
            obs, _, _, trunc, infos2 = env.step({a: infos[a]["recorded_action"] for a in env.agents})
            for i, name in enumerate(env.possible_agents):
                np.testing.assert_array_equal(obs[name], rows[i][schema.NEXT_OBSERVATION][t].numpy())
            infos = infos2
            t += 1
        assert t == d.n_frames - 1


def test_own_action_state_at_a_later_start_frame(dialogs):
    d = next(x for x in dialogs if (x.actions[0, 1:] > 0).any())
    t = int(np.flatnonzero(d.actions[0] > 0)[0]) + 2  # two frames into agent 0's first backchannel
    env = _env([d], mdp=MdpConfig(own_action_state=True, own_action_max_run_s=10.0))
    obs, _ = env.reset(options={"start_frame": t})
    own = obs["speaker_0"][env.n_features:]
    assert own.argmax() == d.actions[0, t - 1] != 0  # not "none": it was already backchannelling
    assert own[-1] > 0
    from dyad.mdp.tuples import own_action_features

    np.testing.assert_allclose(own, own_action_features(d.actions[0], 3, d.hop_s, 10.0)[t])
