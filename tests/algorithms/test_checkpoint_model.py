"""Model files: the training fold's standardisation, feature config and action names travel with
the weights, and inference on raw observations applies the saved standardisation."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from algorithms import PolicyConfig, algorithm_preset, build_qnetwork, train
from algorithms.checkpoint import QFUNCTION_FORMAT, TrainedQFunction, load_qfunction, save_qfunction
from algorithms.networks import QFunction
from algorithms.train import TrainResult
from dyad.features import FeatureConfig, Standardizer, config_hash, feature_names
from dyad.mdp import schema
from dyad.mdp.config import MdpConfig

from .alg_tabular import chain_mdp, sample_tuples

BASE = dict(gamma=0.8, hidden=[16], progress=False, batch_size=64, lr=1e-2, logger="none", epochs=1)


def _raw(td: TensorDict, seed: int = 0) -> TensorDict:
    """``td`` with observations made 'raw': far from zero mean / unit variance per column, as
    speech features are (dB, semitones)."""
    g = torch.Generator().manual_seed(seed)
    F = td.get(schema.OBSERVATION).shape[-1]
    scale = torch.rand(F, generator=g) * 30 + 5
    loc = torch.randn(F, generator=g) * 40 - 60
    out = td.clone()
    noise = torch.randn(td.batch_size[0], F, generator=g) * 0.1
    out.set(schema.OBSERVATION, td.get(schema.OBSERVATION) * scale + loc + noise)
    out.set(schema.NEXT_OBSERVATION, td.get(schema.NEXT_OBSERVATION) * scale + loc + noise)
    return out


def _standardised(norm: Standardizer, td: TensorDict) -> TensorDict:
    out = td.clone()
    for key in (schema.OBSERVATION, schema.NEXT_OBSERVATION):
        out.set(key, norm.transform(td.get(key)))
    return out


@pytest.fixture(scope="module")
def fold():
    P, R = chain_mdp(5)
    raw_train = _raw(sample_tuples(P, R, np.tile([0.6, 0.4], (5, 1)), 300, seed=3, episode_len=30), seed=0)
    raw_test = _raw(sample_tuples(P, R, np.tile([0.6, 0.4], (5, 1)), 90, seed=4, episode_len=30), seed=1)
    norm = Standardizer().fit(raw_train.get(schema.OBSERVATION))   # the training fold only
    return raw_train, raw_test, norm


def _fake_result(in_features: int, n_actions: int = 2, *, name: str = "batch_dqn", group_key: str | None = None,
                 n_groups: int = 1, seed: int = 0, **kw) -> TrainResult:
    """A TrainResult around a freshly initialised network (what is saved does not depend on training)."""
    cfg = algorithm_preset(name, **{**BASE, "hidden": [24, 12], **kw})
    torch.manual_seed(seed)
    net = build_qnetwork(cfg, in_features, n_actions, n_groups)
    net.trained_groups.fill_(True)
    policy = PolicyConfig() if group_key is None else PolicyConfig(kind="asymmetric", group_key=group_key)
    return TrainResult(qnet=QFunction(net, group_key, n_actions), history=[], config=cfg,
                       policy=dataclasses.replace(policy, n_groups=n_groups), steps=0, steps_per_epoch=1)


@pytest.mark.parametrize("policy", [PolicyConfig(), PolicyConfig(kind="asymmetric", group_key="role")])
def test_loaded_model_on_raw_features_equals_trained_net_on_standardised(fold, tmp_path, policy):
    raw_train, raw_test, norm = fold
    res = train(_standardised(norm, raw_train), algorithm_preset("dqn", **BASE), policy, n_actions=2)
    path = save_qfunction(tmp_path / "model.pt", res, normalizer=norm, action_names=["none", "laugh"])
    qf = load_qfunction(path)
    assert isinstance(qf, TrainedQFunction) and qf.normalized and qf.action_names == ["none", "laugh"]
    expected = res.qnet.q_values(_standardised(norm, raw_test))
    got = qf.q_values(raw_test)
    assert torch.equal(got, expected)                         # exactly, not approximately
    assert torch.equal(qf.q_values(raw_test, next_state=True),
                       res.qnet.q_values(_standardised(norm, raw_test), next_state=True))
    q, q_next = qf.q_and_next(raw_test)
    assert torch.equal(q, expected)
    group = None if policy.kind == "symmetric" else raw_test.get("role")
    assert torch.equal(qf.greedy_actions(raw_test.get(schema.OBSERVATION), group), expected.argmax(-1))
    assert torch.equal(raw_test.get(schema.OBSERVATION), fold[1].get(schema.OBSERVATION))  # input untouched


def test_skipping_the_normalisation_would_be_caught(fold, tmp_path):
    """The raw/standardised gap is large, so a missing standardisation cannot pass the test above."""
    raw_train, raw_test, norm = fold
    res = train(_standardised(norm, raw_train), algorithm_preset("dqn", **BASE), n_actions=2)
    qf = load_qfunction(save_qfunction(tmp_path / "model.pt", res, normalizer=norm))
    with_norm = qf.q_values(raw_test)
    without = qf.qfunction.q_values(raw_test)                 # the plain net on raw inputs
    assert (with_norm - without).abs().max() > 1.0
    assert not torch.equal(res.qnet.q_values(raw_test), with_norm)


def test_model_file_records_features_actions_and_own_action_state(tmp_path):
    fcfg = FeatureConfig(f0_min_hz=80)
    names = feature_names(fcfg)
    res = _fake_result(len(names) + 3)
    norm = Standardizer().fit(np.random.default_rng(0).normal(size=(50, len(names) + 3)))
    mdp = MdpConfig(own_action_state=True, own_action_max_run_s=4.0)
    path = save_qfunction(tmp_path / "m.pt", res, normalizer=norm, feature_config=fcfg,
                          action_names=("none", "laugh"), mdp_config=mdp,
                          feature_names=names + ["own_prev_none", "own_prev_laugh", "own_run"])
    state = torch.load(path, weights_only=True)              # plain data: loads without pickle code
    assert state["format"] == QFUNCTION_FORMAT
    qf = load_qfunction(path)
    assert qf.feature_config == fcfg and qf.feature_config_hash == config_hash(fcfg)
    assert qf.feature_names == names and qf.observation_names[-3:] == ["own_prev_none", "own_prev_laugh", "own_run"]
    assert qf.own_action_state and qf.own_action_max_run_s == 4.0
    assert qf.normalizer.state_dict() == norm.state_dict()
    assert "standardises raw inputs" in repr(qf)


def test_save_refuses_pieces_that_do_not_describe_the_network(tmp_path):
    res = _fake_result(212)
    with pytest.raises(ValueError, match="gives 209 observation columns, the network takes 212.*mdp_config"):
        save_qfunction(tmp_path / "m.pt", res, feature_config=FeatureConfig(), action_names=["none", "laugh"])
    with pytest.raises(ValueError, match="3 action names"):
        save_qfunction(tmp_path / "m.pt", res, action_names=["a", "b", "c"])
    with pytest.raises(ValueError, match="normalizer has 5 dims"):
        save_qfunction(tmp_path / "m.pt", res, normalizer=Standardizer().fit(np.ones((3, 5))))
    bad = feature_names() + ["x", "y", "z"]
    with pytest.raises(ValueError, match="column 209 is 'x', expected 'own_prev_none'"):
        save_qfunction(tmp_path / "m.pt", res, feature_config=FeatureConfig(), action_names=["none", "laugh"],
                       mdp_config=MdpConfig(own_action_state=True), feature_names=bad)
    assert not (tmp_path / "m.pt").exists()


def test_model_saved_without_normalizer_says_so_and_applies_none(fold, tmp_path):
    _, raw_test, _ = fold
    res = _fake_result(5)
    path = save_qfunction(tmp_path / "m.pt", res)
    with pytest.warns(UserWarning, match="saved without a normalizer"):
        qf = load_qfunction(path)
    assert not qf.normalized and "NO normaliser" in repr(qf)
    assert torch.equal(qf.q_values(raw_test), res.qnet.q_values(raw_test))
    with pytest.raises(ValueError, match="trained on raw observations"):
        load_qfunction(path, normalizer=Standardizer().fit(np.ones((3, 5))))


def test_first_format_file_loads_with_a_warning_and_takes_the_fold_normalizer(fold, tmp_path):
    """Files written before normalisers were bundled (weights only) keep loading."""
    from dyad.atomic import write_json_atomic

    _, raw_test, norm = fold
    res = _fake_result(5)
    qnet = res.qnet
    old = {"config": res.config.to_dict(), "policy": res.policy.to_dict(), "in_features": 5,
           "n_actions": 2, "group_key": None, "state_dict": qnet.net.state_dict()}
    torch.save(old, tmp_path / "old.pt")
    with pytest.warns(UserWarning, match="first-format model file.*normalizer.json"):
        plain = load_qfunction(tmp_path / "old.pt")
    assert not plain.normalized and torch.equal(plain.q_values(raw_test), qnet.q_values(raw_test))
    write_json_atomic(tmp_path / "normalizer.json", norm.state_dict())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        qf = load_qfunction(tmp_path / "old.pt", normalizer=tmp_path / "normalizer.json")
    assert torch.equal(qf.q_values(raw_test), qnet.q_values(_standardised(norm, raw_test)))


def test_a_different_normalizer_than_the_saved_one_is_refused(fold, tmp_path):
    raw_train, _, norm = fold
    path = save_qfunction(tmp_path / "m.pt", _fake_result(5), normalizer=norm)
    assert load_qfunction(path, normalizer=norm.state_dict()).normalized       # the same one is fine
    other = Standardizer().fit(raw_train.get(schema.OBSERVATION)[:10])
    with pytest.raises(ValueError, match="differs from the one saved"):
        load_qfunction(path, normalizer=other)


def test_unreadable_model_file_names_the_file(tmp_path):
    (tmp_path / "m.pt").write_bytes(b"not a torch file")
    with pytest.raises(RuntimeError, match="m.pt: unreadable"):
        load_qfunction(tmp_path / "m.pt")


def test_recurrent_model_on_raw_sequences(fold, tmp_path):
    """q_and_next of a DRQN model standardises both observation keys before running episodes."""
    _, raw_test, norm = fold
    res = _fake_result(5, name="drqn", batch_size=48, seq_len=6, burn_in=2, rnn_hidden=8)
    qf = load_qfunction(save_qfunction(tmp_path / "m.pt", res, normalizer=norm))
    q, q_next = qf.q_and_next(raw_test)
    e, e_next = res.qnet.q_and_next(_standardised(norm, raw_test))
    assert torch.equal(q, e) and torch.equal(q_next, e_next)
    with pytest.raises(ValueError, match="recurrent"):
        qf.q_from_observations(raw_test.get(schema.OBSERVATION))
