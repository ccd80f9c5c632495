"""Benchmark: rewards for 10 hours of dialog (connection events + both agents' pace at 40 Hz).

Synthetic dialogs shaped like the simulator's output (alternating turns with gaps and overlaps,
laughs, smiles, nods, shakes and gaze-at-partner events for both speakers). Prints the median
wall time of ``connection_events`` + ``agent_rewards`` over all dialogs, next to a direct
baseline that counts the CEs of every frame's window by broadcasting (frames x CEs) in the
same process, and the ratio. ``--head`` also times the nod/shake detector on 120 Hz head
motion of one speaker per dialog (IEMOCAP-like).

Run:
    python benchmarks/rewards.py            # 10 h, 3 repeats
    python benchmarks/rewards.py --hours 1 --repeats 1 --head
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from dyad.corpus.model import Dialog, Event, HeadMotion, Speaker, Turn
from dyad.rewards import RewardConfig, agent_rewards, connection_events, counted_events, detect_head_gestures
from dyad.timebase import frame_end_times, n_frames


def synthetic_dialog(rng: np.random.Generator, index: int, duration: float, head: bool) -> Dialog:
    turns: list[list[Turn]] = [[], []]
    events: list[list[Event]] = [[], []]
    t, who = 0.0, 0
    while t < duration - 5:
        length = rng.uniform(1.0, 8.0)
        turns[who].append(Turn(t, min(t + length, duration)))
        listener = 1 - who
        for _ in range(rng.poisson(length / 3)):
            kind = str(rng.choice(["laugh", "smile", "nod", "shake"], p=[0.3, 0.3, 0.3, 0.1]))
            s = min(t + rng.uniform(0, length), duration - 0.1)
            events[listener].append(Event(kind, s, min(s + rng.uniform(0.2, 1.5), duration), "simulator"))
        for sp in (0, 1):
            s = min(t + rng.uniform(0, length), duration - 0.1)
            events[sp].append(Event("gaze_at_partner", s, min(s + rng.uniform(0.5, 3.0), duration), "simulator"))
        t += length + rng.uniform(-0.4, 1.5)
        t = max(t, turns[who][-1].start + 0.5)
        who = 1 - who
    hm = None
    if head:
        times = np.arange(0, duration, 1 / 120)
        hm = HeadMotion(times, rng.normal(0, 0.3, (times.size, 3)).cumsum(axis=0) * 0.05, rate=120.0)
    speakers = (Speaker("a", "F", turns=turns[0], events=events[0], head=hm), Speaker("b", "M", turns=turns[1], events=events[1]))
    return Dialog(f"d{index:04d}", f"S{index % 5}", speakers, duration)


def direct_rewards(dialog: Dialog, cfg: RewardConfig, hop_s: float) -> np.ndarray:
    """Baseline: frame-by-CE comparison matrix per speaker (what a straightforward version does)."""
    ces = connection_events(dialog, cfg)
    tau = frame_end_times(n_frames(dialog.duration, hop_s), hop_s)
    out = []
    for agent in (0, 1):
        times, weights = counted_events(ces, 1 - agent, cfg)
        inside = (times[None, :] > tau[:, None] - cfg.window_s) & (times[None, :] <= tau[:, None])
        out.append((inside * weights[None, :]).sum(axis=1) / cfg.window_s)
    return np.asarray(out, dtype=np.float32)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=10.0)
    ap.add_argument("--dialog-minutes", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--head", action="store_true", help="also time the nod/shake detector on 120 Hz head motion")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    n_dialogs = max(1, int(round(args.hours * 60 / args.dialog_minutes)))
    dialogs = [synthetic_dialog(rng, i, args.dialog_minutes * 60, args.head) for i in range(n_dialogs)]
    cfg = RewardConfig(head_gestures="annotations")  # CE + pace cost alone; the detector is timed apart
    hop = 0.025
    total_frames = sum(n_frames(d.duration, hop) for d in dialogs)
    n_ces = sum(len(connection_events(d, cfg)) for d in dialogs)
    print(f"{n_dialogs} dialogs, {args.hours:g} h, {total_frames} frames, {n_ces} connection events")

    def run_fast() -> list[np.ndarray]:
        return [agent_rewards(d, cfg, hop) for d in dialogs]

    def run_direct() -> list[np.ndarray]:
        return [direct_rewards(d, cfg, hop) for d in dialogs]

    fast_t, direct_t = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        fast = run_fast()
        fast_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        direct = run_direct()
        direct_t.append(time.perf_counter() - t0)
    # both must agree (up to the float rounding of window edges in the baseline)
    worst = max(float(np.max(np.abs(a - b))) for a, b in zip(fast, direct))
    fm, dm = statistics.median(fast_t), statistics.median(direct_t)
    print(f"connection_events + agent_rewards   median {fm:8.3f} s   ({args.hours * 3600 / fm:,.0f}x real time)")
    print(f"direct baseline (frames x CEs)      median {dm:8.3f} s")
    print(f"speed-up vs baseline                {dm / fm:8.1f}x   max |difference| {worst:.2e} CE/s")
    if args.head:
        det_t = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            n = sum(len(detect_head_gestures(d.speakers[0].head)) for d in dialogs)
            det_t.append(time.perf_counter() - t0)
        print(f"nod/shake detector, {args.hours:g} h at 120 Hz   median {statistics.median(det_t):8.3f} s   ({n} gestures)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
