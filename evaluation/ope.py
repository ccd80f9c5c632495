"""Importance-sampling off-policy evaluation (paper eq. 3 and the estimators around it).

Two layers:

* **Pure estimators** on ``[n_windows, T]`` tensors of rewards and of the evaluation- and
  behaviour-policy probabilities of the *taken* actions: :func:`step_wis` (exactly eq. 3),
  :func:`per_decision_is`, :func:`ordinary_is`, :func:`weighted_is` (trajectory-wise WIS),
  :func:`behaviour_value` and :func:`effective_sample_size`. They are the reference the
  golden-value tests pin down.
* **Windowed statistics** over whole test folds: :func:`make_windows` finds every window of
  length T shifted by one frame inside each agent's trajectory, and
  :func:`window_statistics` streams over the T steps (never over windows), computing the
  importance weights of all windows at once from *cumulative* log-ratios,
  ``log rho_t^(s) = C[s + t + 1] - C[s]`` with ``C = cumsum(log pi_e - log pi_b)``. It keeps
  per-group (dialog) sums, so :func:`estimates` evaluates every estimator, and the bootstrap
  re-evaluates them for resampled dialogs, with a matrix product.

Numerics: all weights are computed in float64 and in log space. For every step t the weights
of all windows are rescaled by ``exp(-max_i log rho_t^(i))`` before summing; self-normalised
estimators (step-WIS, WIS) are invariant to that scale, the unnormalised ones (PDIS, OIS)
multiply it back in log space. A zero evaluation-policy probability on a taken action makes
that window's weight exactly 0 from that step on (tracked with a cumulative zero count, so no
``-inf - -inf`` ever appears). Behaviour probabilities must be > 0 (the behaviour model
smooths and clips them); a 0 raises. If, at some step, every window has weight 0, step-WIS
has no support there: that step contributes 0 and is counted in the diagnostics.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = [
    "evaluation_policy_probs",
    "taken_probs",
    "log_importance_weights",
    "step_wis",
    "per_decision_is",
    "ordinary_is",
    "weighted_is",
    "behaviour_value",
    "effective_sample_size",
    "Windows",
    "make_windows",
    "gather_windows",
    "window_log_weights",
    "WindowStats",
    "window_statistics",
    "estimates",
    "ESTIMATORS",
]

#: Names of the estimators :func:`estimates` returns, in report order.
ESTIMATORS: tuple[str, ...] = ("step_wis", "per_decision_is", "ordinary_is", "weighted_is", "behaviour")


# --------------------------------------------------------------------------------------------
# evaluation policy
# --------------------------------------------------------------------------------------------
def evaluation_policy_probs(q: Tensor, greedy_prob: float = 0.9, dtype: torch.dtype = torch.float64) -> Tensor:
    """The paper's evaluation policy: ``greedy_prob`` on argmax Q, the rest spread evenly.

    Args:
        q: ``[N, A]`` Q-values, ``A >= 2``. Ties go to the lowest action index (torch argmax).
        greedy_prob: probability of the greedy action (paper: 0.9); every other action gets
            ``(1 - greedy_prob) / (A - 1)``.
        dtype: float64 by default, so 0.1 stays 0.1 inside the importance weights.

    Returns:
        ``[N, A]`` probabilities (rows sum to 1).

    Raises:
        ValueError: if any Q-value is NaN or inf (the message counts the rows).

    Examples:
        >>> evaluation_policy_probs(torch.tensor([[0.0, 1.0, 0.5]]), 0.9).round(decimals=6).tolist()
        [[0.05, 0.9, 0.05]]
    """
    if q.ndim != 2 or q.shape[1] < 2:
        raise ValueError(f"q must be [N, A] with A >= 2 actions, got shape {tuple(q.shape)}")
    if not 0.0 <= greedy_prob <= 1.0:
        raise ValueError(f"greedy_prob must be in [0, 1], got {greedy_prob}")
    # argmax treats NaN as the maximum, so a diverged network would silently become a valid policy
    bad = ~torch.isfinite(q).all(1)
    if bool(bad.any()):
        first = int(torch.nonzero(bad)[0, 0])
        raise ValueError(
            f"Q-values are non-finite (NaN or inf) in {int(bad.sum())} of {q.shape[0]} rows "
            f"(first: row {first}); the evaluation policy is undefined there (diverged network?)"
        )
    n_actions = q.shape[1]
    probs = torch.full(q.shape, (1.0 - greedy_prob) / (n_actions - 1), dtype=dtype)
    probs.scatter_(1, q.argmax(1, keepdim=True).cpu(), greedy_prob)
    return probs


def taken_probs(probs: Tensor, actions: Tensor) -> Tensor:
    """``probs[i, actions[i]]`` as a ``[N]`` tensor (probability of the logged action)."""
    actions = actions.reshape(-1).long()
    if actions.numel() and (actions.min() < 0 or actions.max() >= probs.shape[1]):
        raise ValueError(
            f"logged actions must be in [0, {probs.shape[1]}), got range "
            f"[{int(actions.min())}, {int(actions.max())}]"
        )
    return probs.gather(1, actions[:, None]).squeeze(1)


# --------------------------------------------------------------------------------------------
# pure estimators on [n_windows, T]
# --------------------------------------------------------------------------------------------
def _check_inputs(rewards: Tensor, pi_e: Tensor, pi_b: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    if not (rewards.shape == pi_e.shape == pi_b.shape) or rewards.ndim != 2:
        raise ValueError(
            "rewards, pi_e and pi_b must all be [n_windows, T]; got "
            f"{tuple(rewards.shape)}, {tuple(pi_e.shape)}, {tuple(pi_b.shape)}"
        )
    if rewards.shape[0] == 0 or rewards.shape[1] == 0:
        raise ValueError(f"need at least one window of at least one step, got {tuple(rewards.shape)}")
    r, e, b = (x.detach().to(torch.float64) for x in (rewards, pi_e, pi_b))
    if not torch.isfinite(r).all():
        raise ValueError("rewards contain NaN or inf")
    if ((e < 0) | (e > 1) | ~torch.isfinite(e)).any():
        raise ValueError("pi_e must be probabilities in [0, 1]")
    if ((b <= 0) | (b > 1) | ~torch.isfinite(b)).any():
        raise ValueError(
            "pi_b must be in (0, 1]: a zero behaviour probability on a logged action makes "
            "importance weights undefined; smooth or clip the behaviour policy"
        )
    return r, e, b


def log_importance_weights(pi_e: Tensor, pi_b: Tensor) -> Tensor:
    """Cumulative log importance weights ``log rho_t = sum_{k<=t} log pi_e_k - log pi_b_k``.

    Args:
        pi_e, pi_b: ``[n, T]`` probabilities of the taken actions (``pi_b > 0``).

    Returns:
        ``[n, T]`` float64; ``-inf`` from the first step where ``pi_e = 0`` on.
    """
    e = pi_e.to(torch.float64)
    b = pi_b.to(torch.float64)
    # log(0) = -inf and -inf + finite = -inf, so the cumulative sum never produces NaN here.
    return torch.cumsum(torch.log(e) - torch.log(b), dim=1)


def _scaled(logw: Tensor) -> tuple[Tensor, Tensor]:
    """Column-wise rescaled weights ``exp(logw - max)`` and the per-column log scale."""
    m = logw.max(dim=0).values
    m_safe = torch.where(torch.isfinite(m), m, torch.zeros_like(m))
    return torch.exp(logw - m_safe), m


def _discounts(T: int, gamma: float) -> Tensor:
    return torch.full((T,), float(gamma), dtype=torch.float64).pow(torch.arange(T, dtype=torch.float64))


def _times_exp(log_scale: Tensor, x: Tensor) -> Tensor:
    """``exp(log_scale) * x`` that is 0 (not NaN) where x == 0 or log_scale == -inf."""
    out = torch.exp(log_scale.clamp(max=709.0)) * x
    out = torch.where(log_scale > 709.0, torch.sign(x) * torch.exp(log_scale + torch.log(x.abs())), out)
    return torch.where(x == 0, torch.zeros_like(out), out)


def step_wis(rewards: Tensor, pi_e: Tensor, pi_b: Tensor, gamma: float) -> Tensor:
    """Step-wise weighted importance sampling, exactly paper eq. 3.

    ``V = sum_i sum_t gamma^t (rho_t^(i) / sum_j rho_t^(j)) r_t^(i)`` with
    ``rho_t = prod_{k<=t} pi_e(a_k|s_k) / pi_b(a_k|s_k)``. A step where every weight is 0
    (no window supported by pi_e) contributes 0.

    Args:
        rewards: ``[n_windows, T]`` rewards ``r_t`` of each window.
        pi_e: ``[n_windows, T]`` evaluation-policy probability of the taken action.
        pi_b: ``[n_windows, T]`` behaviour-policy probability of the taken action (> 0).
        gamma: discount factor.

    Returns:
        0-d float64 tensor.

    Examples:
        >>> r = torch.tensor([[1.0, 1.0], [0.0, 2.0]])
        >>> e = torch.tensor([[0.5, 0.5], [0.5, 0.5]]); b = torch.full((2, 2), 0.5)
        >>> float(step_wis(r, e, b, 1.0))  # pi_e = pi_b: the on-policy mean return
        2.0
    """
    r, e, b = _check_inputs(rewards, pi_e, pi_b)
    w, _ = _scaled(log_importance_weights(e, b))
    den = w.sum(0)
    num = (w * r).sum(0)
    per_step = torch.where(den > 0, num / torch.where(den > 0, den, torch.ones_like(den)), torch.zeros_like(den))
    return (_discounts(r.shape[1], gamma) * per_step).sum()


def per_decision_is(rewards: Tensor, pi_e: Tensor, pi_b: Tensor, gamma: float) -> Tensor:
    """Per-decision importance sampling: ``(1/n) sum_i sum_t gamma^t rho_t^(i) r_t^(i)``.

    Args and Returns as :func:`step_wis`.

    Examples:
        >>> r = torch.tensor([[1.0, 1.0]]); e = torch.tensor([[1.0, 1.0]]); b = torch.full((1, 2), 0.5)
        >>> float(per_decision_is(r, e, b, 1.0))  # 2 * 1 + 4 * 1
        6.0
    """
    r, e, b = _check_inputs(rewards, pi_e, pi_b)
    w, m = _scaled(log_importance_weights(e, b))
    per_step = _times_exp(m, (w * r).sum(0) / r.shape[0])
    return (_discounts(r.shape[1], gamma) * per_step).sum()


def ordinary_is(rewards: Tensor, pi_e: Tensor, pi_b: Tensor, gamma: float) -> Tensor:
    """Ordinary (trajectory-wise) importance sampling: ``(1/n) sum_i rho_{T-1}^(i) G^(i)``,
    ``G^(i) = sum_t gamma^t r_t^(i)``.

    Args and Returns as :func:`step_wis`.
    """
    r, e, b = _check_inputs(rewards, pi_e, pi_b)
    logw_final = log_importance_weights(e, b)[:, -1:]
    w, m = _scaled(logw_final)
    ret = (r * _discounts(r.shape[1], gamma)).sum(1)
    return _times_exp(m[0], (w[:, 0] * ret).sum() / r.shape[0])


def weighted_is(rewards: Tensor, pi_e: Tensor, pi_b: Tensor, gamma: float) -> Tensor:
    """Trajectory-wise weighted IS: ``sum_i rho_{T-1}^(i) G^(i) / sum_j rho_{T-1}^(j)``
    (0 if every final weight is 0).

    Args and Returns as :func:`step_wis`.
    """
    r, e, b = _check_inputs(rewards, pi_e, pi_b)
    w, _ = _scaled(log_importance_weights(e, b)[:, -1:])
    ret = (r * _discounts(r.shape[1], gamma)).sum(1)
    den = w[:, 0].sum()
    if den == 0:
        return torch.zeros((), dtype=torch.float64)
    return (w[:, 0] * ret).sum() / den


def behaviour_value(rewards: Tensor, gamma: float) -> Tensor:
    """The behaviour policy's own value: the mean discounted return of the windows.

    Examples:
        >>> float(behaviour_value(torch.tensor([[1.0, 1.0], [0.0, 2.0]]), 0.5))  # (1.5 + 1) / 2
        1.25
    """
    if rewards.ndim != 2 or rewards.numel() == 0:
        raise ValueError(f"rewards must be a non-empty [n_windows, T] tensor, got {tuple(rewards.shape)}")
    r = rewards.detach().to(torch.float64)
    return (r * _discounts(r.shape[1], gamma)).sum(1).mean()


def effective_sample_size(pi_e: Tensor, pi_b: Tensor) -> Tensor:
    """Kish effective sample size per step, ``(sum_i rho_t^(i))^2 / sum_i (rho_t^(i))^2``.

    Returns ``[T]`` float64 (0 where every weight is 0); it equals n when all weights agree.
    """
    dummy = torch.zeros_like(pi_e, dtype=torch.float64)
    _, e, b = _check_inputs(dummy, pi_e, pi_b)
    w, _ = _scaled(log_importance_weights(e, b))
    s1, s2 = w.sum(0), (w * w).sum(0)
    return torch.where(s2 > 0, s1 * s1 / torch.where(s2 > 0, s2, torch.ones_like(s2)), torch.zeros_like(s2))


# --------------------------------------------------------------------------------------------
# windows over whole trajectories
# --------------------------------------------------------------------------------------------
@dataclass
class Windows:
    """Every window of ``horizon`` consecutive frames inside one trajectory, shifted by one.

    Attributes:
        order: ``[N]`` permutation that sorts the input rows by (episode, frame); window
            positions below index the *sorted* sequence.
        starts: ``[n_windows]`` sorted-sequence position of each window's first frame.
        horizon: window length T.
        group: ``[n_windows]`` dense group index (0..G-1) of each window, the bootstrap unit.
        group_ids: ``[G]`` original group id (e.g. the dialog index) of each dense index.
        n_segments: contiguous runs of frames (an episode with a gap in ``frame`` is split).
        n_short_segments: runs shorter than T, which give no window.
    """

    order: Tensor
    starts: Tensor
    horizon: int
    group: Tensor
    group_ids: Tensor
    n_segments: int
    n_short_segments: int

    @property
    def n_windows(self) -> int:
        return int(self.starts.numel())

    @property
    def n_groups(self) -> int:
        return int(self.group_ids.numel())


def make_windows(episode: Tensor, frame: Tensor, horizon: int, group: Tensor | None = None) -> Windows:
    """Find all length-``horizon`` windows, shifted by one frame, within each trajectory.

    Rows may come in any order; they are sorted by (episode, frame). A jump in ``frame``
    inside an episode ends a contiguous run (windows never bridge a gap).

    Args:
        episode: ``[N]`` trajectory id per row (one per (dialog, agent)).
        frame: ``[N]`` frame index per row.
        horizon: window length T >= 1.
        group: ``[N]`` bootstrap-unit id per row (the dialog); defaults to ``episode``.

    Returns:
        :class:`Windows`.

    Examples:
        >>> w = make_windows(torch.tensor([0, 0, 0, 1, 1]), torch.tensor([0, 1, 2, 0, 1]), 2)
        >>> w.starts.tolist(), w.group.tolist()
        ([0, 1, 3], [0, 0, 1])
    """
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    episode = episode.reshape(-1).long()
    frame = frame.reshape(-1).long()
    if episode.shape != frame.shape:
        raise ValueError(f"episode and frame must have the same length, got {episode.numel()} and {frame.numel()}")
    group = episode if group is None else group.reshape(-1).long()
    n = episode.numel()
    if n == 0:
        raise ValueError("no rows to build windows from")
    # Stable two-key sort: by frame, then (stably) by episode.
    order = torch.argsort(frame, stable=True)
    order = order[torch.argsort(episode[order], stable=True)]
    ep, fr, gr = episode[order], frame[order], group[order]
    new_run = torch.ones(n, dtype=torch.bool)
    new_run[1:] = (ep[1:] != ep[:-1]) | (fr[1:] != fr[:-1] + 1)
    if n > 1 and bool(((ep[1:] == ep[:-1]) & (fr[1:] == fr[:-1])).any()):
        raise ValueError("duplicate (episode, frame) rows: each frame of a trajectory must appear once")
    run_id = torch.cumsum(new_run.long(), 0) - 1
    run_start = torch.nonzero(new_run).squeeze(1)
    run_len = torch.diff(torch.cat([run_start, torch.tensor([n])]))
    # Position p starts a window iff its run continues for at least `horizon` frames from p.
    remaining = run_start[run_id] + run_len[run_id] - torch.arange(n)
    starts = torch.nonzero(remaining >= horizon).squeeze(1)
    group_ids, dense = torch.unique(gr[starts], return_inverse=True)
    return Windows(
        order=order,
        starts=starts,
        horizon=int(horizon),
        group=dense.reshape(-1),
        group_ids=group_ids,
        n_segments=int(run_start.numel()),
        n_short_segments=int((run_len < horizon).sum()),
    )


def gather_windows(x_sorted: Tensor, windows: Windows) -> Tensor:
    """Materialise ``[n_windows, T]`` from a per-row tensor already in ``windows.order``."""
    idx = windows.starts[:, None] + torch.arange(windows.horizon)[None, :]
    return x_sorted[idx]


def _cumulative_log_ratio(pi_e_sorted: Tensor, pi_b_sorted: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    e = pi_e_sorted.detach().reshape(-1).to(torch.float64)
    b = pi_b_sorted.detach().reshape(-1).to(torch.float64)
    if ((b <= 0) | (b > 1) | ~torch.isfinite(b)).any():
        raise ValueError("pi_b must be in (0, 1] on every logged action (smooth or clip the behaviour policy)")
    if ((e < 0) | (e > 1) | ~torch.isfinite(e)).any():
        raise ValueError("pi_e must be probabilities in [0, 1]")
    zero = e == 0
    log_ratio = torch.where(zero, torch.zeros_like(e), torch.log(e)) - torch.log(b)
    c = torch.cat([torch.zeros(1, dtype=torch.float64), torch.cumsum(log_ratio, 0)])
    z = torch.cat([torch.zeros(1, dtype=torch.long), torch.cumsum(zero.long(), 0)])
    return c, z, log_ratio


def window_log_weights(pi_e_sorted: Tensor, pi_b_sorted: Tensor, windows: Windows) -> Tensor:
    """``[n_windows, T]`` log rho from cumulative log-ratios (vectorised, no loop).

    ``log rho_t^(s) = C[s + t + 1] - C[s]``, ``-inf`` where a ``pi_e = 0`` lies in
    ``[s, s + t]``. Inputs are per-row, already in ``windows.order``.
    """
    c, z, _ = _cumulative_log_ratio(pi_e_sorted, pi_b_sorted)
    s = windows.starts[:, None]
    idx = s + torch.arange(windows.horizon)[None, :] + 1
    logw = c[idx] - c[s]
    return logw.masked_fill((z[idx] - z[s]) > 0, float("-inf"))


@dataclass
class WindowStats:
    """Per-group, per-step sufficient statistics of every estimator.

    Weights at step t are stored rescaled by ``exp(-log_scale[t])``.

    Attributes:
        gamma, horizon: as used.
        log_scale: ``[T]`` common log scale of step t's weights (about the log of their sum;
            ``-inf`` where every weight is 0).
        w: ``[G, T]`` sum of rescaled rho_t over the group's windows.
        wr: ``[G, T]`` sum of rescaled rho_t * r_t.
        w2: ``[G, T]`` sum of squared rescaled rho_t (effective sample size).
        r: ``[G, T]`` sum of r_t (the behaviour policy's own value).
        n: ``[G]`` number of windows.
        w_ret: ``[G]`` sum of rescaled rho_{T-1} * G (discounted window return).
        final_log_weights: ``[n_windows]`` log rho_{T-1} of every window (weight diagnostics).
    """

    gamma: float
    horizon: int
    log_scale: Tensor
    w: Tensor
    wr: Tensor
    w2: Tensor
    r: Tensor
    n: Tensor
    w_ret: Tensor
    final_log_weights: Tensor


#: Largest spread (nats) of the cumulative log-ratio inside one chunk for the factorised path:
#: weights are exp(C[q] - C[p]) = exp(ref) * u[p] * v[q] with u, v in [exp(-300), 1], so no
#: product underflows (exp(-600) > 1e-308) and none overflows.
_FACTOR_RANGE = 300.0


def _chunk_factorised(cs: Tensor, r_seq: Tensor, T: int) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor] | None:
    """Per-step sums over the K windows of a zero-free chunk as matrix-vector products.

    ``cs`` = C[a .. b + T - 1] (K + T values), ``r_seq`` = r[a .. b + T - 2]. The linear
    trend beta of C is removed first: ``C[q] - C[p] = beta (q - p) + (D[q] - D[p])`` and
    ``q - p = t + 1`` depends on the step only, so ``exp(D[q] - D[p])`` factorises without the
    drift inflating the spread. Returns per-step (scale [T], W, WR, W2) and the final-step
    weights [K] (same scale), or ``None`` if the detrended spread exceeds ``_FACTOR_RANGE``.
    """
    K = cs.numel() - T
    n = cs.numel()
    beta = (cs[-1] - cs[0]) / (n - 1)
    d = cs - beta * torch.arange(n, dtype=torch.float64)
    if float(d.max() - d.min()) > _FACTOR_RANGE:
        return None
    dmin = d[:K].min()
    dmax = d[1:].max()
    u = torch.exp(dmin - d[:K])
    v = torch.exp(d[1:] - dmax)  # v[j] <-> C[a + 1 + j]
    W = u @ v.unfold(0, T, 1)  # [K, T] Hankel view: v[p + t]
    WR = u @ (v * r_seq).unfold(0, T, 1)
    W2 = (u * u) @ (v * v).unfold(0, T, 1)
    scale = (dmax - dmin) + beta * torch.arange(1, T + 1, dtype=torch.float64)
    return scale, W, WR, W2, u * v[T - 1 : T - 1 + K]


def _chunk_stepwise(cs: Tensor, zs: Tensor, r_seq: Tensor, T: int) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """The same sums by an exact loop over steps (chunks with pi_e = 0 or a wide spread)."""
    K = cs.numel() - T
    c0, z0 = cs[:K], zs[:K]
    scale = torch.empty(T, dtype=torch.float64)
    W, WR, W2 = (torch.empty(T, dtype=torch.float64) for _ in range(3))
    w = torch.zeros(K, dtype=torch.float64)
    for t in range(T):
        logw = cs[t + 1 : t + 1 + K] - c0
        logw.masked_fill_((zs[t + 1 : t + 1 + K] - z0) > 0, float("-inf"))
        m = logw.max()
        if torch.isfinite(m):
            w = torch.exp(logw - m)
            scale[t] = m
        else:
            w = torch.zeros(K, dtype=torch.float64)
            scale[t] = 0.0
        r_t = r_seq[t : t + K]
        W[t], WR[t], W2[t] = w.sum(), (w * r_t).sum(), (w * w).sum()
    return scale, W, WR, W2, w


def window_statistics(
    rewards: Tensor,
    pi_e: Tensor,
    pi_b: Tensor,
    windows: Windows,
    gamma: float,
    *,
    block_elems: int = 1 << 19,
    factorise: bool = True,
    num_threads: int | None = None,
) -> WindowStats:
    """Accumulate :class:`WindowStats` over all windows from the cumulative log-ratio.

    Windows are processed in chunks of consecutive starts (one trajectory, one dialog). The
    weight of window p at step t is ``exp(C[p + t + 1] - C[p])``; inside a chunk it factorises
    as ``exp(ref) * u[p] * v[p + t]``, so the per-step sums over the chunk's windows are
    matrix-vector products with the unfolded (Hankel) view of ``v``: no Python loop over
    windows, and none over steps (after removing the chunk's linear trend of C, which only
    rescales each step). A chunk whose detrended spread exceeds 300 nats is halved until it
    fits; chunks containing a ``pi_e = 0`` action, or still too wide at 64 windows, use an
    exact per-step loop instead. Chunk results are
    merged with a running per-step log scale (as in a streaming log-sum-exp), so nothing
    overflows whatever T is.

    Args:
        rewards, pi_e, pi_b: ``[N]`` per-row reward and taken-action probabilities, in the
            *original* row order (``windows.order`` is applied here).
        windows: from :func:`make_windows` on the same rows.
        gamma: discount factor.
        block_elems: window-steps per chunk (``chunk = block_elems // T`` windows), which
            bounds memory and keeps the working set in cache.
        factorise: use the matrix-vector path where it is safe (``False`` = per-step loop
            everywhere, the reference the tests compare against).
        num_threads: torch intra-op threads during the call (restored after); ``None``
            keeps the current setting. The kernels are many small matrix-vector products,
            which OpenMP oversubscription on a shared machine slows down badly.

    Returns:
        :class:`WindowStats`.
    """
    if num_threads is not None and num_threads != torch.get_num_threads():
        saved = torch.get_num_threads()
        torch.set_num_threads(num_threads)
        try:
            return window_statistics(rewards, pi_e, pi_b, windows, gamma, block_elems=block_elems, factorise=factorise)
        finally:
            torch.set_num_threads(saved)
    if windows.n_windows == 0:
        raise ValueError(
            f"no window of length {windows.horizon} fits in any trajectory "
            f"({windows.n_segments} runs, all shorter): lower ope.horizon"
        )
    order = windows.order
    n_rows = order.numel()
    if rewards.numel() != n_rows or pi_e.numel() != n_rows or pi_b.numel() != n_rows:
        raise ValueError(f"rewards, pi_e and pi_b must have one entry per row ({n_rows}) of the windows")
    rew = rewards.detach().reshape(-1).to(torch.float64)[order].contiguous()
    if not torch.isfinite(rew).all():
        raise ValueError("rewards contain NaN or inf")
    c, z, _ = _cumulative_log_ratio(pi_e.reshape(-1)[order], pi_b.reshape(-1)[order])
    T, G = windows.horizon, windows.n_groups
    starts, group = windows.starts, windows.group
    nw = starts.numel()
    disc = _discounts(T, gamma)
    f64 = dict(dtype=torch.float64)
    R = torch.full((T,), float("-inf"), **f64)  # running per-step log scale
    acc = {k: torch.zeros(G, T, **f64) for k in ("w", "wr", "w2")}
    acc_r = torch.zeros(G, T, **f64)
    w_ret = torch.zeros(G, **f64)
    # Chunks: runs of consecutive starts of one group, cut every `block` windows.
    brk = torch.ones(nw, dtype=torch.bool)
    brk[1:] = (starts[1:] != starts[:-1] + 1) | (group[1:] != group[:-1])
    run_first = torch.nonzero(brk).squeeze(1).tolist()
    run_end = [*run_first[1:], nw]
    block = max(1, block_elems // T)
    cuts = [(i, min(i + block, e)) for f, e in zip(run_first, run_end) for i in range(f, e, block)]
    cuts.reverse()
    s_list, g_list = starts.tolist(), group.tolist()
    while cuts:
        i0, i1 = cuts.pop()
        a, k = s_list[i0], i1 - i0
        g = g_list[i0]
        cs = c[a : a + k + T]
        r_seq = rew[a : a + k + T - 1]
        zero_free = bool(z[a + k + T - 1] == z[a])
        res = _chunk_factorised(cs, r_seq, T) if (factorise and zero_free) else None
        if res is None and factorise and zero_free and k >= 64:
            # too wide a spread for one factorisation: halve the chunk and retry
            mid = i0 + k // 2
            cuts.extend([(mid, i1), (i0, mid)])
            continue
        scale, W, WR, W2, w_last = res if res is not None else _chunk_stepwise(cs, z[a : a + k + T], r_seq, T)
        cr = torch.cat([torch.zeros(1, **f64), torch.cumsum(r_seq, 0)])
        acc_r[g] += cr[k : k + T] - cr[:T]  # sum over the chunk's windows of r[p + t]
        total = torch.where(W > 0, scale + torch.log(torch.where(W > 0, W, torch.ones_like(W))), torch.full_like(W, float("-inf")))
        R_new = torch.maximum(R, total)
        ok = torch.isfinite(R_new)
        ref = torch.where(ok, R_new, torch.zeros_like(R_new))
        k_old = torch.where(ok, torch.exp(R - ref), torch.zeros_like(ref))
        k_new = torch.where(ok & (W > 0), torch.exp(scale - ref), torch.zeros_like(ref))
        for key, val, kk_old, kk_new in (("w", W, k_old, k_new), ("wr", WR, k_old, k_new), ("w2", W2, k_old * k_old, k_new * k_new)):
            acc[key].mul_(kk_old)
            acc[key][g] += kk_new * val
        w_ret.mul_(k_old[-1])
        returns = r_seq.unfold(0, T, 1) @ disc  # discounted return of each window of the chunk
        w_ret[g] += k_new[-1] * (w_last @ returns)
        R = R_new
    final = c[starts + T] - c[starts]
    final = final.masked_fill((z[starts + T] - z[starts]) > 0, float("-inf"))
    return WindowStats(
        gamma=float(gamma),
        horizon=T,
        log_scale=R,
        w=acc["w"],
        wr=acc["wr"],
        w2=acc["w2"],
        r=acc_r,
        n=torch.bincount(group, minlength=G).to(torch.float64),
        w_ret=w_ret,
        final_log_weights=final,
    )


def estimates(stats: WindowStats, counts: Tensor | None = None) -> dict[str, Tensor]:
    """Every estimator from :class:`WindowStats`, for one or many group multiplicities.

    Args:
        stats: from :func:`window_statistics`.
        counts: ``[G]`` or ``[B, G]`` multiplicity of each group (a bootstrap resample);
            None = every group once (the point estimate).

    Returns:
        ``{name: value}`` for :data:`ESTIMATORS`, plus ``"ess"`` (``[T]`` or ``[B, T]``) and
        ``"unsupported_steps"``; values are 0-d (or ``[B]``) float64. A resample with no window
        gives NaN; step-WIS steps and trajectory WIS without support (every weight 0) give 0,
        like the pure functions.
    """
    single = counts is None or counts.ndim == 1
    c = torch.ones(1, stats.n.numel(), dtype=torch.float64) if counts is None else counts.to(torch.float64)
    if c.ndim == 1:
        c = c[None, :]
    disc = _discounts(stats.horizon, stats.gamma)
    n = c @ stats.n  # [B]
    W, WR, W2, R = c @ stats.w, c @ stats.wr, c @ stats.w2, c @ stats.r  # [B, T]
    ok = W > 0
    wis_t = torch.where(ok, WR / torch.where(ok, W, torch.ones_like(W)), torch.zeros_like(W))
    n_safe = torch.where(n > 0, n, torch.full_like(n, float("nan")))
    out = {
        "step_wis": (wis_t * disc).sum(1),
        "per_decision_is": (_times_exp(stats.log_scale[None, :], WR) * disc).sum(1) / n_safe,
        "ordinary_is": _times_exp(stats.log_scale[-1], c @ stats.w_ret) / n_safe,
        # 0 when every final weight is 0, as the pure weighted_is and docs/evaluation.md say
        "weighted_is": torch.where(
            W[:, -1] > 0, (c @ stats.w_ret) / torch.where(W[:, -1] > 0, W[:, -1], torch.ones_like(n)), torch.zeros_like(n)
        ),
        "behaviour": (R * disc).sum(1) / n_safe,
        "ess": torch.where(W2 > 0, W * W / torch.where(W2 > 0, W2, torch.ones_like(W2)), torch.zeros_like(W2)),
        "unsupported_steps": (~ok).sum(1).to(torch.float64),
    }
    for name in ("step_wis", "weighted_is"):
        out[name] = torch.where(n > 0, out[name], torch.full_like(n, float("nan")))
    if single:
        out = {k: v[0] for k, v in out.items()}
    return out
