"""collect_fold: a fold's tuples reach the learner through the collector into torchrl storages."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch

from dyad.mdp import schema
from dyad.mdp.collector import DatasetCollector
from dyad.mdp.config import MdpConfig
from dyad.mdp.dataset import build_dataset_from_arrays
from dyad.mdp.config import check_policy_view
from dyad.mdp.fold_data import collect_fold
from dyad.mdp.folds import fit_normalizer, loso_fold, normalize_td, view
from dyad.mdp.synthetic import synthetic_corpus_arrays
from dyad.mdp.tuples import MdpError

from .conftest import ACTIONS, FEATURE_NAMES, N_FEATURES, assert_identical


def _ptr(t: torch.Tensor) -> int:
    return t.untyped_storage().data_ptr()


@pytest.fixture(scope="module")
def own_dataset(tmp_path_factory):
    arrays = synthetic_corpus_arrays(5, 1, n_frames=120, n_features=N_FEATURES, n_actions=len(ACTIONS), seed=3)
    return build_dataset_from_arrays(arrays, feature_names=FEATURE_NAMES, action_names=ACTIONS,
                                     mdp=MdpConfig(own_action_state=True), cache_dir=tmp_path_factory.mktemp("own"),
                                     config={"test": "own"})


@pytest.mark.parametrize("k", range(5))
@pytest.mark.parametrize("normalize", [True, False])
def test_learner_rows_equal_loso_fold_rows_exactly(dataset, k, normalize):
    """Every schema key, dtype and value of what the learner gets equals the fold's rows
    (standardised with the same train-only fit), with batches that split episodes."""
    data = collect_fold(dataset, k, normalize=normalize, frames_per_batch=97)
    fold = loso_fold(dataset, k, normalize=normalize)
    want_train, want_test = fold.train.to_tensordict(), fold.test.to_tensordict()
    if normalize:
        want_train, want_test = normalize_td(fold.normalizer, want_train), normalize_td(fold.normalizer, want_test)
        assert data.normalizer.state_dict() == fold.normalizer.state_dict()
    assert_identical(data.train, want_train)
    assert_identical(data.test, want_test)
    assert torch.equal(data.row_index("train"), fold.train_index)
    assert torch.equal(data.row_index("test"), fold.test_index)


def test_own_action_columns_reach_the_learner(own_dataset):
    data = collect_fold(own_dataset, 3, frames_per_batch=50)
    fold = loso_fold(own_dataset, 3)
    assert_identical(data.train, normalize_td(fold.normalizer, fold.train.to_tensordict()))
    assert schema.OWN_ACTION_STATE in data.train.keys()


@pytest.mark.parametrize("k", range(5))
def test_no_test_session_row_reaches_the_learner(dataset, k):
    data = collect_fold(dataset, k)
    test_session = dataset.index_of("session", data.test_session)
    assert test_session not in data.train.get(schema.SESSION).unique().tolist()
    assert data.test.get(schema.SESSION).unique().tolist() == [test_session]
    assert set(data.row_index("train").tolist()).isdisjoint(data.row_index("test").tolist())
    for key in (schema.DIALOG, schema.EPISODE, schema.SPEAKER):
        assert set(data.train.get(key).unique().tolist()).isdisjoint(data.test.get(key).unique().tolist())
    assert len(data.train) + len(data.test) == len(dataset)


def test_the_learner_reads_the_torchrl_storage(dataset):
    from torchrl.data import TensorStorage

    data = collect_fold(dataset, 2)
    storage = data.storage("train")
    assert isinstance(storage, TensorStorage) and len(storage) == len(data.fold.train_index)
    # data.train is the storage's memory (no copy after collection) ...
    assert _ptr(data.train.get(schema.OBSERVATION)) == _ptr(storage._storage.get(schema.OBSERVATION))
    # ... and not the memmap's: standardising in the storage leaves the dataset raw
    assert _ptr(data.train.get(schema.OBSERVATION)) != _ptr(dataset.td.get(schema.OBSERVATION))
    raw = dataset.td.get(schema.OBSERVATION)[data.fold.train_index[:50]]
    assert torch.equal(raw, loso_fold(dataset, 2, normalize=False).train[:50].get(schema.OBSERVATION))


def test_replay_buffer_over_the_storage_is_one_epoch(dataset):
    data = collect_fold(dataset, 1)
    n = len(data.train)
    rb = data.replay_buffer(1000)
    keys = torch.cat([(lambda b: b.get(schema.EPISODE) * 10**6 + b.get(schema.FRAME))(rb.sample())
                      for _ in range(-(-n // 1000))])
    want = data.train.get(schema.EPISODE) * 10**6 + data.train.get(schema.FRAME)
    assert torch.equal(keys.sort().values, want.sort().values)


def test_dataset_collector_batches_are_memmap_views(dataset):
    rows = [slice(10, 400), slice(900, 1300)]
    col = DatasetCollector(dataset, rows, frames_per_batch=128)
    batches = list(col)
    assert [b.shape[0] for b in batches] == [128, 128, 128, 6, 128, 128, 128, 16]  # never across two parts
    base = _ptr(dataset.td.get(schema.OBSERVATION))
    assert all(_ptr(b.get(schema.OBSERVATION)) == base for b in batches)
    assert torch.equal(torch.cat([b.get(schema.FRAME) for b in batches]),
                       torch.cat([dataset.td[r].get(schema.FRAME) for r in rows]))
    # resume at a batch boundary (torchrl collector protocol)
    col.reset()
    it = iter(col)
    next(it), next(it)
    state = col.state_dict()
    rest = list(it)
    col2 = DatasetCollector(dataset, rows, frames_per_batch=128)
    col2.load_state_dict(state)
    assert [b.shape[0] for b in col2] == [b.shape[0] for b in rest]


def test_dataset_collector_extends_a_bare_storage(dataset):
    from torchrl.data import LazyTensorStorage

    storage = LazyTensorStorage(700)
    rows = [slice(0, 300), slice(600, 1000)]
    assert DatasetCollector(dataset, rows, frames_per_batch=128).extend(storage) == 700
    assert len(storage) == 700
    assert_identical(storage.get(slice(None)), torch.cat([dataset.td[r].to_tensordict() for r in rows]))


def test_dataset_collector_feeds_a_replay_buffer(dataset):
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(2000))
    col = DatasetCollector(dataset, [slice(0, 1500)], frames_per_batch=400, replay_buffer=rb)
    assert all(b is None for b in col)
    assert len(rb) == 1500
    stored = rb.storage.get(slice(None)).exclude("index")  # the buffer adds its own "index" key
    assert_identical(stored, dataset.td[:1500].to_tensordict())


def test_role_view_key_trains_one_group_only(dataset):
    female = dataset.index_of("role", "F")
    data = collect_fold(dataset, 2, view="role", view_key="F")
    fold = loso_fold(dataset, 2, normalize=False)
    assert data.train.get(schema.ROLE).unique().tolist() == [female]
    assert data.test.get(schema.ROLE).unique().tolist() == [female]
    raw_train = view(fold.train, "role", "F", tables=dataset.tables)
    # normalisation is fitted on the group's training rows only
    norm = fit_normalizer([raw_train.get(schema.OBSERVATION)])
    torch.testing.assert_close(torch.as_tensor(data.normalizer.mean), torch.as_tensor(norm.mean))
    assert data.normalizer.n_samples == len(raw_train)
    assert_identical(data.train, normalize_td(data.normalizer, raw_train))
    assert_identical(data.test, normalize_td(data.normalizer, view(fold.test, "role", "F", tables=dataset.tables)))
    # the same through MdpConfig (mdp.view / mdp.view_key)
    again = collect_fold(dataset, 2, mdp=MdpConfig(view="role", view_key="F"))
    assert_identical(again.train, data.train)


def test_view_config_errors(dataset):
    with pytest.raises(ValueError, match="view_key"):
        MdpConfig(view_key="F")
    with pytest.raises(KeyError, match="no role 'X'"):
        collect_fold(dataset, 0, view="role", view_key="X")
    # speakers are not shared across sessions: a one-speaker view has no held-out rows
    speaker = dataset.tables["speaker"][0]
    with pytest.raises(MdpError, match="no (test|training) rows of speaker"):
        for k in range(5):
            collect_fold(dataset, k, view="speaker", view_key=speaker)


def test_policy_groups_must_be_the_views_groups(dataset):
    asym_role = SimpleNamespace(kind="asymmetric", group_key="role")
    check_policy_view("role", None, asym_role)
    check_policy_view("pooled", None, SimpleNamespace(kind="symmetric", group_key="role"))
    check_policy_view("role", "F", SimpleNamespace(kind="symmetric", group_key="role"))  # one group
    with pytest.raises(ValueError, match="policy.group_key=speaker"):
        check_policy_view("speaker", None, asym_role)
    with pytest.raises(ValueError, match="policy.kind=asymmetric"):
        collect_fold(dataset, 0, view="role", policy=SimpleNamespace(kind="symmetric", group_key="role"))
    assert collect_fold(dataset, 0, view="role", policy=asym_role).group_key == schema.ROLE


def test_every_view_grouping_is_a_learner_group_key():
    from algorithms.config import GROUP_KEYS

    assert {c for c in schema.VIEW_GROUP_KEYS.values() if c is not None} <= set(GROUP_KEYS)


@pytest.mark.parametrize("kind", ["role", "speaker"])
def test_learner_groups_are_the_view_groups(dataset, kind):
    """An asymmetric learner routes every row of view ``name`` to the network of ``name``: the
    MDP's views and the algorithms' groups are one definition (``schema.VIEW_GROUP_KEYS``)."""
    from algorithms import AlgorithmConfig, PolicyConfig, train

    column = schema.VIEW_GROUP_KEYS[kind]
    data = collect_fold(dataset, 0, view=kind if kind == "role" else "pooled")
    policy = PolicyConfig(kind="asymmetric", group_key=column)
    res = train(data.train, AlgorithmConfig(name="t", epochs=1, batch_size=256, logger="none", progress=False),
                policy, n_actions=len(ACTIONS), eval_td=None, seed=0)
    qnet = res.qnet.net  # the GroupedQNetwork inside the QFunction
    assert res.qnet.group_key == column
    names = dataset.tables[kind]
    present = {names[i] for i in data.train.get(column).unique().tolist()}
    assert {names[i] for i in torch.nonzero(qnet.trained_groups).squeeze(1).tolist()} == present
    for name in sorted(present)[:3]:
        rows = view(data.train, kind, name, tables=dataset.tables)[:64]
        own = qnet.nets[names.index(name)](rows.get(schema.OBSERVATION))
        routed = qnet(rows.get(schema.OBSERVATION), rows.get(column))
        assert torch.equal(own, routed)
        other = qnet.nets[(names.index(name) + 1) % len(names)](rows.get(schema.OBSERVATION))
        assert not torch.equal(own, other)  # the check can fail: another group's network differs
