"""Benchmarks of the evaluation stage (run: ``python benchmarks/evaluation.py [--scale S]``).

1. Step-wise WIS over N frames (paper scale: 3 M frames, T = 250), vectorised streaming
   statistics (:func:`evaluation.ope.window_statistics`) against a naive per-window Python
   loop on a subset, same process; prints medians and the per-window speed ratio and checks
   both give the same number on the subset. Target: <= 60 s at paper scale on 2 cores.
2. The behaviour-policy index (:class:`evaluation.behaviour.NearestNeighbourBehaviour` with
   the configured defaults, ``--set key=value`` to override) over the training fold + the test
   queries at paper scale (~2.3 M + 0.58 M 209-d states), with recall@k against exact search in
   the full standardised space on a sample, the mean pi_b difference, wall and CPU time, peak
   RSS, the exact-search time per query on the same sample (the baseline, same process) and
   the load average. Target: <= 10 min, recall@k >= 0.9. ``--scale`` keeps the leading
   fraction of both folds.

   States (``--states``): ``simulated`` (default) are the real dyad states of fold 0 of the
   paper-scale simulated corpus (``experiment=paper``: dyad.simulate + dyad.features through
   the pipeline's caches; minutes the first time): 1 s summary statistics at 40 Hz, so
   consecutive rows are nearly identical and the intrinsic dimension is low. ``iid`` draws
   every row independently (20 latent factors + noise), a worst case no real run sees.

WIS data are synthetic (backchannel runs, smooth rewards, realistic log-ratios): its timings
do not depend on the values, only on the sizes.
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


def _fold0(ds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from dyad.mdp import loso_fold

    fold = loso_fold(ds, 0, n_folds=5, normalize=False)
    return (np.asarray(fold.train["observation"], dtype=np.float32), np.asarray(fold.train["action"]).reshape(-1),
            np.asarray(fold.test["observation"], dtype=np.float32))


def simulated_states(cache_dir: str | None, experiment: str = "paper", dataset: str | None = None):
    """Fold 0 (train, test) of the simulated corpus of ``experiment``: real dyad states.

    The corpus is generated by ``dyad.simulate`` and featurised by ``dyad.features`` through
    the platform's own cached pipeline stages (corpus, features, tuple dataset), so the first
    call takes minutes (paper scale: ~4 min simulation + ~3 min features + the dataset) and
    later calls only read the memmapped dataset.

    Args:
        cache_dir: the dyad cache_dir (None: run.yaml's).
        experiment: the experiment preset whose corpus is used.
        dataset: a tuple dataset directory already built by the pipeline (skips the stages).

    Returns:
        ``(train_x, train_a, test_x)`` float32/int64 arrays (raw, unstandardised features).
    """
    import os

    if dataset is not None:
        from dyad.mdp.dataset import DyadDataset

        return _fold0(DyadDataset.load(dataset))

    from hydra import compose, initialize_config_module

    from dyad.config import to_run_config
    from dyad.experiments.pipeline import ArtifactCache, build_tuples, extract_features, load_corpus

    overrides = [f"experiment={experiment}"] + ([f"cache_dir={cache_dir}"] if cache_dir else [])
    with initialize_config_module(config_module="dyad.conf", version_base="1.3"):
        rc = to_run_config(compose("run", overrides=overrides))
    cache = ArtifactCache(os.path.expanduser(rc.cache_dir))
    corpus, _ = load_corpus(rc, cache, progress=False)
    extract_features(rc, corpus, cache, progress=False)
    ds = build_tuples(rc, corpus, cache)
    print(f"[index] dataset {ds.path}", flush=True)
    return _fold0(ds)


def iid_states(n: int, n_features: int, seed: int) -> np.ndarray:
    """Worst case: rows drawn independently (no autocorrelation), 20 latent factors + noise."""
    rng = np.random.default_rng(seed)
    mix = np.random.default_rng(1).standard_normal((20, n_features), dtype=np.float32)
    out = np.empty((n, n_features), dtype=np.float32)
    step = 200_000
    for i in range(0, n, step):
        m = min(step, n - i)
        out[i : i + m] = rng.standard_normal((m, 20), dtype=np.float32) @ mix + 0.3 * rng.standard_normal((m, n_features), dtype=np.float32)
    return out


def _load_average() -> str:
    import os

    return "load average " + ", ".join(f"{v:.2f}" for v in os.getloadavg())


def _peak_rss_gb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # kB on Linux


def bench_index(scale: float, states: str, k: int, recall_sample: int, cache_dir: str | None, overrides: dict,
                dataset: str | None = None) -> None:
    from tensordict import TensorDict

    from evaluation.behaviour import NearestNeighbourBehaviour
    from evaluation.config import BehaviourConfig

    t0 = time.perf_counter()
    if states == "simulated":
        xtr, atr, xq = simulated_states(cache_dir, dataset=dataset)
        # a fraction of each fold keeps whole leading episodes (time order, autocorrelation)
        xtr, atr, xq = xtr[: int(len(xtr) * scale)], atr[: int(len(atr) * scale)], xq[: int(len(xq) * scale)]
    else:
        n_train, n_query = int(2_400_000 * scale), int(600_000 * scale)
        xtr, xq = iid_states(n_train, 209, 2), iid_states(n_query, 209, 3)
        atr = (np.random.default_rng(4).random(n_train) < 0.1).astype(np.int64)
    print(f"[index] states={states}: {len(xtr):,} train + {len(xq):,} queries, d={xtr.shape[1]} "
          f"(loaded in {time.perf_counter() - t0:.0f} s)", flush=True)
    train = TensorDict({"observation": torch.from_numpy(xtr), "action": torch.from_numpy(atr)}, batch_size=[len(xtr)])
    test = TensorDict({"observation": torch.from_numpy(xq), "action": torch.zeros(len(xq), dtype=torch.int64)},
                      batch_size=[len(xq)])
    cfg = BehaviourConfig(k=k, exact_threshold=0, recall_sample=recall_sample, **overrides)
    import numba

    print(f"[index] config: {cfg}; numba threads {numba.get_num_threads()}; {_load_average()}", flush=True)
    w0, c0 = time.perf_counter(), time.process_time()
    nn = NearestNeighbourBehaviour(cfg).fit(train, 2)
    t_build, c_build = time.perf_counter() - w0, time.process_time() - c0
    print(f"[index] build+prepare {t_build:.1f} s wall, {c_build:.1f} s CPU; {_load_average()}", flush=True)
    w0, c0 = time.perf_counter(), time.process_time()
    nn.probs(test)
    t_query, c_query = time.perf_counter() - w0, time.process_time() - c0
    rec = nn.recall(test)
    per_q_index = rec["index_seconds"] / rec["n_sample"]
    per_q_exact = rec["exact_seconds"] / rec["n_sample"]
    print(f"[index] train={len(xtr):,} queries={len(xq):,} d={xtr.shape[1]} k={k} states={states}: "
          f"build+prepare {t_build:.1f} s, query {t_query:.1f} s ({t_query / len(xq) * 1e3:.3f} ms/query), "
          f"total {t_build + t_query:.1f} s wall, {c_build + c_query:.1f} s CPU (target <= 600 s at 2.4 M + 0.6 M); "
          f"peak RSS {_peak_rss_gb():.2f} GB; "
          f"recall@{k} = {rec['recall_at_k']:.3f} on {rec['n_sample']} queries (target >= 0.9), "
          f"mean |pi_b - pi_b exact| = {rec['pi_b_mean_abs_diff']:.4f}; "
          f"exact search {per_q_exact * 1e3:.1f} ms/query vs index {per_q_index * 1e3:.3f} ms/query on the same sample "
          f"(ratio {per_q_exact / per_q_index:.0f}x); all queries exact ~ {per_q_exact * len(xq):.0f} s; {_load_average()}",
          flush=True)


def _parse_overrides(items: list[str]) -> dict:
    """``key=value`` BehaviourConfig overrides (values parsed as YAML scalars)."""
    import yaml

    out = {}
    for it in items:
        key, _, val = it.partition("=")
        out[key] = yaml.safe_load(val)
    return out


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
    ap.add_argument("--states", choices=["simulated", "iid"], default="simulated",
                    help="index states: real features of the paper-scale simulated corpus (fold 0), or i.i.d. rows (worst case)")
    ap.add_argument("--cache-dir", default=None, help="dyad cache_dir for the simulated corpus (default: run.yaml's)")
    ap.add_argument("--dataset", default=None, help="a built tuple dataset directory to take fold 0 from (skips the pipeline)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="BehaviourConfig overrides for the index, e.g. --set projection_dims=null rerank_candidates=0")
    args = ap.parse_args()
    print(f"scale={args.scale} torch threads={torch.get_num_threads()}")
    if not args.skip_wis:
        bench_wis(int(3_000_000 * args.scale), args.horizon, args.repeats, args.naive_windows, args.threads)
    if not args.skip_index:
        bench_index(args.scale, args.states, args.k, args.recall_sample, args.cache_dir, _parse_overrides(args.set), args.dataset)


if __name__ == "__main__":
    main()
