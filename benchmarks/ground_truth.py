"""Ground-truth rollouts on the simulated partner: cost per window, and the warm-up reuse.

Side by side in one process, on the built-in simulated dialog, for the same windows, policy
and number of rollouts:

* **baseline**: every rollout (behaviour replay, greedy, each evaluation-policy rollout)
  restores ``start - warmup`` and replays the warm-up with a fresh streaming extractor
  (``evaluation.ground_truth.rollout_rewards``), as the ground truth did before;
* **current**: ``evaluation.ground_truth.ground_truth_value`` (warm-up once per window, the
  extractor deep-copied per rollout, ``restore(start + 1)``; behaviour replay only on the
  first ``replay_check_windows`` windows).

It prints the median seconds per window of each (over ``--repeats``), their ratio, the
Monte-Carlo SE of the value and the load average.

    python benchmarks/ground_truth.py --windows 3 --rollouts 3 --horizon 250 --repeats 1
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import warnings
from pathlib import Path

# this directory holds benchmarks/evaluation.py, which would shadow the evaluation package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np
import torch


def _builtin_td():
    from dyad.mdp.builtin import builtin_dialog

    b = builtin_dialog()
    return b, b.transitions()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--windows", type=int, default=3)
    ap.add_argument("--rollouts", type=int, default=3)
    ap.add_argument("--horizon", type=int, default=250)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from dyad.features import FeatureConfig, StreamingExtractor
    from dyad.mdp.builtin import BUILTIN_DIALOG_INDEX
    from dyad.mdp.simulated import builtin_partner
    from dyad.rewards import RewardConfig
    from evaluation.config import GroundTruthConfig
    from evaluation.ground_truth import _row_td, evaluation_policy_draws, ground_truth_value, rollout_rewards, sample_windows
    from evaluation.ope import make_windows

    b, td = _builtin_td()
    T = args.horizon
    w = make_windows(td.get("episode"), td.get("frame"), T, group=td.get("dialog"))
    med = float(td.get("observation")[:, 0].median())
    q_fn = lambda t: torch.stack([torch.zeros(t.batch_size[0]), t.get("observation")[:, 0] - med], 1)  # noqa: E731
    cfg = GroundTruthConfig(n_windows=args.windows, n_rollouts=args.rollouts, seed=0)
    make = lambda d: builtin_partner(BUILTIN_DIALOG_INDEX, action_names=b.action_names)  # noqa: E731
    hop = 0.025
    warm, tail = int(round(cfg.warmup_s / hop)), int(round(cfg.tail_s / hop))
    rcfg = RewardConfig()

    def baseline() -> float:
        partner, ex = make(0), StreamingExtractor(FeatureConfig())
        pick = sample_windows(w, cfg.n_windows, cfg.seed)
        t0 = time.perf_counter()
        for j, p in enumerate(pick):
            row = int(w.order[int(w.starts[p])])
            agent, start = int(td.get("agent")[row]), int(td.get("frame")[row])
            kw = dict(warmup_frames=warm, tail_frames=tail, reward_cfg=rcfg, hop_s=hop)
            rollout_rewards(partner, agent, start, T, None, **kw)
            ids = {k: td.get(k)[row] for k in ("agent", "speaker", "dialog", "episode")}
            greedy = lambda o, f: int(q_fn(_row_td(ids, o, f, None)).argmax())  # noqa: E731  same Q path
            rollout_rewards(partner, agent, start, T, greedy, extractor=ex, **kw)
            for m in range(cfg.n_rollouts):
                u = np.random.default_rng([cfg.seed, j, m]).random((T, 2))
                it = iter(range(T))
                rollout_rewards(partner, agent, start, T,
                                lambda o, f: evaluation_policy_draws(u[next(it)], greedy(o, f), 2, 0.9),
                                extractor=ex, **kw)
        return (time.perf_counter() - t0) / len(pick)

    def current() -> tuple[float, dict]:
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            gt = ground_truth_value(q_fn, td, w, make, cfg, gamma=0.99, greedy_prob=0.9, hop_s=hop)
        return (time.perf_counter() - t0) / gt["n_windows"], gt

    base_t, cur_t = [], []
    gt: dict = {}
    for _ in range(args.repeats):
        base_t.append(baseline())
        t, gt = current()
        cur_t.append(t)
    mb, mc = statistics.median(base_t), statistics.median(cur_t)
    print(f"windows={args.windows} rollouts={args.rollouts} T={T} repeats={args.repeats} load={os.getloadavg()}")
    print(f"baseline (warm-up + replay per rollout): {mb:.2f} s/window (median)")
    print(f"current  (warm-up once per window):      {mc:.2f} s/window (median), ratio {mb / mc:.2f}x")
    print(f"value {gt['value']:.4f} value_se {gt['value_se']:.4f} ({gt['relative_se']:.2%}), "
          f"greedy {gt['greedy_value']:.4f}, gain {gt['gain']:.4f} +- {gt['gain_se']:.4f}")


if __name__ == "__main__":
    main()
