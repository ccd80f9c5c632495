"""Benchmark of the MDP stage: dataset build, env stepping, interactive simulated stepping.

1. **Dataset build** at the paper's scale: a 10-hour corpus (both agents: ~2.9 M tuples,
   ~2.4 GB of float32 observations, ~4.9 GB on disk with the next observations) built from
   per-dialog cached features and rewards. The per-dialog caches are synthesised directly
   (random float32 features (T, 209) per speaker saved as ``.npy``, rewards and labels of
   the right sizes): this measures the MDP stage, not feature extraction. The build runs in
   a child process so its peak RSS (VmHWM) is its own. Baseline, side by side: writing the
   same bytes the dataset holds to disk with plain sequential ``write`` calls.
   Targets: <= 120 s on 2 cores; peak RSS <= 1.5x the output size.
2. **Env stepping** in steps/s: the raw PettingZoo env and the same env through torchrl's
   ``PettingZooWrapper`` (ratio = wrapper overhead).
3. **Interactive simulated stepping** (target >= 40 steps/s = real time): the env in
   simulated mode with the simulator's InteractivePartner, streaming features and pace
   rewards, if ``dyad.simulate`` is available.

4. **Fold preparation** (``--fold-hours``, default 2 h): a fold's learner data the old way
   (``loso_fold``, then a copy of the rows and standardised observations, as the pipeline did)
   versus ``dyad.mdp.collect_fold`` (the collector streams memmap slices into a torchrl
   storage and standardises in place), alternating in one child process, medians and ratio,
   on the first and a middle fold; the two are checked bitwise equal.

5. **From a simulated corpus** (``--simulated-corpus``): a real corpus written by
   ``dyad.simulate`` (default 0.5 h: 5 sessions x 2 dialogs), its feature cache warmed by
   ``dyad.features.cached_features`` (not timed), then ``dyad.mdp.build_dataset`` timed in a
   child process: the real path, reading the cached features and computing rewards and labels
   with the real stages. Targets scaled to its size: <= 120 s per 10 hours; peak RSS growth
   during the build <= 1.5x the output (at this scale the interpreter's own ~0.8 GB would
   dominate an absolute ratio).

Every target is checked; the script exits with status 1 if any is missed.

Run: ``python benchmarks/dataset.py [--hours 10] [--out /tmp/dyad-bench-mdp] [--fold-hours 2]
[--simulated-corpus [--sim-hours 0.5]]``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HOP_S = 0.025
N_FEATURES = 209
ACTIONS = ("none", "laugh")


def _vm_hwm_bytes() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return -1


def synthesise_caches(root: Path, hours: float, dialog_minutes: float, n_sessions: int, seed: int = 0) -> list[dict]:
    """Per-dialog cached arrays on disk: features per speaker, rewards (2, T), labels (2, T)."""
    rng = np.random.default_rng(seed)
    n_dialogs = max(n_sessions, int(round(hours * 60 / dialog_minutes)))
    T = int(dialog_minutes * 60 / HOP_S)
    root.mkdir(parents=True, exist_ok=True)
    index = []
    for k in range(n_dialogs):
        d = root / f"d{k:04d}"
        d.mkdir(exist_ok=True)
        for i in (0, 1):
            np.save(d / f"features_{i}.npy", rng.standard_normal((T, N_FEATURES), dtype=np.float32))
        np.save(d / "rewards.npy", rng.random((2, T), dtype=np.float32))
        np.save(d / "actions.npy", (rng.random((2, T)) < 0.05).astype(np.int64))
        index.append({"dialog": f"d{k:04d}", "session": f"s{k % n_sessions}", "n_frames": T, "path": str(d)})
    (root / "index.json").write_text(json.dumps(index))
    return index


def build_child(cache_root: Path, out: Path) -> dict:
    """Child process: build the dataset from the caches; report time, peak RSS, size."""
    from dyad.mdp.dataset import DialogHeader, DyadDataset, build_dataset_from_arrays
    from dyad.mdp.tuples import DialogArrays

    index = json.loads((cache_root / "index.json").read_text())
    headers = [DialogHeader(e["dialog"], e["session"], (f"{e['dialog']}_A", f"{e['dialog']}_B"), ("F", "M"), e["n_frames"]) for e in index]
    rss0 = _vm_hwm_bytes()

    def load(i: int) -> DialogArrays:
        e = index[i]
        d = Path(e["path"])
        return DialogArrays(
            dialog=e["dialog"], session=e["session"], speakers=headers[i].speakers, roles=headers[i].roles,
            features=(np.load(d / "features_0.npy", mmap_mode="r"), np.load(d / "features_1.npy", mmap_mode="r")),
            actions=np.load(d / "actions.npy"), rewards=np.load(d / "rewards.npy"), hop_s=HOP_S,
        )

    t0 = time.perf_counter()
    ds = build_dataset_from_arrays(headers=headers, load=load, feature_names=[f"f{i}" for i in range(N_FEATURES)],
                                   action_names=ACTIONS, cache_dir=out, config={"bench": 1}, force=True)
    elapsed = time.perf_counter() - t0
    size = sum(p.stat().st_size for p in ds.path.rglob("*.memmap"))
    obs_bytes = ds.td["observation"].numel() * 4
    peak_build = _vm_hwm_bytes()

    from dyad.mdp.folds import loso_fold

    t0 = time.perf_counter()
    reopened = DyadDataset.load(ds.path)
    fold = loso_fold(reopened, 2, normalize=False)  # a middle fold: train = two slices
    load_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    fold = loso_fold(reopened, 2, normalize=True)  # + train-only standardisation (first fold: one pass)
    norm_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    loso_fold(reopened, 3, normalize=True)  # later folds combine the cached session statistics
    norm2_s = time.perf_counter() - t0
    return {"seconds": elapsed, "peak_rss": peak_build, "rss_before": rss0, "output_bytes": size,
            "observation_bytes": obs_bytes, "tuples": len(ds), "path": str(ds.path),
            "fold_load_s": load_s, "fold_load_and_normalise_s": norm_s, "next_fold_normalised_s": norm2_s, "fold_n_train": len(fold.train_index),
            "peak_rss_after_fold": _vm_hwm_bytes()}


def _standardised_copy(td, norm):
    """The pipeline's fold preparation before ``collect_fold`` (kept verbatim as the baseline):
    a copy of the rows in memory, then both observations standardised (new tensors)."""
    import torch

    from dyad.mdp import schema
    from dyad.mdp.folds import normalize_td

    out = td.to_tensordict() if hasattr(td, "to_tensordict") else td.clone()
    if norm is not None:
        out = normalize_td(norm, out)
        for key in (schema.OBSERVATION, schema.NEXT_OBSERVATION):
            out.set(key, torch.as_tensor(out.get(key), dtype=torch.float32))
    return out


def fold_mem_child(out: Path, which: str) -> dict:
    """Child process: the peak RSS growth of preparing middle fold 2 one way (old or new)."""
    from dyad.mdp import collect_fold
    from dyad.mdp.dataset import DyadDataset
    from dyad.mdp.folds import loso_fold

    (path,) = [p.parent for p in out.glob("*/dyad_meta.json")]
    ds = DyadDataset.load(path)
    rss0 = _vm_hwm_bytes()
    if which == "old":
        fold = loso_fold(ds, 2, n_folds=5, normalize=True)
        got = (_standardised_copy(fold.train, fold.normalizer), _standardised_copy(fold.test, fold.normalizer))
    else:
        data = collect_fold(ds, 2, n_folds=5, normalize=True)
        got = (data.train, data.test)
    held = sum(t.numel() * t.element_size() for td in got for t in td.values(True, True))
    return {"rss_growth": _vm_hwm_bytes() - rss0, "held_bytes": held}


def fold_prep_child(cache_root: Path, out: Path, repeats: int) -> dict:
    """Child process: a fold's learner data, the old way (loso_fold + copy + standardise) and
    through ``collect_fold`` (collector -> torchrl storage, in-place standardisation), side by
    side, alternating, on a first and a middle fold. Checks the two are bitwise equal."""
    import gc

    import torch

    from dyad.mdp import collect_fold, schema
    from dyad.mdp.dataset import DialogHeader, build_dataset_from_arrays
    from dyad.mdp.folds import loso_fold, session_stats
    from dyad.mdp.tuples import DialogArrays

    index = json.loads((cache_root / "index.json").read_text())
    headers = [DialogHeader(e["dialog"], e["session"], (f"{e['dialog']}_A", f"{e['dialog']}_B"), ("F", "M"), e["n_frames"]) for e in index]

    def load(i: int) -> DialogArrays:
        e = index[i]
        d = Path(e["path"])
        return DialogArrays(dialog=e["dialog"], session=e["session"], speakers=headers[i].speakers, roles=headers[i].roles,
                            features=(np.load(d / "features_0.npy", mmap_mode="r"), np.load(d / "features_1.npy", mmap_mode="r")),
                            actions=np.load(d / "actions.npy"), rewards=np.load(d / "rewards.npy"), hop_s=HOP_S)

    ds = build_dataset_from_arrays(headers=headers, load=load, feature_names=[f"f{i}" for i in range(N_FEATURES)],
                                   action_names=ACTIONS, cache_dir=out, config={"bench": "folds"})
    session_stats(ds)  # the per-session statistics cache both paths use (one pass, not timed)

    def old(k: int):
        fold = loso_fold(ds, k, n_folds=5, normalize=True)
        return _standardised_copy(fold.train, fold.normalizer), _standardised_copy(fold.test, fold.normalizer)

    def new(k: int):
        data = collect_fold(ds, k, n_folds=5, normalize=True)
        return data.train, data.test

    res: dict = {"tuples": len(ds)}
    for k in (0, 2):
        a, b = old(k), new(k)  # warm the page cache for both; and check they agree
        for key in (schema.OBSERVATION, schema.NEXT_OBSERVATION, schema.ACTION, schema.REWARD, schema.EPISODE):
            assert torch.equal(a[0].get(key), b[0].get(key)) and torch.equal(a[1].get(key), b[1].get(key)), key
        res[f"fold{k}_n_train"] = len(a[0])
        del a, b
        times: dict[str, list[float]] = {"old": [], "new": []}
        for _ in range(repeats):
            for name, fn in (("old", old), ("new", new)):
                gc.collect()
                t0 = time.perf_counter()
                got = fn(k)
                times[name].append(time.perf_counter() - t0)
                del got
        res[f"fold{k}"] = {name: statistics.median(v) for name, v in times.items()}
        res[f"fold{k}_all"] = times
    return res


def bench_fold_prep(out: Path, hours: float, repeats: int) -> dict:
    synthesise_caches(out / "caches", hours, 5.0, 5, seed=1)
    proc = subprocess.run([sys.executable, __file__, "--child", "folds", "--out", str(out), "--fold-repeats", str(repeats)],
                          capture_output=True, text=True, check=True)
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    for which in ("old", "new"):  # each in a fresh process, so the peak is its own
        proc = subprocess.run([sys.executable, __file__, "--child", "foldmem", "--which", which, "--out", str(out)],
                              capture_output=True, text=True, check=True)
        res[f"mem_{which}"] = json.loads(proc.stdout.strip().splitlines()[-1])
    return res


def simulated_corpus_child(root: Path, out: Path) -> dict:
    """Child process: ``build_dataset`` on a simulated corpus whose feature cache is warm."""
    import dyad.simulate  # noqa: F401 - registers the "simulated" reader
    from dyad.corpus import read_corpus
    from dyad.mdp import build_dataset

    corpus = read_corpus("simulated", root=root)
    rss0 = _vm_hwm_bytes()
    t0 = time.perf_counter()
    ds = build_dataset(corpus, action_space="laugh", cache_dir=out / "datasets",
                       feature_cache_dir=out / "features", force=True)
    elapsed = time.perf_counter() - t0
    size = sum(p.stat().st_size for p in ds.path.rglob("*.memmap"))
    return {"seconds": elapsed, "peak_rss": _vm_hwm_bytes(), "rss_before": rss0, "output_bytes": size,
            "tuples": len(ds), "dialogs": ds.meta["counts"]["dialogs"], "frames": ds.meta["counts"]["frames"],
            "hop_s": ds.meta["hop_s"], "mean_reward": ds.meta["counts"]["mean_reward"],
            "actions": ds.meta["counts"]["actions"]}


def bench_simulated_corpus(out: Path, hours: float, sessions: int) -> dict:
    """Simulate a corpus, warm its feature cache (untimed), time ``build_dataset`` in a child."""
    from dyad.corpus import read_corpus
    from dyad.features import FeatureConfig, cached_features
    from dyad.simulate import simulate_corpus
    from dyad.simulate.config import SimConfig

    per_session = 2
    cfg = SimConfig(seed=0, sessions=sessions, dialogs_per_session=per_session,
                    minutes=hours * 60.0 / (sessions * per_session))
    t0 = time.perf_counter()
    root = simulate_corpus(cfg, out / "corpus", progress=False, overwrite=True)
    sim_s = time.perf_counter() - t0
    corpus = read_corpus("simulated", root=root)
    t0 = time.perf_counter()
    feats = FeatureConfig()
    for d in corpus.dialogs:
        for i in (0, 1):
            cached_features(d, i, feats, out / "features")
    feat_s = time.perf_counter() - t0
    proc = subprocess.run([sys.executable, __file__, "--child", "simcorpus", "--out", str(out)],
                          capture_output=True, text=True, check=True)
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    res.update({"simulate_s": sim_s, "feature_cache_s": feat_s, "hours": hours})
    return res


def baseline_write(out_dir: Path, nbytes: int, chunk: int = 64 << 20) -> float:
    """Seconds to write ``nbytes`` sequentially with plain ``write`` calls, fsynced."""
    out_dir.mkdir(parents=True, exist_ok=True)
    buf = np.random.default_rng(0).bytes(chunk)
    path = out_dir / "baseline.bin"
    t0 = time.perf_counter()
    with open(path, "wb") as fh:
        left = nbytes
        while left > 0:
            n = min(left, chunk)
            fh.write(buf[:n])
            left -= n
        fh.flush()
        os.fsync(fh.fileno())
    elapsed = time.perf_counter() - t0
    path.unlink()
    return elapsed


def bench_env(n_steps: int = 2000, repeats: int = 3) -> dict:
    """Steps/s of the replay env: raw PettingZoo vs through torchrl's PettingZooWrapper."""
    import torch
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    from dyad.mdp.env import DyadParallelEnv
    from dyad.mdp.synthetic import synthetic_dialog

    dialog = synthetic_dialog("bench", "s0", n_frames=n_steps + 1, n_features=N_FEATURES, seed=1)

    def raw() -> float:
        env = DyadParallelEnv([dialog], action_names=ACTIONS)
        obs, infos = env.reset(seed=0)
        t0 = time.perf_counter()
        n = 0
        while env.agents:
            obs, *_ , infos = env.step({a: infos[a]["recorded_action"] for a in env.agents})
            n += 1
        return n / (time.perf_counter() - t0)

    def wrapped() -> float:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            env = PettingZooWrapper(DyadParallelEnv([dialog], action_names=ACTIONS), return_state=False)
        td = env.reset()
        t0 = time.perf_counter()
        n = 0
        while True:
            td["speaker", "action"] = torch.zeros(2, dtype=torch.int64)
            td = env.step(td)
            n += 1
            if td["next", "done"].any():
                break
            td = td["next"]
        return n / (time.perf_counter() - t0)

    raw_sps = [raw() for _ in range(repeats)]
    wrapped_sps = [wrapped() for _ in range(repeats)]
    return {"raw_steps_per_s": statistics.median(raw_sps), "torchrl_steps_per_s": statistics.median(wrapped_sps)}


def bench_simulated(n_steps: int = 400) -> dict | None:
    """Steps/s of the env in simulated mode (InteractivePartner + streaming features + rewards)."""
    try:
        from dyad.mdp.env import DyadParallelEnv

        env = DyadParallelEnv(mode="simulated")
    except ImportError as exc:
        return {"skipped": f"simulated mode unavailable: {exc}"}
    env.reset(seed=0)
    n_steps = min(n_steps, env.n_frames - 2)
    t0 = time.perf_counter()
    for k in range(n_steps):
        env.step({a: int(k % 80 < 20) for a in env.agents})  # some laughs, so the partner reacts
    sps = n_steps / (time.perf_counter() - t0)

    import torch
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        wrapped = PettingZooWrapper(DyadParallelEnv(mode="simulated", max_cycles=n_steps), return_state=False)
    td = wrapped.reset()
    t0 = time.perf_counter()
    for k in range(n_steps):
        td["speaker", "action"] = torch.full((2,), int(k % 80 < 20), dtype=torch.int64)
        td = wrapped.step(td)
        if td["next", "done"].any():
            break
        td = td["next"]
    wsps = (k + 1) / (time.perf_counter() - t0)
    return {"simulated_steps_per_s": sps, "simulated_torchrl_steps_per_s": wsps, "steps": n_steps}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--hours", type=float, default=10.0)
    p.add_argument("--dialog-minutes", type=float, default=5.0)
    p.add_argument("--sessions", type=int, default=5)
    p.add_argument("--out", type=Path, default=Path("/tmp/dyad-bench-mdp"))
    p.add_argument("--keep", action="store_true", help="keep the caches and dataset")
    p.add_argument("--skip-build", action="store_true")
    p.add_argument("--simulated-corpus", action="store_true",
                   help="also build from a simulated corpus's real feature cache via build_dataset")
    p.add_argument("--sim-hours", type=float, default=0.5, help="size of that simulated corpus")
    p.add_argument("--fold-hours", type=float, default=2.0,
                   help="corpus size of the fold-preparation comparison (0: skip); the old path holds ~3 copies of a middle fold's training rows")
    p.add_argument("--fold-repeats", type=int, default=3)
    p.add_argument("--which", choices=["old", "new"], help=argparse.SUPPRESS)
    p.add_argument("--child", choices=["build", "simcorpus", "folds", "foldmem"], help=argparse.SUPPRESS)
    args = p.parse_args()

    if args.child == "build":
        print(json.dumps(build_child(args.out / "caches", args.out / "datasets")))
        return
    if args.child == "folds":
        print(json.dumps(fold_prep_child(args.out / "caches", args.out / "datasets", args.fold_repeats)))
        return
    if args.child == "foldmem":
        print(json.dumps(fold_mem_child(args.out / "datasets", args.which)))
        return
    if args.child == "simcorpus":
        print(json.dumps(simulated_corpus_child(args.out / "corpus", args.out)))
        return

    results: dict = {}
    misses: list[str] = []

    def check(ok: bool, what: str) -> str:
        if not ok:
            misses.append(what)
        return "met" if ok else "MISSED"

    if not args.skip_build:
        t0 = time.perf_counter()
        index = synthesise_caches(args.out / "caches", args.hours, args.dialog_minutes, args.sessions)
        print(f"synthesised {len(index)} dialogs of cached arrays in {time.perf_counter() - t0:.1f} s (not timed)")
        proc = subprocess.run([sys.executable, __file__, "--child", "build", "--out", str(args.out)],
                              capture_output=True, text=True, check=True)
        build = json.loads(proc.stdout.strip().splitlines()[-1])
        base = baseline_write(args.out / "baseline", build["output_bytes"])
        results["build"] = build
        gb = 1e9
        print(f"dataset: {build['tuples']:,} tuples, observations {build['observation_bytes'] / gb:.2f} GB, "
              f"output {build['output_bytes'] / gb:.2f} GB")
        limit_s = 120.0 * args.hours / 10.0
        verdict = check(build["seconds"] <= limit_s, f"build {build['seconds']:.1f} s > {limit_s:.0f} s")
        print(f"build time: {build['seconds']:.1f} s (target <= {limit_s:.0f} s: {verdict}); baseline sequential "
              f"write of the same bytes: {base:.1f} s; ratio {build['seconds'] / base:.2f}x")
        # at the scale the absolute peak is checked; below it the interpreter's own
        # memory would dominate, so the growth during the build is
        full = args.hours >= 10.0
        rss = build["peak_rss"] if full else build["peak_rss"] - build["rss_before"]
        verdict = check(rss <= 1.5 * build["output_bytes"], f"peak RSS {rss / gb:.2f} GB > 1.5x output")
        print(f"peak RSS: {build['peak_rss'] / gb:.2f} GB (before build {build['rss_before'] / gb:.2f} GB); "
              f"{'peak' if full else 'growth'} / output {rss / build['output_bytes']:.2f}x (target <= 1.5x: {verdict})")
        print(f"loading middle fold 2 (open + LOSO views, no copy): {build['fold_load_s']:.2f} s; with the "
              f"train-only standardisation over {build['fold_n_train']:,} rows: {build['fold_load_and_normalise_s']:.1f} s; "
              f"next fold (cached session statistics): {build['next_fold_normalised_s']:.2f} s; "
              f"peak RSS after: {build['peak_rss_after_fold'] / gb:.2f} GB")
        if not args.keep:
            shutil.rmtree(args.out, ignore_errors=True)
    if args.fold_hours > 0:
        fp = bench_fold_prep(args.out / "folds", args.fold_hours, args.fold_repeats)
        results["fold_prep"] = fp
        for k, what in ((0, "first fold (train = one slice)"), (2, "middle fold (train = two slices)")):
            t = fp[f"fold{k}"]
            print(f"fold preparation, {what}, {fp[f'fold{k}_n_train']:,} training rows of {fp['tuples']:,} "
                  f"({args.fold_hours} h corpus), median of {args.fold_repeats}: loso_fold + copy + standardise "
                  f"{t['old']:.2f} s, collect_fold (collector -> torchrl storage) {t['new']:.2f} s; "
                  f"ratio old/new {t['old'] / t['new']:.2f}x (bitwise equal: checked)")
        mo, mn = fp["mem_old"], fp["mem_new"]
        print(f"fold preparation, middle fold, peak RSS growth (fresh process each): old path "
              f"{mo['rss_growth'] / 1e9:.2f} GB, collect_fold {mn['rss_growth'] / 1e9:.2f} GB, for "
              f"{mn['held_bytes'] / 1e9:.2f} GB of train + test rows held; ratio old/new "
              f"{mo['rss_growth'] / max(mn['rss_growth'], 1):.2f}x")
        if not args.keep:
            shutil.rmtree(args.out / "folds", ignore_errors=True)
    env = bench_env()
    results["env"] = env
    print(f"env steps/s (median of 3): raw PettingZoo {env['raw_steps_per_s']:.0f}, "
          f"through torchrl PettingZooWrapper {env['torchrl_steps_per_s']:.0f} "
          f"(ratio {env['raw_steps_per_s'] / env['torchrl_steps_per_s']:.1f}x)")
    sim = bench_simulated()
    results["simulated"] = sim
    if sim and "simulated_steps_per_s" in sim:
        verdict = check(sim["simulated_steps_per_s"] >= 40.0, f"simulated {sim['simulated_steps_per_s']:.1f} steps/s < 40")
        print(f"simulated interactive steps/s: {sim['simulated_steps_per_s']:.1f} raw, "
              f"{sim['simulated_torchrl_steps_per_s']:.1f} through torchrl, over {sim['steps']} steps "
              f"(target >= 40: {verdict})")
    else:
        print(f"simulated interactive stepping: {sim['skipped']}")
        misses.append("simulated stepping not measured")
    if args.simulated_corpus:
        out = args.out / "simulated-corpus"
        sc = bench_simulated_corpus(out, args.sim_hours, args.sessions)
        results["simulated_corpus"] = sc
        gb = 1e9
        limit_s = 120.0 * args.sim_hours / 10.0
        verdict = check(sc["seconds"] <= limit_s, f"simulated-corpus build {sc['seconds']:.1f} s > {limit_s:.1f} s")
        growth = sc["peak_rss"] - sc["rss_before"]
        verdict_rss = check(growth <= 1.5 * sc["output_bytes"],
                            f"simulated-corpus RSS growth {growth / gb:.2f} GB > 1.5x output")
        print(f"simulated corpus ({sc['hours']} h, {sc['dialogs']} dialogs; simulated in {sc['simulate_s']:.0f} s, "
              f"features cached in {sc['feature_cache_s']:.0f} s, not timed): build_dataset {sc['tuples']:,} tuples "
              f"in {sc['seconds']:.1f} s (target <= {limit_s:.1f} s: {verdict}); output {sc['output_bytes'] / gb:.3f} GB; "
              f"peak RSS {sc['peak_rss'] / gb:.2f} GB, growth {growth / gb:.3f} GB = "
              f"{growth / sc['output_bytes']:.2f}x output (target <= 1.5x: {verdict_rss})")
        if not args.keep:
            shutil.rmtree(out, ignore_errors=True)
    if not args.keep and args.out.is_dir() and not any(args.out.iterdir()):
        args.out.rmdir()
    print(json.dumps(results))
    if misses:
        print("targets missed: " + "; ".join(misses), file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
