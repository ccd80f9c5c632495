"""Small MDPs whose answer is known, written as tuple-schema TensorDicts (test helpers)."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict


def chain_mdp(n_states: int = 5, stay_reward: float = 0.1, goal_reward: float = 1.0):
    """A chain where the myopic action is wrong: action 0 pays ``stay_reward`` now and resets to
    state 0; action 1 pays nothing but moves right, and at the last state pays ``goal_reward``
    forever. Deterministic. Returns (P [S, A, S], R [S, A])."""
    S, A = n_states, 2
    P = np.zeros((S, A, S))
    R = np.zeros((S, A))
    for s in range(S):
        P[s, 0, 0] = 1.0
        R[s, 0] = stay_reward
        P[s, 1, min(s + 1, S - 1)] = 1.0
        R[s, 1] = goal_reward if s == S - 1 else 0.0
    return P, R


def value_iteration(P: np.ndarray, R: np.ndarray, gamma: float, tol: float = 1e-10) -> np.ndarray:
    """Q* of a tabular MDP (P [S, A, S'], R [S, A])."""
    Q = np.zeros_like(R)
    while True:
        Q_new = R + gamma * P @ Q.max(-1)
        if np.abs(Q_new - Q).max() < tol:
            return Q_new
        Q = Q_new


def empirical_model(td: TensorDict, n_states: int, n_actions: int):
    """Maximum-likelihood (P, R) from tuples with one-hot observations."""
    s = td["observation"].argmax(-1).numpy()
    a = td["action"].numpy()
    s2 = td["next", "observation"].argmax(-1).numpy()
    r = td["next", "reward"].squeeze(-1).numpy()
    counts = np.zeros((n_states, n_actions, n_states))
    rsum = np.zeros((n_states, n_actions))
    np.add.at(counts, (s, a, s2), 1)
    np.add.at(rsum, (s, a), r)
    n = counts.sum(-1)
    assert (n > 0).all(), "every (s, a) must be covered"
    return counts / n[..., None], rsum / n


def sample_tuples(P: np.ndarray, R: np.ndarray, behaviour: np.ndarray, n: int, seed: int = 0,
                  episode_len: int = 50, extra: dict | None = None) -> TensorDict:
    """Tuples from trajectories of ``behaviour`` [S, A] (rows sum to 1), one-hot observations,
    every ``episode_len`` steps a new episode from a uniform random state (truncation)."""
    rng = np.random.default_rng(seed)
    S, A = R.shape
    s = rng.integers(S)
    obs, act, nxt, rew, trunc, ep, fr = [], [], [], [], [], [], []
    for i in range(n):
        t = i % episode_len
        if t == 0:
            s = rng.integers(S)
        a = rng.choice(A, p=behaviour[s])
        s2 = rng.choice(S, p=P[s, a])
        obs.append(s); act.append(a); nxt.append(s2); rew.append(R[s, a])
        trunc.append(t == episode_len - 1); ep.append(i // episode_len); fr.append(t)
        s = s2
    eye = torch.eye(S)
    N = n
    td = TensorDict({
        "observation": eye[torch.tensor(obs)],
        "action": torch.tensor(act, dtype=torch.int64),
        "next": TensorDict({
            "observation": eye[torch.tensor(nxt)],
            "reward": torch.tensor(rew, dtype=torch.float32).unsqueeze(-1),
            "done": torch.tensor(trunc).unsqueeze(-1),
            "terminated": torch.zeros(N, 1, dtype=torch.bool),
            "truncated": torch.tensor(trunc).unsqueeze(-1),
        }, [N]),
        "episode": torch.tensor(ep, dtype=torch.int64),
        "frame": torch.tensor(fr, dtype=torch.int64),
        "agent": torch.zeros(N, dtype=torch.int64),
        "role": torch.zeros(N, dtype=torch.int64),
        "speaker": torch.zeros(N, dtype=torch.int64),
    }, [N])
    for k, v in (extra or {}).items():
        td[k] = v
    return td


def all_states(n_states: int, **ids) -> TensorDict:
    """One row per state (one-hot), for reading off the greedy policy."""
    eye = torch.eye(n_states)
    td = TensorDict({"observation": eye, ("next", "observation"): eye}, [n_states])
    for k, v in ids.items():
        td[k] = torch.full((n_states,), v, dtype=torch.int64)
    return td


def two_goal_line_mdp(n_states: int = 5, near_reward: float = 0.7, far_reward: float = 1.0):
    """A line whose optimal action depends on the state: action 0 moves left, action 1 right.
    Taking action 0 at the left end pays ``near_reward`` per step (and stays), action 1 at the
    right end pays ``far_reward`` (and stays); nothing else pays. Near the left end the smaller,
    closer reward is worth more (go left), further right the larger one (go right).
    Deterministic. Returns (P [S, A, S], R [S, A])."""
    S, A = n_states, 2
    P = np.zeros((S, A, S))
    R = np.zeros((S, A))
    for s in range(S):
        P[s, 0, max(s - 1, 0)] = 1.0
        P[s, 1, min(s + 1, S - 1)] = 1.0
    R[0, 0] = near_reward
    R[S - 1, 1] = far_reward
    return P, R


def cql_fixed_point(td: TensorDict, n_states: int, n_actions: int, gamma: float, alpha: float,
                    steps: int = 20_000, lr: float = 0.5) -> np.ndarray:
    """The tabular fixed point of discrete CQL as the training loop optimises it, on ``td``.

    The loss is ``loss_qvalue + alpha * loss_cql`` with torchrl's ``DiscreteCQLLoss``:
    ``loss_qvalue = 0.5 * mean smooth_l1(Q(s, a), y)`` with the target
    ``y = r + gamma * max_a' Q_target(s', a')`` and ``loss_cql = mean[logsumexp_a Q(s, a) -
    Q(s, a_logged)]``. With a table ``Q`` and ``Q_target = Q`` at convergence, the gradient in
    ``Q(s, a)`` of the expected loss is (``w(s, a)`` the data's frequency of ``(s, a)``,
    ``w(s)`` of ``s``, ``pi = softmax Q(s, .)``)::

        0.5 * sum_{tuples (s, a)} clip(Q(s, a) - y, -1, 1) / N + alpha * (w(s) pi(a|s) - w(s, a))

    and the fixed point is where it vanishes, i.e. (inside the quadratic zone)
    ``Q(s, a) = E[y | s, a] - 2 alpha (pi(a|s) / mu(a|s) - 1)``: the conservative term lowers
    the actions the data rarely takes (``mu < pi``) and raises the frequent ones. Solved by
    preconditioned gradient descent on the table (each state's step divided by ``w(s)``).
    """
    s = td["observation"].argmax(-1).numpy()
    a = td["action"].numpy()
    s2 = td["next", "observation"].argmax(-1).numpy()
    r = td["next", "reward"].squeeze(-1).numpy().astype(np.float64)
    alive = 1.0 - td["next", "terminated"].squeeze(-1).numpy().astype(np.float64)
    N = len(s)
    w = np.zeros((n_states, n_actions))
    np.add.at(w, (s, a), 1.0 / N)
    ws = w.sum(1, keepdims=True)
    assert (ws > 0).all(), "every state must be covered"
    Q = np.zeros((n_states, n_actions))
    for _ in range(steps):
        y = r + gamma * alive * Q[s2].max(-1)
        g = np.zeros_like(Q)
        np.add.at(g, (s, a), 0.5 * np.clip(Q[s, a] - y, -1.0, 1.0) / N)
        pi = np.exp(Q - Q.max(1, keepdims=True))
        pi /= pi.sum(1, keepdims=True)
        g += alpha * (ws * pi - w)
        Q -= lr * g / ws
        if np.abs(g).max() < 1e-13:
            break
    return Q
