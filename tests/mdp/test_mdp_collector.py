"""Offline collection: fast path == stepping the env with recorded actions == the dataset."""

from __future__ import annotations

import pytest
import torch

from dyad.mdp import schema
from dyad.mdp.collector import OfflineCollector
from dyad.mdp.config import MdpConfig
from dyad.mdp.dataset import build_dataset_from_arrays
from dyad.mdp.synthetic import synthetic_corpus_arrays

from .conftest import assert_identical

ACTIONS = ("none", "laugh", "smile")


@pytest.fixture(scope="module")
def dialogs():
    return synthetic_corpus_arrays(3, 2, n_frames=150, n_features=5, n_actions=3, seed=7)


@pytest.mark.parametrize("own_action", [False, True])
def test_step_path_equals_fast_path_exactly(dialogs, own_action):
    mdp = MdpConfig(own_action_state=own_action)
    fast = torch.cat(list(OfflineCollector(dialogs, action_names=ACTIONS, mdp=mdp, frames_per_batch=997)), 0)
    slow = torch.cat(list(OfflineCollector(dialogs, action_names=ACTIONS, mdp=mdp, frames_per_batch=997, fast=False)), 0)
    assert_identical(fast, slow)
    assert fast.shape[0] == sum(d.n_transitions for d in dialogs)


def test_step_path_can_disagree(dialogs):
    # the equality above is not vacuous: acting otherwise than recorded changes the actions
    slow = OfflineCollector(dialogs[:1], action_names=ACTIONS, fast=False,
                            policy=lambda obs, infos: {a: 2 for a in obs}).collect_dialog(0)
    fast = OfflineCollector(dialogs[:1], action_names=ACTIONS).collect_dialog(0)
    assert not torch.equal(slow[schema.ACTION], fast[schema.ACTION])
    assert torch.equal(slow[schema.NEXT_OBSERVATION], fast[schema.NEXT_OBSERVATION])  # partners do not react


def test_collector_equals_dataset(dialogs, tmp_path):
    ds = build_dataset_from_arrays(dialogs, feature_names=[f"f{i}" for i in range(5)], action_names=ACTIONS,
                                   cache_dir=tmp_path)
    col = OfflineCollector(dialogs, action_names=ACTIONS, frames_per_batch=10**6)
    (batch,) = list(col)
    assert_identical(batch, ds.td.to_tensordict())
    assert col.tables == ds.tables


def test_batches_sizes_and_total_frames(dialogs):
    n = sum(d.n_transitions for d in dialogs)
    col = OfflineCollector(dialogs, action_names=ACTIONS, frames_per_batch=100)
    sizes = [b.shape[0] for b in col]
    assert sum(sizes) == n and all(s == 100 for s in sizes[:-1]) and len(sizes) == len(col)
    capped = OfflineCollector(dialogs, action_names=ACTIONS, frames_per_batch=64, total_frames=300)
    assert sum(b.shape[0] for b in capped) == 300


def test_feeds_replay_buffers_and_storages(dialogs, tmp_path):
    from torchrl.data import LazyMemmapStorage, LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer

    n = sum(d.n_transitions for d in dialogs)
    rb = TensorDictReplayBuffer(storage=LazyMemmapStorage(n, scratch_dir=tmp_path), batch_size=32)
    assert OfflineCollector(dialogs, action_names=ACTIONS, frames_per_batch=500).extend(rb) == n
    assert len(rb) == n
    sample = rb.sample()
    assert sample[schema.OBSERVATION].shape == (32, 5) and sample[schema.REWARD].shape == (32, 1)
    # replay_buffer= : torchrl convention, the iterator yields None and fills the buffer
    rb2 = ReplayBuffer(storage=LazyTensorStorage(n))
    col = OfflineCollector(dialogs, action_names=ACTIONS, frames_per_batch=500, replay_buffer=rb2)
    assert all(b is None for b in col) and len(rb2) == n
    # a bare storage
    st = LazyTensorStorage(n)
    OfflineCollector(dialogs, action_names=ACTIONS, frames_per_batch=500).extend(st)
    assert len(st) == n and torch.equal(st[torch.arange(n)][schema.FRAME], rb2.storage[torch.arange(n)][schema.FRAME])


def test_state_dict_resumes(dialogs):
    col = OfflineCollector(dialogs, action_names=ACTIONS, frames_per_batch=10**6)
    full = torch.cat(list(col), 0)
    col2 = OfflineCollector(dialogs, action_names=ACTIONS, frames_per_batch=10**6)
    col2.load_state_dict({"next_dialog": 2, "frames": 0})
    rest = torch.cat(list(col2), 0)
    k = sum(d.n_transitions for d in sorted(dialogs, key=lambda d: (d.session, d.dialog))[:2])
    assert torch.equal(rest[schema.OBSERVATION], full[k:][schema.OBSERVATION])


def test_env_from_dataset_replays_the_dataset(dialogs, tmp_path):
    from dyad.mdp.env import DyadParallelEnv

    ds = build_dataset_from_arrays(dialogs, feature_names=[f"f{i}" for i in range(5)], action_names=ACTIONS,
                                   cache_dir=tmp_path)
    restored = [ds.dialog_arrays(d) for d in ds.tables["dialog"]]
    stepped = torch.cat(list(OfflineCollector(restored, action_names=ACTIONS, fast=False, frames_per_batch=10**6)), 0)
    assert_identical(stepped, ds.td.to_tensordict())
    env = DyadParallelEnv.from_dataset(ds, sessions=[ds.sessions[1]])
    assert {d.session for d in env.dialogs} == {ds.sessions[1]} and len(env.dialogs) == 2


def test_collector_from_dataset_with_own_action_state(dialogs, tmp_path):
    ds = build_dataset_from_arrays(dialogs, feature_names=[f"f{i}" for i in range(5)], action_names=ACTIONS,
                                   cache_dir=tmp_path)
    with_own = build_dataset_from_arrays(dialogs, feature_names=[f"f{i}" for i in range(5)], action_names=ACTIONS,
                                         cache_dir=tmp_path, mdp=MdpConfig(own_action_state=True))
    (batch,) = list(OfflineCollector.from_dataset(ds, mdp=MdpConfig(own_action_state=True), frames_per_batch=10**6))
    assert_identical(batch, with_own.td.to_tensordict())


def test_torchrl_rollout_with_recorded_actions_equals_fast_path(dialogs):
    import warnings

    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    from dyad.mdp.env import DyadParallelEnv

    col = OfflineCollector(dialogs, action_names=ACTIONS)
    k = 1
    fast = col.collect_dialog(k)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = PettingZooWrapper(DyadParallelEnv([col.dialogs[k]], action_names=ACTIONS), return_state=False)

    def recorded_policy(td):
        return td.set(("speaker", "action"), td.get(("speaker", "info", "recorded_action")).long())

    roll = env.rollout(10**6, policy=recorded_policy, break_when_any_done=True)
    n = col.dialogs[k].n_frames - 1
    assert roll.shape[0] == n
    for agent in (0, 1):
        rows = fast[fast[schema.AGENT] == agent]
        assert torch.equal(roll["speaker", "observation"][:, agent], rows[schema.OBSERVATION])
        assert torch.equal(roll["speaker", "action"][:, agent], rows[schema.ACTION])
        assert torch.equal(roll["next", "speaker", "observation"][:, agent], rows[schema.NEXT_OBSERVATION])
        assert torch.equal(roll["next", "speaker", "reward"][:, agent], rows[schema.REWARD])
        assert torch.equal(roll["next", "speaker", "truncated"][:, agent], rows[schema.TRUNCATED])
        assert not roll["next", "speaker", "terminated"].any()


def test_grouped_rollout_flattens_to_schema(dialogs):
    import warnings

    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    from dyad.mdp.collector import grouped_to_schema
    from dyad.mdp.env import DyadParallelEnv

    col = OfflineCollector(dialogs, action_names=ACTIONS, mdp=MdpConfig(own_action_state=True))
    k = 0
    fast = col.collect_dialog(k)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = PettingZooWrapper(DyadParallelEnv([col.dialogs[k]], action_names=ACTIONS,
                                                mdp=MdpConfig(own_action_state=True)), return_state=False)
    roll = env.rollout(10**6, policy=lambda td: td.set(("speaker", "action"),
                                                       td.get(("speaker", "info", "recorded_action")).long()),
                       break_when_any_done=True)
    rows = grouped_to_schema(roll, n_features=5)
    for key in (schema.OBSERVATION, schema.ACTION, schema.NEXT_OBSERVATION, schema.REWARD, schema.DONE,
                schema.TERMINATED, schema.TRUNCATED, schema.AGENT, schema.FRAME, schema.TIME,
                schema.OWN_ACTION_STATE, schema.NEXT_OWN_ACTION_STATE):
        assert torch.equal(rows[key], fast[key]), key
    assert (rows[schema.EPISODE] == rows[schema.AGENT]).all()  # dialog 0 of this env
    assert (rows[schema.SPEAKER] == -1).all()


def test_grouped_key_names_come_from_the_schema(dialogs):
    """The wrapper's grouped keys are named in schema.py, and the collector spells none itself."""
    import ast
    import inspect
    import warnings

    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    import dyad.mdp.collector as collector
    from dyad.mdp.env import DyadParallelEnv

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = PettingZooWrapper(DyadParallelEnv(dialogs[:1], action_names=ACTIONS), return_state=False)
    roll = env.rollout(5)
    keys = set(roll.keys(True, True))
    for name, key in schema.group_keys()._asdict().items():
        assert key in keys, (name, key)
    for key in (schema.GROUP_OBSERVATION, schema.GROUP_ACTION, schema.GROUP_NEXT_OBSERVATION, schema.GROUP_REWARD,
                schema.GROUP_DONE, schema.GROUP_TERMINATED, schema.GROUP_TRUNCATED, schema.GROUP_RECORDED_ACTION,
                schema.GROUP_FRAME, schema.GROUP_DIALOG):
        assert key in keys, key
    literals = {n.value for n in ast.walk(ast.parse(inspect.getsource(collector.grouped_to_schema)))
                if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    assert not literals & {"info", "observation", "action", "reward", "done", "terminated", "truncated", "next"}


def _wrapped(env):
    import warnings

    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return PettingZooWrapper(env, return_state=False)


def _recorded(td):
    return td.set(("speaker", "action"), td.get(("speaker", "info", "recorded_action")).long())


def test_grouped_rows_carry_the_real_ids_and_distinct_episodes(dialogs):
    """Online rows: dialog / session / speaker / role index the same tables as the offline
    collector (and so the dataset), every trajectory of the rollout has its own episode ids,
    and ``time`` uses the env's hop."""
    from dyad.mdp.collector import grouped_to_schema, online_id_tables
    from dyad.mdp.env import DyadParallelEnv

    col = OfflineCollector(dialogs, action_names=ACTIONS)
    env = DyadParallelEnv(list(reversed(dialogs)), action_names=ACTIONS)  # env order != table order
    wrapped = _wrapped(env)
    wrapped.set_seed(3)
    n_steps = 149 * 3 + 20  # >= 3 whole episodes (auto-reset onto seeded random dialogs), then a part
    roll = wrapped.rollout(n_steps, policy=_recorded, break_when_any_done=False)
    rows = grouped_to_schema(roll, env=env)
    assert online_id_tables(env) == col.tables
    done = roll["next", "speaker", "done"].any(-2).squeeze(-1)
    n_traj = int(done.sum()) + (0 if bool(done[-1]) else 1)
    assert n_traj >= 4
    assert torch.unique(rows[schema.EPISODE]).numel() == 2 * n_traj
    for ep in torch.unique(rows[schema.EPISODE]).tolist():
        r = rows[rows[schema.EPISODE] == ep]
        k, agent = int(r[schema.DIALOG][0]), int(r[schema.AGENT][0])
        assert (r[schema.DIALOG] == k).all() and (r[schema.AGENT] == agent).all()
        ref = col.collect_dialog(k)
        ref = ref[(ref[schema.AGENT] == agent) & torch.isin(ref[schema.FRAME], r[schema.FRAME])]
        for key in (schema.SPEAKER, schema.ROLE, schema.SESSION, schema.DIALOG, schema.OBSERVATION,
                    schema.ACTION, schema.REWARD, schema.FRAME, schema.TIME, schema.TRUNCATED):
            assert torch.equal(r[key], ref[key]), (ep, key)
    assert (rows[schema.SPEAKER] >= 0).all() and (rows[schema.SESSION] >= 0).all()
    # a second rollout (it may replay the same dialogs) gets new episode ids with the offset
    more = grouped_to_schema(wrapped.rollout(50, policy=_recorded), env=env,
                             episode_offset=int(rows[schema.EPISODE].max()) + 1)
    assert not torch.isin(more[schema.EPISODE], rows[schema.EPISODE]).any()
    # ids into a caller's tables (e.g. a dataset's); a name missing from them is an error
    with pytest.raises(KeyError, match="speaker"):
        grouped_to_schema(roll, env=env, tables={**col.tables, "speaker": ["nobody"]})


def test_grouped_time_uses_the_timebase_hop(dialogs):
    from dyad.mdp.collector import grouped_to_schema
    from dyad.mdp.env import DyadParallelEnv
    from dyad.mdp.tuples import DialogArrays
    from dyad.timebase import DEFAULT_HOP_S

    d = dialogs[0]
    slow = DialogArrays(d.dialog, d.session, d.speakers, d.roles, d.features, d.actions, d.rewards, hop_s=0.01)
    env = DyadParallelEnv([slow], action_names=ACTIONS)
    roll = _wrapped(env).rollout(10, policy=_recorded)
    frame = roll["speaker", "info", "frame"][:, 0].round().double()
    assert torch.allclose(grouped_to_schema(roll, env=env)[schema.TIME][:10].double(), (frame + 1) * 0.01)
    assert torch.allclose(grouped_to_schema(roll)[schema.TIME][:10].double(), (frame + 1) * DEFAULT_HOP_S)


def test_partner_header_names_match_the_partners_dialog():
    """Simulated mode: the ids the env reports are the ones the partner gives its dialog."""
    from dyad.mdp.simulated import builtin_partner, partner_header

    p = builtin_partner(2, audio=False)
    h = partner_header(p)
    p.step([-1, -1])
    d = p.dialog_so_far()
    assert (h.dialog, h.session, h.speakers, h.roles) == (d.id, d.session, tuple(s.id for s in d.speakers),
                                                          tuple(s.role for s in d.speakers))
