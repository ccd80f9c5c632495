"""Gradient steps per second of ``algorithms.train`` vs a hand-written plain PyTorch loop.

The paper's network (209-100-25-2, ReLU), batch 256, 1 or 2 threads, for batch-DQN, offline
DQN and NFQ. Each plain loop does the identical update on the same data (same initial weights, same
loss, same optimizer, the same minibatches; for batch-DQN the same filter draws, the same
index_select ring buffer and the same buffer samples), so the final weights are compared and
the script fails if they differ by more than ``WEIGHT_TOL``. Timings are end-to-end wall clock of ``train()`` (setup, sampling, loss,
optimizer, target refresh, one final evaluation on 1024 tuples) against the plain loop's wall
clock; the two alternate, and the median over repeats is reported, with the ratio of the
medians and the median of the per-repeat ratios (each ``train()`` timing against the plain timing
right after it, which is what a shared, drifting machine load disturbs least). The load average
is printed before and after each table.

Run: ``/work/venv/bin/python benchmarks/training.py [--steps 588] [--repeats 5] [--threads 1,2]``
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
import warnings
from pathlib import Path

import torch
from tensordict import TensorDict
from torch import nn

# run from a checkout: an editable install made before algorithms/__init__.py existed maps
# `algorithms` to a namespace package
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from algorithms import algorithm_preset, train  # noqa: E402
from algorithms.networks import make_mlp  # noqa: E402

F, A, BATCH, GAMMA = 209, 2, 256, 0.99
#: max |w_train - w_plain| accepted at the end of a timing run (both are float32 CPU runs of the
#: same operations; measured 0.0)
WEIGHT_TOL = 1e-5


def make_data(n: int, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n + 1, F, generator=g)
    return TensorDict({
        "observation": obs[:-1].clone(),
        "action": torch.randint(0, A, (n,), generator=g),
        "next": TensorDict({
            "observation": obs[1:].clone(),
            "reward": torch.rand(n, 1, generator=g),
            "done": torch.zeros(n, 1, dtype=torch.bool),
            "terminated": torch.zeros(n, 1, dtype=torch.bool),
        }, [n]),
    }, [n])


def config(name: str, steps: int, n: int, **kw):
    steps_per_epoch = math.ceil(n / BATCH)
    if steps % steps_per_epoch:
        raise SystemExit(f"--steps {steps} must be a multiple of the epoch length "
                         f"ceil(n / batch) = ceil({n} / {BATCH}) = {steps_per_epoch} steps "
                         f"(e.g. --steps {max(1, round(steps / steps_per_epoch)) * steps_per_epoch})")
    return algorithm_preset(name, epochs=steps // steps_per_epoch, batch_size=BATCH, gamma=GAMMA,
                            progress=False, logger="none", eval_every_steps=10**9,
                            residual_max_samples=1024, checkpoint_every_steps=10**9, **kw)


# ---- plain PyTorch loops: the same update, no torchrl, no tensordict -------------------------
def _tensors(td):
    return (td["observation"], td["action"], td["next", "observation"], td["next", "reward"].squeeze(-1),
            td["next", "terminated"].squeeze(-1))


def plain_dqn(td, steps, seed, target_update_interval=1000, lr=1e-3):
    obs, act, nobs, rew, term = _tensors(td)
    n = obs.shape[0]
    torch.manual_seed(seed)
    net = make_mlp(F, A)
    target = make_mlp(F, A)
    target.load_state_dict(net.state_dict())
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    rng = torch.Generator().manual_seed(seed)
    for step in range(steps):
        idx = torch.randint(n, (BATCH,), generator=rng)
        q = net(obs[idx]).gather(-1, act[idx].unsqueeze(-1)).squeeze(-1)
        with torch.no_grad():
            y = rew[idx] + GAMMA * (~term[idx]).float() * target(nobs[idx]).max(-1).values
        loss = nn.functional.smooth_l1_loss(q, y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if (step + 1) % target_update_interval == 0:
            target.load_state_dict(net.state_dict())
    return net


def plain_nfq(td, steps, seed, lr=1e-3, iteration_epochs=1):
    obs, act, nobs, rew, term = _tensors(td)
    n = obs.shape[0]
    torch.manual_seed(seed)
    net = make_mlp(F, A)
    frozen = make_mlp(F, A)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    rng = torch.Generator().manual_seed(seed)
    perm, pos = torch.randperm(n, generator=rng), 0
    steps_per_iteration = iteration_epochs * math.ceil(n / BATCH)
    for step in range(steps):
        if step % steps_per_iteration == 0:
            frozen.load_state_dict(net.state_dict())
            with torch.no_grad():
                y_all = torch.cat([rew[s:s + 65536] + GAMMA * (~term[s:s + 65536]).float()
                                   * frozen(nobs[s:s + 65536]).max(-1).values for s in range(0, n, 65536)])
        if pos >= n:
            perm, pos = torch.randperm(n, generator=rng), 0
        idx = perm[pos:pos + BATCH]
        pos += BATCH
        q = net(obs[idx]).gather(-1, act[idx].unsqueeze(-1)).squeeze(-1)
        loss = nn.functional.smooth_l1_loss(q, y_all[idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return net


def plain_batch_dqn(td, steps, seed, capacity=50_000, target_update_interval=1000, lr=1e-3,
                    eps_start=1.0, eps_end=0.1, eps_decay_fraction=0.5):
    obs, act, nobs, rew, term = _tensors(td)
    n = obs.shape[0]
    torch.manual_seed(seed)
    net = make_mlp(F, A)
    target = make_mlp(F, A)
    target.load_state_dict(net.state_dict())
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    rng = torch.Generator().manual_seed(seed)
    rb_rng = torch.Generator().manual_seed(seed + 7919)
    buf = [torch.empty(capacity, F), torch.empty(capacity, dtype=torch.long), torch.empty(capacity, F),
           torch.empty(capacity), torch.empty(capacity, dtype=torch.bool)]
    sample = [torch.empty((BATCH, *b.shape[1:]), dtype=b.dtype) for b in buf]
    size = cursor = 0
    decay = round(eps_decay_fraction * steps)
    updates = 0
    for step in range(steps):
        eps = eps_start + (eps_end - eps_start) * min(step / decay, 1.0)
        idx = torch.randint(n, (BATCH,), generator=rng)
        with torch.no_grad():
            greedy = net(obs[idx]).argmax(-1)
        keep = idx[(torch.rand(BATCH, generator=rb_rng) < eps) | (greedy == act[idx])]
        k = keep.numel()
        # the ring write without allocating temporaries: gather straight into the (at most two)
        # contiguous slices of the ring, as algorithms.losses.PolicyFilteredReplay does
        first = min(k, capacity - cursor)
        for dst, src in zip(buf, (obs, act, nobs, rew, term)):
            torch.index_select(src, 0, keep[:first], out=dst[cursor:cursor + first])
            if first < k:
                torch.index_select(src, 0, keep[first:], out=dst[:k - first])
        cursor = (cursor + k) % capacity
        size = min(size + k, capacity)
        if size < BATCH:
            continue
        j = torch.randint(size, (BATCH,), generator=rb_rng)
        for dst, src in zip(sample, buf):
            torch.index_select(src, 0, j, out=dst)
        o, a, no, r, t = sample
        q = net(o).gather(-1, a.unsqueeze(-1)).squeeze(-1)
        with torch.no_grad():
            y = r + GAMMA * (~t).float() * target(no).max(-1).values
        loss = nn.functional.smooth_l1_loss(q, y)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        updates += 1
        if updates % target_update_interval == 0:
            target.load_state_dict(net.state_dict())
    return net


PLAIN = {"batch_dqn": plain_batch_dqn, "dqn": plain_dqn, "nfq": plain_nfq}


def max_weight_diff(ours, plain_net) -> float:
    a = list(ours.parameters())
    b = list(plain_net.parameters())
    return max(float((x - y).abs().max()) for x, y in zip(a, b))


def _load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=588, help="gradient-loop steps per timing (whole epochs)")
    ap.add_argument("--n", type=int, default=256 * 98, help="training tuples")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", default="2", help="intra-op threads, e.g. 2 or 1,2 (one table each)")
    ap.add_argument("--algorithms", default="batch_dqn,dqn,nfq")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    import logging
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    td = make_data(args.n)
    for threads in (int(t) for t in args.threads.split(",")):
        torch.set_num_threads(threads)
        print(f"paper net {F}-100-25-{A}, batch {BATCH}, N={args.n}, {args.steps} steps per timing, "
              f"{threads} threads, median of {args.repeats} ({_load()})", flush=True)
        print(f"{'algorithm':<10} {'train() steps/s':>16} {'plain steps/s':>14} {'ratio':>7} "
              f"{'paired':>7} {'max |dw|':>10}")
        for name in args.algorithms.split(","):
            cfg = config(name, args.steps, args.n)
            ours, plain = [], []
            # the plain loop gets the preset's NFQ iteration length (the same update)
            extra = {"iteration_epochs": cfg.iteration_epochs} if name == "nfq" else {}
            train(td, cfg, n_actions=A)                           # warm-up (allocator, lazy inits)
            PLAIN[name](td, args.steps // 4, 0, **extra)
            for _ in range(args.repeats):
                t = time.perf_counter()
                res = train(td, cfg, n_actions=A, seed=0)
                ours.append(args.steps / (time.perf_counter() - t))
                t = time.perf_counter()
                net = PLAIN[name](td, args.steps, 0, **extra)
                plain.append(args.steps / (time.perf_counter() - t))
            # same initial weights, same minibatches (and for batch-DQN the same filter draws
            # and buffer samples): the same update, so the same final weights
            diff = max_weight_diff(res.qnet.net.nets[0], net)
            if not diff <= WEIGHT_TOL:
                raise SystemExit(f"{name}: train() and the plain loop end {diff:.3e} apart "
                                 f"(> {WEIGHT_TOL}): they no longer do the identical update")
            mo, mp = statistics.median(ours), statistics.median(plain)
            # each train() timing next to the plain one right after it: robust to load drifts
            paired = statistics.median(o / p for o, p in zip(ours, plain))
            print(f"{name:<10} {mo:>16.1f} {mp:>14.1f} {mo / mp:>7.2f} {paired:>7.2f} {diff:>10.2e}",
                  flush=True)
        print(f"({_load()})", flush=True)


if __name__ == "__main__":
    main()
