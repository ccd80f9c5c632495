"""Benchmarks of the evaluation stage (run: ``python benchmarks/evaluation.py [--scale S]``).

1. Step-wise WIS over N frames (paper scale: 3 M frames, T = 250), vectorised streaming
   statistics (:func:`evaluation.ope.window_statistics`) against a naive per-window Python
   loop on a subset, same process; prints medians and the per-window speed ratio and checks
   both give the same number on the subset. Target: <= 60 s at paper scale on 2 cores.
2. The behaviour-policy index: pynndescent over 2.4 M training states + 0.6 M queries at paper
   scale (209-d, standardised), with recall@k against exact search on a sample. Target:
   <= 10 min, recall@k >= 0.9. ``--scale`` shrinks both N's (e.g. 0.25) when time or memory
   is short; the printed lines say which scale ran.

Data are synthetic (Gaussian states, backchannel runs, smooth rewards): timings do not depend
on the values, only on the sizes.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

# This script is named evaluation.py: drop its own folder from the path so that
# `import evaluation` finds the package, not this file.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402
import torch  # noqa: E402


def _synthetic_fold(n_frames: int, episode_len: int, n_features: int, seed: int):
    rng = np.random.default_rng(seed)
    n_ep = max(1, n_frames // episode_len)
    n = n_ep * episode_len
    episode = np.repeat(np.arange(n_ep), episode_len)
    frame = np.tile(np.arange(episode_len), n_ep)
    dialog = episode // 2
    # Realistic log-ratios: a smoothed k-NN pi_b(laugh|s) in [1/42, 41/42] around a 10 % rate,
    # logged actions drawn from it, and a 0.9-greedy evaluation policy whose greedy action
    # agrees with the state's propensity 70 % of the time.
    p1 = np.clip(rng.beta(0.6, 5.0, n), 1 / 42, 41 / 42)
    actions = (rng.random(n) < p1).astype(np.int64)
    greedy = np.where(rng.random(n) < 0.7, (p1 > 0.3).astype(np.int64), 1 - (p1 > 0.3))
    reward = (0.2 + 0.1 * np.sin(frame / 100.0)).astype(np.float32)
    pi_e = np.where(actions == greedy, 0.9, 0.1)
    pi_b = np.where(actions == 1, p1, 1 - p1)
    return (torch.from_numpy(x) for x in (episode, frame, dialog, actions, reward, pi_e, pi_b))


def naive_step_wis(rewards: np.ndarray, pi_e: np.ndarray, pi_b: np.ndarray, starts: np.ndarray, T: int, gamma: float) -> float:
    """Per-window loop: the baseline a user would write (rho by cumulative product)."""
    num = np.zeros(T)
    den = np.zeros(T)
    for s in starts:
        rho = np.cumprod(pi_e[s : s + T] / pi_b[s : s + T])
        num += rho * rewards[s : s + T]
        den += rho
    return float(np.sum(gamma ** np.arange(T) * num / den))


def bench_wis(n_frames: int, T: int, repeats: int, naive_windows: int, threads_list: list[int] | None = None) -> None:
    from evaluation.ope import estimates, make_windows, window_statistics

    ep, fr, dia, _, r, pe, pb = _synthetic_fold(n_frames, episode_len=12_000, n_features=0, seed=0)
    t0 = time.perf_counter()
    w = make_windows(ep, fr, T, group=dia)
    t_win = time.perf_counter() - t0
    meds = {}
    for threads in (threads_list or [1]):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            est = estimates(window_statistics(r, pe, pb, w, 0.99, num_threads=threads))
            times.append(time.perf_counter() - t0)
        meds[threads] = statistics.median(times)
        print(f"[wis] frames={ep.numel():,} windows={w.n_windows:,} T={T} dialogs={w.n_groups} threads={threads}: "
              f"make_windows {t_win:.2f} s, window_statistics+estimates median {meds[threads]:.2f} s over {repeats} "
              f"(target <= 60 s at 3 M frames)  step_wis={float(est['step_wis']):.6f}", flush=True)
    med = min(meds.values())
    # naive baseline on a subset: first `naive_windows` windows of the first trajectory(ies)
    sub = w.starts[:naive_windows].numpy()
    o = w.order
    R, E, B = r[o].double().numpy(), pe[o].double().numpy(), pb[o].double().numpy()
    t0 = time.perf_counter()
    v_naive = naive_step_wis(R, E, B, sub, T, 0.99)
    t_naive = time.perf_counter() - t0
    n_sub = sub.size
    last = int(sub[-1]) + T
    sub_ep, sub_fr = ep[o][:last], fr[o][:last]
    ws = make_windows(sub_ep, sub_fr, T)
    keep = ws.starts <= int(sub[-1])  # exactly the naive loop's windows
    ws.starts, ws.group = ws.starts[keep], ws.group[keep]
    assert ws.n_windows == n_sub
    t0 = time.perf_counter()
    v_vec = float(estimates(window_statistics(r[o][:last], pe[o][:last], pb[o][:last], ws, 0.99, num_threads=1))["step_wis"])
    t_vec = time.perf_counter() - t0
    per_naive, per_vec = t_naive / n_sub, med / w.n_windows
    print(f"[wis] naive per-window loop on {n_sub:,} windows: {t_naive:.2f} s ({per_naive * 1e6:.1f} us/window); "
          f"vectorised same subset {t_vec:.3f} s; full-run {per_vec * 1e6:.2f} us/window; "
          f"ratio naive/vectorised per window = {per_naive / per_vec:.0f}x; "
          f"naive extrapolated to all windows = {per_naive * w.n_windows:.0f} s; "
          f"same value: {v_naive:.10f} vs {v_vec:.10f} (|diff| {abs(v_naive - v_vec):.2e})")


def bench_index(n_train: int, n_query: int, n_features: int, k: int, recall_sample: int) -> None:
    from tensordict import TensorDict

    from evaluation.behaviour import NearestNeighbourBehaviour
    from evaluation.config import BehaviourConfig

    rng = np.random.default_rng(1)
    # Structured (low intrinsic dimension) states like speech features, not isotropic noise:
    # 209 features driven by 20 latent factors plus noise.
    def states(n):
        z = rng.standard_normal((n, 20), dtype=np.float32)
        out = np.empty((n, n_features), dtype=np.float32)
        step = 200_000
        for i in range(0, n, step):
            out[i : i + step] = z[i : i + step] @ mix + 0.3 * rng.standard_normal((min(step, n - i), n_features), dtype=np.float32)
        return out

    mix = rng.standard_normal((20, n_features), dtype=np.float32)
    xtr = states(n_train)
    atr = (rng.random(n_train) < 0.1).astype(np.int64)
    xq = states(n_query)
    train = TensorDict({"observation": torch.from_numpy(xtr), "action": torch.from_numpy(atr)}, batch_size=[n_train])
    test = TensorDict({"observation": torch.from_numpy(xq), "action": torch.zeros(n_query, dtype=torch.int64)}, batch_size=[n_query])
    cfg = BehaviourConfig(k=k, exact_threshold=0, recall_sample=recall_sample)
    t0 = time.perf_counter()
    nn = NearestNeighbourBehaviour(cfg).fit(train, 2)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    nn.probs(test)
    t_query = time.perf_counter() - t0
    t0 = time.perf_counter()
    rec = nn.recall(test)
    t_rec = time.perf_counter() - t0
    per_q_exact = t_rec / rec["n_sample"]
    print(f"[index] train={n_train:,} queries={n_query:,} d={n_features} k={k}: build+prepare {t_build:.1f} s, "
          f"query {t_query:.1f} s, total {t_build + t_query:.1f} s (target <= 600 s at 2.4 M + 0.6 M); "
          f"recall@{k} = {rec['recall_at_k']:.3f} on {rec['n_sample']} queries (target >= 0.9); "
          f"exact search baseline {per_q_exact * 1e3:.1f} ms/query -> all queries exact ~ {per_q_exact * n_query:.0f} s "
          f"(ratio exact/index query time {per_q_exact * n_query / t_query:.1f}x)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scale", type=float, default=1.0, help="fraction of paper scale (1.0 = 3 M frames; 2.4 M + 0.6 M states)")
    ap.add_argument("--horizon", type=int, default=250)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--naive-windows", type=int, default=20_000)
    ap.add_argument("--skip-index", action="store_true")
    ap.add_argument("--skip-wis", action="store_true")
    ap.add_argument("--k", type=int, default=20)
    ap.add_argument("--recall-sample", type=int, default=1000)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch threads for the WIS kernel (each is timed)")
    args = ap.parse_args()
    print(f"scale={args.scale} torch threads={torch.get_num_threads()}")
    if not args.skip_wis:
        bench_wis(int(3_000_000 * args.scale), args.horizon, args.repeats, args.naive_windows, args.threads)
    if not args.skip_index:
        bench_index(int(2_400_000 * args.scale), int(600_000 * args.scale), 209, args.k, args.recall_sample)


if __name__ == "__main__":
    main()
