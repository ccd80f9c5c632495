"""Reading an hour of dyadic audio: lazy readers vs decoding everything up front.

Writes (in a temp folder) one hour of dialogs in the generic layout (mono wav per speaker,
turns, events, 120 Hz head motion) and in the IEMOCAP layout (stereo wavs, transcriptions, one
forced alignment per utterance, 120 Hz MOCAP_head), then times, side by side in this process:

- ``read``: the reader as shipped (headers only; IEMOCAP also probes <= 60 s per actor for the
  channel map);
- ``eager``: the same read followed by decoding every speaker's audio (what a reader without
  lazy audio costs; the baseline);
- ``cached``: the read with ``cache_dir`` set, after a first read filled the cache.

Usage:
    python benchmarks/corpus_read.py [--minutes-per-dialog 10] [--dialogs 6] [--repeats 3]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from dyad.corpus import read_corpus
from dyad.corpus.audio import write_wav
from dyad.corpus.testing import speech_like


def _turns(duration: float, rng: np.random.Generator) -> tuple[list, list]:
    """Alternating turns of 1-4 s with small gaps."""
    t, who, out = 0.3, 0, ([], [])
    while t < duration - 5:
        d = float(rng.uniform(1.0, 4.0))
        out[who].append((round(t, 4), round(t + d, 4)))
        t += d + float(rng.uniform(0.1, 0.6))
        who = 1 - who
    return out


def write_generic(root: Path, n_dialogs: int, minutes: float, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    dur = minutes * 60
    spk, turns, events = ["dialog\tsession\tspeaker\trole\taudio"], ["dialog\tspeaker\tstart\tend\ttext"], \
        ["dialog\tspeaker\ttype\tstart\tend"]
    for k in range(n_dialogs):
        did = f"d{k:02d}"
        tt = _turns(dur, rng)
        sig = speech_like(dur, tt, seed=k)
        for i in range(2):
            sid = f"{did}_{i}"
            write_wav(root / "audio" / f"{sid}.wav", sig[:, i])
            spk.append(f"{did}\tS{k % 5 + 1}\t{sid}\t{'AB'[i]}\taudio/{sid}.wav")
            turns += [f"{did}\t{sid}\t{s}\t{e}\tsome words here" for s, e in tt[i]]
            for s, e in tt[i][::4]:
                events.append(f"{did}\t{sid}\tlaugh\t{s}\t{min(e, s + 0.8)}")
        t = np.arange(0, dur, 1 / 120)
        head = root / "head" / did
        head.mkdir(parents=True, exist_ok=True)
        a = np.stack([np.sin(t), np.cos(t), t % 7], axis=1)
        np.savetxt(head / f"{did}_0.tsv", np.column_stack([t, a]), fmt="%.5f", delimiter="\t",
                   header="time\tpitch\troll\tyaw", comments="")
    for name, rows in (("speakers", spk), ("turns", turns), ("events", events)):
        (root / f"{name}.tsv").write_text("\n".join(rows) + "\n")


def write_iemocap(root: Path, n_dialogs: int, minutes: float, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    dur = minutes * 60
    for k in range(n_dialogs):
        sess = k % 5 + 1
        did = f"Ses0{sess}F_impro{k + 1:02d}"
        sdir = root / f"Session{sess}"
        ddir = sdir / "dialog"
        for sub in ("wav", "transcriptions", "MOCAP_head"):
            (ddir / sub).mkdir(parents=True, exist_ok=True)
        tt = _turns(dur, rng)
        write_wav(ddir / "wav" / f"{did}.wav", speech_like(dur, tt, seed=k))
        fa = sdir / "sentences" / "ForcedAlignment" / did
        fa.mkdir(parents=True, exist_ok=True)
        lines = []
        for who, spans in zip("FM", tt):
            for j, (s, e) in enumerate(spans):
                uid = f"{did}_{who}{j:03d}"
                lines.append((s, f"{uid} [{s:08.4f}-{e:08.4f}]: words [LAUGHTER] words"))
                n = int((e - s) * 100) - 1
                mid = n // 2
                rows = ["\t SFrm  EFrm    SegAScr Word", f"\t    0 {mid - 1:5d}    -100 WORD",
                        f"\t{mid:5d} {min(n, mid + 30):5d}    -100 ++LAUGHTER++",
                        f"\t{min(n, mid + 30) + 1:5d} {n + 1:5d}    -100 </s>", " Total score: -300"]
                (fa / f"{uid}.wdseg").write_text("\n".join(rows) + "\n")
        (ddir / "transcriptions" / f"{did}.txt").write_text("\n".join(x for _, x in sorted(lines)) + "\n")
        t = (np.arange(int(dur * 120)) + 1) / 120
        cols = np.column_stack([np.arange(1, len(t) + 1), t, np.sin(t), np.cos(t), t % 3, t, t, t])
        with open(ddir / "MOCAP_head" / f"{did}.txt", "w") as f:
            f.write("Frame# Time pitch roll yaw tra_x tra_y tra_z\n(units)\n")
            np.savetxt(f, cols, fmt="%.4f")


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dialogs", type=int, default=6)
    ap.add_argument("--minutes-per-dialog", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    hours = args.dialogs * args.minutes_per_dialog / 60
    tmp = Path(tempfile.mkdtemp(prefix="dyad-bench-corpus-"))
    try:
        t0 = time.perf_counter()
        write_generic(tmp / "generic", args.dialogs, args.minutes_per_dialog)
        write_iemocap(tmp / "IEMOCAP_full_release", args.dialogs, args.minutes_per_dialog)
        print(f"wrote {hours:.2f} h of dialogs in each layout in {time.perf_counter() - t0:.1f} s ({tmp})")
        for name, root in (("generic", tmp / "generic"), ("iemocap", tmp / "IEMOCAP_full_release")):
            def read(**kw):
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    return read_corpus(name, root=root, **kw)

            def cached():
                return read(cache_dir=str(tmp / "cache"))

            def eager():
                c = read()
                for d in c:
                    for s in d.speakers:
                        s.audio.samples
                return c

            c = read()
            n_ev = sum(len(s.events) for d in c for s in d.speakers)
            n_tu = sum(len(s.turns) for d in c for s in d.speakers)
            lazy_t = _median_time(read, args.repeats)
            eager_t = _median_time(eager, args.repeats)
            cached()  # fill the cache
            cached_t = _median_time(cached, args.repeats)
            print(f"{name:8s} {len(c)} dialogs, {n_tu} turns, {n_ev} events, skipped {len(c.skipped)}: "
                  f"read median {lazy_t:.3f} s ({lazy_t / hours:.3f} s per hour), "
                  f"eager median {eager_t:.3f} s (eager/read {eager_t / lazy_t:.1f}x), "
                  f"cached median {cached_t:.3f} s (read/cached {lazy_t / cached_t:.1f}x)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
