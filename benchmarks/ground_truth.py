"""Ground-truth rollouts on the simulated partner: one by one against many in lockstep.

Side by side in one process, on the built-in simulated dialog, for the same windows, policy
and number of rollouts (``evaluation.ground_truth.ground_truth_value`` both times):

* **sequential**: ``batch_rollouts = 1``, the reference path: one rollout after the other,
  one ``StreamingExtractor`` push and one Q-function call per frame;
* **lockstep**: ``batch_rollouts = B``: up to B rollouts (of any windows) advanced together,
  one ``MultiStreamExtractor`` push and one Q-function call per frame for all of them
  (``--jobs``: with the windows split over that many forked processes).

CPU time counts this process and its finished children (``os.times``).

The partners share one recording (as ``InteractivePartner.from_dialog`` partners share a
state file), so neither side pays for recording the dialog. It prints the median wall and
CPU seconds per window of each (over ``--repeats``), their ratios, whether the per-window
values agree exactly, the Monte-Carlo SE and the load average before and after.

    python benchmarks/ground_truth.py --windows 8 --rollouts 3 --horizon 250 --batch 32 --repeats 3
    python benchmarks/ground_truth.py --q mlp   # a torch MLP Q-function (batched matmuls)
    python benchmarks/ground_truth.py --jobs 2  # lockstep in 2 processes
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--windows", type=int, default=8)
    ap.add_argument("--rollouts", type=int, default=3)
    ap.add_argument("--horizon", type=int, default=250)
    ap.add_argument("--batch", type=int, default=32, help="batch_rollouts of the lockstep run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=1, help="n_jobs (forked processes) of the lockstep run")
    ap.add_argument("--q", choices=("linear", "mlp"), default="linear",
                    help="linear: reads one feature (row-wise exact); mlp: 209-100-25-2 torch network, seeded")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from dyad.mdp.builtin import BUILTIN_DIALOG_INDEX, builtin_dialog
    from dyad.mdp.simulated import builtin_partner
    from dyad.simulate import InteractivePartner
    from evaluation.config import GroundTruthConfig
    from evaluation.ground_truth import ground_truth_value
    from evaluation.ope import make_windows

    b = builtin_dialog()
    td = b.transitions()
    T = args.horizon
    w = make_windows(td.get("episode"), td.get("frame"), T, group=td.get("dialog"))
    obs = td.get("observation")
    if args.q == "linear":
        med = float(obs[:, 0].median())
        q_fn = lambda t: torch.stack([torch.zeros(t.batch_size[0]), t.get("observation")[:, 0] - med], 1)  # noqa: E731
    else:
        torch.manual_seed(0)
        net = torch.nn.Sequential(torch.nn.Linear(obs.shape[1], 100), torch.nn.ReLU(), torch.nn.Linear(100, 25),
                                  torch.nn.ReLU(), torch.nn.Linear(25, 2))
        mean, std = obs.mean(0), obs.std(0).clamp_min(1e-6)

        def q_fn(t):
            with torch.no_grad():
                return net((t.get("observation") - mean) / std)

    first = builtin_partner(BUILTIN_DIALOG_INDEX, action_names=b.action_names)
    rec = first.recording  # recorded once; every partner below shares it (as from_dialog partners share a file)

    def make(d: int) -> InteractivePartner:
        return InteractivePartner(first.cfg, first.seed, first.dialog_index, first.duration_s,
                                  session_index=first.session_index, action_names=first.action_names, recording=rec)

    def cpu() -> float:  # this process and its (forked, finished) children
        t = os.times()
        return t.user + t.system + t.children_user + t.children_system

    def run(batch: int, jobs: int = 1) -> tuple[float, float, dict]:
        cfg = GroundTruthConfig(n_windows=args.windows, n_rollouts=args.rollouts, seed=0, batch_rollouts=batch, n_jobs=jobs)
        t0, c0 = time.perf_counter(), cpu()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            gt = ground_truth_value(q_fn, td, w, make, cfg, gamma=0.99, greedy_prob=0.9, hop_s=0.025)
        n = gt["n_windows"]
        return (time.perf_counter() - t0) / n, (cpu() - c0) / n, gt

    load0 = os.getloadavg()
    seq_w, seq_c, lock_w, lock_c = [], [], [], []
    same = True
    for _ in range(args.repeats):
        sw, sc, g_seq = run(1)
        lw, lc, g_lock = run(args.batch, args.jobs)
        seq_w.append(sw), seq_c.append(sc), lock_w.append(lw), lock_c.append(lc)
        same &= g_seq["window_values"] == g_lock["window_values"] and g_seq["window_greedy"] == g_lock["window_greedy"]
    med = statistics.median
    print(f"windows={g_seq['n_windows']} rollouts={args.rollouts} T={T} batch_rollouts={args.batch} q={args.q} "
          f"repeats={args.repeats} load before {load0} after {os.getloadavg()}")
    print(f"sequential (batch_rollouts=1):  {med(seq_w):.3f} s/window wall, {med(seq_c):.3f} s/window CPU (medians)")
    print(f"lockstep   (batch_rollouts={args.batch}, n_jobs={args.jobs}): {med(lock_w):.3f} s/window wall, {med(lock_c):.3f} s/window CPU (medians)")
    print(f"ratio sequential / lockstep: wall {med(seq_w) / med(lock_w):.2f}x, CPU {med(seq_c) / med(lock_c):.2f}x")
    frames = (args.rollouts + 1) * T
    print(f"per rollout frame (CPU): sequential {1e3 * med(seq_c) / frames:.3f} ms, lockstep {1e3 * med(lock_c) / frames:.3f} ms "
          f"({frames} rollout frames per window + warm-up)")
    print(f"per-window values identical on every repeat: {same}")
    if not same:
        d = np.abs(np.subtract(g_seq["window_values"], g_lock["window_values"]))
        print(f"  max |difference| of a window value {d.max():.3g}; windows that differ {int((d > 0).sum())}")
    print(f"value {g_lock['value']:.4f} value_se {g_lock['value_se']:.4f} ({g_lock['relative_se']:.2%}), "
          f"greedy {g_lock['greedy_value']:.4f}, gain {g_lock['gain']:.4f} +- {g_lock['gain_se']:.4f}")


if __name__ == "__main__":
    main()
