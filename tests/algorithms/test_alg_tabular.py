"""Correctness on a tabular MDP whose Q* is known (value iteration in the test).

The chain MDP is built so that the *myopic* policy and the *behaviour* policy are both wrong:
action 0 pays 0.1 now and resets the chain, action 1 pays nothing until the end of the chain
(1 per step there). The behaviour policy takes action 0 70% of the time. Q* (gamma 0.8) has the
optimal greedy policy "always 1" with gaps >= 0.3, so an algorithm that imitates the data, or
that ignores the future, fails these tests. Its optimal action is the same (1) in every state,
so the recover-the-optimal-policy tests also run on a second MDP whose optimal action depends on
the state (``two_goal_line_mdp``: go left near a small reward, right further away; gaps >= 0.24),
with a behaviour policy that takes the wrong action 70% of the time in every state.

Robustness: every claim is checked on seed 0 in the fast tier and on seeds 1, 2, 3 in the slow
tier (``SLOW_SEEDS``), so no claim rests on one lucky seed.

CQL is conservative on purpose, so "CQL recovers the optimal policy" holds only for a penalty
small against the value gaps. ``cql_fixed_point`` solves the tabular fixed point of the loss the
training loop minimises: there ``Q(s, a) = E[y | s, a] - 2 alpha (pi(a|s) / mu(a|s) - 1)``,
which lowers the action the behaviour takes 30% of the time and raises the 70% one, and the
shift accumulates through the bootstrap. On these data the fixed point's greedy policy is
optimal on both MDPs for alpha <= 0.03 and wrong for alpha >= 0.2 on the chain (states 0 and 1
go to the behaviour's action) and alpha >= 0.05 on the two-goal line (state 1); at the
previous alpha = 0.1 the chain's state 0 kept only a 0.044 margin (Q* gap 0.31), which is why
that test passed on seed 0 only (together with torchrl 0.15's
CQL bootstrapping from the online network, fixed in ``algorithms/losses/cql.py``). The tests use alpha = 0.01 (fixed-point margins 0.28 on the
chain, 0.17 on the two-goal line: most of the Q* gaps 0.31 and 0.24), check that the learned Q
is close to the fixed point, and show the conservative shift itself at alpha = 0.3.
"""


from __future__ import annotations

import numpy as np
import pytest
import torch
from .alg_tabular import (all_states, chain_mdp, cql_fixed_point, empirical_model, sample_tuples,
                          two_goal_line_mdp, value_iteration)

from algorithms import PolicyConfig, algorithm_preset, train

GAMMA = 0.8
N_STATES = 5
#: max |Q - Q*| over all (state, action) pairs for NFQ and offline DQN (Q* ranges over
#: [1.74, 5.0] on the chain, [2.24, 5.0] on the two-goal line: 1-3% of the values)
Q_TOL = 0.05

COMMON = dict(gamma=GAMMA, hidden=[32], progress=False, batch_size=128, lr=1e-2, logger="none")
#: offline DQN and CQL use a smaller step and a longer run: at lr 1e-2 the minibatch noise
#: alone left DQN 0.15-0.49 off Q* at 60 epochs (0.02-0.07 at 120) depending on the seed; at
#: lr 3e-3 and 300 epochs (8 steps per epoch, a target refresh every 16) it was within 0.005 of
#: Q* on seeds 0-3 on both MDPs
CQL_ALPHA = 0.01
CONFIGS = {
    "nfq": dict(epochs=120, iteration_epochs=4),
    "dqn": dict(epochs=300, lr=3e-3, target_update_interval=16),
    "double_dqn": dict(epochs=60, target_update_interval=16, double_dqn=True),
    "batch_dqn": dict(epochs=60, target_update_interval=16, replay_capacity=500),
    # alpha chosen from CQL's tabular fixed point (module docstring, test_cql_fixed_point_*)
    "cql": dict(epochs=300, lr=3e-3, target_update_interval=16, cql_alpha=CQL_ALPHA),
}
#: seeds of the slow tier (seed 0 runs in the fast tier)
SLOW_SEEDS = (1, 2, 3)
#: max |Q - Q_cql| between the learned CQL values and CQL's tabular fixed point (values in
#: [1.6, 5]; measured 0.024-0.049 on seeds 0-3, both MDPs, 300 epochs)
CQL_TOL = 0.1
#: the same at the large alpha of the conservative-shift test (measured 0.06-0.23 at 200
#: epochs: the softmax-weighted penalty is stiffer)
CQL_SHIFT_TOL = 0.3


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


def _run(name: str, td, seed: int = 0, **extra):
    """Train once per (algorithm, data, seed, overrides) and share the result between tests."""
    key = (name, id(td), seed, tuple(sorted(extra.items())))
    if key not in _RUNS:
        _RUNS[key] = _train(name, td, seed, **extra)
    return _RUNS[key]


def _train(name: str, td, seed: int = 0, **extra):
    preset = "dqn" if name == "double_dqn" else name
    cfg = algorithm_preset(preset, **{**COMMON, **CONFIGS.get(name, {}), **extra})
    res = train(td, cfg, PolicyConfig(), n_actions=2, seed=seed)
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


ALGORITHMS = ["nfq", "dqn", "double_dqn", "batch_dqn", "cql"]


def _assert_optimal_policy(name, kind, seed):
    td, q_star, _ = _mdp(kind)
    _, q = _run(name, td, seed)
    assert q.argmax(-1).tolist() == q_star.argmax(-1).tolist(), (name, kind, seed, q)


@pytest.mark.parametrize("kind", ["chain", "two_goal"])
@pytest.mark.parametrize("name", ALGORITHMS)
def test_recovers_optimal_greedy_policy(kind, name):
    _assert_optimal_policy(name, kind, 0)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["chain", "two_goal"])
@pytest.mark.parametrize("name", ALGORITHMS)
def test_recovers_optimal_greedy_policy_on_more_seeds(kind, name):
    for seed in SLOW_SEEDS:
        _assert_optimal_policy(name, kind, seed)


def _assert_q_star(name, kind, seed):
    td, q_star, q_star_data = _mdp(kind)
    _, q = _run(name, td, seed)
    err = (q - torch.from_numpy(q_star_data)).abs().max().item()
    assert err < Q_TOL, (name, kind, seed, err, q)
    assert q.argmax(-1).tolist() == q_star.argmax(-1).tolist()


@pytest.mark.parametrize("kind", ["chain", "two_goal"])
@pytest.mark.parametrize("name", ["nfq", "dqn"])
def test_recovers_q_star(name, kind):
    _assert_q_star(name, kind, 0)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["chain", "two_goal"])
@pytest.mark.parametrize("name", ["nfq", "dqn"])
def test_recovers_q_star_on_more_seeds(name, kind):
    for seed in SLOW_SEEDS:
        _assert_q_star(name, kind, seed)


#: a tenth of offline DQN's budget (30 of 300 epochs)
SHORT_DQN = dict(epochs=30)


@pytest.mark.parametrize("kind", ["chain", "two_goal"])
def test_short_dqn_budget_misses_q_star(kind):
    """The Q* tolerance can fail: with a tenth of the budget offline DQN is > 2 Q_TOL off
    (measured 0.15-1.24 on seeds 0-3; its greedy policy is right nonetheless)."""
    td, _, q_star_data = _mdp(kind)
    _, q = _run("dqn", td, 0, **SHORT_DQN)
    assert (q - torch.from_numpy(q_star_data)).abs().max().item() > 2 * Q_TOL


def test_cql_fixed_point_explains_the_alpha():
    """CQL's tabular fixed point: optimal with a margin at the test's alpha on both MDPs, the
    behaviour's action in the chain's states 0 and 1 at alpha = 0.3 (the conservative shift)."""
    for kind, state in (("chain", 0), ("two_goal", 1)):
        td, q_star, _ = _mdp(kind)
        q = cql_fixed_point(td, N_STATES, 2, GAMMA, CQL_ALPHA)
        assert q.argmax(-1).tolist() == q_star.argmax(-1).tolist(), kind
        gap = np.abs(q[:, 1] - q[:, 0])
        assert gap.min() > 0.15, (kind, gap)
        # the penalty narrows the smallest gap, it does not widen it
        assert gap[state] < np.abs(q_star[state, 1] - q_star[state, 0])
        # at alpha = 0.1 (the earlier choice) the chain's state 0 is nearly a tie / the line flips
        q_01 = cql_fixed_point(td, N_STATES, 2, GAMMA, 0.1)
        if kind == "chain":
            assert 0 < q_01[0, 1] - q_01[0, 0] < 0.1
        else:
            assert q_01.argmax(-1).tolist() != q_star.argmax(-1).tolist()
    td, q_star, _ = _mdp("chain")
    q = cql_fixed_point(td, N_STATES, 2, GAMMA, CQL_SHIFT_ALPHA)
    assert q.argmax(-1).tolist() == [0, 0, 1, 1, 1]
    assert (q_star.argmax(-1) == 1).all()


def _assert_cql_near_fixed_point(kind, seed, alpha=CQL_ALPHA, tol=CQL_TOL):
    td, _, _ = _mdp(kind)
    _, q = _run("cql", td, seed, **({} if alpha == CQL_ALPHA else {"cql_alpha": alpha}))
    q_fp = cql_fixed_point(td, N_STATES, 2, GAMMA, alpha)
    err = (q - torch.from_numpy(q_fp)).abs().max().item()
    assert err < tol, (kind, seed, alpha, err, q)
    assert q.argmax(-1).tolist() == q_fp.argmax(-1).tolist()


@pytest.mark.parametrize("kind", ["chain", "two_goal"])
def test_cql_reaches_its_tabular_fixed_point(kind):
    _assert_cql_near_fixed_point(kind, 0)


#: a penalty large against the chain's value gaps: CQL must then prefer the logged action
CQL_SHIFT_ALPHA = 0.3


def test_cql_large_alpha_shifts_the_policy_to_the_behaviour_action():
    """The conservative shift: at alpha = 0.3 CQL takes the behaviour's action (0) in the
    chain's states 0 and 1, where Q* says 1, as its fixed point predicts."""
    _assert_cql_near_fixed_point("chain", 0, CQL_SHIFT_ALPHA, CQL_SHIFT_TOL)
    td, q_star, _ = _mdp("chain")
    _, q = _run("cql", td, 0, cql_alpha=CQL_SHIFT_ALPHA)
    assert q.argmax(-1).tolist() == [0, 0, 1, 1, 1]
    _, q_small = _run("cql", td, 0)
    assert (q[:2, 1] - q[:2, 0] < q_small[:2, 1] - q_small[:2, 0]).all()


@pytest.mark.slow
def test_cql_fixed_point_and_shift_on_more_seeds():
    for seed in SLOW_SEEDS:
        for kind in ("chain", "two_goal"):
            _assert_cql_near_fixed_point(kind, seed)
        _assert_cql_near_fixed_point("chain", seed, CQL_SHIFT_ALPHA, CQL_SHIFT_TOL)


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
