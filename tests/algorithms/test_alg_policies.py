"""Symmetric vs asymmetric per-agent policies: parameter sharing, and a two-role toy."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from .alg_tabular import all_states, sample_tuples

from algorithms import PolicyConfig, algorithm_preset, train
from algorithms.networks import GroupedQNetwork, QFunction, make_mlp, make_qvalue_actor
from algorithms.losses import make_dqn_loss

S = 3


def _two_role_data(n_per_role=600):
    """Same states, same dynamics, opposite rewards: role 0 is paid for action 1, role 1 for
    action 0. No observation tells the roles apart; only the role id does."""
    P = np.full((S, 2, S), 1.0 / S)
    tds = []
    for role in (0, 1):
        R = np.zeros((S, 2))
        R[:, 1 - role] = 1.0
        td = sample_tuples(P, R, np.full((S, 2), 0.5), n_per_role, seed=role)
        td["role"] = torch.full((n_per_role,), role, dtype=torch.int64)
        td["speaker"] = torch.full((n_per_role,), 10 + role, dtype=torch.int64)
        td["episode"] = td["episode"] + 1000 * role
        tds.append(td)
    return torch.cat(tds)


CFG = dict(gamma=0.5, hidden=[16], progress=False, batch_size=128, lr=1e-2, epochs=30,
           target_update_interval=10, logger="none")


@pytest.fixture(scope="module")
def two_role():
    return _two_role_data()


def _greedy(qf, role):
    return qf.q_values(all_states(S, role=role)).argmax(-1).tolist()


def test_asymmetric_learns_both_roles(two_role):
    res = train(two_role, algorithm_preset("dqn", **CFG), PolicyConfig(kind="asymmetric", group_key="role"),
                n_actions=2)
    assert _greedy(res.qnet, 0) == [1] * S
    assert _greedy(res.qnet, 1) == [0] * S


def test_symmetric_cannot_tell_the_roles_apart(two_role):
    res = train(two_role, algorithm_preset("dqn", **CFG), PolicyConfig(kind="symmetric"), n_actions=2)
    g0, g1 = _greedy(res.qnet, 0), _greedy(res.qnet, 1)
    assert g0 == g1                                  # one network, role is not an input
    correct = sum(a == 1 for a in g0) + sum(a == 0 for a in g1)
    assert correct == S                              # so exactly half the (state, role) pairs are wrong


def test_symmetric_shares_one_network():
    torch.manual_seed(0)
    net = GroupedQNetwork(lambda: make_mlp(4, 2, [8]), 1)
    assert len(net.nets) == 1
    x = torch.randn(10, 4)
    torch.testing.assert_close(net(x, torch.zeros(10, dtype=torch.long)), net(x, torch.ones(10, dtype=torch.long)))


def test_asymmetric_has_separate_parameters_and_routes_gradients():
    torch.manual_seed(0)
    net = GroupedQNetwork(lambda: make_mlp(4, 2, [8]), 2)
    p0, p1 = list(net.nets[0].parameters()), list(net.nets[1].parameters())
    assert all(a.data_ptr() != b.data_ptr() for a, b in zip(p0, p1))
    assert not all(torch.equal(a, b) for a, b in zip(p0, p1))     # independently initialised
    x = torch.randn(10, 4)
    role = torch.tensor([0] * 5 + [1] * 5)
    out = net(x, role)
    torch.testing.assert_close(out[:5], net.nets[0](x[:5]))
    torch.testing.assert_close(out[5:], net.nets[1](x[5:]))
    # a role-0 batch trains only role 0's network, through torchrl's DQNLoss
    actor = make_qvalue_actor(net, "role")
    loss = make_dqn_loss(actor)
    from tensordict import TensorDict
    n = 8
    td = TensorDict({"observation": torch.randn(n, 4), "action": torch.randint(0, 2, (n,)),
                     "role": torch.zeros(n, dtype=torch.long),
                     "next": TensorDict({"observation": torch.randn(n, 4), "reward": torch.randn(n, 1),
                                         "role": torch.zeros(n, dtype=torch.long),
                                         "done": torch.zeros(n, 1, dtype=torch.bool),
                                         "terminated": torch.zeros(n, 1, dtype=torch.bool)}, [n])}, [n])
    loss(td)["loss"].backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in net.nets[0].parameters())
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in net.nets[1].parameters())


def test_per_speaker_policy_refuses_unseen_speakers(two_role):
    cfg = algorithm_preset("dqn", **{**CFG, "epochs": 1})
    res = train(two_role, cfg, PolicyConfig(kind="asymmetric", group_key="speaker"), n_actions=2)
    assert res.policy.n_groups == 12
    res.qnet.q_values(all_states(S, speaker=10))
    with pytest.raises(ValueError, match="speaker ids \\[3\\]"):
        res.qnet.q_values(all_states(S, speaker=3))
    with pytest.raises(KeyError, match="speaker"):
        res.qnet.q_values(all_states(S))


def test_asymmetric_needs_the_group_key():
    td = _two_role_data(50)
    del td["role"]
    with pytest.raises(KeyError, match="role"):
        train(td, algorithm_preset("dqn", **{**CFG, "epochs": 1}), PolicyConfig(kind="asymmetric"), n_actions=2)


def test_qfunction_is_a_plain_callable(two_role):
    torch.manual_seed(0)
    net = GroupedQNetwork(lambda: make_mlp(S, 2, [8]), 1)
    net.trained_groups.fill_(True)
    qf = QFunction(net, None, 2, chunk_size=7)
    q = qf(two_role)
    assert q.shape == (len(two_role), 2) and not q.requires_grad
    torch.testing.assert_close(q, net(two_role["observation"]).detach())


@pytest.mark.parametrize("share_params", [False, True])
def test_routing_equals_torchrl_multiagent_mlp(share_params):
    """GroupedQNetwork computes what torchrl's MultiAgentMLP(share_params=...) computes for
    each row's own agent, without evaluating the other agents' networks."""
    from torch import nn
    from torchrl.modules import MultiAgentMLP
    torch.manual_seed(0)
    n_agents, f, a, b = 2, 5, 3, 16
    ma = MultiAgentMLP(n_agent_inputs=f, n_agent_outputs=a, n_agents=n_agents, centralized=False,
                       share_params=share_params, depth=2, num_cells=[8, 4], activation_class=nn.ReLU)
    grouped = GroupedQNetwork(lambda: make_mlp(f, a, [8, 4]), 1 if share_params else n_agents)
    for k, net in enumerate(grouped.nets):
        p = ma.params if share_params else ma.params[k]
        net.load_state_dict(p.flatten_keys(".").to_dict())
    x = torch.randn(b, f)
    agent = torch.randint(0, n_agents, (b,))
    expected = ma(x[:, None].expand(b, n_agents, f))[torch.arange(b), agent]
    torch.testing.assert_close(grouped(x, agent), expected)


@pytest.mark.parametrize("kind", ["symmetric", "asymmetric"])
def test_trained_qfunction_as_a_torchrl_qvalue_actor(two_role, kind):
    from torchrl.modules import QValueActor
    cfg = algorithm_preset("dqn", **{**CFG, "epochs": 2})
    res = train(two_role, cfg, PolicyConfig(kind=kind, group_key="role"), n_actions=2)
    actor = res.qnet.actor()
    assert isinstance(actor, QValueActor)
    keys = ["observation"] if kind == "symmetric" else ["observation", "role"]
    out = actor(two_role.select(*keys).clone())
    q = res.qnet.q_values(two_role)
    torch.testing.assert_close(out["action_value"], q)
    assert torch.equal(out["action"], q.argmax(-1))
