"""Speed and accuracy of the 209-dim speech state, against a straightforward librosa+pyin pipeline.

Run: ``python benchmarks/features.py [--seconds 120] [--baseline-seconds 30] [--repeats 5]``

Everything runs single-threaded (one core). Prints, in one process:
- batch extraction speed in multiples of real time (median over repeats) for each pitch
  backend of dyad, and for the baseline: ``librosa.feature.mfcc`` + RMS dB + ``librosa.pyin``
  + ``librosa.feature.delta`` + the same vectorised functionals; the ratio dyad/baseline;
- streaming cost per 25 ms frame (p50, p99, max) when pushing one frame of audio at a time;
- many streams (``MultiStreamExtractor``, one frame per stream per push) against the same
  streams pushed one ``StreamingExtractor`` at a time: CPU and wall ms per stream-frame,
  the ratio, and that the rows are identical (``--only-streams`` runs just these two);
- pitch accuracy per backend on synthetic voiced signals with known f0 contours (median
  relative error, voicing recall) and false voicing on white noise and silence.
Targets (issue #4): >= 300x real time, >= 20x the baseline, streaming p99 far below 25 ms.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

SR = 16_000


def harmonic(f0: np.ndarray, amp: float, rng: np.random.Generator, noise_db: float = -30.0) -> np.ndarray:
    phase = 2 * np.pi * np.cumsum(f0) / SR
    x = sum(np.where(k * f0 < SR / 2 - 200, np.sin(k * phase) / k, 0.0) for k in range(1, 9))
    x = x * amp / np.sqrt(np.mean(x**2))
    return x + rng.standard_normal(len(x)) * amp * 10 ** (noise_db / 20)


def speechlike(seconds: float, seed: int = 0) -> np.ndarray:
    """Voiced stretches with moving f0 and level, noise bursts, near-silent pauses."""
    rng = np.random.default_rng(seed)
    parts, total = [], int(seconds * SR)
    while sum(len(p) for p in parts) < total:
        dur = int(rng.uniform(0.15, 0.6) * SR)
        kind = rng.choice(["voiced", "voiced", "noise", "pause"])
        if kind == "voiced":
            t = np.arange(dur) / SR
            f0 = rng.uniform(90, 260) * (1 + 0.2 * np.sin(2 * np.pi * rng.uniform(1, 4) * t))
            parts.append(harmonic(f0, rng.uniform(0.02, 0.4), rng))
        elif kind == "noise":
            parts.append(rng.standard_normal(dur) * rng.uniform(0.01, 0.1))
        else:
            parts.append(rng.standard_normal(dur) * 1e-4)
    return np.concatenate(parts)[:total].astype(np.float32)


def timed(fn, repeats: int) -> tuple[float, float]:
    """Median (wall, CPU) seconds. CPU time of this single-threaded process is the cost on
    one core; wall time also counts waiting for the core on a shared machine."""
    fn()  # warm-up (imports, numba JIT of librosa's pyin helpers)
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def librosa_pyin_baseline(x: np.ndarray) -> np.ndarray:
    """What one would write with librosa: mfcc, rms, pyin, delta, then the functionals."""
    import librosa

    from dyad.features.functionals import causal_functionals

    y = x.astype(np.float64)
    kw = dict(n_fft=640, hop_length=400, center=False)
    mfcc = librosa.feature.mfcc(y=y, sr=SR, n_mfcc=13, window="hamming", **kw)
    rms = librosa.feature.rms(y=y, frame_length=640, hop_length=400, center=False)
    intensity = librosa.amplitude_to_db(rms, ref=1.0)
    f0, _, prob = librosa.pyin(y, fmin=75, fmax=600, sr=SR, frame_length=640, hop_length=400, center=False)
    pitch = 12 * np.log2(np.nan_to_num(f0, nan=27.5) / 27.5)
    n = min(mfcc.shape[1], intensity.shape[1], len(pitch))
    prosody = np.vstack([intensity[:, :n], pitch[None, :n], prob[None, :n]])
    deltas = librosa.feature.delta(prosody, width=3, mode="nearest")
    desc = np.vstack([mfcc[:, :n], prosody, deltas]).T
    return causal_functionals(desc, n, 40, min_valid=3, empty_value=0.0).astype(np.float32)


def streaming_costs(x: np.ndarray, chunk: int) -> np.ndarray:
    from dyad.features import StreamingExtractor

    ex = StreamingExtractor()
    ex.push(x[:SR])  # warm-up
    ex.reset()
    wall, cpu = [], []
    for start in range(0, len(x) - chunk + 1, chunk):
        t0, c0 = time.perf_counter(), time.process_time()
        ex.push(x[start : start + chunk])
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return np.asarray(wall), np.asarray(cpu)


def multistream_costs(x: np.ndarray, n_streams: int, n_frames: int, repeats: int) -> dict[str, float]:
    """ms per stream-frame (median over repeats, CPU and wall) of ``n_streams`` streams advanced
    one frame at a time: one ``MultiStreamExtractor`` push per frame vs one
    ``StreamingExtractor`` push per stream and frame. The streams are forks of extractors
    warmed up on different stretches of ``x`` (full 1 s history), as in the ground truth."""
    from dyad.features import StreamingExtractor
    from dyad.features.streaming import MultiStreamExtractor

    hop = 400
    offsets = [(i * 7919 * hop) % (len(x) - (n_frames + 60) * hop) // hop * hop for i in range(n_streams)]
    warmed = []
    for off in offsets:
        ex = StreamingExtractor()
        ex.push(x[off : off + 60 * hop])
        warmed.append(ex)
    audio = np.stack([x[off + 60 * hop : off + (60 + n_frames) * hop] for off in offsets]).reshape(n_streams, n_frames, hop)
    import copy

    def single():
        exs = [copy.deepcopy(e) for e in warmed]
        return [np.concatenate([exs[b].push(audio[b, k]) for k in range(n_frames)]) for b in range(n_streams)]

    def multi():
        ms = MultiStreamExtractor.from_extractors(warmed)
        return np.concatenate([ms.push(audio[:, k]) for k in range(n_frames)], axis=1)

    same = all(np.array_equal(a, m) for a, m in zip(single(), multi()))
    (sw, sc), (mw, mc) = timed(single, repeats), timed(multi, repeats)
    per = 1e3 / (n_streams * n_frames)
    return {"single_cpu": sc * per, "single_wall": sw * per, "multi_cpu": mc * per, "multi_wall": mw * per, "same": same}


def accuracy(backend: str) -> dict[str, float]:
    from dyad.features import FeatureConfig
    from dyad.features.pitch import get_pitch_backend

    cfg = FeatureConfig(pitch_backend=backend, allow_noncausal=backend == "pyin")
    fn, _ = get_pitch_backend(backend)
    rng = np.random.default_rng(7)
    t = np.arange(2 * SR) / SR
    contours = {
        "glide": 100 + 100 * t,
        "vibrato": 180 + 40 * np.sin(2 * np.pi * 3 * t),
        "low": 85 + 15 * t,
        "risefall": 220 + 120 * np.sin(np.pi * t / 2),
    }

    def run(x):
        n = len(x) // cfg.hop_samples
        seg = np.concatenate([np.zeros(cfg.win_samples - cfg.hop_samples), x[: n * cfg.hop_samples]])
        return fn(seg.astype(np.float64), n, cfg)

    errors, recall = [], []
    for f0_true in contours.values():
        f0, _ = run(harmonic(f0_true, 0.3, rng, noise_db=-25.0))
        n = len(f0)
        centre = (np.arange(n) + 1) * cfg.hop_samples - cfg.win_samples // 2
        full = (np.arange(n) + 1) * cfg.hop_samples >= cfg.win_samples
        truth = f0_true[np.clip(centre, 0, None)]
        ok = full & np.isfinite(f0)
        errors.append(np.abs(f0[ok] - truth[ok]) / truth[ok])
        recall.append(ok.sum() / full.sum())
    f0_noise, _ = run(rng.standard_normal(4 * SR) * 0.1)
    f0_sil, _ = run(np.zeros(2 * SR))
    err = np.concatenate(errors)
    return {
        "median_err_%": 100 * float(np.median(err)),
        "p90_err_%": 100 * float(np.percentile(err, 90)),
        "voicing_recall_%": 100 * float(np.mean(recall)),
        "noise_voiced_%": 100 * float(np.isfinite(f0_noise).mean()),
        "silence_voiced_%": 100 * float(np.isfinite(f0_sil).mean()),
    }


def streaming_section(x: np.ndarray) -> None:
    print("\n# streaming, cost per push in ms (CPU | wall)")
    for chunk, label in [(400, "one 25 ms frame per push"), (160, "10 ms pushes"), (1600, "100 ms pushes")]:
        w, c = streaming_costs(x[: 60 * SR], chunk)
        w, c = w * 1e3, c * 1e3
        print(f"{label:26s} CPU p50 {np.percentile(c, 50):.3f} p99 {np.percentile(c, 99):.3f} max {c.max():.3f}"
              f"  | wall p50 {np.percentile(w, 50):.3f} p99 {np.percentile(w, 99):.3f} max {w.max():.3f}")


def multistream_section(x: np.ndarray, args: argparse.Namespace) -> None:
    print(f"\n# many streams, one frame per stream per push, {args.stream_frames} frames, ms per stream-frame "
          f"(median of {args.repeats}; load {os.getloadavg()})")
    print(f"{'streams':>7s} {'single CPU':>10s} {'multi CPU':>10s} {'ratio':>6s} {'single wall':>11s} {'multi wall':>10s} {'ratio':>6s}  rows identical")
    for n in (int(v) for v in args.streams.split(",")):
        r = multistream_costs(x, n, args.stream_frames, args.repeats)
        print(f"{n:7d} {r['single_cpu']:10.3f} {r['multi_cpu']:10.3f} {r['single_cpu'] / r['multi_cpu']:5.1f}x "
              f"{r['single_wall']:11.3f} {r['multi_wall']:10.3f} {r['single_wall'] / r['multi_wall']:5.1f}x  {r['same']}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=120.0, help="audio length for dyad's pipeline")
    parser.add_argument("--baseline-seconds", type=float, default=30.0, help="audio length for the pyin pipelines")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--streams", default="1,8,32,64", help="stream counts of the multi-stream section")
    parser.add_argument("--stream-frames", type=int, default=200, help="frames pushed per stream in the multi-stream section")
    parser.add_argument("--only-streams", action="store_true", help="run only the streaming and multi-stream sections")
    args = parser.parse_args()

    from dyad.features import FeatureConfig, extract_features

    x = speechlike(args.seconds, seed=1)
    if args.only_streams:
        streaming_section(x)
        multistream_section(x, args)
        return
    xb = x[: int(args.baseline_seconds * SR)]
    print(f"# features benchmark, single thread, {args.seconds:g} s speech-like audio (pyin pipelines: {args.baseline_seconds:g} s), median of {args.repeats}")
    rows = {}
    rows["dyad yin (default)"] = timed(lambda: extract_features(x), args.repeats), args.seconds
    rows["dyad praat"] = timed(lambda: extract_features(x, FeatureConfig(pitch_backend="praat")), args.repeats), args.seconds
    pyin_reps = max(2, args.repeats // 2)
    rows["dyad pyin (non-causal)"] = timed(lambda: extract_features(xb, FeatureConfig(pitch_backend="pyin", allow_noncausal=True)), pyin_reps), args.baseline_seconds
    rows["baseline librosa+pyin"] = timed(lambda: librosa_pyin_baseline(xb), pyin_reps), args.baseline_seconds
    rt = {k: (secs / w, secs / c) for k, ((w, c), secs) in rows.items()}
    base_wall, base_cpu = rt["baseline librosa+pyin"]
    print(f"{'pipeline':26s} {'x RT (CPU)':>11s} {'vs baseline':>12s} {'x RT (wall)':>12s} {'vs baseline':>12s}")
    for name, (w, c) in rt.items():
        print(f"{name:26s} {c:11.1f} {c / base_cpu:11.1f}x {w:12.1f} {w / base_wall:11.1f}x")
    wall, cpu = rt["dyad yin (default)"]
    for label, v, b in (("CPU", cpu, base_cpu), ("wall", wall, base_wall)):
        print(f"[{label}] target >= 300x real time: {'PASS' if v >= 300 else 'FAIL'} ({v:.0f}x); "
              f">= 20x baseline: {'PASS' if v / b >= 20 else 'FAIL'} ({v / b:.1f}x)")
    print(f"2 channel-hours at the default: {2 * 3600 / cpu:.1f} s CPU on one core ({2 * 3600 / wall:.1f} s wall)")

    streaming_section(x)
    multistream_section(x, args)

    print("\n# pitch accuracy (4 known contours, harmonic + noise at -25 dB; 4 s white noise; 2 s silence)")
    print(f"{'backend':8s} {'median err %':>12s} {'p90 err %':>10s} {'voicing recall %':>17s} {'noise voiced %':>15s} {'silence voiced %':>17s}")
    for backend in ("yin", "praat", "pyin"):
        a = accuracy(backend)
        print(f"{backend:8s} {a['median_err_%']:12.3f} {a['p90_err_%']:10.3f} {a['voicing_recall_%']:17.1f} {a['noise_voiced_%']:15.1f} {a['silence_voiced_%']:17.1f}")


if __name__ == "__main__":
    main()
