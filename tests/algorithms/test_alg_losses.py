"""torchrl-style loss tests: frozen targets, nonzero gradients, untouched inputs, the filter."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import HardUpdate

from algorithms.losses import (NFQ_TARGET, BCLoss, NFQLoss, PolicyFilteredReplay, RecurrentTDLoss,
                               linear_epsilon, make_cql_loss, make_dqn_loss)
from algorithms.networks import GroupedQNetwork, RecurrentQNetwork, make_mlp, make_qvalue_actor
from algorithms.transitions import compact_transitions

F, A, B = 6, 3, 32


def _batch(n=B, seed=0, shape=None):
    g = torch.Generator().manual_seed(seed)
    shape = shape or (n,)
    td = TensorDict({
        "observation": torch.randn(*shape, F, generator=g),
        "action": torch.randint(0, A, shape, generator=g),
        "next": TensorDict({
            "observation": torch.randn(*shape, F, generator=g),
            "reward": torch.randn(*shape, 1, generator=g),
            "terminated": torch.zeros(*shape, 1, dtype=torch.bool),
            "done": torch.zeros(*shape, 1, dtype=torch.bool),
        }, list(shape)),
    }, list(shape))
    return td


def _actor(seed=0, n_groups=1, group_key=None):
    torch.manual_seed(seed)
    net = GroupedQNetwork(lambda: make_mlp(F, A, [16, 8]), n_groups)
    return net, make_qvalue_actor(net, group_key)


def _loss(kind):
    net, actor = _actor()
    if kind == "dqn":
        return net, make_dqn_loss(actor, gamma=0.9)
    if kind == "double_dqn":
        return net, make_dqn_loss(actor, gamma=0.9, double_dqn=True)
    if kind == "cql":
        return net, make_cql_loss(actor, gamma=0.9)
    if kind == "nfq":
        return net, NFQLoss(net, gamma=0.9)
    if kind == "bc":
        return net, BCLoss(net)
    torch.manual_seed(0)
    rnet = GroupedQNetwork(lambda: RecurrentQNetwork(F, A, rnn_hidden=8, hidden=[8]), 1, recurrent=True)
    return rnet, RecurrentTDLoss(rnet, gamma=0.9, burn_in=2)


def _input(kind, loss):
    if kind == "drqn":
        return _batch(shape=(4, 7))
    td = _batch()
    if kind == "nfq":
        td.set(NFQ_TARGET, loss.compute_targets(td))
    return td


def _total(kind, out):
    return out["loss_qvalue"] + out["loss_cql"] if kind == "cql" else out["loss"]


KINDS = ["dqn", "double_dqn", "cql", "nfq", "bc", "drqn"]
#: keys torchrl's value losses add to their input on purpose (prioritized replay bookkeeping)
TORCHRL_WRITES = {"dqn": {"td_error"}, "double_dqn": {"td_error"}, "cql": {"td_error", "pred_val"}}


@pytest.mark.parametrize("kind", KINDS)
def test_gradients_nonzero_on_online_params_only(kind):
    _, loss = _loss(kind)
    td = _input(kind, loss)
    _total(kind, loss(td)).backward()
    grads = [p.grad for p in loss.parameters()]
    assert grads and all(g is not None and g.abs().sum() > 0 for g in grads)
    if hasattr(loss, "target_value_network_params"):
        for p in loss.target_value_network_params.values(True, True):
            assert p.grad is None and not p.requires_grad


@pytest.mark.parametrize("kind", KINDS)
def test_input_tensordict_unchanged(kind):
    _, loss = _loss(kind)
    td = _input(kind, loss)
    before = td.clone()
    loss(td)
    keys_before = set(before.keys(True, True))
    added = set(td.keys(True, True)) - keys_before
    assert added == TORCHRL_WRITES.get(kind, set()), added
    for key in keys_before:
        assert torch.equal(td.get(key), before.get(key)), key


@pytest.mark.parametrize("kind", ["dqn", "double_dqn", "cql", "drqn"])
def test_target_network_frozen_between_hard_updates(kind):
    _, loss = _loss(kind)
    interval = 5
    updater = HardUpdate(loss, value_network_update_interval=interval)
    opt = torch.optim.Adam(loss.parameters(), lr=1e-2)
    frozen = loss.target_value_network_params.clone()
    td = _input(kind, loss)
    for i in range(1, 2 * interval + 1):
        opt.zero_grad()
        _total(kind, loss(td.clone())).backward()
        opt.step()
        updater.step()
        target = loss.target_value_network_params
        online = loss.value_network_params
        if i % interval:
            assert (target == frozen).all(), f"target moved at step {i}"
            assert not (online == frozen).all()
        else:
            assert (target == online.data).all(), f"target not refreshed at step {i}"
            frozen = target.clone()


def test_nfq_targets_frozen_while_fitting():
    _, loss = _loss("nfq")
    td = _batch(256)
    loss.freeze()
    y0 = loss.compute_targets(td)
    opt = torch.optim.Adam(loss.parameters(), lr=1e-2)
    online_before = loss.value_network_params.clone()
    td.set(NFQ_TARGET, y0)
    for _ in range(20):
        opt.zero_grad()
        loss(td)["loss"].backward()
        opt.step()
    assert not (loss.value_network_params == online_before).all()
    torch.testing.assert_close(loss.compute_targets(td), y0, rtol=0, atol=0)
    loss.freeze()
    assert not torch.equal(loss.compute_targets(td), y0)
    # the definition: r + gamma * max_a' Q_k(s', a')
    with torch.no_grad():
        net = loss.value_network
        with loss.target_value_network_params.to_module(net):
            q_next = net(td["next", "observation"])
    expected = td["next", "reward"].squeeze(-1) + 0.9 * q_next.max(-1).values
    torch.testing.assert_close(loss.compute_targets(td), expected)


def test_nfq_regression_loss_is_zero_at_its_own_targets():
    _, loss = _loss("nfq")
    td = _batch()
    q = loss.value_network(td["observation"])
    td.set(NFQ_TARGET, q.gather(-1, td["action"][:, None]).squeeze(-1).detach())
    assert loss(td)["loss"].item() == pytest.approx(0.0, abs=1e-12)


def test_terminated_tuples_do_not_bootstrap():
    _, loss = _loss("nfq")
    td = _batch()
    td["next", "terminated"] = torch.ones(B, 1, dtype=torch.bool)
    torch.testing.assert_close(loss.compute_targets(td), td["next", "reward"].squeeze(-1))


def _filter_setup(eps):
    net, _ = _actor()
    td = compact_transitions(_batch(2000, seed=1))
    with torch.no_grad():
        greedy = net(td["observation"]).argmax(-1)
    rb = PolicyFilteredReplay(10_000, generator=torch.Generator().manual_seed(0))
    stats = rb.offer(td, greedy, epsilon=eps)
    return td, greedy, rb, stats


def test_batch_dqn_buffer_admits_only_greedy_agreeing_tuples_at_epsilon_zero():
    td, greedy, rb, stats = _filter_setup(0.0)
    agree = greedy == td["action"]
    assert 0 < agree.sum() < len(td)
    assert len(rb) == int(agree.sum())
    stored = rb.stored()
    # every stored tuple is one of the agreeing ones and is unchanged
    agreeing = td[agree]
    torch.testing.assert_close(stored["observation"], agreeing["observation"])
    torch.testing.assert_close(stored["action"], agreeing["action"])
    assert stats["agreement"] == pytest.approx(agree.float().mean().item())


def test_batch_dqn_epsilon_is_probability_of_the_logged_action():
    td, greedy, rb, stats = _filter_setup(1.0)
    assert len(rb) == len(td)                                  # epsilon 1: always the logged action
    td, greedy, rb, stats = _filter_setup(0.4)
    agree = (greedy == td["action"]).float().mean().item()
    expected = 0.4 + 0.6 * agree
    assert stats["agreement"] == pytest.approx(expected, abs=0.04)
    assert stats["greedy_agreement"] == pytest.approx(agree)


def test_batch_dqn_buffer_capacity_and_state_roundtrip():
    net, _ = _actor()
    td = compact_transitions(_batch(500, seed=2))
    greedy = torch.zeros(500, dtype=torch.long)
    rb = PolicyFilteredReplay(100, generator=torch.Generator().manual_seed(0))
    rb.offer(td, greedy, epsilon=1.0)
    assert len(rb) == 100                                       # capacity << data
    state = rb.state_dict()
    a = rb.sample(16)
    rb2 = PolicyFilteredReplay(100, generator=torch.Generator().manual_seed(123))
    rb2.load_state_dict(state)
    b = rb2.sample(16)
    assert torch.equal(a["observation"], b["observation"])


def test_linear_epsilon():
    assert linear_epsilon(0, start=1.0, end=0.1, decay_steps=10) == 1.0
    assert linear_epsilon(5, start=1.0, end=0.1, decay_steps=10) == pytest.approx(0.55)
    assert linear_epsilon(50, start=1.0, end=0.1, decay_steps=10) == pytest.approx(0.1)


@pytest.mark.parametrize("chunk", [30, 64, 130])
def test_batch_dqn_ring_keeps_the_newest_capacity_tuples(chunk):
    td = compact_transitions(_batch(390, seed=3))
    td.set("action", torch.arange(390))                       # a row id to follow each tuple
    rb = PolicyFilteredReplay(100, generator=torch.Generator().manual_seed(0))
    for start in range(0, 390, chunk):
        part = td[start:start + chunk]
        rb.offer(part, part["action"], epsilon=0.0)            # greedy == logged: all admitted
    assert len(rb) == 100
    assert sorted(rb.stored()["action"].tolist()) == list(range(290, 390))
    torch.testing.assert_close(rb.stored()["observation"], td[rb.stored()["action"]]["observation"])
    state = rb.state_dict()
    rb2 = PolicyFilteredReplay(100, generator=torch.Generator().manual_seed(9))
    rb2.load_state_dict(state)
    rb.offer(td[:7], td[:7]["action"], epsilon=0.0)
    rb2.offer(td[:7], td[:7]["action"], epsilon=0.0)           # same slots overwritten
    assert torch.equal(rb.stored()["action"], rb2.stored()["action"])


# ---- DirectDQNLoss: torchrl's DQNLoss with a direct call path (the speed fix) ----------------

def _dqn_pair_input(n=40, seed=5, n_groups=1, terminated_rate=0.3):
    g = torch.Generator().manual_seed(seed)
    td = _batch(n, seed=seed)
    term = torch.rand(n, 1, generator=g) < terminated_rate
    td["next", "terminated"] = term
    td["next", "done"] = term
    if n_groups > 1:
        role = torch.randint(0, n_groups, (n,), generator=g)
        td["role"] = role
        td["next", "role"] = role
    return td


def _direct_loss(double, n_groups=1, seed=0, loss_function="smooth_l1"):
    from algorithms.losses import DirectDQNLoss
    net, actor = _actor(seed, n_groups=n_groups, group_key="role" if n_groups > 1 else None)
    loss = make_dqn_loss(actor, gamma=0.9, double_dqn=double, loss_function=loss_function)
    assert isinstance(loss, DirectDQNLoss)
    with torch.no_grad():                       # a target that differs from the online network
        for p in loss.target_value_network_params.values(True, True):
            if p.is_floating_point():
                p.add_(0.3 * torch.randn(p.shape, generator=torch.Generator().manual_seed(1)))
    return loss


def _both_paths(loss, td):
    """(loss, grads, td_error) of the direct path and of torchrl's own DQNLoss.forward."""
    from torchrl.objectives import DQNLoss
    out = []
    for forward in (loss.forward, lambda t: DQNLoss.forward(loss, t)):
        loss.zero_grad(set_to_none=True)
        t = td.clone()
        value = forward(t)["loss"]
        value.backward()
        out.append((value.detach(), [p.grad.clone() for p in loss.parameters()], t["td_error"]))
    return out


@pytest.mark.parametrize("double, n_groups, loss_function", [
    (False, 1, "smooth_l1"), (True, 1, "smooth_l1"), (False, 2, "smooth_l1"), (True, 2, "smooth_l1"),
    (False, 1, "l2"), (True, 1, "l1")])
def test_direct_dqn_loss_is_bit_identical_to_torchrl_dqn_loss(double, n_groups, loss_function):
    loss = _direct_loss(double, n_groups, loss_function=loss_function)
    td = _dqn_pair_input(n_groups=n_groups)
    (l1, g1, e1), (l2, g2, e2) = _both_paths(loss, td)
    assert torch.equal(l1, l2) and torch.equal(e1, e2)
    assert all(torch.equal(a, b) for a, b in zip(g1, g2))
    # and the target network really is used (a refreshed target changes the loss)
    HardUpdate(loss, value_network_update_interval=1).step()
    (l3, _, _), (l4, _, _) = _both_paths(loss, td)
    assert torch.equal(l3, l4) and not torch.equal(l1, l3)


def test_direct_dqn_loss_follows_a_loaded_state_and_renamed_keys():
    loss = _direct_loss(False)
    other = _direct_loss(False, seed=3)
    loss.load_state_dict(other.state_dict())    # new online and target weights
    td = _dqn_pair_input()
    (l1, g1, _), (l2, g2, _) = _both_paths(loss, td)
    assert torch.equal(l1, l2) and all(torch.equal(a, b) for a, b in zip(g1, g2))
    assert torch.equal(l1, other(td.clone())["loss"].detach())
    # the accepted-keys table of DQNLoss still applies on the direct path
    loss.set_keys(reward="engagement", terminated="ended")
    renamed = td.clone()
    renamed["next", "engagement"] = renamed["next"].pop("reward")
    renamed["next", "ended"] = renamed["next"].pop("terminated")
    (l5, _, _), (l6, _, _) = _both_paths(loss, renamed)
    assert torch.equal(l5, l6) and torch.equal(l5, l1)


def test_direct_dqn_loss_falls_back_to_torchrl_for_priority_weights():
    loss = _direct_loss(False)
    td = _dqn_pair_input()
    plain = loss(td.clone())["loss"]
    weighted = td.clone()
    weighted["priority_weight"] = torch.linspace(0.0, 2.0, td.batch_size[0])
    (l1, _, _), (l2, _, _) = _both_paths(loss, weighted)
    assert torch.equal(l1, l2) and not torch.equal(l1, plain.detach())


def test_periodic_hard_update_copies_exactly_when_hard_update_does():
    from algorithms.losses import PeriodicHardUpdate
    a, b = _direct_loss(False), _direct_loss(False)
    ua = HardUpdate(a, value_network_update_interval=3)
    ub = PeriodicHardUpdate(b, value_network_update_interval=3)
    for step in range(8):
        for loss in (a, b):
            with torch.no_grad():
                for p in loss.value_network_params.values(True, True):
                    if p.is_floating_point():
                        p.add_(1.0)
        ua.step()
        ub.step()
        assert ua.counter == ub.counter
        assert (a.target_value_network_params == b.target_value_network_params).all(), step


def test_replay_sample_into_a_preallocated_batch_equals_a_fresh_sample():
    td = compact_transitions(_batch(300, seed=4))
    a = PolicyFilteredReplay(100, generator=torch.Generator().manual_seed(2))
    b = PolicyFilteredReplay(100, generator=torch.Generator().manual_seed(2))
    for rb in (a, b):
        rb.offer(td, td["action"], epsilon=0.0)
    out = b.empty_batch(32)
    for _ in range(3):
        fresh, reused = a.sample(32), b.sample(32, out=out)
        assert reused is out
        for key in fresh.keys(True, True):
            assert torch.equal(fresh.get(key), reused.get(key)), key


def test_direct_dqn_loss_accepts_keyword_tensors_like_dqn_loss():
    """``@dispatch``: ``loss(observation=..., next_reward=...)`` works as on torchrl's DQNLoss."""
    from torchrl.objectives import DQNLoss
    loss = _direct_loss(False)
    td = _dqn_pair_input()
    kwargs = {"_".join(k) if isinstance(k, tuple) else k: td.get(k)
              for k in loss.in_keys}
    assert "next_reward" in kwargs and "observation" in kwargs
    by_keywords = loss(**kwargs)
    assert isinstance(by_keywords, torch.Tensor)
    assert torch.equal(by_keywords, loss(td.clone())["loss"])
    assert torch.equal(by_keywords, DQNLoss.forward(loss, **kwargs))
    with pytest.raises(Exception):               # a missing input is still an error
        loss(**{k: v for k, v in kwargs.items() if k != "next_reward"})


def test_cql_td_target_uses_the_target_network():
    """torchrl 0.15's DiscreteCQLLoss passes the target parameters as ``params=`` (ignored by
    TD0Estimator) and so bootstraps from the online network; ours must use the target one:
    with cql_alpha's term aside, ``loss_qvalue`` is exactly half DQNLoss's TD loss with the same
    (deliberately different) target network, and it changes when the target changes."""
    from torchrl.objectives import DQNLoss
    torch.manual_seed(0)
    _, actor = _actor(0)
    cql = make_cql_loss(actor, gamma=0.9)
    ref = DQNLoss(actor, delay_value=True, action_space="categorical", loss_function="smooth_l1")
    ref.make_value_estimator(gamma=0.9)
    with torch.no_grad():
        for loss in (cql, ref):
            for p in loss.target_value_network_params.values(True, True):
                if p.is_floating_point():
                    p.add_(0.5)
    td = _dqn_pair_input()
    half_td = cql(td.clone())["loss_qvalue"]
    assert torch.allclose(2 * half_td, ref(td.clone())["loss"], rtol=1e-6, atol=0)
    with torch.no_grad():
        for p in cql.target_value_network_params.values(True, True):
            if p.is_floating_point():
                p.add_(0.5)
    assert not torch.allclose(cql(td.clone())["loss_qvalue"], half_td)
