"""DRQN: slices with burn-in, and a memory task a feed-forward Q-network cannot solve."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from algorithms import PolicyConfig, algorithm_preset, train

T = 6  # frames per episode


def _cue_episodes(n_episodes: int, seed: int) -> TensorDict:
    """At frame 0 the observation shows a cue c in {0, 1}; afterwards it is blank. Every frame
    pays 1 for action c. The behaviour policy is uniform. Only memory of frame 0 tells what to
    do on blank frames."""
    g = torch.Generator().manual_seed(seed)
    cue = torch.randint(0, 2, (n_episodes,), generator=g)
    obs = torch.zeros(n_episodes, T + 1, 3)
    obs[torch.arange(n_episodes), 0, cue] = 1.0
    obs[:, 1:, 2] = 1.0
    action = torch.randint(0, 2, (n_episodes, T), generator=g)
    reward = (action == cue[:, None]).float()
    n = n_episodes * T
    last = torch.zeros(n_episodes, T, 1, dtype=torch.bool)
    last[:, -1] = True
    return TensorDict({
        "observation": obs[:, :-1].reshape(n, 3),
        "action": action.reshape(n),
        "episode": torch.arange(n_episodes).repeat_interleave(T),
        "frame": torch.arange(T).repeat(n_episodes),
        "role": torch.zeros(n, dtype=torch.int64),
        "cue": cue.repeat_interleave(T),
        "next": TensorDict({
            "observation": obs[:, 1:].reshape(n, 3),
            "reward": reward.reshape(n, 1),
            "terminated": torch.zeros(n, 1, dtype=torch.bool),
            "truncated": last.reshape(n, 1),
            "done": last.reshape(n, 1),
        }, [n]),
    }, [n])


def _blank_accuracy(res, td) -> float:
    greedy = res.qnet.q_values(td).argmax(-1)
    blank = td["frame"] > 0
    return float((greedy[blank] == td["cue"][blank]).float().mean())


COMMON = dict(gamma=0.5, progress=False, lr=1e-2, logger="none", target_update_interval=20)


@pytest.mark.slow
def test_drqn_remembers_what_an_mlp_cannot():
    train_td, test_td = _cue_episodes(300, 0), _cue_episodes(100, 1)
    drqn = train(train_td, algorithm_preset("drqn", **COMMON, epochs=40, batch_size=96, seq_len=T,
                                            burn_in=0, rnn_hidden=16, hidden=[16]),
                 PolicyConfig(), n_actions=2)
    mlp = train(train_td, algorithm_preset("dqn", **COMMON, epochs=40, batch_size=96, hidden=[16]),
                PolicyConfig(), n_actions=2)
    assert _blank_accuracy(drqn, test_td) > 0.95
    assert abs(_blank_accuracy(mlp, test_td) - 0.5) < 0.15


def test_drqn_slices_and_burn_in_train_and_evaluate():
    td = _cue_episodes(40, 0)
    res = train(td, algorithm_preset("drqn", **COMMON, epochs=3, batch_size=24, seq_len=4, burn_in=2,
                                     rnn_hidden=8, hidden=[8]), PolicyConfig(), n_actions=2, eval_td=td)
    # one epoch = N / (slices per step * seq_len) steps: 240 / (4 * 4)
    assert res.steps_per_epoch == 15
    assert all(torch.isfinite(torch.tensor(res.column("train_bellman_residual"))))
    q, q_next = res.qnet.q_and_next(td)
    # inside an episode Q(s') of a row is Q(s) of the next row (the same history)
    inner = td["frame"] < T - 1
    torch.testing.assert_close(q_next[inner], q[1:][inner[:-1]])


def test_drqn_asymmetric_routes_by_role():
    td = torch.cat([_cue_episodes(20, 0), _cue_episodes(20, 1)])
    td["role"][len(td) // 2:] = 1
    td["episode"][len(td) // 2:] += 1000
    res = train(td, algorithm_preset("drqn", **COMMON, epochs=1, batch_size=24, seq_len=4, burn_in=2,
                                     rnn_hidden=8, hidden=[8]),
                PolicyConfig(kind="asymmetric", group_key="role"), n_actions=2)
    assert res.qnet.net.n_groups == 2
    assert res.qnet.q_values(td).shape == (len(td), 2)


def test_drqn_needs_episode_and_frame():
    td = _cue_episodes(10, 0)
    del td["frame"]
    with pytest.raises(KeyError, match="frame"):
        train(td, algorithm_preset("drqn", **COMMON, epochs=1, batch_size=24, seq_len=4, burn_in=2),
              n_actions=2)


def test_recurrent_q_values_batched_equal_one_episode_at_a_time():
    td = _cue_episodes(12, 3)
    td = td[torch.randperm(len(td), generator=torch.Generator().manual_seed(0))]   # any row order
    res = train(td, algorithm_preset("drqn", **COMMON, epochs=1, batch_size=24, seq_len=4, burn_in=2,
                                     rnn_hidden=8, hidden=[8]), PolicyConfig(), n_actions=2)
    qf = res.qnet
    q_all, qn_all = qf.q_and_next(td)
    qf.chunk_size = 1                                   # forces one episode per forward pass
    q_one, qn_one = qf.q_and_next(td)
    torch.testing.assert_close(q_all, q_one)
    torch.testing.assert_close(qn_all, qn_one)
    # and it matches running the network by hand on one episode in frame order
    ep = td["episode"] == 5
    rows = torch.nonzero(ep).squeeze(-1)[torch.argsort(td["frame"][ep])]
    seq = torch.cat([td["observation"][rows], td["next", "observation"][rows[-1:]]])[None]
    out, _ = qf.net(seq)
    torch.testing.assert_close(q_all[rows], out[0, :-1])


def _slices(S=4, L=7, F=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict({
        "observation": torch.randn(S, L, F, generator=g),
        "action": torch.randint(0, 2, (S, L), generator=g),
        "next": TensorDict({
            "observation": torch.randn(S, L, F, generator=g),
            "reward": torch.randn(S, L, 1, generator=g),
            "terminated": torch.zeros(S, L, 1, dtype=torch.bool),
            "done": torch.zeros(S, L, 1, dtype=torch.bool),
        }, [S, L]),
    }, [S, L])


def _recurrent_loss(burn_in):
    from algorithms.losses import RecurrentTDLoss
    from algorithms.networks import GroupedQNetwork, RecurrentQNetwork
    torch.manual_seed(0)
    net = GroupedQNetwork(lambda: RecurrentQNetwork(5, 2, rnn_hidden=8, hidden=[8]), 1, recurrent=True)
    return RecurrentTDLoss(net, gamma=0.9, burn_in=burn_in)


def test_burn_in_steps_get_no_loss_and_no_gradient():
    b = 3
    loss = _recurrent_loss(b)
    td = _slices()
    base = loss(td)["loss"]
    # rewards and actions of burn-in steps do not enter the loss
    other = td.clone()
    other["action"][:, :b] = 1 - other["action"][:, :b]
    other["next", "reward"][:, :b] += 10.0
    torch.testing.assert_close(loss(other)["loss"], base, rtol=0, atol=0)
    # no gradient flows into the burn-in part: d loss / d s_t = 0 for t < burn_in
    obs = td["observation"].clone().requires_grad_(True)
    td_grad = td.clone()
    td_grad.set("observation", obs)
    loss(td_grad)["loss"].backward()
    assert torch.count_nonzero(obs.grad[:, :b]) == 0
    assert torch.count_nonzero(obs.grad[:, b:]) > 0


def test_burn_in_hidden_state_is_carried_into_the_trained_part():
    b = 3
    loss = _recurrent_loss(b)
    td = _slices()
    q_trained = loss(td)["chosen_action_value"]
    # the online Q of the trained steps depends on the burn-in observations (through the state) ...
    other = td.clone()
    other["observation"][:, :b] += 1.0
    assert not torch.allclose(loss(other)["chosen_action_value"], q_trained)
    # ... and equals running the network on the trained part from the burn-in's final state
    net = loss.value_network
    with torch.no_grad():
        _, hidden = net(td["observation"][:, :b], None)
        q, _ = net(td["observation"][:, b:], None, hidden)
    pred = q.gather(-1, td["action"][:, b:].unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(pred.mean(), q_trained)
    # and differs from a zero initial state (burn-in that carried nothing would match this)
    with torch.no_grad():
        q0, _ = net(td["observation"][:, b:], None)
    assert not torch.allclose(q0.gather(-1, td["action"][:, b:].unsqueeze(-1)).squeeze(-1).mean(), q_trained)
