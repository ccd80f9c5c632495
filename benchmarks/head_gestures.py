"""Benchmark: accuracy and speed of the nod/shake detector on synthetic head motion.

Synthetic 120 Hz head motion (``dyad.rewards.synthetic``: sine-burst nods and shakes of 1-3
cycles at 1.5-4 Hz, 3-10 deg, with noise, drift, wander and posture shifts), in variants: the
constant-amplitude bursts (``rect``), gestures that build up and die down (``sqrt_sine``), the
same with 0.5 deg of speech-band head wobble (0.5-4 Hz, every axis), and a strongly tapered
``hann`` envelope (informative: its smallest swings fall below ``min_swing_deg``). Prints, for
the zero-phase (default) and the causal detector: the share of gestures found within 150 ms of
their true time (the last significant extremum, where an event ends and its CE is marked
offline), the share whose start is also within 150 ms of the first extremum, the spurious
events among gestures, the false events per minute on gesture-free motion (with the variant's
wobble), the causal mode's confirmation latency (``confirmed_at`` minus the event's end:
negative = known before the gesture is over, as a gesture is counted once its first
``min_extrema`` extrema are confirmed), and the median detection time per hour of motion.

With ``--simulated`` it also scores the detector against the nods and shakes the simulator
(``dyad.simulate``) annotates for the speakers whose head motion it renders: a gesture counts
as found when a detected event of its type overlaps it (within the tolerance).

Run:
    python benchmarks/head_gestures.py              # 5 seeds (20-24) x 10 min per variant
    python benchmarks/head_gestures.py --variants rect --wander 2 --shifts 3
    python benchmarks/head_gestures.py --simulated  # plus 4 simulated dialogs of 4 min
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from dyad.rewards import HeadGestureConfig
from dyad.rewards.head_gestures import detect_gestures
from dyad.rewards.synthetic import match, synthetic_head

VARIANTS = {
    "rect": {},
    "sqrt_sine": {"envelope": "sqrt_sine"},
    "sqrt_sine+wobble0.5": {"envelope": "sqrt_sine", "wobble_deg": 0.5},
    "rect+wobble0.5": {"wobble_deg": 0.5},
    "hann": {"envelope": "hann"},
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=20, help="the defaults were tuned on seeds 0-5")
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated, of {list(VARIANTS)}")
    ap.add_argument("--wander", type=float, default=1.0, help="head wander std (deg)")
    ap.add_argument("--shifts", type=float, default=1.0, help="posture shifts per minute")
    ap.add_argument("--tolerance", type=float, default=0.150)
    ap.add_argument("--simulated", action="store_true", help="also score on the simulator's head motion")
    ap.add_argument("--sim-sessions", type=int, default=4)
    ap.add_argument("--sim-minutes", type=float, default=4.0)
    args = ap.parse_args(argv)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    total_min = args.seeds * args.minutes
    print(f"{args.seeds} seeds x {args.minutes:g} min per variant; wander {args.wander:g} deg, {args.shifts:g} posture shifts/min; "
          f"tolerance {1000 * args.tolerance:.0f} ms")
    for name in args.variants.split(","):
        kw = dict(minutes=args.minutes, wander_deg=args.wander, posture_shifts_per_min=args.shifts, **VARIANTS[name])
        gest = [synthetic_head(s, **kw) for s in seeds]
        quiet = [synthetic_head(1000 + s, gestures=False, **kw)[0] for s in seeds]
        for causal in (False, True):
            cfg = HeadGestureConfig(causal=causal)
            found = starts = n = spurious = 0
            latency: list[float] = []
            times = []
            for head, truth in gest:
                t0 = time.perf_counter()
                det = detect_gestures(head, cfg)
                times.append(time.perf_counter() - t0)
                ev = [g.event for g in det]
                latency += [g.confirmed_at - g.event.end for g in det]
                f, fp, _, _ = match(ev, truth, args.tolerance, on="end")
                found, n, spurious = found + f, n + len(truth), spurious + fp
                starts += match(ev, truth, args.tolerance, on="start")[0]
            false = sum(len(detect_gestures(h, cfg)) for h in quiet)
            per_hour = statistics.median(times) * 60.0 / args.minutes
            lat = f", confirmed {np.median(latency):+.2f} s (p95 {np.percentile(latency, 95):+.2f}) after the end" if causal else ""
            print(f"{name:>20} {'causal' if causal else 'zero-phase':>10}: found {found}/{n} = {100 * found / n:.1f} %, "
                  f"start too {100 * starts / n:.1f} %, {spurious} spurious, {false / total_min:.2f} false/min without gestures"
                  f"{lat}, {per_hour:.2f} s per hour of motion", flush=True)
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
                ev = [g.event for g in detect_gestures(head, c)]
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
