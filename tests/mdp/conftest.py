"""Fixtures for the MDP tests: small synthetic dyads and a dataset built from them."""

from __future__ import annotations

import pytest
import torch

from dyad.mdp.config import MdpConfig
from dyad.mdp.dataset import build_dataset_from_arrays
from dyad.mdp.synthetic import synthetic_corpus_arrays

N_FEATURES = 7
ACTIONS = ("none", "laugh", "smile")
FEATURE_NAMES = tuple(f"f{i}" for i in range(N_FEATURES))


@pytest.fixture(scope="module")
def arrays():
    return synthetic_corpus_arrays(5, 2, n_frames=300, n_features=N_FEATURES, n_actions=len(ACTIONS), seed=1)


@pytest.fixture(scope="module")
def dataset(arrays, tmp_path_factory):
    return build_dataset_from_arrays(
        arrays, feature_names=FEATURE_NAMES, action_names=ACTIONS, mdp=MdpConfig(),
        cache_dir=tmp_path_factory.mktemp("mdp"), config={"test": 1},
    )


@pytest.fixture(scope="session", autouse=True)
def _builtin_cache(tmp_path_factory):
    """Keep the built-in dialog's cache out of the user's home during tests."""
    import os

    old = os.environ.get("DYAD_CACHE")
    os.environ["DYAD_CACHE"] = str(tmp_path_factory.mktemp("dyad-cache"))
    yield
    if old is None:
        os.environ.pop("DYAD_CACHE", None)
    else:
        os.environ["DYAD_CACHE"] = old


def assert_identical(got, want) -> None:
    """Same keys, batch size, dtypes, shapes and values (bit for bit) in two tensordicts."""
    assert set(got.keys(True, True)) == set(want.keys(True, True))
    assert got.batch_size == want.batch_size
    for key in want.keys(True, True):
        x, y = got.get(key), want.get(key)
        assert x.dtype == y.dtype and x.shape == y.shape, key
        assert torch.equal(x, y), key
