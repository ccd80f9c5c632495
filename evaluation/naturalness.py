"""Naturalness of generated backchannels (paper Sec. IV-C, Table III), per backchannel type.

Run the greedy policy over the test states, cut each agent's per-frame actions into contiguous
segments of each backchannel type, and compare their durations with the human's (the logged
actions of the same test fold):

* duration mean, max, std (population, ddof = 0), median and IQR (q75 - q25);
* count, rate (segments per minute of test time) and occupancy (fraction of frames active);
* the symmetric KL divergence between the two duration histograms.

Histogram: bins of ``bin_width_s`` from 0 to ``max_duration_s`` plus one overflow bin for
longer segments, so both histograms share the same support whatever the policy does (an NFQ
laugh of 198 s lands in the overflow bin instead of stretching the bins). Each bin gets a
pseudo-count ``smoothing`` before normalising, so KL stays finite when one side has an empty
bin. ``symmetric="sum"`` reports KL(p||q) + KL(q||p) (Jeffreys), ``"mean"`` half of it. If
either side has no segment at all, KL is NaN (a histogram of nothing is not a distribution).

A segment of frames ``t0..t1`` spans ``[t0 * hop, (t1 + 1) * hop)`` (``dyad.timebase``).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor

from evaluation.config import NaturalnessConfig

__all__ = ["run_length_segments", "duration_stats", "duration_histogram", "symmetric_kl", "naturalness"]


def run_length_segments(actions: np.ndarray, hop_s: float, n_actions: int | None = None) -> dict[int, np.ndarray]:
    """Contiguous runs of each non-zero action in one trajectory.

    The same contract as ``ActionSpace.segments`` (which is keyed by name); this version is
    keyed by action index and used when no action space object is at hand.

    Args:
        actions: ``(T,)`` int per-frame actions of one contiguous trajectory (0 = none).
        hop_s: frame hop in seconds.
        n_actions: action-space size (so absent types still get an empty array).

    Returns:
        ``{action: (k, 2) float64 [start, end) seconds}`` for every action >= 1.

    Examples:
        >>> run_length_segments(np.array([0, 1, 1, 0, 1]), 0.5)[1].tolist()
        [[0.5, 1.5], [2.0, 2.5]]
    """
    a = np.asarray(actions).reshape(-1).astype(np.int64)
    n_act = int(n_actions if n_actions is not None else (a.max() + 1 if a.size else 1))
    out: dict[int, np.ndarray] = {}
    if a.size == 0:
        return {k: np.zeros((0, 2)) for k in range(1, n_act)}
    change = np.flatnonzero(np.diff(a)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [a.size]])  # exclusive frame index
    vals = a[starts]
    for k in range(1, n_act):
        sel = vals == k
        # rounded like ActionSpace.segments: 10 * 0.025 is 0.25, not 0.25000000000000006
        out[k] = np.round(np.stack([starts[sel] * hop_s, ends[sel] * hop_s], 1).astype(np.float64).reshape(-1, 2), 9)
    return out


def duration_stats(durations: np.ndarray, total_seconds: float, active_seconds: float | None = None) -> dict[str, float]:
    """Summary of segment durations (population std, ddof = 0).

    Examples:
        >>> s = duration_stats(np.array([1.0, 2.0, 3.0, 10.0]), 120.0)
        >>> s["mean"], s["max"], s["iqr"], s["rate"]  # iqr = 4.75 - 1.75; 4 segments / 2 min
        (4.0, 10.0, 3.0, 2.0)
    """
    d = np.asarray(durations, dtype=np.float64).reshape(-1)
    nan = float("nan")
    active = float(d.sum()) if active_seconds is None else float(active_seconds)
    out = {
        "count": float(d.size),
        "rate": float(d.size / (total_seconds / 60.0)) if total_seconds > 0 else nan,
        "occupancy": active / total_seconds if total_seconds > 0 else nan,
        "mean": float(d.mean()) if d.size else nan,
        "max": float(d.max()) if d.size else nan,
        "std": float(d.std(ddof=0)) if d.size else nan,
        "median": float(np.median(d)) if d.size else nan,
        "iqr": float(np.subtract(*np.percentile(d, [75, 25]))) if d.size else nan,
    }
    return out


def histogram_edges(cfg: NaturalnessConfig) -> np.ndarray:
    """Bin edges: ``0, w, 2w, ..., max_duration_s, inf`` (last bin = overflow)."""
    if cfg.bin_width_s <= 0 or cfg.max_duration_s <= 0:
        raise ValueError("naturalness.bin_width_s and max_duration_s must be > 0")
    n = int(math.ceil(cfg.max_duration_s / cfg.bin_width_s - 1e-9))
    return np.concatenate([np.arange(n + 1) * cfg.bin_width_s, [np.inf]])


def duration_histogram(durations: np.ndarray, cfg: NaturalnessConfig) -> np.ndarray:
    """Smoothed, normalised duration histogram on :func:`histogram_edges`."""
    counts, _ = np.histogram(np.asarray(durations, dtype=np.float64), bins=histogram_edges(cfg))
    p = counts.astype(np.float64) + cfg.smoothing
    total = p.sum()
    if total <= 0:
        raise ValueError("empty histogram with naturalness.smoothing = 0")
    return p / total


def symmetric_kl(p: np.ndarray, q: np.ndarray, how: str = "sum") -> float:
    """``KL(p||q) + KL(q||p)`` (``how="sum"``) or half of it (``"mean"``), natural log.

    Examples:
        >>> round(symmetric_kl(np.array([0.5, 0.5]), np.array([0.25, 0.75])), 6)  # 0.25 ln 2 + 0.25 ln 1.5
        0.274653
    """
    p, q = np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64)
    if (p <= 0).any() or (q <= 0).any():
        raise ValueError("symmetric_kl needs strictly positive histograms (use smoothing > 0)")
    j = float(np.sum((p - q) * (np.log(p) - np.log(q))))
    if how == "sum":
        return j
    if how == "mean":
        return 0.5 * j
    raise ValueError(f"naturalness.symmetric must be 'sum' or 'mean', got {how!r}")


def _contiguous_runs(episode: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, list[slice]]:
    order = np.lexsort((frame, episode))
    ep, fr = episode[order], frame[order]
    brk = np.flatnonzero((ep[1:] != ep[:-1]) | (fr[1:] != fr[:-1] + 1)) + 1
    bounds = np.concatenate([[0], brk, [len(order)]])
    return order, [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]


def _segments(actions: np.ndarray, hop_s: float, n_actions: int, names: Sequence[str], action_space: Any) -> dict[str, np.ndarray]:
    if action_space is not None:
        return {str(k): np.asarray(v, dtype=np.float64).reshape(-1, 2) for k, v in action_space.segments(actions, hop_s).items()}
    return {names[k]: v for k, v in run_length_segments(actions, hop_s, n_actions).items()}


def naturalness(
    policy_actions: Tensor | np.ndarray,
    human_actions: Tensor | np.ndarray,
    episode: Tensor | np.ndarray,
    frame: Tensor | np.ndarray,
    action_names: Sequence[str],
    cfg: NaturalnessConfig | None = None,
    *,
    hop_s: float,
    action_space: Any = None,
) -> dict[str, dict[str, Any]]:
    """Duration statistics per backchannel type, policy vs human, with symmetric KL.

    Args:
        policy_actions: ``[N]`` the evaluated policy's action at every test row (e.g. the
            greedy action, ``EVAL_POLICY_ACTION``).
        human_actions: ``[N]`` the logged actions of the same rows.
        episode, frame: ``[N]`` trajectory id and frame index (rows in any order; gaps in
            ``frame`` split a trajectory, so no segment bridges missing frames).
        action_names: names of the action space, index 0 = "none".
        cfg: binning and smoothing.
        hop_s: frame hop in seconds of the dataset (required: durations are frames x hop_s).
        action_space: optional ``dyad.actions.ActionSpace``; its ``segments`` is used when
            given (the run-length fallback :func:`run_length_segments` otherwise).

    Returns:
        ``{type: {"policy": stats, "human": stats, "kl": float, "policy_durations": list,
        "human_durations": list, "bins": edges}}`` for every type except "none".
    """
    cfg = cfg or NaturalnessConfig()
    arr = lambda x: (x.numpy() if isinstance(x, Tensor) else np.asarray(x)).reshape(-1).astype(np.int64)  # noqa: E731
    pol, hum, ep, fr = arr(policy_actions), arr(human_actions), arr(episode), arr(frame)
    if not (len(pol) == len(hum) == len(ep) == len(fr)):
        raise ValueError("policy_actions, human_actions, episode and frame must have the same length")
    n_actions = len(action_names)
    for what, a in (("policy", pol), ("human", hum)):
        if a.size and (a.min() < 0 or a.max() >= n_actions):
            raise ValueError(f"{what} actions outside [0, {n_actions}) ({list(action_names)})")
    order, runs = _contiguous_runs(ep, fr)
    durs: dict[str, dict[str, list[np.ndarray]]] = {"policy": {}, "human": {}}
    active: dict[str, dict[str, float]] = {"policy": {}, "human": {}}
    for side, acts in (("policy", pol[order]), ("human", hum[order])):
        for run in runs:
            for name, seg in _segments(acts[run], hop_s, n_actions, action_names, action_space).items():
                # rounded so a duration on a bin edge (0.25 s) always lands in the same bin
                durs[side].setdefault(name, []).append(np.round(seg[:, 1] - seg[:, 0], 9))
        for k in range(1, n_actions):
            active[side][action_names[k]] = float((acts == k).sum() * hop_s)
    total = len(pol) * hop_s
    edges = histogram_edges(cfg)
    out: dict[str, dict[str, Any]] = {}
    for k in range(1, n_actions):
        name = action_names[k]
        p_d = np.concatenate(durs["policy"].get(name, []) or [np.zeros(0)])
        h_d = np.concatenate(durs["human"].get(name, []) or [np.zeros(0)])
        kl = (
            symmetric_kl(duration_histogram(p_d, cfg), duration_histogram(h_d, cfg), cfg.symmetric)
            if p_d.size and h_d.size
            else float("nan")
        )
        out[name] = {
            "policy": duration_stats(p_d, total, active["policy"][name]),
            "human": duration_stats(h_d, total, active["human"][name]),
            "kl": kl,
            "policy_durations": p_d.tolist(),
            "human_durations": h_d.tolist(),
            "bins": edges.tolist(),
        }
    return out
