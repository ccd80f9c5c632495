"""Leave-one-session-out folds, zero-copy loading, train-only normalisation, views."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dyad.mdp import schema
from dyad.features import Standardizer
from dyad.mdp.folds import fold_sessions, normalize_td, loso_fold, view, views


def _storage_ptr(t):
    return t.untyped_storage().data_ptr()


@pytest.mark.parametrize("k", range(5))
def test_no_session_leaks(dataset, k):
    fold = loso_fold(dataset, k, n_folds=5)
    train_s = set(fold.train[schema.SESSION].unique().tolist())
    test_s = set(fold.test[schema.SESSION].unique().tolist())
    assert train_s.isdisjoint(test_s)
    assert len(test_s) == 1 and fold.test_session == dataset.sessions[k]
    # no dialog, episode or speaker of the test session appears in training either
    for key in (schema.DIALOG, schema.EPISODE, schema.SPEAKER):
        assert set(fold.train[key].unique().tolist()).isdisjoint(fold.test[key].unique().tolist())
    # train and test together are the whole dataset, each row exactly once
    rows = torch.cat([fold.train_index, fold.test_index])
    assert torch.equal(rows.sort().values, torch.arange(len(dataset)))
    assert len(fold.train) + len(fold.test) == len(dataset)


def test_leak_detector_can_fail(dataset):
    # the property above is not vacuous: a deliberately wrong split is caught
    fold = loso_fold(dataset, 2)
    bad_train = torch.cat([fold.train_index, fold.test_index[:5]])
    assert not set(dataset.td[bad_train][schema.SESSION].tolist()).isdisjoint(fold.test[schema.SESSION].tolist())


def test_loading_a_fold_is_zero_copy(dataset):
    base = _storage_ptr(dataset.td[schema.OBSERVATION])
    for k in range(5):
        fold = loso_fold(dataset, k, normalize=False)
        assert _storage_ptr(fold.test[schema.OBSERVATION]) == base
        assert _storage_ptr(fold.test[schema.NEXT_OBSERVATION]) == _storage_ptr(dataset.td[schema.NEXT_OBSERVATION])
        for part in fold.train_parts:
            assert _storage_ptr(part[schema.OBSERVATION]) == base
        assert fold.train_is_view == (k in (0, 4))
        if fold.train_is_view:
            assert _storage_ptr(fold.train[schema.OBSERVATION]) == base


def test_normalisation_fitted_on_train_only(dataset):
    fold = loso_fold(dataset, 1)
    norm = fold.normalizer
    assert isinstance(norm, Standardizer) and norm.n_samples == len(fold.train)
    train_obs = fold.train[schema.OBSERVATION].double()
    torch.testing.assert_close(torch.as_tensor(norm.mean), train_obs.mean(0), rtol=1e-6, atol=1e-8)
    torch.testing.assert_close(torch.as_tensor(norm.std), train_obs.std(0, unbiased=False), rtol=1e-6, atol=1e-8)
    # fitted on train rows only: differs from a fit on everything, equals a fit on train alone
    everything = Standardizer().fit(dataset.td[schema.OBSERVATION])
    assert not np.allclose(norm.mean, everything.mean, atol=1e-7)
    normed = normalize_td(norm, fold.train)
    torch.testing.assert_close(normed[schema.OBSERVATION].mean(0), torch.zeros(train_obs.shape[1]), atol=1e-4, rtol=0)
    # the memmap itself is untouched
    assert not torch.equal(normed[schema.OBSERVATION], fold.train[schema.OBSERVATION])


def test_replay_buffer_epoch_covers_train_rows_once(dataset):
    fold = loso_fold(dataset, 2)
    rb = fold.replay_buffer(batch_size=256, normalize=True)
    n = len(fold.train_index)
    idx = []
    test_sessions = set(fold.test[schema.SESSION].unique().tolist())
    for _ in range(-(-n // 256)):
        batch = rb.sample()
        idx.append(batch["index"])
        assert set(batch[schema.SESSION].tolist()).isdisjoint(test_sessions)
        # samples are standardised with the train statistics; the memmap stays raw
        raw = dataset.td[batch["index"]]
        torch.testing.assert_close(batch[schema.OBSERVATION], fold.normalizer.transform(raw[schema.OBSERVATION]))
        torch.testing.assert_close(batch[schema.NEXT_OBSERVATION], fold.normalizer.transform(raw[schema.NEXT_OBSERVATION]))
        assert torch.equal(batch[schema.ACTION], raw[schema.ACTION])
    # one pass is an exact epoch: every training row once
    assert torch.equal(torch.cat(idx).sort().values, fold.train_index.sort().values)


def test_fold_sessions_grouping_and_errors():
    assert fold_sessions([f"s{i}" for i in range(5)], 5) == [(f"s{i}",) for i in range(5)]
    groups = fold_sessions([f"s{i:02d}" for i in range(12)], 5)
    assert [len(g) for g in groups] == [3, 3, 2, 2, 2]
    assert sorted(s for g in groups for s in g) == [f"s{i:02d}" for i in range(12)]
    with pytest.raises(ValueError, match="at least 5 sessions"):
        fold_sessions(["a", "b"], 5)


def test_bad_fold_index(dataset):
    with pytest.raises(ValueError, match="fold must be in"):
        loso_fold(dataset, 5)


def test_views(dataset):
    td = dataset.td
    assert view(td, "pooled") is td
    female = view(td, "role", "F", tables=dataset.tables)
    assert len(female) > 0 and (female[schema.ROLE] == dataset.index_of("role", "F")).all()
    male = view(td, "role", dataset.index_of("role", "M"))
    assert len(female) + len(male) == len(td)
    by_role = views(td, "role", tables=dataset.tables)
    assert set(by_role) == {"F", "M"}
    by_speaker = views(td, "speaker", tables=dataset.tables)
    assert sum(len(v) for v in by_speaker.values()) == len(td)
    for name, v in by_speaker.items():
        assert (v[schema.SPEAKER] == dataset.index_of("speaker", name)).all()
    with pytest.raises(KeyError, match="no role 'X'"):
        view(td, "role", "X", tables=dataset.tables)
    with pytest.raises(ValueError, match="view kind"):
        view(td, "bogus")
    with pytest.raises(ValueError, match="needs key"):
        view(td, "speaker")


def test_fold_normaliser_from_cached_session_stats(dataset, monkeypatch):
    import dyad.mdp.folds as folds

    fold = loso_fold(dataset, 3)
    assert (dataset.path / folds.SESSION_STATS_FILE).exists()
    direct = folds.fit_normalizer([p[schema.OBSERVATION] for p in fold.train_parts])
    np.testing.assert_allclose(fold.normalizer.mean, direct.mean, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fold.normalizer.std, direct.std, rtol=1e-9, atol=1e-12)
    assert fold.normalizer.n_samples == len(fold.train_index)

    # later folds reuse the cached statistics: no further pass over the rows
    def no_pass(*a, **k):
        raise AssertionError("recomputed")

    monkeypatch.setattr(folds, "fit_normalizer", no_pass)
    again = loso_fold(dataset, 0)
    assert again.normalizer.n_samples == len(again.train_index)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_middle_fold_training_rows_zero_copy(dataset, k):
    """A middle fold's training rows (two slices) can be read without concatenating them."""
    fold = loso_fold(dataset, k, normalize=False)
    assert not fold.train_is_view
    rows = fold.train_rows
    assert len(rows) == len(fold.train_index) and rows.batch_size == (len(fold.train_index),)
    base = _storage_ptr(dataset.td[schema.OBSERVATION])
    # a slice inside one block is a view of the memmap, across the gap only its rows are gathered
    first = len(fold.train_parts[0])
    assert _storage_ptr(rows[10:20][schema.OBSERVATION]) == base
    assert _storage_ptr(rows[first + 5 : first + 9][schema.OBSERVATION]) == base
    idx = torch.tensor([first + 3, 0, first - 1, len(rows) - 1, first, 7])
    got = rows[idx]
    want = dataset.td[fold.train_index[idx]]
    for key in (schema.OBSERVATION, schema.ACTION, schema.REWARD, schema.SESSION, schema.FRAME):
        assert torch.equal(got[key], want[key]), key
    span = rows[first - 2 : first + 2]
    assert torch.equal(span[schema.FRAME], dataset.td[fold.train_index[first - 2 : first + 2]][schema.FRAME])
    assert torch.equal(rows[-1][schema.FRAME], want[schema.FRAME][3])
    mask = torch.zeros(len(rows), dtype=torch.bool)
    mask[[2, first + 1]] = True
    assert torch.equal(rows[mask][schema.EPISODE], dataset.td[fold.train_index[mask]][schema.EPISODE])
    with pytest.raises(IndexError):
        rows[torch.tensor([len(rows)])]
    # sampling through the fold's replay buffer reads the memmap too; none of this made fold.train
    fold.replay_buffer(64).sample()
    assert fold._train is None
    # and fold.train still works (the documented copy), equal to the lazy rows
    assert torch.equal(fold.train[schema.OBSERVATION], rows.to_tensordict()[schema.OBSERVATION])
