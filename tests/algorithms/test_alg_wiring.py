"""train() wires every config flag into the part it controls (each test fails if the flag is
dropped on the way): batch-DQN's policy filter, double DQN, the discount of DQN and CQL."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from algorithms import algorithm_preset, build_loss_module, build_qnetwork, train
from algorithms.losses import PolicyFilteredReplay
from algorithms.transitions import compact_transitions

from .alg_tabular import chain_mdp, sample_tuples

BASE = dict(gamma=0.8, hidden=[16], progress=False, batch_size=64, lr=1e-2, logger="none",
            target_update_interval=7, replay_capacity=150, epochs=4, checkpoint_every_steps=5)


@pytest.fixture(scope="module")
def data():
    P, R = chain_mdp(5)
    return sample_tuples(P, R, np.tile([0.6, 0.4], (5, 1)), 400, seed=3, episode_len=40)


# ---- 1. batch-DQN's policy filter inside train() ----------------------------------------------

def test_train_admits_exactly_the_greedy_agreeing_tuples_at_epsilon_zero(data):
    """At epsilon 0 a tuple enters the buffer iff its logged action is the greedy one, so the
    admitted fraction equals the greedy agreement at every step (an always-admit filter gives 1)."""
    res = train(data, algorithm_preset("batch_dqn", **BASE, eps_start=0.0, eps_end=0.0),
                n_actions=2, seed=0)
    agreement = np.array(res.column("agreement"))
    greedy = np.array(res.column("greedy_agreement"))
    assert (greedy < 0.999).any(), "the test needs steps where greedy and logged actions differ"
    np.testing.assert_allclose(agreement, greedy, atol=1e-9)


def test_train_admits_everything_at_epsilon_one(data):
    res = train(data, algorithm_preset("batch_dqn", **BASE, eps_start=1.0, eps_end=1.0),
                n_actions=2, seed=0)
    assert res.column("agreement") == [1.0] * len(res.history)


def test_offer_indices_equals_offer_of_the_gathered_rows():
    g = torch.Generator().manual_seed(0)
    n = 300
    td = compact_transitions(TensorDict({
        "observation": torch.randn(n, 4, generator=g), "action": torch.randint(0, 3, (n,), generator=g),
        ("next", "observation"): torch.randn(n, 4, generator=g),
        ("next", "reward"): torch.randn(n, 1, generator=g),
        ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool)}, [n]))
    idx = torch.randint(n, (200,), generator=g)
    greedy = torch.randint(0, 3, (200,), generator=g)
    a = PolicyFilteredReplay(1000, generator=torch.Generator().manual_seed(5))
    b = PolicyFilteredReplay(1000, generator=torch.Generator().manual_seed(5))
    for eps in (0.0, 0.3):
        sa = a.offer(td[idx], greedy, eps)
        sb = b.offer_indices(td, idx, greedy, eps)
        assert sa == sb
    assert 0 < len(a) < 400 and len(a) == len(b)
    ra, rb = a.sample(64), b.sample(64)
    for key in ("observation", "action", ("next", "reward")):
        assert torch.equal(ra[key], rb[key])


# ---- 2. double DQN ----------------------------------------------------------------------------

def _loss(name, **kw):
    cfg = algorithm_preset(name, **{**BASE, **kw})
    torch.manual_seed(0)
    qnet = build_qnetwork(cfg, 2, 2, 1)
    return build_loss_module(cfg, qnet, None)


@pytest.mark.parametrize("flag", [False, True])
def test_double_dqn_flag_reaches_the_loss(flag):
    assert _loss("dqn", double_dqn=flag).double_dqn is flag
    assert _loss("batch_dqn", double_dqn=flag).double_dqn is flag


def _set_linear(params, weight):
    """The MLP [2 -> 2] with hidden=[] set to a given linear map (no bias)."""
    leaves = [v for _, v in params.items(True, True)]
    w, b = leaves
    w.data.copy_(torch.tensor(weight))
    b.data.zero_()


def _one_tuple(gamma):
    # s' = (1, 0): online Q(s') = (1, 2) -> argmax 1; target Q(s') = (5, 3) -> max 5, double 3
    td = compact_transitions(TensorDict({
        "observation": torch.tensor([[0.0, 1.0]]), "action": torch.tensor([0]),
        ("next", "observation"): torch.tensor([[1.0, 0.0]]),
        ("next", "reward"): torch.tensor([[0.5]]),
        ("next", "terminated"): torch.zeros(1, 1, dtype=torch.bool)}, [1]))
    return td


@pytest.mark.parametrize("double, next_value", [(True, 3.0), (False, 5.0)])
def test_double_dqn_target_is_target_net_at_online_argmax(double, next_value):
    loss = _loss("dqn", hidden=[], double_dqn=double, loss_function="l2")
    _set_linear(loss.value_network_params, [[1.0, 0.0], [2.0, 0.0]])       # online
    _set_linear(loss.target_value_network_params, [[5.0, 0.0], [3.0, 0.0]])  # target
    td = _one_tuple(0.8)
    loss(td)
    pred = 0.0                                  # online Q(s=(0,1), a=0) = 0
    target = 0.5 + 0.8 * next_value
    assert td["td_error"].item() == pytest.approx((pred - target) ** 2)


# ---- 3. the discount reaches DQN's and CQL's value estimators --------------------------------

@pytest.mark.parametrize("name", ["dqn", "batch_dqn", "cql"])
@pytest.mark.parametrize("gamma", [0.5, 0.8])
def test_gamma_reaches_the_td_target(name, gamma):
    loss = _loss(name, hidden=[], gamma=gamma)
    assert loss.value_estimator.gamma == pytest.approx(gamma)
    _set_linear(loss.target_value_network_params, [[5.0, 0.0], [3.0, 0.0]])
    td = _one_tuple(gamma)
    value = loss.value_estimator.value_estimate(td.clone(), target_params=loss.target_value_network_params)
    assert value.item() == pytest.approx(0.5 + gamma * 5.0)


# ---- 4. the fast call path computes torchrl's own DQN updates --------------------------------

@pytest.mark.parametrize("double", [False, True])
def test_train_dqn_equals_a_loop_over_torchrl_dqn_loss(data, double):
    """train()'s offline DQN (preallocated minibatches, DirectDQNLoss, PeriodicHardUpdate) ends
    with exactly the weights of a plain loop over torchrl's own DQNLoss and HardUpdate on
    freshly indexed minibatches, drawn from the same seeded generator."""
    from torchrl.objectives import DQNLoss, HardUpdate, ValueEstimators
    from algorithms.networks import make_qvalue_actor
    cfg = algorithm_preset("dqn", **{**BASE, "double_dqn": double})
    res = train(data, cfg, n_actions=2, seed=3)
    batches = compact_transitions(data)
    n = batches.batch_size[0]
    torch.manual_seed(3)
    qnet = build_qnetwork(cfg, 5, 2, 1)
    loss = DQNLoss(make_qvalue_actor(qnet.nets[0], None), loss_function="smooth_l1", delay_value=True,
                   double_dqn=double, action_space="categorical")
    loss.make_value_estimator(ValueEstimators.TD0, gamma=cfg.gamma)
    updater = HardUpdate(loss, value_network_update_interval=cfg.target_update_interval)
    opt = torch.optim.Adam(loss.parameters(), lr=cfg.lr)
    rng = torch.Generator().manual_seed(3)
    for _ in range(res.steps):
        batch = batches[torch.randint(n, (cfg.batch_size,), generator=rng)]
        value = loss(batch)["loss"]
        opt.zero_grad(set_to_none=True)
        value.backward()
        opt.step()
        updater.step()
    assert res.steps > 2 * cfg.target_update_interval
    for ours, theirs in zip(res.qnet.net.parameters(), qnet.parameters()):
        assert torch.equal(ours, theirs)
