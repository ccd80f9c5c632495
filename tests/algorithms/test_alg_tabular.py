"""Correctness on a tabular MDP whose Q* is known (value iteration in the test).

The chain MDP is built so that the *myopic* policy and the *behaviour* policy are both wrong:
action 0 pays 0.1 now and resets the chain, action 1 pays nothing until the end of the chain
(1 per step there). The behaviour policy takes action 0 70% of the time. Q* (gamma 0.8) has the
optimal greedy policy "always 1" with gaps >= 0.3, so an algorithm that imitates the data, or
that ignores the future, fails these tests.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from .alg_tabular import all_states, chain_mdp, empirical_model, sample_tuples, value_iteration

from algorithms import PolicyConfig, algorithm_preset, train

GAMMA = 0.8
N_STATES = 5
#: |Q - Q*| tolerance for NFQ and offline DQN (Q* ranges over [1.74, 5.0]: about 1-3%)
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


@pytest.fixture(scope="module")
def mdp():
    P, R = chain_mdp(N_STATES)
    behaviour = np.tile([0.7, 0.3], (N_STATES, 1))
    td = sample_tuples(P, R, behaviour, 1000, seed=0)
    q_star = value_iteration(P, R, GAMMA)
    P_hat, R_hat = empirical_model(td, N_STATES, 2)
    q_star_data = value_iteration(P_hat, R_hat, GAMMA)
    return td, q_star, q_star_data


_RUNS: dict = {}


def _run(name: str, td, **extra):
    """Train once per (algorithm, overrides) and share the result between tests."""
    key = (name, tuple(sorted(extra.items())))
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


@pytest.mark.parametrize("name", ["nfq", "dqn", "double_dqn", "batch_dqn", "cql"])
def test_recovers_optimal_greedy_policy(mdp, name):
    td, q_star, _ = mdp
    _, q = _run(name, td)
    assert q.argmax(-1).tolist() == q_star.argmax(-1).tolist(), (name, q)


@pytest.mark.parametrize("name", ["nfq", "dqn"])
def test_recovers_q_star(mdp, name):
    td, q_star, q_star_data = mdp
    _, q = _run(name, td)
    err = (q - torch.from_numpy(q_star_data)).abs().max().item()
    assert err < Q_TOL, (name, err, q)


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
