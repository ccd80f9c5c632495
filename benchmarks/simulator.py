"""Simulator speed: one hour of dyadic audio with annotations, and the interactive step rate.

Times CPU seconds of this process (``time.process_time``: one core's work, robust to a shared
machine), side by side (median of ``--repeats`` runs):

- ``write``: ``simulate_corpus`` of ``--hours`` of dialog (default 1 h = 5 sessions x 2
  dialogs x 6 min; both 16 kHz channels, 120 Hz head motion, turns/events tables, state
  files), against the 60 s per hour target and against real time;
- ``dynamics``: the latent dynamics alone (``record_dialog(audio=False)``), the cost of
  event-level statistics and ground-truth rollouts;
- ``step``: ``InteractivePartner.step`` with audio (what the two-agent env calls 40 times per
  simulated second) and without audio, against real time (40 steps/s);
- ``per-frame writer``: rendering a dialog through the step API one frame at a time (the
  baseline a writer without block rendering would have) against the block-rendering writer.

Usage:
    python benchmarks/simulator.py [--hours 1.0] [--repeats 1] [--steps 4000]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from dyad.simulate import InteractivePartner, SimConfig, simulate_corpus
from dyad.simulate.recording import record_dialog


def _median_time(fn, repeats: int) -> float:
    """Median CPU seconds of this process (the machine may be shared: wall time is not one core's)."""
    times = []
    for _ in range(repeats):
        t = time.process_time()
        fn()
        times.append(time.process_time() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hours", type=float, default=1.0, help="hours of dialog to write (5 sessions x 2 dialogs)")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--steps", type=int, default=4000, help="interactive steps timed")
    args = ap.parse_args()

    cfg = SimConfig(minutes=args.hours * 60.0 / 10.0)
    hours = cfg.sessions * cfg.dialogs_per_session * cfg.minutes / 60.0
    tmp = Path(tempfile.mkdtemp(prefix="dyad-simbench-"))
    try:
        k = [0]

        def write() -> None:
            k[0] += 1
            simulate_corpus(cfg, tmp / f"c{k[0]}", progress=False)

        t_write = _median_time(write, args.repeats)
        size = sum(p.stat().st_size for p in (tmp / "c1").rglob("*") if p.is_file())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    def dynamics() -> None:
        for d in range(cfg.sessions * cfg.dialogs_per_session):
            record_dialog(cfg, 0, d, d // 2, audio=False)

    t_dyn = _median_time(dynamics, args.repeats)

    short = SimConfig(minutes=1.0)
    p = InteractivePartner(short, seed=0, dialog_index=0)
    n = min(args.steps, p.n_frames)

    def steps(partner: InteractivePartner) -> None:
        partner.restore(0)
        for _ in range(n):
            partner.step((-1, -1))

    t_step = _median_time(lambda: steps(p), args.repeats)
    q = InteractivePartner(short, seed=0, dialog_index=0, audio=False)
    t_step_na = _median_time(lambda: steps(q), args.repeats)
    t_block = _median_time(lambda: record_dialog(short, 0, 0, 0), args.repeats)
    restore_times = []
    for f in np.linspace(1, p.n_frames - 1, 200):
        t0 = time.process_time()
        p.restore(int(f))
        restore_times.append(time.process_time() - t0)
    t_restore, t_restore_mean = statistics.median(restore_times), statistics.fmean(restore_times)

    print(f"simulator benchmark ({hours:.2f} h of dialog = {hours * 3600 * 40:.0f} frames per speaker, 2 channels at 16 kHz)")
    print(f"  write {hours:.2f} h corpus (generic)  {t_write:8.2f} s   {t_write / hours:6.1f} s per hour   "
          f"target 60 s/h: {60.0 / (t_write / hours):5.2f}x headroom   {3600.0 * hours / t_write:7.0f}x real time   ({size / 1e6:.0f} MB)")
    print(f"  dynamics only                 {t_dyn:8.2f} s   {t_dyn / hours:6.1f} s per hour   {3600.0 * hours / t_dyn:7.0f}x real time")
    print(f"  step with audio               {n / t_step:8.0f} steps/s   {n / t_step / 40.0:7.1f}x real time (40 steps/s)")
    print(f"  step without audio            {n / t_step_na:8.0f} steps/s   {n / t_step_na / 40.0:7.1f}x real time")
    print(f"  restore, 200 frames: median {t_restore * 1e3:6.2f} ms  mean {t_restore_mean * 1e3:6.2f} ms")
    per_frame = t_step * short.frames_per_dialog / n
    print(f"  1 min dialog: block writer {t_block:6.2f} s vs per-frame stepping {per_frame:6.2f} s "
          f"(block rendering {per_frame / t_block:4.1f}x faster)")


if __name__ == "__main__":
    main()
