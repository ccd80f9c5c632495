"""The training loop: one readable loop for NFQ, offline DQN, batch-DQN, DRQN, CQL and BC.

Each algorithm is a configuration of shared parts (``algorithms.config``); the steps below are
the whole algorithm, in the order they happen (CleanRL style):

    for step in range(total_steps):
        1. NFQ only, at the start of iteration k: freeze Q_k, targets over the whole set
        2. get a minibatch: uniform | exact epochs | batch-DQN's filtered replay | DRQN slices
        3. loss (torchrl loss module), gradient step (Adam, or full-batch Rprop for NFQ)
        4. target network refresh every N steps (torchrl HardUpdate)
        5. every M steps: Bellman residual on train and held-out data, Q values, throughput
           -> history and logger; every C steps: atomic checkpoint

All randomness comes from seeded generators whose states are checkpointed, so a run resumed
from any checkpoint ends with the same numbers as an uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import torch
from tensordict import TensorDictBase
from torchrl.data import ReplayBuffer, SliceSampler, TensorStorage
from tqdm.auto import tqdm

from algorithms.bellman import residual_stats
from algorithms.checkpoint import load_checkpoint, save_checkpoint
from algorithms.config import AlgorithmConfig, PolicyConfig
from algorithms.losses import (NFQ_TARGET, BCLoss, NFQLoss, PeriodicHardUpdate, PolicyFilteredReplay,
                               RecurrentTDLoss, linear_epsilon, make_cql_loss, make_dqn_loss)
from algorithms.networks import (GroupedQNetwork, QFunction, RecurrentQNetwork, make_mlp,
                                 make_qvalue_actor)
from algorithms.transitions import compact_transitions, validate_transitions
from dyad.mdp import schema

CHECKPOINT_FORMAT = 2  # 2: batch-DQN replay is a tensor ring (format 1 held a torchrl ReplayBuffer)
#: history fields that measure wall-clock time (not reproducible across runs)
TIMING_KEYS = ("steps_per_s", "samples_per_s")


@dataclass
class TrainResult:
    """What :func:`train` returns.

    Attributes:
        qnet: the trained Q-function, ``qnet.q_values(td) -> [N, A]``.
        history: one dict per evaluation point (every ``eval_every_steps`` steps, by default
            every epoch, and at the end): ``step``, ``epoch``, ``loss``, ``train_bellman_residual``,
            ``test_bellman_residual`` (if ``eval_td``), Q statistics, ``steps_per_s``,
            ``samples_per_s``; batch-DQN adds ``epsilon``, ``agreement``, ``greedy_agreement``,
            ``buffer_size``; NFQ adds ``iteration``.
        config: the algorithm config used.
        policy: the policy config used (with ``n_groups`` resolved).
        steps: gradient-loop steps run in total.
        steps_per_epoch: steps in one pass-equivalent over the training set.
        resumed_from_step: the checkpoint step this call resumed from (``None``: fresh run).
    """

    qnet: QFunction
    history: list[dict[str, float]]
    config: AlgorithmConfig
    policy: PolicyConfig
    steps: int
    steps_per_epoch: int
    resumed_from_step: int | None = None

    def column(self, key: str) -> list[float]:
        """One history field over time (``nan`` where absent)."""
        return [row.get(key, float("nan")) for row in self.history]


def _as_config(cfg: Any, cls: type) -> Any:
    if cfg is None:
        return cls()
    if isinstance(cfg, cls):
        return cfg
    if isinstance(cfg, Mapping) or hasattr(cfg, "items"):
        try:
            from omegaconf import DictConfig, OmegaConf
            if isinstance(cfg, DictConfig):
                cfg = OmegaConf.to_container(cfg, resolve=True)
        except ImportError:  # pragma: no cover - omegaconf is a dependency
            pass
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(cfg) - names
        if unknown:
            raise ValueError(f"{cls.__name__}: unknown fields {sorted(unknown)}")
        return cls(**dict(cfg))
    raise TypeError(f"expected a {cls.__name__}, a mapping or None, got {type(cfg).__name__}")


def build_qnetwork(cfg: AlgorithmConfig, in_features: int, n_actions: int, n_groups: int) -> GroupedQNetwork:
    """The Q-network of ``cfg`` (MLP or recurrent), one copy per group."""
    if cfg.recurrent:
        def make_base():
            return RecurrentQNetwork(in_features, n_actions, rnn_type=cfg.rnn_type,
                                     rnn_hidden=cfg.rnn_hidden, hidden=cfg.hidden[-1:],
                                     activation=cfg.activation)
    else:
        def make_base():
            return make_mlp(in_features, n_actions, cfg.hidden, cfg.activation)
    return GroupedQNetwork(make_base, n_groups, recurrent=cfg.recurrent)


def build_loss_module(cfg: AlgorithmConfig, qnet: GroupedQNetwork, group_key: str | None):
    """The loss module of ``cfg`` for ``qnet`` (the one :func:`train` optimises).

    Args:
        cfg: the algorithm config (objective, target, gamma, loss function, double DQN, burn-in).
        qnet: the Q-network from :func:`build_qnetwork`.
        group_key: the id key an asymmetric policy routes on, ``None`` for a symmetric one.

    Returns:
        a torchrl ``LossModule``: ``DQNLoss`` (offline DQN, batch-DQN), ``DiscreteCQLLoss``,
        :class:`NFQLoss`, :class:`BCLoss` or :class:`RecurrentTDLoss`.

    Examples:
        >>> cfg = algorithm_preset("dqn", double_dqn=True)               # doctest: +SKIP
        >>> build_loss_module(cfg, build_qnetwork(cfg, 209, 2, 1), None).double_dqn  # doctest: +SKIP
        True
    """
    if cfg.recurrent:
        return RecurrentTDLoss(qnet, gamma=cfg.gamma, burn_in=cfg.burn_in,
                               loss_function=cfg.loss_function, double_dqn=cfg.double_dqn,
                               group_key=group_key)
    if cfg.objective == "bc":
        return BCLoss(qnet, group_key=group_key)
    if cfg.target == "iteration":
        return NFQLoss(qnet, gamma=cfg.gamma, loss_function=cfg.loss_function, group_key=group_key)
    # symmetric: the actor wraps the single MLP itself (the same Parameter objects), which
    # keeps the per-step functional parameter swaps of torchrl's losses shallow
    actor = make_qvalue_actor(qnet.nets[0] if group_key is None else qnet, group_key)
    if cfg.objective == "cql":
        return make_cql_loss(actor, gamma=cfg.gamma, loss_function=cfg.loss_function)
    return make_dqn_loss(actor, gamma=cfg.gamma, loss_function=cfg.loss_function,
                         double_dqn=cfg.double_dqn)


class _EpochSampler:
    """Exact passes: a fresh seeded permutation per epoch, consumed batch by batch."""

    def __init__(self, n: int, batch_size: int, generator: torch.Generator) -> None:
        self.n, self.batch_size, self.generator = n, batch_size, generator
        self.perm = torch.randperm(n, generator=generator)
        self.pos = 0

    def next(self) -> torch.Tensor:
        if self.pos >= self.n:
            self.perm = torch.randperm(self.n, generator=self.generator)
            self.pos = 0
        idx = self.perm[self.pos:self.pos + self.batch_size]
        self.pos += self.batch_size
        return idx

    def state_dict(self) -> dict[str, Any]:
        return {"perm": self.perm, "pos": self.pos}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.perm, self.pos = state["perm"], int(state["pos"])


class _Gather:
    """``source[idx]`` written into a preallocated minibatch, one ``index_select`` per key.

    Indexing a tensordict builds a new one (nested ``"next"`` included) every step, which on
    the paper's network costs about as much as the copies themselves; the minibatch here is
    allocated once per batch length and refilled in place. It is only read by the loss of the
    same step; entries a loss wrote into it (``td_error``, CQL's ``pred_val``, which may carry
    the previous step's graph) are dropped before it is refilled.
    """

    def __init__(self, source: TensorDictBase) -> None:
        self.source = source
        self.keys = list(source.keys(True, True))
        self.top_keys = frozenset(source.keys())
        self.batches: dict[int, tuple[TensorDictBase, list[tuple[torch.Tensor, torch.Tensor]]]] = {}

    def __call__(self, idx: torch.Tensor) -> TensorDictBase:
        size = idx.numel()
        if size not in self.batches:
            batch = self.source[idx].clone()
            self.batches[size] = batch, [(self.source.get(k), batch.get(k)) for k in self.keys]
        batch, pairs = self.batches[size]
        _drop_loss_outputs(batch, self.top_keys)
        for src, dst in pairs:
            torch.index_select(src, 0, idx, out=dst)
        return batch


def _drop_loss_outputs(batch: TensorDictBase, top_keys: frozenset) -> None:
    """Remove what a loss wrote into a reused minibatch (keys outside ``top_keys``)."""
    for key in [k for k in batch.keys() if k not in top_keys]:
        del batch[key]


def _sorted_by_episode(data: TensorDictBase) -> TensorDictBase:
    """``data`` with each episode contiguous and in frame order (SliceSampler needs it)."""
    ep, fr = data.get(schema.EPISODE), data.get(schema.FRAME)
    key = ep * (int(fr.max()) + 1) + fr
    if bool((torch.diff(key) > 0).all()):
        return data
    return data[torch.argsort(key, stable=True)]


def _make_logger(cfg: AlgorithmConfig, ckpt_dir: Path | None, run_dir: Path | None):
    """The default torchrl logger: ``cfg.logger`` (CSV by default) in ``cfg.log_dir``, else
    ``<run_dir>/logs``, else ``<ckpt_dir>/logs``; with none of them, no files (a warning says
    so: the history stays in memory, in ``TrainResult.history``)."""
    if cfg.logger == "none":
        return None
    log_dir = cfg.log_dir
    for base in (run_dir, ckpt_dir):
        if log_dir is None and base is not None:
            log_dir = str(base / "logs")
    if log_dir is None:
        warnings.warn(f"train({cfg.name}): logger={cfg.logger!r} but no log_dir, run_dir or ckpt_dir: "
                      "nothing is written, the history is only in TrainResult.history "
                      "(set logger='none' to silence this)", stacklevel=3)
        return None
    if cfg.logger == "csv":
        from torchrl.record.loggers import CSVLogger
        return CSVLogger(exp_name=cfg.name, log_dir=log_dir)
    try:
        from torchrl.record.loggers import TensorboardLogger
        return TensorboardLogger(exp_name=cfg.name, log_dir=log_dir)
    except ImportError as err:
        raise ImportError("AlgorithmConfig.logger='tensorboard' needs the tensorboard package "
                          "(pip install 'tensorboard>=2.15,<3')") from err


def train(train_td: TensorDictBase, cfg: AlgorithmConfig | Mapping | None = None,
          policy_cfg: PolicyConfig | Mapping | None = None, *, n_actions: int,
          eval_td: TensorDictBase | None = None, logger=None,
          ckpt_dir: str | os.PathLike | None = None, seed: int = 0,
          on_step: Callable[[int], None] | None = None,
          run_dir: str | os.PathLike | None = None) -> TrainResult:
    """Train a Q-function (or BC policy) on a batch of tuples in the dyad schema.

    Args:
        train_td: training tuples [N] (``observation``, ``action``, ``("next", ...)``, plus the
            id key the policy routes on; ``episode``/``frame`` for DRQN). Not modified.
        cfg: :class:`AlgorithmConfig` (or a mapping of its fields); ``None`` = batch-DQN defaults.
        policy_cfg: :class:`PolicyConfig` (symmetric or asymmetric); ``None`` = symmetric.
        n_actions: size of the action space.
        eval_td: held-out tuples for the test Bellman residual in the history.
        logger: a torchrl logger (``log_scalar``); ``None`` = built from ``cfg.logger`` (CSV
            by default) in ``cfg.log_dir``, else ``<run_dir>/logs``, else ``<ckpt_dir>/logs``.
            If none of the three is set nothing is written to disk (with a warning, unless
            ``cfg.logger == "none"``): the history is kept in memory in the result.
        ckpt_dir: directory for atomic checkpoints; a run with the same config and seed resumes
            from it (``cfg.resume``).
        seed: seeds network initialisation and every random draw.
        on_step: called with the step count after every step (e.g. to stop a run early).
        run_dir: the run's output directory (e.g. Hydra's); the default CSV logs go to
            ``<run_dir>/logs`` when ``cfg.log_dir`` is not set.

    Returns:
        :class:`TrainResult`.

    Examples:
        >>> from algorithms import AlgorithmConfig, PolicyConfig, train
        >>> res = train(td, AlgorithmConfig(name="dqn", sampling="uniform"), PolicyConfig(),
        ...             n_actions=2, eval_td=test_td)                   # doctest: +SKIP
        >>> res.qnet.q_values(test_td).argmax(-1)                        # doctest: +SKIP
    """
    cfg = _as_config(cfg, AlgorithmConfig)
    policy_cfg = _as_config(policy_cfg, PolicyConfig)
    cfg.validate()
    policy_cfg.validate()
    group_key = None if policy_cfg.kind == "symmetric" else policy_cfg.group_key
    id_keys = (group_key,) if group_key else ()
    seq_keys = (schema.EPISODE, schema.FRAME) if cfg.recurrent else ()
    validate_transitions(train_td, n_actions, name="train_td", extra_keys=id_keys + seq_keys)
    if eval_td is not None:
        validate_transitions(eval_td, n_actions, name="eval_td", extra_keys=id_keys + seq_keys)
    ckpt_dir = Path(ckpt_dir) if ckpt_dir is not None else None

    data = compact_transitions(train_td, group_key=group_key, extra_keys=seq_keys)
    if cfg.recurrent:
        data = _sorted_by_episode(data)
    n = data.batch_size[0]
    in_features = data.get(schema.OBSERVATION).shape[-1]
    if group_key is None:
        n_groups = 1
    else:
        seen = data.get(group_key)
        if int(seen.min()) < 0:
            raise ValueError(f"train_td: {group_key!r} ids must be >= 0")
        n_groups = policy_cfg.n_groups or int(seen.max()) + 1
        if int(seen.max()) >= n_groups:
            raise ValueError(f"train_td: {group_key!r} id {int(seen.max())} >= PolicyConfig.n_groups={n_groups}")
    policy_cfg = dataclasses.replace(policy_cfg, n_groups=n_groups)
    if group_key is not None and eval_td is not None:
        unseen = set(eval_td.get(group_key).unique().tolist()) - set(data.get(group_key).unique().tolist())
        if unseen:
            raise ValueError(f"eval_td: {group_key!r} ids {sorted(unseen)[:10]} have no training data, so an "
                             f"asymmetric policy on {group_key!r} has no network for them (for held-out "
                             "speakers use group_key='role' or a symmetric policy)")

    # ---- seeding: network init from the global RNG, every draw from our own generators --------
    torch.manual_seed(seed)
    qnet = build_qnetwork(cfg, in_features, n_actions, n_groups)
    if group_key is None:
        qnet.trained_groups.fill_(True)
    else:
        qnet.trained_groups[data.get(group_key).unique()] = True
    rng = torch.Generator().manual_seed(seed)                  # minibatches, epsilon draws
    replay_rng = torch.Generator().manual_seed(seed + 7919)    # batch-DQN buffer / DRQN slices

    # ---- the parts: loss module, target refresh, optimizer, sampler ----------------------------
    updater = None
    loss_module = build_loss_module(cfg, qnet, group_key)
    if cfg.target == "network":
        updater = PeriodicHardUpdate(loss_module, value_network_update_interval=cfg.target_update_interval)
    elif cfg.target == "iteration":
        updater = PeriodicHardUpdate(loss_module, value_network_update_interval=1)  # "freeze Q_k"
    params = list(loss_module.parameters())
    if cfg.optimizer == "adam":
        optimizer = torch.optim.Adam(params, lr=cfg.lr)
    else:
        optimizer = torch.optim.Rprop(params, lr=cfg.lr)
    full_batch = cfg.optimizer == "rprop"

    if cfg.sampling == "slices":
        slice_len = cfg.burn_in + cfg.seq_len
        num_slices = cfg.batch_size // slice_len
        slices = ReplayBuffer(storage=TensorStorage(data), batch_size=num_slices * slice_len,
                              sampler=SliceSampler(slice_len=slice_len, traj_key=schema.EPISODE,
                                                   strict_length=True, truncated_key=None),
                              generator=replay_rng)
        samples_per_step = num_slices * cfg.seq_len
    else:
        samples_per_step = n if full_batch else cfg.batch_size
    steps_per_epoch = 1 if full_batch else math.ceil(n / samples_per_step)
    total_steps = cfg.epochs * steps_per_epoch
    eval_every = cfg.eval_every_steps or steps_per_epoch
    steps_per_iteration = cfg.iteration_epochs * steps_per_epoch
    # NFQ: iterations start every steps_per_iteration steps; a last, shorter one fits the rest
    epoch_sampler = _EpochSampler(n, cfg.batch_size, rng) if cfg.sampling == "epoch" else None
    replay = None
    if cfg.sampling == "policy_filtered":
        replay = PolicyFilteredReplay(cfg.replay_capacity, generator=replay_rng)
        push_batch = cfg.push_batch_size or cfg.batch_size
        learning_starts = cfg.learning_starts or cfg.batch_size
        eps_decay_steps = round(cfg.eps_decay_fraction * total_steps)
    # NFQ's targets y_i, one per tuple, rewritten in place at each iteration
    nfq_targets = torch.zeros(n if cfg.target == "iteration" else 0)
    # what a minibatch needs: NFQ regresses on precomputed targets and never reads s'
    fit_data = data
    if cfg.target == "iteration" or cfg.objective == "bc":
        fit_data = data.select(schema.OBSERVATION, schema.ACTION, *id_keys)
    if cfg.target == "iteration":
        fit_data.set(NFQ_TARGET, nfq_targets)                 # gathered with the minibatch
    gather = _Gather(fit_data)
    replay_batch = None                                       # batch-DQN's preallocated minibatch

    # fixed, seeded subset for the train residual (independent of the training draws)
    residual_td = train_td
    if cfg.residual_max_samples is not None and cfg.residual_max_samples < n:
        sub = torch.randperm(n, generator=torch.Generator().manual_seed(seed))[:cfg.residual_max_samples]
        residual_td = train_td[torch.sort(sub).values]
    qfunction = QFunction(qnet, group_key, n_actions, chunk_size=cfg.eval_chunk_size)

    # ---- resume -------------------------------------------------------------------------------
    identity = {"format": CHECKPOINT_FORMAT, "config": cfg.to_dict(), "policy": policy_cfg.to_dict(),
                "seed": seed, "n": n, "n_actions": n_actions, "in_features": in_features,
                "data": _fingerprint(data)}
    step, history, resumed_from = 0, [], None
    acc = _new_accumulator()
    state = load_checkpoint(ckpt_dir) if (ckpt_dir is not None and cfg.resume) else None
    if state is not None:
        mismatch = [k for k in identity if state.get("identity", {}).get(k) != identity[k]]
        if mismatch:
            raise ValueError(f"{ckpt_dir}: the checkpoint was written by a run with a different "
                             f"{', '.join(mismatch)}; use another ckpt_dir or resume=False")
        loss_module.load_state_dict(state["loss_module"])
        qnet.load_state_dict(state["qnet"])
        optimizer.load_state_dict(state["optimizer"])
        if updater is not None:
            updater.counter = state["updater_counter"]
        rng.set_state(state["rng"])
        replay_rng.set_state(state["replay_rng"])
        torch.set_rng_state(state["torch_rng"])
        if epoch_sampler is not None:
            epoch_sampler.load_state_dict(state["epoch_sampler"])
        if replay is not None:
            replay.load_state_dict(state["replay"])
        nfq_targets.copy_(state["nfq_targets"])
        step, history, acc = state["step"], state["history"], state["acc"]
        resumed_from = step

    def checkpoint() -> None:
        save_checkpoint(ckpt_dir, {
            "identity": identity, "step": step, "history": history, "acc": acc,
            "loss_module": loss_module.state_dict(), "qnet": qnet.state_dict(),
            "optimizer": optimizer.state_dict(),
            "updater_counter": updater.counter if updater is not None else 0,
            "rng": rng.get_state(), "replay_rng": replay_rng.get_state(),
            "torch_rng": torch.get_rng_state(),
            "epoch_sampler": epoch_sampler.state_dict() if epoch_sampler is not None else None,
            "replay": replay.state_dict() if replay is not None else None,
            "nfq_targets": nfq_targets,
            "epsilon": (linear_epsilon(step, start=cfg.eps_start, end=cfg.eps_end, decay_steps=eps_decay_steps)
                        if replay is not None else None),
        })

    if logger is None:
        logger = _make_logger(cfg, ckpt_dir, Path(run_dir) if run_dir is not None else None)
    if logger is not None and resumed_from is None:
        logger.log_hparams({**cfg.to_dict(), **{f"policy_{k}": v for k, v in policy_cfg.to_dict().items()},
                            "seed": seed})

    pbar = tqdm(total=total_steps, initial=step, disable=not cfg.progress, desc=cfg.name,
                dynamic_ncols=True)
    while step < total_steps:
        t0 = time.perf_counter()
        info: dict[str, float] = {}
        # 1. NFQ: at the start of iteration k, freeze Q_k and compute the targets over the set
        if cfg.target == "iteration" and step % steps_per_iteration == 0:
            updater.step()                                    # Q_k := current network
            nfq_targets.copy_(loss_module.compute_targets(data, cfg.eval_chunk_size))
            if cfg.reinit_each_iteration and step > 0:
                _reinitialise(qnet)                           # fit Q_{k+1} from scratch
                optimizer.state.clear()

        # 2. minibatch
        batch = None
        if full_batch:
            pass                                              # the whole set, in chunks (below)
        elif cfg.sampling == "uniform":
            idx = torch.randint(n, (cfg.batch_size,), generator=rng)
            batch = gather(idx)
        elif cfg.sampling == "epoch":
            idx = epoch_sampler.next()
            batch = gather(idx)
        elif cfg.sampling == "slices":
            batch = slices.sample().reshape(num_slices, slice_len)
        else:                                                 # batch-DQN
            idx = torch.randint(n, (push_batch,), generator=rng)
            with torch.no_grad():
                greedy = qnet(data.get(schema.OBSERVATION)[idx],
                              data.get(group_key)[idx] if group_key else None).argmax(-1)
            epsilon = linear_epsilon(step, start=cfg.eps_start, end=cfg.eps_end, decay_steps=eps_decay_steps)
            info.update(replay.offer_indices(data, idx, greedy, epsilon), epsilon=epsilon)
            if len(replay) >= learning_starts:
                if replay_batch is None:
                    replay_batch = replay.empty_batch(cfg.batch_size)
                _drop_loss_outputs(replay_batch, gather.top_keys)
                batch = replay.sample(cfg.batch_size, out=replay_batch)

        # 3. gradient step
        if full_batch:
            optimizer.zero_grad(set_to_none=True)
            total = 0.0
            for start in range(0, n, cfg.eval_chunk_size):
                chunk = fit_data[start:start + cfg.eval_chunk_size]     # with its NFQ targets
                part = loss_module(chunk)["loss"] * (chunk.batch_size[0] / n)
                part.backward()
                total += float(part.detach())
            _clip(params, cfg.max_grad_norm)
            optimizer.step()
            info["loss"] = total
        elif batch is not None:
            out = loss_module(batch)
            if cfg.objective == "cql":
                loss = out["loss_qvalue"] + cfg.cql_alpha * out["loss_cql"]
                info["loss_cql"] = float(out["loss_cql"].detach())
            else:
                loss = out["loss"]
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            _clip(params, cfg.max_grad_norm)
            optimizer.step()
            info["loss"] = float(loss.detach())

        # 4. target network: copied from the online one every target_update_interval steps
        if cfg.target == "network" and (batch is not None):
            updater.step()

        step += 1
        _accumulate(acc, info, time.perf_counter() - t0, samples_per_step if "loss" in info else 0)
        pbar.update(1)

        # 5. history, logging, checkpoint
        if step % eval_every == 0 or step == total_steps:
            row = _evaluate(qfunction, residual_td, eval_td, cfg, acc, step, steps_per_epoch)
            if cfg.target == "iteration":
                row["iteration"] = float((step - 1) // steps_per_iteration)
            history.append(row)
            acc = _new_accumulator()
            if logger is not None:
                for key, value in row.items():
                    if key != "step":
                        logger.log_scalar(key, value, step=step)
            pbar.set_postfix({k: f"{row[k]:.4g}" for k in ("loss", "train_bellman_residual") if k in row})
        if ckpt_dir is not None and (step % cfg.checkpoint_every_steps == 0 or step == total_steps):
            checkpoint()
        if on_step is not None:
            on_step(step)
    pbar.close()
    return TrainResult(qnet=qfunction, history=history, config=cfg, policy=policy_cfg, steps=step,
                       steps_per_epoch=steps_per_epoch, resumed_from_step=resumed_from)


@torch.no_grad()
def _fingerprint(data: TensorDictBase) -> tuple[float, ...]:
    """Cheap content summary of the training tuples (a checkpoint is only resumed on the same
    data): sums over about 4096 evenly spaced rows, never a copy of the whole set."""
    n = data.batch_size[0]
    rows = torch.arange(0, n, max(1, n // 4096))
    return tuple(round(float(data.get(key)[rows].sum(dtype=torch.float64)), 6)
                 for key in (schema.OBSERVATION, schema.ACTION, schema.REWARD, schema.NEXT_OBSERVATION))


def _clip(params: list[torch.Tensor], max_norm: float | None) -> None:
    if max_norm is not None:
        torch.nn.utils.clip_grad_norm_(params, max_norm)


@torch.no_grad()
def _reinitialise(module: torch.nn.Module) -> None:
    for m in module.modules():
        if m is not module and hasattr(m, "reset_parameters"):
            m.reset_parameters()


def _new_accumulator() -> dict[str, float]:
    return {"n_steps": 0.0, "n_updates": 0.0, "seconds": 0.0, "samples": 0.0}


def _accumulate(acc: dict[str, float], info: dict[str, float], seconds: float, samples: int) -> None:
    acc["n_steps"] += 1
    acc["seconds"] += seconds
    acc["samples"] += samples
    if "loss" in info:
        acc["n_updates"] += 1
    for key, value in info.items():
        if key in ("buffer_size", "epsilon"):
            acc[key] = float(value)                 # last value of the interval
        else:
            acc["sum_" + key] = acc.get("sum_" + key, 0.0) + float(value)
            acc["cnt_" + key] = acc.get("cnt_" + key, 0.0) + 1


def _evaluate(qf: QFunction, residual_td: TensorDictBase, eval_td: TensorDictBase | None,
              cfg: AlgorithmConfig, acc: dict[str, float], step: int, steps_per_epoch: int) -> dict[str, float]:
    row: dict[str, float] = {"step": float(step), "epoch": step / steps_per_epoch}
    for key in list(acc):
        if key.startswith("sum_"):
            name = key[4:]
            row[name] = acc[key] / max(acc["cnt_" + name], 1.0)
    for key in ("buffer_size", "epsilon"):
        if key in acc:
            row[key] = acc[key]
    row["updates"] = acc["n_updates"]
    row["steps_per_s"] = acc["n_steps"] / acc["seconds"] if acc["seconds"] > 0 else float("nan")
    row["samples_per_s"] = acc["samples"] / acc["seconds"] if acc["seconds"] > 0 else float("nan")
    for prefix, td in (("train", residual_td), ("test", eval_td)):
        if td is None:
            continue
        for key, value in residual_stats(qf, td, cfg.gamma).items():
            row[f"{prefix}_{key}"] = value
    return row
