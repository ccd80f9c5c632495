"""The main job of ``dyad run``: corpus -> features -> rewards -> dataset -> training -> evaluation -> report.

Stages, each with its progress bar and its wall time recorded in the report:

1. **corpus**: read by the configured reader; the simulated corpus is generated once per
   simulator config and cached (``<cache_dir>/corpus/<hash>/``).
2. **dataset**: features, rewards and action labels become the memmapped tuple dataset
   (``dyad.mdp.build_dataset``), cached by config hash (``<cache_dir>/datasets/``; the
   feature cache is inside it), built under a lock so parallel jobs build it once.
3. **folds**: for every leave-one-session-out fold, the behaviour policy (nearest neighbours
   on the training fold, cached by dataset hash, fold and config) and the human backchannel
   durations of the test fold.
4. **training and evaluation**: every algorithm of the job (``algorithm`` plus
   ``baselines``) on every fold, then every evaluator on the test fold. Each finished
   (algorithm, fold) is saved at once (``folds/<algorithm>/fold_<k>.json``), so an
   interrupted job rerun in the same directory resumes there.
5. **report**: ``report.md``, figures, CSV/JSON, config, versions; then ``DONE.json``.

A directory holding ``DONE.json`` is a finished job: rerunning into it raises
:class:`JobExists` unless ``overwrite=true``. With ``prepare_only=true`` the job stops after
stage 2 and each requested fold's behaviour index (:func:`prepare_caches`, ``PREPARED.json``).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from dyad.config import ConfigError, RunConfig, algorithms_to_train, bind_light_modules, to_run_config
from dyad.experiments.cache import ArtifactCache, config_hash, to_plain, write_json_atomic
from dyad.experiments.results import BEHAVIOUR, HUMAN, METRIC_BELLMAN, FoldResult, RunResults
from dyad.experiments.rundir import (CHECKPOINT_DIR, DONE_FILE, FOLDS_DIR, PREPARED_FILE, JobExists, done_record,
                                    guard_run_dir)
from dyad.mdp import schema

log = logging.getLogger(__name__)
bind_light_modules()

#: Algorithm fields that do not change a fold's numbers (left out of the fold's config hash).
_ALGO_BOOKKEEPING = ("progress", "log_dir", "logger", "resume", "checkpoint_every_steps")


#: CPU seconds per stage of the current job (beside the wall times; on a shared machine the
#: CPU time is what the stage costs, the wall time also counts the other processes).
_CPU: dict[str, float] = {}


@contextmanager
def stage(timings: dict[str, float], name: str) -> Iterator[None]:
    t0, c0 = time.perf_counter(), time.process_time()
    log.info("stage %s ...", name)
    try:
        yield
    finally:
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        timings[name] = timings.get(name, 0.0) + dt
        _CPU[name] = _CPU.get(name, 0.0) + dc
        log.info("stage %s done in %.1f s (%.1f s CPU)", name, dt, dc)


def _bar(iterable: Any = None, **kw: Any) -> Any:
    from tqdm.auto import tqdm

    return tqdm(iterable, **kw)


# ------------------------------------------------------------------------------------------
# stages


def load_corpus(rc: RunConfig, cache: ArtifactCache, *, progress: bool) -> tuple[Any, dict[str, Any]]:
    """Read the configured corpus (``corpus.reader`` selects the reader).

    The simulated reader generates its corpus on first use and caches it under
    ``corpus.cache_dir`` (``<cache_dir>/corpus`` by default) keyed by the simulator config;
    the lock taken here makes the first job of a parallel sweep generate it while the others
    wait and then read it.

    Returns:
        ``(corpus, info)`` with ``info`` describing where it came from (for the report).
    """
    from dyad.corpus.config import read_corpus_from_config

    corpus_cfg = OmegaConf.to_container(rc.corpus, resolve=True)
    reader = corpus_cfg["reader"]
    if reader == "simulated":
        corpus_cfg["progress"] = bool(corpus_cfg.get("progress", True)) and progress
        from dyad.simulate.config import SimulatedCorpusConfig

        if corpus_cfg.get("cache_dir") == SimulatedCorpusConfig.cache_dir:
            # the reader's own default is relative to the working directory; a run keeps every
            # cached artifact under one cache_dir, shared by the jobs of a sweep
            corpus_cfg["cache_dir"] = str(cache.dir("corpus"))
    key = config_hash("corpus", {k: v for k, v in corpus_cfg.items() if k != "progress"})
    with cache.lock("corpus", key):
        corpus = read_corpus_from_config(corpus_cfg)
    info: dict[str, Any] = {"reader": reader, "key": key, "n_dialogs": len(getattr(corpus, "dialogs", []))}
    root = corpus_cfg.get("root") or getattr(corpus, "root", None)
    if root:
        info["root"] = str(root)
    return corpus, info


def extract_features(rc: RunConfig, corpus: Any, cache: ArtifactCache, *, progress: bool) -> None:
    """Compute (or find cached) the features of every speaker channel, with a progress bar.

    ``build_dataset`` would compute them too; doing it here first shows the work and its
    speed, and leaves ``build_dataset`` only cache reads.
    """
    from dyad.features import cached_features

    channels = [(d, i) for d in corpus.dialogs for i in (0, 1)]
    seconds = sum(d.duration for d, _ in channels)
    with _bar(total=round(seconds / 60.0, 1), desc="features (channel-minutes)", unit="min", disable=not progress) as bar:
        for d, i in channels:
            cached_features(d, i, rc.features, cache.dir("features"))
            bar.update(round(d.duration / 60.0, 3))


def build_tuples(rc: RunConfig, corpus: Any, cache: ArtifactCache) -> Any:
    """The memmapped tuple dataset (built once per config; see ``dyad.mdp.build_dataset``)."""
    from dyad.mdp import build_dataset

    # Features are cached per (dialog, speaker, feature config) in their own directory, so
    # datasets that differ only in reward or action space share them.
    return build_dataset(corpus, features=rc.features, reward=rc.reward, action_space=rc.action_space,
                         mdp=rc.mdp, cache_dir=cache.dir("datasets"), feature_cache_dir=cache.dir("features"))


# ------------------------------------------------------------------------------------------
# the job


def run_experiment(cfg: DictConfig, run_dir: str | Path, *, algorithm_on_command_line: bool = False,
                   overrides: list[str] | None = None, prepare_only: bool | None = None) -> float | None:
    """Run one ``dyad run`` job into ``run_dir``; returns the primary algorithm's mean test Bellman residual.

    Args:
        cfg: the composed config (``conf/run.yaml`` plus overrides).
        run_dir: the job's output directory (Hydra's ``runtime.output_dir``).
        algorithm_on_command_line: ``algorithm=...`` was an override (decides whether the
            baselines are trained when ``train_baselines`` is null).
        overrides: the job's command-line overrides, kept in ``DONE.json`` and the results
            (``dyad report`` groups a sweep's jobs by them).
        prepare_only: stop once the caches are built (``None``: the config's ``prepare_only``;
            see :func:`prepare_caches`); returns ``None``.

    Raises:
        ConfigError: an invalid config (before any work).
        JobExists: ``run_dir`` holds a finished job and ``overwrite`` is false.
    """
    run_dir = Path(run_dir)
    rc = to_run_config(cfg)
    algos = algorithms_to_train(rc, algorithm_on_command_line=algorithm_on_command_line)
    guard_run_dir(run_dir, rc.overwrite)
    run_dir.mkdir(parents=True, exist_ok=True)
    set_threads(rc)
    torch.manual_seed(rc.seed)
    np.random.seed(rc.seed % (2**32))
    cache = ArtifactCache(os.path.expanduser(rc.cache_dir))
    timings: dict[str, float] = {}
    _CPU.clear()
    t_start, c_start = time.perf_counter(), time.process_time()
    prepare_only = rc.prepare_only if prepare_only is None else bool(prepare_only)
    from dyad.experiments.report import versions

    # the code that runs is the code at job start (a long job may outlive several commits)
    job_versions = versions()
    if not prepare_only:
        write_json_atomic(run_dir / "versions.json", job_versions)

    with stage(timings, "corpus"):
        corpus, corpus_info = load_corpus(rc, cache, progress=rc.progress)
    corpus_info["skipped"] = report_skips(corpus)
    with cache.lock("datasets", config_hash(corpus_info, rc.features, rc.reward, rc.action_space)):
        with stage(timings, "features"):
            extract_features(rc, corpus, cache, progress=rc.progress)
        with stage(timings, "dataset"), _bar(total=1, desc="dataset (tuples: build or cache read)",
                                              disable=not rc.progress) as dbar:
            ds = build_tuples(rc, corpus, cache)
            dbar.update(1)
    from dyad.actions import get_action_space

    action_space = get_action_space(rc.action_space)
    action_names = list(ds.action_names)
    n_actions = len(action_names)
    if tuple(action_space.action_names) != tuple(action_names):
        raise ConfigError(f"dataset actions {action_names} differ from action_space {list(action_space.action_names)}")
    hop_s = float(getattr(rc.features, "hop_s", 0.025))
    dataset_hash = ds.meta.get("config_hash", "")
    n_folds = int(rc.mdp.n_folds)
    folds = list(rc.folds) if rc.folds is not None else list(range(n_folds))  # checked by to_run_config
    eval_cfg = dataclasses.replace(
        rc.eval, behaviour=dataclasses.replace(rc.eval.behaviour, cache_dir=str(cache.dir("behaviour_index"))))
    if prepare_only:
        prepare_caches(rc, ds, cache, eval_cfg, folds, run_dir, corpus_info=corpus_info, timings=timings,
                       versions=job_versions, overrides=overrides)
        return None

    results = RunResults(meta={
        "name": rc.name, "seed": rc.seed, "action_names": action_names, "ope_horizon": rc.eval.ope.horizon,
        "algorithms": list(algos), "folds": folds, "corpus": corpus_info, "dataset": _dataset_summary(ds),
        "overrides": list(overrides) if overrides is not None else None, "versions": job_versions,
        # the naturalness KL's bins: the duration histograms are drawn on them
        "naturalness": {k: getattr(rc.eval.naturalness, k) for k in ("bin_width_s", "max_duration_s")},
    })
    from dyad.experiments.evaluate import (behaviour_metrics, file_ground_truth, file_policy_result, greedy_actions,
                                           human_durations, save_fold_evaluation, saved_behaviour_report)

    simulated = all((getattr(d, "metadata", {}) or {}).get("sim_state") for d in corpus.dialogs)

    fold_dir = run_dir / FOLDS_DIR
    units = [(k, name) for k in folds for name in algos]
    gt_folds = [k for k in folds if simulated and (rc.ground_truth_folds is None or k in rc.ground_truth_folds)]
    results.meta["ground_truth_folds"] = gt_folds
    # one bar per stage (position keeps them on separate lines while they advance together)
    bar = _bar(total=len(units), desc="train+evaluate (algorithm x fold)", disable=not rc.progress, position=0)
    beh_bar = _bar(total=len(folds), desc="behaviour policy (folds)", disable=not rc.progress, position=1)
    gt_bar = _bar(total=len(gt_folds) * len(algos), desc="ground truth (algorithm x fold)",
                  disable=not rc.progress or not gt_folds, position=2)
    timeline_fold = rc.timeline_fold if rc.timeline_fold in folds else folds[0]
    for k in folds:
        with stage(timings, "folds"):
            from dyad.mdp import collect_fold

            # the fold's tuples reach the learners through the MDP's collector, into torchrl
            # storages, standardised with the train-only fit (train collected on first use);
            # mdp.view / mdp.view_key select the groups, checked against the policy's
            fold = collect_fold(ds, k, mdp=rc.mdp, n_folds=n_folds, policy=rc.policy)
            norm = fold.normalizer
            test = fold.test
            hum = FoldResult(algorithm=HUMAN, fold=k, test_session=fold.test_session, seed=rc.seed)
            hum.durations, hum.metrics = human_durations(test, action_names, eval_cfg, hop_s=hop_s, action_space=action_space)
            results.add(hum)
        train = ctx = None
        greedy_by_algo: dict[str, torch.Tensor] = {}
        fold_keys: dict[str, str] = {}
        for name, algo_cfg in algos.items():
            saved = fold_dir / name / f"fold_{k}.json"
            ckpt = run_dir / CHECKPOINT_DIR / name / f"fold_{k}"
            fold_key = fold_config_hash(rc, algo_cfg, k, dataset_hash=dataset_hash, ground_truth=k in gt_folds)
            fold_keys[name] = fold_key
            done = load_fold_result(saved, fold_key, ckpt)
            if done is not None:  # finished by an earlier, interrupted run of this job with this config
                results.add(done)
                bar.update(1)
                gt_bar.update(int(k in gt_folds))
                continue
            t0 = time.perf_counter()
            if train is None:
                train = fold.train
            if ctx is None:
                with stage(timings, "behaviour policy"):
                    ctx = fit_behaviour(cache, train, test, n_actions, eval_cfg, dataset_hash=dataset_hash, fold=k)
                beh_bar.update(1)
            with stage(timings, f"train {name}"):
                from algorithms.train import train as train_algorithm

                set_threads(rc)
                if not rc.progress and getattr(algo_cfg, "progress", False):
                    algo_cfg = dataclasses.replace(algo_cfg, progress=False)  # progress=false silences every bar
                res = train_algorithm(train, algo_cfg, rc.policy, n_actions=n_actions, eval_td=test,
                                      ckpt_dir=ckpt, seed=rc.seed)
                if norm is not None:  # the model is only usable with its training-fold standardisation
                    write_json_atomic(ckpt / "normalizer.json", norm.state_dict())
                from algorithms.checkpoint import MODEL_NAME, save_qfunction

                # the deployable model: weights + this fold's standardisation + feature config + actions
                save_qfunction(ckpt / MODEL_NAME, res, normalizer=norm, feature_config=rc.features,
                               action_names=action_names, feature_names=ds.feature_names, mdp_config=rc.mdp)
            with stage(timings, f"evaluate {name}"):
                from evaluation.evaluate import evaluate_policy

                fr = FoldResult(algorithm=name, fold=k, test_session=fold.test_session, seed=rc.seed)
                fr.history = [_history_row(h) for h in res.history]
                # eq. 2 with the gamma the network was trained with (Table 1), not the OPE discount
                result, eval_td = evaluate_policy(res.qnet.q_values, ctx, eval_cfg, action_names=action_names,
                                                  hop_s=hop_s, action_space=action_space,
                                                  bellman_gamma=float(algo_cfg.gamma))
                file_policy_result(fr, result)
            gt = None
            if k in gt_folds:
                with stage(timings, f"ground truth {name}"):
                    gt = _ground_truth(rc, res.qnet, test, ctx, corpus, ds, norm, action_names, hop_s)
                    if gt:
                        file_ground_truth(fr, gt, result, eval_td=eval_td, ctx=ctx, cfg=eval_cfg)
            if res.history and "train_bellman_residual" in res.history[-1]:
                fr.metrics["bellman_residual_train"] = float(res.history[-1]["train_bellman_residual"])
            fr.seconds = time.perf_counter() - t0
            fr.config_hash = fold_key
            greedy_by_algo[name] = greedy_actions(eval_td)
            # diagnostics the flat metrics drop (full ESS curve, weight quantiles, pi_b reliability
            # tables, per-window truth); written before the fold file, so a fold file never has an older one
            save_fold_evaluation(fold_dir / name, k, name, result, config_hash=fold_key,
                                 behaviour_report=ctx.behaviour_report, ground_truth=gt or None)
            write_json_atomic(saved, fr.to_dict())
            results.add(fr)
            bar.update(1)
            gt_bar.update(int(k in gt_folds))
        if ctx is None:
            beh_bar.update(1)  # every algorithm of this fold was already done
        first = next((f for f in results.of(next(iter(algos))) if f.fold == k), None)
        beh = FoldResult(algorithm=BEHAVIOUR, fold=k, test_session=fold.test_session, seed=rc.seed)
        # every algorithm loaded from its fold file (a resumed job): the pi_b report saved with them
        beh_report = ctx.behaviour_report if ctx is not None else saved_behaviour_report(fold_dir, k, fold_keys)
        beh.metrics = behaviour_metrics(first.metrics if first else {}, beh_report)
        if first is not None and "ground_truth.behaviour_value" in first.metrics:
            # the logged policy's true value on the same windows is its recorded return; beside it
            # the behaviour estimate (mean discounted logged return) on exactly those windows
            beh.metrics["ground_truth.value"] = first.metrics["ground_truth.behaviour_value"]
            for key in ("ground_truth.n_windows", "ground_truth.n_windows_total", "ground_truth.ope.behaviour.value"):
                if key in first.metrics:
                    beh.metrics[key] = first.metrics[key]
            if "ground_truth.ope.behaviour.value" in beh.metrics:
                beh.metrics["ope.behaviour.bias"] = beh.metrics["ground_truth.ope.behaviour.value"] - beh.metrics["ground_truth.value"]
            if "ground_truth.behaviour_value_full" in first.metrics:  # over all windows: the recorded return, exact
                beh.metrics["ground_truth.value_full"] = first.metrics["ground_truth.behaviour_value_full"]
                beh.metrics["ground_truth.value_full_se"] = 0.0
        results.add(beh)
        if k == timeline_fold:
            tl_path = fold_dir / f"timeline_fold_{k}.json"
            if greedy_by_algo or not tl_path.is_file():
                results.timeline = _timeline(corpus, ds, test, greedy_by_algo, action_names, rc.timeline_seconds)
                write_json_atomic(tl_path, results.timeline)
            else:
                results.timeline = json.loads(tl_path.read_text())
    for b in (bar, beh_bar, gt_bar):
        b.close()

    with stage(timings, "report"):
        from dyad.experiments.report import write_report

        timings_total = time.perf_counter() - t_start
        results.meta["timings"] = {**timings, "total": timings_total}
        results.meta["cpu_timings"] = {**_CPU, "total": time.process_time() - c_start}
        results.meta["summary"] = {
            "experiment": rc.name, "corpus": corpus_info.get("reader"), "action_space": getattr(rc.action_space, "name", "?"),
            "algorithms": ", ".join(algos), "policy": getattr(rc.policy, "kind", "?"), "folds": len(folds), "seed": rc.seed,
        }
        write_report(results, run_dir, config=cfg, title=f"dyad run report: {rc.name}", config_summary=results.meta["summary"],
                     progress=rc.progress)
    # last: DONE.json also keeps the job's overrides and .hydra files (see dyad.experiments.rundir)
    write_json_atomic(run_dir / DONE_FILE, done_record(run_dir, overrides=overrides, seconds=time.perf_counter() - t_start))
    primary = next(iter(algos))
    vals = results.values(primary, METRIC_BELLMAN)
    return float(np.mean(vals)) if vals else None


def prepare_caches(rc: RunConfig, ds: Any, cache: ArtifactCache, eval_cfg: Any, folds: list[int], run_dir: Path, *,
                   corpus_info: dict[str, Any], timings: dict[str, float], versions: dict[str, Any],
                   overrides: list[str] | None) -> dict[str, Any]:
    """``prepare_only=true``: build each fold's behaviour index into the cache, write ``PREPARED.json``.

    The corpus, features and dataset are already cached when this runs. For every requested
    fold the fold's tuples are collected and, when the behaviour index is cached (training
    fold above ``eval.behaviour.exact_threshold`` states), it is built under its lock; below
    the threshold exact search is used and nothing is cached. No training, no evaluation, no
    ``results.json`` or ``DONE.json``: the directory is not a finished job, and a later run
    with the same config and ``cache_dir`` finds every artifact in the cache.

    Returns:
        The ``PREPARED.json`` record: cache dir, corpus, dataset, and per fold the index status
        (``"cached"`` or ``"exact search (nothing to cache)"``) and the training-state count.
    """
    from dyad.mdp import collect_fold

    n_folds = int(rc.mdp.n_folds)
    bcfg = eval_cfg.behaviour
    per_fold: dict[str, Any] = {}
    n_actions = len(ds.action_names)
    with _bar(total=len(folds), desc="prepare: behaviour index (folds)", disable=not rc.progress) as bar:
        for k in folds:
            with stage(timings, "behaviour policy"):
                fold = collect_fold(ds, k, mdp=rc.mdp, n_folds=n_folds, policy=rc.policy)
                train = fold.train
                n_train = int(train.batch_size[0])
                if n_train >= int(bcfg.exact_threshold):
                    fit_behaviour(cache, train, fold.test, n_actions, eval_cfg, dataset_hash=ds.meta.get("config_hash", ""),
                                  fold=k)
                    status = "cached"
                else:
                    status = "exact search (nothing to cache)"
            per_fold[str(k)] = {"test_session": fold.test_session, "n_train": n_train, "behaviour_index": status}
            bar.update(1)
    record = {"prepared_at": time.time(), "cache_dir": str(cache.root), "corpus": corpus_info,
              "dataset": _dataset_summary(ds), "folds": per_fold, "timings": dict(timings), "versions": versions,
              "overrides": list(overrides) if overrides is not None else None}
    write_json_atomic(Path(run_dir) / PREPARED_FILE, record)
    log.info("prepare_only: caches ready in %s (%d fold(s)); no training, no results", cache.root, len(folds))
    return record


def fold_config_hash(rc: RunConfig, algo_cfg: Any, fold: int, *, dataset_hash: str, ground_truth: bool) -> str:
    """Hash of everything that determines one (algorithm, fold) result file.

    Stored in ``folds/<algorithm>/fold_<k>.json``; a resumed job reuses a fold file only if
    its hash matches, so changing, say, ``algorithm.lr`` and rerunning an interrupted job in
    the same directory recomputes the fold instead of mixing two configs in one report.
    Bookkeeping (progress bars, log and checkpoint cadence, the cache location) is left out.
    """
    algo = {k: v for k, v in to_plain(algo_cfg).items() if k not in _ALGO_BOOKKEEPING}
    ev = to_plain(rc.eval)
    ev.get("behaviour", {}).pop("cache_dir", None)
    if not ground_truth:
        ev.pop("ground_truth", None)
    return config_hash(dataset_hash, fold, algo, rc.policy, ev, rc.mdp, rc.seed, ground_truth)


def load_fold_result(saved: Path, fold_key: str, ckpt_dir: Path) -> FoldResult | None:
    """The finished (algorithm, fold) of an interrupted run, if it was made by this config.

    A fold file (or checkpoint) made by another config is removed with a warning, and the fold
    is recomputed.
    """
    if not saved.is_file():
        return None
    try:
        fr = FoldResult.from_dict(json.loads(saved.read_text()))
    except (ValueError, TypeError) as exc:
        log.warning("%s is unreadable (%s): recomputing this fold", saved, exc)
        fr = None
    if fr is not None and fr.config_hash == fold_key:
        return fr
    if fr is not None:
        log.warning("%s was made by another config (hash %s, this job %s): recomputing this fold",
                    saved, fr.config_hash or "none", fold_key)
    saved.unlink(missing_ok=True)
    shutil.rmtree(ckpt_dir, ignore_errors=True)  # its checkpoint belongs to the same other config
    return None


def fit_behaviour(cache: ArtifactCache, train: Any, test: Any, n_actions: int, eval_cfg: Any, *,
                  dataset_hash: str, fold: int) -> Any:
    """``evaluation.evaluate.prepare_fold`` under the behaviour-index build lock.

    The nearest-neighbour index (pynndescent above ``behaviour.exact_threshold`` training
    states) is cached by ``evaluation.behaviour``; the lock makes the first of several
    parallel jobs on the same fold build it while the others wait and then load it, instead
    of every job building it at once. Below the threshold nothing is cached and no lock is
    taken (exact search is cheap and needs no coordination).
    """
    from evaluation.evaluate import prepare_fold

    bcfg = eval_cfg.behaviour
    n_train = int(train.batch_size[0])
    if bcfg.cache_dir is None or n_train < int(bcfg.exact_threshold):
        return prepare_fold(train, test, n_actions, eval_cfg)
    fields = {f: getattr(bcfg, f, None) for f in ("standardise", "std_floor", "n_neighbors", "n_trees", "low_memory", "seed")}
    key = config_hash("behaviour_index", dataset_hash, fold, n_train, fields)
    with cache.lock("behaviour_index", key):
        return prepare_fold(train, test, n_actions, eval_cfg)


def report_skips(corpus: Any) -> dict[str, Any]:
    """Log the corpus reader's counted skips; return their count and the first few (for the report)."""
    skipped = list(getattr(corpus, "skipped", []) or [])
    warnings = list(getattr(corpus, "warnings", []) or [])
    if skipped:
        log.warning("corpus: %d item(s) skipped while reading (first: %s); `dyad inspect` lists them all",
                    len(skipped), "; ".join(str(x) for x in skipped[:3]))
    else:
        log.info("corpus: nothing skipped while reading")
    if warnings:
        log.info("corpus: %d repair(s) while reading (first: %s)", len(warnings), "; ".join(str(x) for x in warnings[:3]))
    return {"count": len(skipped), "first": [str(x) for x in skipped[:10]], "warnings": len(warnings)}


def set_threads(rc: RunConfig) -> None:
    """Apply ``torch_threads``, again before every training: building the behaviour index
    (pynndescent, numba, threadpoolctl) resets the OpenMP thread count torch shares, and two
    spinning threads per tiny matrix product made training several times slower (measured:
    NFQ 6.4 s CPU for 1800 steps at 1 thread, 38 s after the reset)."""
    if rc.torch_threads:
        torch.set_num_threads(int(rc.torch_threads))


def _ground_truth(rc: RunConfig, qnet: Any, test: Any, ctx: Any, corpus: Any, ds: Any, norm: Any,
                  action_names: list[str], hop_s: float) -> dict[str, Any] | None:
    """The simulator's true value of the policy on a sample of this fold's OPE windows."""
    from dyad.simulate import InteractivePartner
    from evaluation.ground_truth import ground_truth_value

    if getattr(qnet, "recurrent", False):
        log.warning("ground truth skipped: recurrent Q-functions are not supported by evaluation.ground_truth")
        return None
    by_id = {d.id: d for d in corpus.dialogs}
    names = ds.tables["dialog"]

    def make_partner(dialog_index: int) -> Any:
        return InteractivePartner.from_dialog(by_id[names[dialog_index]], action_names=action_names)

    transform = None
    if norm is not None:
        transform = lambda x: torch.as_tensor(norm.transform(x), dtype=torch.float32)  # noqa: E731
    return ground_truth_value(qnet.q_values, test, ctx.windows, make_partner, rc.eval.ground_truth,
                              gamma=rc.eval.ope.gamma, greedy_prob=rc.eval.ope.greedy_prob, reward_cfg=rc.reward,
                              feature_cfg=rc.features, observation_transform=transform, hop_s=hop_s,
                              mdp_cfg=rc.mdp)


def _history_row(h: dict[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in h.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}


def _dataset_summary(ds: Any) -> dict[str, Any]:
    tables = ds.tables
    return {"n_tuples": len(ds), "n_dialogs": len(tables.get("dialog", [])), "n_sessions": len(tables.get("session", [])),
            "action_names": list(ds.action_names), "n_features": len(ds.feature_names), "path": str(ds.path),
            "config_hash": ds.meta.get("config_hash")}


def _timeline(corpus: Any, ds: Any, test: Any, policy_actions: dict[str, torch.Tensor],
              action_names: list[str], seconds: float) -> dict[str, Any]:
    """Data of the timeline figure: the first test episode, its first ``seconds``."""
    episode = test.get(schema.EPISODE).reshape(-1)
    first = episode[0]
    rows = torch.nonzero(episode == first).squeeze(1)
    times = test.get(schema.TIME).reshape(-1)
    rows = rows[times[rows] <= times[rows[0]] + seconds]
    dialog_id = ds.tables["dialog"][int(test.get(schema.DIALOG)[rows[0]])]
    agent = int(test.get(schema.AGENT)[rows[0]])
    t = test.get(schema.TIME)[rows].double()
    t_end = float(t.max()) if t.numel() else 0.0
    out: dict[str, Any] = {
        "dialog": dialog_id, "agent": agent, "time": t.tolist(),
        "reward": test.get(schema.REWARD)[rows].reshape(-1).tolist(),
        "recorded_action": test.get(schema.ACTION)[rows].reshape(-1).tolist(),
        "policy_action": {name: a[rows].reshape(-1).tolist() for name, a in policy_actions.items()},
        "action_names": action_names, "partner_turns": [], "partner_events": {}, "cues": [],
    }
    dialog = next((d for d in getattr(corpus, "dialogs", []) if getattr(d, "id", None) == dialog_id), None)
    if dialog is not None:
        partner = dialog.speakers[1 - agent]
        out["partner_turns"] = [[tr.start, tr.end] for tr in partner.turns if tr.start < t_end]
        ev: dict[str, list[list[float]]] = {}
        for e in partner.events:
            if e.start < t_end:
                ev.setdefault(e.type, []).append([e.start, e.end])
        out["partner_events"] = ev
        out["cues"] = _cues(dialog, 1 - agent, t_end)
    return out


def _cues(dialog: Any, speaker_index: int, t_end: float) -> list[float]:
    """Laughable-cue times of a simulated speaker (from its latent state file), if any."""
    path = (getattr(dialog, "metadata", {}) or {}).get("sim_state")
    if not path or not Path(path).is_file():
        return []
    try:
        with np.load(path, allow_pickle=False) as z:
            for key in ("cue_times", f"cue_times_{speaker_index}", "cues"):
                if key in z.files:
                    arr = np.asarray(z[key])
                    if arr.ndim == 2 and arr.shape[0] == 2:
                        arr = arr[speaker_index]
                    return [float(x) for x in arr.reshape(-1) if np.isfinite(x) and x < t_end]
    except (OSError, ValueError):
        return []
    return []


__all__ = ["run_experiment", "prepare_caches", "JobExists", "guard_run_dir", "load_corpus", "build_tuples", "DONE_FILE",
           "PREPARED_FILE"]
