"""The algorithms on a real (memmapped) dyad dataset and its LOSO folds, from the MDP stage."""

from __future__ import annotations

import numpy as np
import pytest

from algorithms import PolicyConfig, algorithm_preset, train
from dyad.mdp.config import MdpConfig
from dyad.mdp.dataset import build_dataset_from_arrays
from dyad.mdp.folds import loso_fold
from dyad.mdp.synthetic import synthetic_corpus_arrays

N_FEATURES = 7
ACTIONS = ("none", "laugh")


@pytest.fixture(scope="module")
def fold(tmp_path_factory):
    arrays = synthetic_corpus_arrays(5, 1, n_frames=120, n_features=N_FEATURES, n_actions=2, seed=1)
    ds = build_dataset_from_arrays(arrays, feature_names=tuple(f"f{i}" for i in range(N_FEATURES)),
                                   action_names=ACTIONS, mdp=MdpConfig(),
                                   cache_dir=tmp_path_factory.mktemp("mdp"), config={"test": 1})
    return loso_fold(ds, 0, n_folds=5)


COMMON = dict(epochs=2, hidden=[8], batch_size=64, progress=False, logger="none", rnn_hidden=8,
              seq_len=8, burn_in=2, replay_capacity=200)


@pytest.mark.parametrize("name, policy", [
    ("batch_dqn", PolicyConfig()),
    pytest.param("nfq", PolicyConfig(kind="asymmetric", group_key="role"), marks=pytest.mark.slow),
    ("drqn", PolicyConfig()),
    pytest.param("cql", PolicyConfig(), marks=pytest.mark.slow),
    pytest.param("bc", PolicyConfig(), marks=pytest.mark.slow)])
def test_trains_on_a_loso_fold(fold, name, policy):
    before = fold.train.clone()
    res = train(fold.train, algorithm_preset(name, **COMMON), policy, n_actions=len(ACTIONS),
                eval_td=fold.test)
    assert np.isfinite(res.column("test_bellman_residual")).all()
    assert res.qnet.q_values(fold.test).shape == (len(fold.test), len(ACTIONS))
    assert (fold.train == before).all()


def test_per_speaker_policy_rejects_the_held_out_session(fold):
    with pytest.raises(ValueError, match="eval_td: 'speaker' ids"):
        train(fold.train, algorithm_preset("dqn", **COMMON), PolicyConfig(kind="asymmetric", group_key="speaker"),
              n_actions=len(ACTIONS), eval_td=fold.test)
