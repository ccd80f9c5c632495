"""The tuple dataset: alignment, schema, ordering, caching, atomicity, bad input."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import torch

from dyad.mdp import schema
from dyad.mdp.config import MdpConfig
from dyad.mdp.dataset import META_FILE, DyadDataset, build_dataset_from_arrays
from dyad.mdp.synthetic import synthetic_dialog
from dyad.mdp.tuples import DialogArrays, MdpError, own_action_features

from .conftest import ACTIONS, FEATURE_NAMES, N_FEATURES


def _build(arrays, path, **kw):
    return build_dataset_from_arrays(arrays, feature_names=FEATURE_NAMES, action_names=ACTIONS,
                                     cache_dir=path, config={"test": 1}, **kw)


def test_alignment_and_role_swap(dataset, arrays):
    td = dataset.td
    by_id = {a.dialog: a for a in arrays}
    for ep in dataset.episodes():
        a = by_id[ep["dialog"]]
        i = ep["agent"]
        rows = td[ep["start"] : ep["stop"]]
        T = a.n_frames
        assert rows.shape[0] == T - 1
        # agent i observes its partner's features; reward is its own row (partner's pace) at t+1
        np.testing.assert_array_equal(rows[schema.OBSERVATION].numpy(), a.features[1 - i][:-1])
        np.testing.assert_array_equal(rows[schema.NEXT_OBSERVATION].numpy(), a.features[1 - i][1:])
        np.testing.assert_array_equal(rows[schema.ACTION].numpy(), a.actions[i][:-1])
        np.testing.assert_array_equal(rows[schema.REWARD][:, 0].numpy(), a.rewards[i][1:])
        np.testing.assert_array_equal(rows[schema.FRAME].numpy(), np.arange(T - 1))
        np.testing.assert_allclose(rows[schema.TIME].numpy(), (np.arange(T - 1) + 1) * a.hop_s, rtol=1e-6)
        assert (rows[schema.AGENT] == i).all()
        assert dataset.tables["speaker"][int(rows[schema.SPEAKER][0])] == a.speakers[i]
        assert dataset.tables["role"][int(rows[schema.ROLE][0])] == a.roles[i]
        assert dataset.tables["dialog"][int(rows[schema.DIALOG][0])] == a.dialog
        assert dataset.tables["session"][int(rows[schema.SESSION][0])] == a.session
        assert (rows[schema.EPISODE] == ep["episode"]).all()
        # only the last transition of the recording is truncated; nothing terminates
        trunc = rows[schema.TRUNCATED][:, 0]
        assert trunc[-1] and not trunc[:-1].any()
        assert not rows[schema.TERMINATED].any()
        assert torch.equal(rows[schema.DONE], rows[schema.TRUNCATED])


def test_both_agents_of_every_dyad(dataset, arrays):
    assert len(dataset) == sum(a.n_transitions for a in arrays)
    assert dataset.meta["counts"]["episodes"] == 2 * len(arrays)
    eps = dataset.episodes()
    assert sorted((e["dialog"], e["agent"]) for e in eps) == sorted((a.dialog, i) for a in arrays for i in (0, 1))


def test_schema_shapes_and_dtypes(dataset):
    td = dataset.td
    assert td[schema.OBSERVATION].dtype == torch.float32 and td[schema.OBSERVATION].shape[1:] == (N_FEATURES,)
    assert td[schema.ACTION].dtype == torch.int64 and td[schema.ACTION].shape == td.batch_size
    for key in (schema.REWARD, schema.DONE, schema.TERMINATED, schema.TRUNCATED):
        assert td[key].shape == (*td.batch_size, 1)
    for key in schema.ID_KEYS:
        assert td[key].dtype == torch.int64
    assert schema.OWN_ACTION_STATE not in td.keys(True)


def test_rows_sorted_by_session_and_contiguous(dataset):
    sess = dataset.td[schema.SESSION]
    assert torch.all(sess[1:] >= sess[:-1])
    for s in dataset.sessions:
        r = dataset.session_rows(s)
        k = dataset.index_of("session", s)
        assert (sess[r] == k).all() and int((sess == k).sum()) == r.stop - r.start


def test_metadata(dataset, arrays):
    m = dataset.meta
    assert m["feature_names"] == list(FEATURE_NAMES) and m["action_names"] == list(ACTIONS)
    assert len(m["config_hash"]) == 16 and dataset.path.name == m["config_hash"]
    counts = m["counts"]
    assert counts["tuples"] == len(dataset) and counts["dialogs"] == len(arrays)
    assert sum(counts["actions"].values()) == len(dataset)
    assert counts["actions"]["laugh"] == int((dataset.td[schema.ACTION] == 1).sum())
    assert counts["tuples_per_session"] == {s: dataset.session_rows(s).stop - dataset.session_rows(s).start for s in dataset.sessions}
    assert m["hop_s"] == pytest.approx(0.025)


def test_reused_when_hash_matches_and_zero_copy(dataset, arrays):
    again = _build(arrays, dataset.path.parent)
    assert again.reused and again.path == dataset.path
    obs = again.td[schema.OBSERVATION]
    assert type(obs).__name__ == "MemoryMappedTensor"
    sl = again.td[10:20][schema.OBSERVATION]
    assert sl.untyped_storage().data_ptr() == obs.untyped_storage().data_ptr()


def test_different_config_gives_different_dataset(dataset, arrays):
    other = build_dataset_from_arrays(arrays, feature_names=FEATURE_NAMES, action_names=ACTIONS,
                                      cache_dir=dataset.path.parent, config={"test": 2})
    assert not other.reused and other.path != dataset.path


def test_mismatching_metadata_is_rebuilt(arrays, tmp_path):
    ds = _build(arrays, tmp_path)
    meta_path = ds.path / META_FILE
    meta = json.loads(meta_path.read_text())
    meta["feature_names"][0] = "tampered"
    meta_path.write_text(json.dumps(meta))
    again = _build(arrays, tmp_path)
    assert not again.reused
    assert again.meta["feature_names"] == list(FEATURE_NAMES)
    # a directory with no metadata at all is rebuilt too
    (again.path / META_FILE).unlink()
    third = _build(arrays, tmp_path)
    assert not third.reused and (third.path / META_FILE).exists()
    assert not [p for p in os.listdir(tmp_path) if p.startswith((".tmp-", ".stale-")) or p.endswith((".tmp", ".old"))]
    assert [p for p in os.listdir(tmp_path) if not p.endswith(".lock")] == [third.path.name]


def test_failed_build_leaves_nothing(arrays, tmp_path):
    def load(i):
        if i == 3:
            raise RuntimeError("upstream failed")
        return arrays[i]

    from dyad.mdp.dataset import DialogHeader

    headers = [DialogHeader(a.dialog, a.session, a.speakers, a.roles, a.n_frames) for a in arrays]
    with pytest.raises(RuntimeError, match="upstream failed"):
        build_dataset_from_arrays(headers=headers, load=load, feature_names=FEATURE_NAMES,
                                  action_names=ACTIONS, cache_dir=tmp_path)
    assert [p.name for p in tmp_path.iterdir() if not p.name.endswith(".lock")] == []


def test_chunked_build_equals_single_chunk(arrays, tmp_path):
    a = _build(arrays, tmp_path / "a", mdp=MdpConfig(build_chunk_frames=37))
    b = _build(arrays, tmp_path / "b", mdp=MdpConfig(build_chunk_frames=10**6))
    assert (a.td == b.td).all()


def test_own_action_state_option(arrays, tmp_path):
    ds = _build(arrays, tmp_path, mdp=MdpConfig(own_action_state=True, own_action_max_run_s=0.5))
    td = ds.td
    ep = ds.episodes()[1]
    rows = td[ep["start"] : ep["stop"]]
    a = next(x for x in arrays if x.dialog == ep["dialog"]).actions[ep["agent"]]
    own = rows[schema.OWN_ACTION_STATE]
    assert own.shape == (rows.shape[0], len(ACTIONS) + 1)
    # the one-hot is the previous action, never the current one
    np.testing.assert_array_equal(own[1:, : len(ACTIONS)].argmax(1).numpy(), a[: len(a) - 2])
    assert own[0, 0] == 1.0
    torch.testing.assert_close(rows[schema.NEXT_OWN_ACTION_STATE][:-1], own[1:])
    # what a learner reads, `observation`, is the partner's features followed by the own-action
    # columns (and so is the next observation); feature_names name every column
    partner = next(x for x in arrays if x.dialog == ep["dialog"]).features[1 - ep["agent"]]
    obs, nxt = rows[schema.OBSERVATION], rows[schema.NEXT_OBSERVATION]
    assert obs.shape[1] == N_FEATURES + len(ACTIONS) + 1 == len(ds.feature_names) == ds.meta["n_features"]
    np.testing.assert_array_equal(obs[:, :N_FEATURES].numpy(), partner[:-1])
    np.testing.assert_array_equal(nxt[:, :N_FEATURES].numpy(), partner[1:])
    torch.testing.assert_close(obs[:, N_FEATURES:], own)
    torch.testing.assert_close(nxt[:, N_FEATURES:], rows[schema.NEXT_OWN_ACTION_STATE])
    assert ds.feature_names[N_FEATURES:] == ("own_prev_none", "own_prev_laugh", "own_prev_smile", "own_run")
    assert ds.partner_feature_names == FEATURE_NAMES and ds.n_partner_features == N_FEATURES
    # the replayable per-dialog arrays hold the partner features only
    assert ds.dialog_arrays(ep["dialog"]).n_features == N_FEATURES


def test_own_action_option_changes_what_a_learner_sees(dataset, arrays, tmp_path):
    """With the option on, a learner that reads only `observation` sees more columns."""
    from dyad.mdp.folds import loso_fold

    on = _build(arrays, tmp_path, mdp=MdpConfig(own_action_state=True))
    off_fold, on_fold = loso_fold(dataset, 1), loso_fold(on, 1)
    off_batch = off_fold.replay_buffer(64, shuffle=False).sample()
    on_batch = on_fold.replay_buffer(64, shuffle=False, normalize=False).sample()
    assert off_batch[schema.OBSERVATION].shape == (64, N_FEATURES)
    assert on_batch[schema.OBSERVATION].shape == (64, N_FEATURES + len(ACTIONS) + 1)
    assert on_fold.normalizer.mean.shape == (N_FEATURES + len(ACTIONS) + 1,)
    # the extra columns are the previous action's one-hot (exactly one 1 per row)
    onehot = on_batch[schema.OBSERVATION][:, N_FEATURES : N_FEATURES + len(ACTIONS)]
    assert torch.equal(onehot.sum(1), torch.ones(64))


def test_own_action_run_length():
    acts = np.array([0, 1, 1, 1, 0, 2, 2, 1])
    f = own_action_features(acts, 3, hop_s=0.1, max_run_s=0.25)
    # run length (s) of the action at t-1: [0, 0, .1, .2, .3->cap, 0, .1, .2] / .25
    np.testing.assert_allclose(f[:, 3], [0, 0, 0.4, 0.8, 1.0, 0, 0.4, 0.8], atol=1e-6)
    np.testing.assert_array_equal(f[:, :3].argmax(1), [0, 0, 1, 1, 1, 0, 2, 2])


def _arrays(T=10, F=3, **over):
    base = dict(dialog="bad_dialog", session="s0", speakers=("A", "B"), roles=("F", "M"),
                features=(np.zeros((T, F), np.float32), np.zeros((T, F), np.float32)),
                actions=np.zeros((2, T), np.int64), rewards=np.zeros((2, T), np.float32))
    base.update(over)
    return DialogArrays(**base)


def test_bad_input_names_the_dialog():
    with pytest.raises(MdpError, match="bad_dialog.*no frames"):
        _arrays(T=0)
    with pytest.raises(MdpError, match="bad_dialog.*rewards must be \\(2, 10\\)"):
        _arrays(rewards=np.zeros((2, 9), np.float32))
    with pytest.raises(MdpError, match="bad_dialog.*actions must be"):
        _arrays(actions=np.zeros((2, 11), np.int64))
    with pytest.raises(MdpError, match="bad_dialog.*differ in shape"):
        _arrays(features=(np.zeros((10, 3), np.float32), np.zeros((9, 3), np.float32)))
    with pytest.raises(MdpError, match="bad_dialog.*at least 2 frames"):
        _arrays(T=1)
    with pytest.raises(MdpError, match="bad_dialog.*NaN"):
        _arrays(rewards=np.full((2, 10), np.nan, np.float32))


def test_builder_rejects_label_outside_action_space(tmp_path):
    a = synthetic_dialog("d_big", "s0", n_frames=20, n_features=N_FEATURES, n_actions=5)
    a.actions[0, 3] = 4
    with pytest.raises(MdpError, match="d_big.*outside the 3-action space"):
        _build([a], tmp_path)
    assert [p.name for p in tmp_path.iterdir() if not p.name.endswith(".lock")] == []


def test_yaml_keys_are_exactly_the_config_fields():
    import dataclasses
    from pathlib import Path

    import yaml

    import dyad

    path = Path(dyad.__file__).parent / "conf" / "mdp" / "default.yaml"
    data = yaml.safe_load(path.read_text())
    fields = {f.name: f.default for f in dataclasses.fields(MdpConfig)}
    assert set(data) == set(fields)
    assert data == fields
    MdpConfig(**data)


@pytest.mark.parametrize("bad, match", [
    ({"view": "team"}, "mdp.view"), ({"env_mode": "live"}, "mdp.env_mode"), ({"n_folds": 1}, "n_folds"),
    ({"own_action_max_run_s": 0}, "own_action_max_run_s"), ({"env_max_steps": 0}, "env_max_steps"),
])
def test_config_rejects_bad_values(bad, match):
    with pytest.raises(ValueError, match=match):
        MdpConfig(**bad)


def test_damaged_arrays_are_rebuilt_not_reused(arrays, tmp_path):
    ds = _build(arrays, tmp_path)
    target = ds.path / "next" / "observation.memmap"
    expected = ds.td["next", "observation"].clone()
    os.truncate(target, 1000)  # a half-copied or truncated file
    again = _build(arrays, tmp_path)
    assert not again.reused
    assert torch.equal(again.td["next", "observation"], expected)
    with pytest.raises(MdpError, match="damaged"):
        os.truncate(again.path / "action.memmap", 8)
        DyadDataset.load(again.path)


def test_in_place_edits_never_reach_the_cache(arrays, tmp_path):
    ds = _build(arrays, tmp_path)
    before = ds.td[schema.OBSERVATION][:10].clone()
    ds.td[schema.OBSERVATION][:10] += 100.0  # e.g. a careless in-place normalisation
    assert torch.equal(DyadDataset.load(ds.path).td[schema.OBSERVATION][:10], before)
    again = _build(arrays, tmp_path)
    assert again.reused and torch.equal(again.td[schema.OBSERVATION][:10], before)


def test_check_tuples(dataset):
    from dyad.mdp.tuples import check_tuples

    check_tuples(dataset.td, n_features=N_FEATURES, n_actions=len(ACTIONS))
    bad = dataset.td[:10].to_tensordict()
    bad.set(schema.ACTION, bad.get(schema.ACTION).float())
    with pytest.raises(MdpError, match="'action' has dtype torch.float32"):
        check_tuples(bad)
    bad = dataset.td[:10].to_tensordict()
    del bad["next", "truncated"]
    with pytest.raises(MdpError, match="missing \\('next', 'truncated'\\)"):
        check_tuples(bad)
    with pytest.raises(MdpError, match="actions outside \\[0, 1\\)"):
        check_tuples(dataset.td, n_actions=1)
    bad = dataset.td[:10].to_tensordict()
    bad.set(schema.DONE, torch.ones_like(bad.get(schema.DONE)))
    with pytest.raises(MdpError, match="done"):
        check_tuples(bad)


def test_changed_content_behind_the_same_dialog_ids_is_rebuilt(tmp_path):
    from dyad.mdp.synthetic import synthetic_corpus_arrays

    names = [f"f{i}" for i in range(4)]

    def build(arrays):
        return build_dataset_from_arrays(arrays, feature_names=names, action_names=("none", "laugh"),
                                         cache_dir=tmp_path, config={"test": 1})

    first = build(synthetic_corpus_arrays(5, 1, n_frames=50, n_features=4, seed=1))
    # same dialog ids, other sessions and frame counts
    other = synthetic_corpus_arrays(5, 1, n_frames=80, n_features=4, seed=2)
    for a in other:
        a.session = "x" + a.session
    second = build(other)
    assert not second.reused and len(second) == sum(a.n_transitions for a in other) != len(first)
    assert set(second.sessions) == {a.session for a in other}
    # same ids, sessions and shapes; only the content differs (one reward, one feature row)
    base = synthetic_corpus_arrays(5, 1, n_frames=50, n_features=4, seed=1)
    assert build(base).reused
    base[2].rewards[0, 17] += 0.5
    changed = build(base)
    assert not changed.reused and changed.path != first.path
    base2 = synthetic_corpus_arrays(5, 1, n_frames=50, n_features=4, seed=1)
    base2[0].features[1][3] += 1.0
    assert not build(base2).reused
    # other speakers or roles with the same content: a different dataset too
    base3 = synthetic_corpus_arrays(5, 1, n_frames=50, n_features=4, seed=1)
    base3[4].roles = ("M", "F")
    assert not build(base3).reused


def test_orphaned_build_directories_are_removed(arrays, tmp_path):
    import time

    # atomic_dir's leftovers (``.<hash>.*.tmp`` / ``.<hash>.*.old``) and the former names
    names_ = (".tmp-abc-1-x", ".stale-def-y", ".abc.k2j3.tmp", ".def.q9w8.old", ".tmp-new-2-z", ".new.z1.tmp", "keep")
    old_tmp, old_stale, old_atomic_tmp, old_atomic_old, fresh, fresh_atomic, other = (tmp_path / n for n in names_)
    for d in (old_tmp, old_stale, old_atomic_tmp, old_atomic_old, fresh, fresh_atomic, other):
        d.mkdir()
        (d / "observation.memmap").write_bytes(b"0" * 16)
    past = time.time() - 7 * 3600
    for d in (old_tmp, old_stale, old_atomic_tmp, old_atomic_old, other):
        os.utime(d / "observation.memmap", (past, past))
        os.utime(d, (past, past))
    _build(arrays[:2], tmp_path, mdp=MdpConfig(orphan_max_age_h=6.0))
    names = {p.name for p in tmp_path.iterdir()}
    for gone in (old_tmp, old_stale, old_atomic_tmp, old_atomic_old):
        assert gone.name not in names
    for kept in (fresh, fresh_atomic, other):  # live builds and foreign files stay
        assert kept.name in names
    # off: nothing is removed
    old_tmp.mkdir()
    os.utime(old_tmp, (past, past))
    _build(arrays[:3], tmp_path, mdp=MdpConfig(orphan_max_age_h=None))
    assert old_tmp.exists()
