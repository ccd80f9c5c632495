"""Per-frame cost of the deployable Listener (audio -> features -> normaliser -> greedy action).

Run: ``python benchmarks/listener.py [--seconds 60] [--chunk 400]``

Single thread. Pushes speech-like audio in chunks of ``--chunk`` samples (400 = one 25 ms frame)
into, side by side in one process (each chunk goes through every variant in turn, so machine
load hits them alike):

- ``extractor``: ``dyad.features.StreamingExtractor`` alone (the baseline: the features);
- ``listener mlp``: the paper's Q-network 209-100-25-2, symmetric;
- ``listener own-action``: the same with ``mdp.own_action_state`` (212 inputs, frame by frame);
- ``listener drqn``: GRU(64) + 25-unit head, hidden state carried.

Prints CPU and wall p50 / p99 / max per push in ms, and the listener's overhead over the
extractor (median of per-push differences). Target: far below the 25 ms frame period.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import importlib.util  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

SR = 16_000


def _speechlike(seconds: float) -> np.ndarray:
    spec = importlib.util.spec_from_file_location("bench_features", Path(__file__).with_name("features.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return np.asarray(mod.speechlike(seconds), dtype=np.float32)


def _model(folder: Path, name: str, audio: np.ndarray, own: bool) -> Path:
    from algorithms import PolicyConfig, algorithm_preset, build_qnetwork
    from algorithms.checkpoint import save_qfunction
    from algorithms.networks import QFunction
    from algorithms.train import TrainResult
    from dyad.features import FeatureConfig, Standardizer, extract_features
    from dyad.mdp.config import MdpConfig
    from dyad.mdp.tuples import own_action_features

    cfg = FeatureConfig()
    obs = extract_features(audio[: 20 * SR], cfg)
    if own:
        obs = np.concatenate([obs, own_action_features(np.arange(len(obs)) % 5 == 0, 2, cfg.hop_s, 10.0)], 1)
    acfg = algorithm_preset(name, logger="none", progress=False)
    torch.manual_seed(0)
    net = build_qnetwork(acfg, obs.shape[1], 2, 1)
    net.trained_groups.fill_(True)
    res = TrainResult(qnet=QFunction(net, None, 2), history=[], config=acfg,
                      policy=dataclasses.replace(PolicyConfig(), n_groups=1), steps=0, steps_per_epoch=1)
    return save_qfunction(folder / f"{name}-{own}.pt", res, normalizer=Standardizer().fit(obs), feature_config=cfg,
                          action_names=["none", "laugh"], mdp_config=MdpConfig(own_action_state=own))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--chunk", type=int, default=400)
    args = ap.parse_args()
    torch.set_num_threads(1)
    from algorithms.listener import Listener
    from dyad.features import StreamingExtractor

    x = _speechlike(args.seconds)
    with tempfile.TemporaryDirectory() as tmp:
        variants = {
            "extractor": StreamingExtractor(),
            "listener mlp": Listener(_model(Path(tmp), "batch_dqn", x, own=False)),
            "listener own-action": Listener(_model(Path(tmp), "batch_dqn", x, own=True)),
            "listener drqn": Listener(_model(Path(tmp), "drqn", x, own=False)),
        }
    for v in variants.values():  # warm-up (allocations, first torch calls), then a fresh dialog
        v.push(x[:SR])
        v.reset()
    names = list(variants)
    wall = {n: [] for n in names}
    cpu = {n: [] for n in names}
    for i, start in enumerate(range(0, len(x) - args.chunk + 1, args.chunk)):
        chunk = x[start : start + args.chunk]
        for j in range(len(names)):
            n = names[(i + j) % len(names)]  # rotate the order: no variant always runs first
            t0, c0 = time.perf_counter(), time.process_time()
            variants[n].push(chunk)
            wall[n].append(time.perf_counter() - t0)
            cpu[n].append(time.process_time() - c0)
    print(f"# Listener cost per push of {args.chunk} samples ({args.chunk / SR * 1e3:.0f} ms), "
          f"{len(cpu[names[0]])} pushes, load average {os.getloadavg()[0]:.1f}")
    print(f"{'variant':<22} {'CPU p50':>8} {'CPU p99':>8} {'CPU max':>8} {'wall p50':>9} {'wall p99':>9} {'wall max':>9}")
    for n in names:
        c, w = np.asarray(cpu[n]) * 1e3, np.asarray(wall[n]) * 1e3
        print(f"{n:<22} {np.median(c):8.3f} {np.percentile(c, 99):8.3f} {c.max():8.3f} "
              f"{np.median(w):9.3f} {np.percentile(w, 99):9.3f} {w.max():9.3f}")
    base = np.asarray(cpu["extractor"])
    for n in names[1:]:
        extra = (np.asarray(cpu[n]) - base) * 1e3
        print(f"{n}: CPU overhead over the extractor, median {np.median(extra):.3f} ms per push, "
              f"ratio of medians {np.median(cpu[n]) / np.median(base):.2f}x")


if __name__ == "__main__":
    main()
