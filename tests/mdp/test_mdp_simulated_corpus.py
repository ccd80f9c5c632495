"""The MDP on a simulated corpus written by dyad.simulate and read back by the "simulated" reader."""

from __future__ import annotations

import numpy as np
import pytest

from dyad.mdp import schema
from dyad.mdp.env import DyadParallelEnv
from dyad.mdp.folds import loso_fold
from dyad.mdp.simulated import simulated_backend_factory
from dyad.mdp.wiring import build_dataset

# Writes and reads a 5-session simulated corpus and extracts its features (~10 s).
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def sim_corpus(tmp_path_factory):
    from dyad.corpus.registry import read_corpus
    from dyad.simulate import SimConfig, simulate_corpus

    root = tmp_path_factory.mktemp("simcorpus") / "corpus"
    simulate_corpus(SimConfig(seed=3, sessions=5, dialogs_per_session=1, minutes=0.25), root, progress=False)
    return read_corpus("simulated", root=root)


@pytest.fixture(scope="module")
def sim_dataset(sim_corpus, tmp_path_factory):
    return build_dataset(sim_corpus, action_space="laugh", cache_dir=tmp_path_factory.mktemp("simds"))


def test_dataset_of_simulated_corpus(sim_corpus, sim_dataset):
    ds = sim_dataset
    assert ds.meta["counts"]["sessions"] == 5 and ds.meta["counts"]["dialogs"] == 5
    assert len(ds) == sum(2 * (int(d.duration / 0.025 + 1e-9) - 1) for d in sim_corpus.dialogs)
    assert ds.meta["provenance"]["corpus"] == sim_corpus.name
    for k in range(5):
        fold = loso_fold(ds, k)
        assert set(fold.train[schema.SESSION].unique().tolist()).isdisjoint(fold.test[schema.SESSION].unique().tolist())


def test_simulated_env_on_corpus_dialog_starts_like_the_recording(sim_corpus, sim_dataset):
    """Following the behaviour policy, the interactive partner reproduces the stored tuples' start."""
    ds = sim_dataset
    factory = simulated_backend_factory(sim_corpus.dialogs, action_space="laugh")
    k = 2
    backend = factory(k, np.random.default_rng(0))
    first = backend.reset(0)
    d = sim_corpus.dialogs[k]
    stored = ds.dialog_arrays(d.id)
    np.testing.assert_allclose(first, np.stack([stored.features[0][0], stored.features[1][0]]), rtol=1e-4, atol=1e-4)
    np.testing.assert_array_equal(backend.recorded_actions[:, :-1], stored.actions[:, :-1])
    env = DyadParallelEnv(mode="simulated", simulator=factory, n_dialogs=len(sim_corpus.dialogs),
                          action_names=ds.action_names, feature_names=ds.feature_names, max_cycles=40)
    obs, infos = env.reset(seed=0, options={"dialog": k})
    np.testing.assert_allclose(obs["speaker_0"], stored.features[1][0], rtol=1e-4, atol=1e-4)


def test_replay_env_from_simulated_dataset(sim_dataset):
    from pettingzoo.test import parallel_api_test

    env = DyadParallelEnv.from_dataset(sim_dataset, sessions=[sim_dataset.sessions[0]])
    parallel_api_test(env, num_cycles=2000)
