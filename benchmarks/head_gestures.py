"""Benchmark: accuracy and speed of the nod/shake detector on synthetic head motion.

Synthetic 120 Hz head motion (``dyad.rewards.synthetic``: sine-burst nods and shakes of 1-3
cycles at 1.5-4 Hz, 3-10 deg, with noise, drift, wander and posture shifts). Prints, for the
zero-phase (default) and the causal detector: the share of gestures found within 150 ms of
their first extremum, the spurious events among gestures, the false events per minute on
gesture-free motion, the share of event ends within 150 ms of the last extremum, and the
median detection time per hour of motion.

With ``--simulated`` it also scores the detector against the nods and shakes the simulator
(``dyad.simulate``) annotates for the speakers whose head motion it renders: a gesture counts
as found when a detected event of its type overlaps it (within the tolerance).

Run:
    python benchmarks/head_gestures.py              # 5 seeds x 10 min each
    python benchmarks/head_gestures.py --wander 2 --shifts 3
    python benchmarks/head_gestures.py --simulated  # plus 4 simulated dialogs of 4 min
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from dyad.rewards import HeadGestureConfig, detect_head_gestures
from dyad.rewards.synthetic import match, synthetic_head


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--wander", type=float, default=1.0, help="head wander std (deg)")
    ap.add_argument("--shifts", type=float, default=1.0, help="posture shifts per minute")
    ap.add_argument("--tolerance", type=float, default=0.150)
    ap.add_argument("--simulated", action="store_true", help="also score on the simulator's head motion")
    ap.add_argument("--sim-sessions", type=int, default=4)
    ap.add_argument("--sim-minutes", type=float, default=4.0)
    args = ap.parse_args(argv)
    kw = dict(minutes=args.minutes, wander_deg=args.wander, posture_shifts_per_min=args.shifts)
    gest = [synthetic_head(s, **kw) for s in range(args.seeds)]
    quiet = [synthetic_head(1000 + s, gestures=False, **kw)[0] for s in range(args.seeds)]
    total_min = args.seeds * args.minutes
    print(f"{args.seeds} x {args.minutes:g} min, {sum(len(t) for _, t in gest)} gestures; "
          f"wander {args.wander:g} deg, {args.shifts:g} posture shifts/min")
    for causal in (False, True):
        cfg = HeadGestureConfig(causal=causal)
        found = n = spurious = 0
        ends: list[float] = []
        times = []
        for head, truth in gest:
            t0 = time.perf_counter()
            ev = detect_head_gestures(head, cfg)
            times.append(time.perf_counter() - t0)
            f, fp, _, end_err = match(ev, truth, args.tolerance)
            found, n, spurious = found + f, n + len(truth), spurious + fp
            ends += list(np.abs(end_err))
        false = sum(len(detect_head_gestures(h, cfg)) for h in quiet)
        per_hour = statistics.median(times) * 60.0 / args.minutes
        print(f"{'causal' if causal else 'zero-phase':>10}: found {found}/{n} = {100 * found / n:.1f} % within "
              f"{1000 * args.tolerance:.0f} ms, {spurious} spurious, {false / total_min:.2f} false/min without gestures, "
              f"ends within tolerance {100 * np.mean(np.asarray(ends) <= args.tolerance):.1f} %, "
              f"{per_hour:.2f} s per hour of motion")
    if args.simulated:
        simulated(args)
    return 0


def simulated(args: argparse.Namespace) -> None:
    import tempfile
    from pathlib import Path

    from dyad.corpus.registry import read_corpus
    from dyad.simulate import SimConfig, simulate_corpus

    with tempfile.TemporaryDirectory() as tmp:
        cfg = SimConfig(sessions=args.sim_sessions, dialogs_per_session=1, minutes=args.sim_minutes, seed=11)
        corpus = read_corpus("simulated", root=simulate_corpus(cfg, Path(tmp) / "c", progress=False))
        heads = [(sp.head, sp.events_of("nod", "shake")) for d in corpus for sp in d.speakers if sp.head is not None]
        minutes = sum(h.times[-1] - h.times[0] for h, _ in heads) / 60.0
        print(f"simulated: {len(heads)} tracked speakers, {minutes:.1f} min, {sum(len(a) for _, a in heads)} annotated gestures")
        for causal in (False, True):
            c = HeadGestureConfig(causal=causal)
            found = n = unmatched = 0
            for head, annotated in heads:
                ev = detect_head_gestures(head, c)
                used: set[int] = set()
                for a in annotated:
                    hit = [i for i, e in enumerate(ev) if i not in used and e.type == a.type
                           and e.start < a.end + args.tolerance and e.end > a.start - args.tolerance]
                    if hit:
                        used.add(hit[0])
                found, n, unmatched = found + len(used), n + len(annotated), unmatched + len(ev) - len(used)
            print(f"{'causal' if causal else 'zero-phase':>10}: found {found}/{n} = {100 * found / max(n, 1):.1f} %, "
                  f"{unmatched / minutes:.2f} unannotated detections/min")


if __name__ == "__main__":
    sys.exit(main())
