"""Correctness on a tabular MDP whose Q* is known (value iteration in the test).

The chain MDP is built so that the *myopic* policy and the *behaviour* policy are both wrong:
action 0 pays 0.1 now and resets the chain, action 1 pays nothing until the end of the chain
(1 per step there). The behaviour policy takes action 0 70% of the time. Q* (gamma 0.8) has the
optimal greedy policy "always 1" with gaps >= 0.3, so an algorithm that imitates the data, or
that ignores the future, fails these tests. Its optimal action is the same (1) in every state,
so the recover-the-optimal-policy tests also run on a second MDP whose optimal action depends on
the state (``two_goal_line_mdp``: go left near a small reward, right further away; gaps >= 0.24),
with a behaviour policy that takes the wrong action 70% of the time in every state.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from .alg_tabular import (all_states, chain_mdp, empirical_model, sample_tuples, two_goal_line_mdp,
                          value_iteration)

from algorithms import PolicyConfig, algorithm_preset, train

GAMMA = 0.8
N_STATES = 5
#: max |Q - Q*| over all (state, action) pairs for NFQ and offline DQN (Q* ranges over
#: [1.74, 5.0] on the chain, [2.24, 5.0] on the two-goal line: 1-3% of the values)
Q_TOL = 0.05

COMMON = dict(gamma=GAMMA, hidden=[32], progress=False, batch_size=128, lr=1e-2, logger="none")
CONFIGS = {
    "nfq": dict(epochs=120, iteration_epochs=4),
    "dqn": dict(epochs=60, target_update_interval=16),
    "double_dqn": dict(epochs=60, target_update_interval=16, double_dqn=True),
    "batch_dqn": dict(epochs=60, target_update_interval=16, replay_capacity=500),
    # CQL's penalty is scaled to the value gaps of this MDP (alpha = 1 is for rewards ~ 1/step)
    "cql": dict(epochs=60, target_update_interval=16, cql_alpha=0.1),
}


_MDPS: dict = {}


def _mdp(kind: str):
    """(tuples, Q*, Q* of the data's empirical model) of the chain or the two-goal line."""
    if kind not in _MDPS:
        if kind == "chain":
            P, R = chain_mdp(N_STATES)
            behaviour = np.tile([0.7, 0.3], (N_STATES, 1))
            td = sample_tuples(P, R, behaviour, 1000, seed=0)
        else:
            P, R = two_goal_line_mdp(N_STATES)
            optimal = value_iteration(P, R, GAMMA).argmax(-1)
            behaviour = np.where(optimal[:, None] == 0, [0.3, 0.7], [0.7, 0.3])  # mostly wrong
            td = sample_tuples(P, R, behaviour, 1000, seed=0, episode_len=10)
        q_star = value_iteration(P, R, GAMMA)
        P_hat, R_hat = empirical_model(td, N_STATES, 2)
        _MDPS[kind] = td, q_star, value_iteration(P_hat, R_hat, GAMMA)
    return _MDPS[kind]


@pytest.fixture(scope="module")
def mdp():
    return _mdp("chain")


_RUNS: dict = {}


def _run(name: str, td, **extra):
    """Train once per (algorithm, data, overrides) and share the result between tests."""
    key = (name, id(td), tuple(sorted(extra.items())))
    if key not in _RUNS:
        _RUNS[key] = _train(name, td, **extra)
    return _RUNS[key]


def _train(name: str, td, **extra):
    preset = "dqn" if name == "double_dqn" else name
    cfg = algorithm_preset(preset, **{**COMMON, **CONFIGS.get(name, {}), **extra})
    res = train(td, cfg, PolicyConfig(), n_actions=2, seed=0)
    return res, res.qnet.q_values(all_states(N_STATES)).double()


def test_mdp_is_a_real_test(mdp):
    td, q_star, q_star_data = mdp
    optimal = q_star.argmax(-1)
    assert (optimal == 1).all()
    # the myopic policy (immediate reward) and the behaviour's mode both pick action 0
    _, R = chain_mdp(N_STATES)
    assert (R.argmax(-1)[:-1] == 0).all()
    assert (q_star.max(-1) - q_star.min(-1)).min() > 0.3
    # the data-implied Q* (deterministic MDP) equals the true Q*
    np.testing.assert_allclose(q_star_data, q_star, atol=1e-8)


def test_two_goal_mdp_is_a_real_test():
    td, q_star, q_star_data = _mdp("two_goal")
    optimal = q_star.argmax(-1)
    assert optimal.tolist() == [0, 0, 1, 1, 1]                 # state-dependent
    assert np.abs(q_star[:, 0] - q_star[:, 1]).min() > 0.2
    # the data's majority action is the wrong one in every state
    s, a = td["observation"].argmax(-1).numpy(), td["action"].numpy()
    majority = [np.bincount(a[s == i], minlength=2).argmax() for i in range(N_STATES)]
    assert (np.array(majority) != optimal).all()
    np.testing.assert_allclose(q_star_data, q_star, atol=1e-8)


@pytest.mark.parametrize("kind", ["chain", "two_goal"])
@pytest.mark.parametrize("name", ["nfq", "dqn", "double_dqn", "batch_dqn", "cql"])
def test_recovers_optimal_greedy_policy(kind, name):
    td, q_star, _ = _mdp(kind)
    _, q = _run(name, td)
    assert q.argmax(-1).tolist() == q_star.argmax(-1).tolist(), (name, q)


#: budget overrides for the Q* tests: on the two-goal line, values propagate over the whole
#: line from both ends, and offline DQN needs 120 epochs (60 target refreshes) to be within
#: Q_TOL everywhere (at 60 epochs its greedy policy is right but max |Q - Q*| is ~0.27: see
#: test_short_dqn_budget_misses_q_star_on_the_two_goal_line)
Q_STAR_BUDGET = {("dqn", "two_goal"): dict(epochs=120)}


@pytest.mark.parametrize("name, kind", [("nfq", "chain"), ("dqn", "chain"), ("nfq", "two_goal"),
                                        ("dqn", "two_goal")])
def test_recovers_q_star(name, kind):
    td, q_star, q_star_data = _mdp(kind)
    _, q = _run(name, td, **Q_STAR_BUDGET.get((name, kind), {}))
    err = (q - torch.from_numpy(q_star_data)).abs().max().item()
    assert err < Q_TOL, (name, err, q)
    assert q.argmax(-1).tolist() == q_star.argmax(-1).tolist()


def test_short_dqn_budget_misses_q_star_on_the_two_goal_line():
    """The Q* tolerance can fail: with half the budget offline DQN is still > Q_TOL off."""
    td, _, q_star_data = _mdp("two_goal")
    _, q = _run("dqn", td)
    assert (q - torch.from_numpy(q_star_data)).abs().max().item() > 2 * Q_TOL


@pytest.mark.slow
def test_nfq_rprop_full_batch_recovers_q_star(mdp):
    td, q_star, _ = mdp
    _, q = _run("nfq", td, epochs=300, iteration_epochs=10, optimizer="rprop")
    assert q.argmax(-1).tolist() == q_star.argmax(-1).tolist()
    assert (q - torch.from_numpy(q_star)).abs().max().item() < Q_TOL


def test_behaviour_cloning_imitates_the_data(mdp):
    td, q_star, _ = mdp
    res, logits = _run("bc", td, epochs=10)
    # BC picks the behaviour's most likely action (0), which is *not* optimal here
    assert logits.argmax(-1).tolist() == [0] * N_STATES
    assert (q_star.argmax(-1) != 0).all()


def test_too_few_nfq_iterations_do_not_reach_q_star(mdp):
    """The tolerance test can fail: 3 NFQ iterations leave Q far from Q* (gamma^3 ~ 0.5)."""
    td, _, q_star_data = mdp
    _, q = _run("nfq", td, epochs=12, iteration_epochs=4)
    assert (q - torch.from_numpy(q_star_data)).abs().max().item() > 10 * Q_TOL
