"""The root structured config of ``dyad run``: every stage's dataclass, bound into Hydra.

Each stage owns its config dataclass (``dyad/features/config.py``, ``algorithms/config.py``,
...) and a YAML file per option under ``conf/<group>/``. This module composes them into one
:class:`RunConfig` and registers it with Hydra's ConfigStore as ``run_schema``, which
``conf/run.yaml`` extends. Consequences:

- an unknown key (``algorithm.lrr=1``) or a wrong type (``algorithm.lr=abc``) is rejected by
  Hydra at compose time, naming the key;
- value checks in the stages' ``__post_init__`` (``algorithm.gamma=1.5``) run in
  :func:`to_run_config`, which the app calls before doing any work;
- the corpus group holds a different schema per reader (``generic``, ``iemocap``,
  ``simulated``): it is checked by :func:`validate_corpus` against the schema of its
  ``reader`` key.

The schemas live in this importable module and never in a ``__main__`` script: Hydra's joblib
launcher pickles the config into worker processes that must be able to import them.

Examples:
    >>> from dyad.config import compose_run_config
    >>> cfg = compose_run_config(["experiment=smoke", "algorithm=nfq"])   # doctest: +SKIP
    >>> cfg.algorithm.name                                               # doctest: +SKIP
    'nfq'
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Sequence

from omegaconf import MISSING, DictConfig, OmegaConf


def _optional_schema(module: str, name: str) -> Any:
    """Import a stage's config dataclass; ``None`` while that stage is not installed."""
    try:
        return getattr(importlib.import_module(module), name)
    except (ModuleNotFoundError, AttributeError):
        return None


FeatureConfig = _optional_schema("dyad.features.config", "FeatureConfig")
RewardConfig = _optional_schema("dyad.rewards.config", "RewardConfig")
ActionSpaceConfig = _optional_schema("dyad.actions.config", "ActionSpaceConfig")
MdpConfig = _optional_schema("dyad.mdp.config", "MdpConfig")
AlgorithmConfig = _optional_schema("algorithms.config", "AlgorithmConfig")
PolicyConfig = _optional_schema("algorithms.config", "PolicyConfig")
EvalConfig = _optional_schema("evaluation.config", "EvalConfig")
GenericConfig = _optional_schema("dyad.corpus.config", "GenericConfig")
IemocapConfig = _optional_schema("dyad.corpus.config", "IemocapConfig")
SimulatedCorpusConfig = _optional_schema("dyad.simulate.config", "SimulatedCorpusConfig")

#: The stage schemas by config group (``None`` = not installed: the group is untyped).
GROUP_SCHEMAS: dict[str, Any] = {
    "features": FeatureConfig,
    "reward": RewardConfig,
    "action_space": ActionSpaceConfig,
    "mdp": MdpConfig,
    "algorithm": AlgorithmConfig,
    "policy": PolicyConfig,
    "eval": EvalConfig,
}

#: Corpus schemas by reader name (the ``reader`` key of ``conf/corpus/*.yaml``).
CORPUS_SCHEMAS: dict[str, Any] = {
    k: v for k, v in {"generic": GenericConfig, "iemocap": IemocapConfig, "simulated": SimulatedCorpusConfig}.items()
    if v is not None
}


def register_corpus_schema(reader: str, schema: type) -> None:
    """Declare the config dataclass of a new corpus reader (see ``docs/recipes/new_corpus.md``)."""
    CORPUS_SCHEMAS[reader] = schema


def _field(schema: Any) -> Any:
    if schema is None:
        return field(default_factory=dict)
    return field(default_factory=schema)


def _typed(schema: Any) -> Any:
    return Any if schema is None else schema


@dataclass
class RunConfig:
    """The whole ``dyad run`` job (``conf/run.yaml``; experiments in ``conf/experiment/``).

    Stage groups (one YAML per option in ``conf/<group>/``):
        corpus: the dialogs (``simulated`` default, ``iemocap``, ``generic``); its ``reader``
            key selects the reader and the schema it is checked against.
        features: the 209-dim speech state (``dyad.features.FeatureConfig``).
        reward: engagement reward (``dyad.rewards.RewardConfig``).
        action_space: the backchannels (``laugh``, ``nod``, ``smile``, ``multi``).
        mdp: tuples, folds and views (``dyad.mdp.MdpConfig``).
        algorithm: the algorithm this job trains (``batch_dqn``, ``dqn``, ``nfq``, ``drqn``,
            ``cql``, ``bc``).
        baselines: further algorithms trained in the same job with the same folds, keyed by
            name (default: ``nfq`` and ``dqn``, so one ``dyad run`` fills the paper's
            tables and its Figure 2). Composed from the same ``conf/algorithm/`` files:
            override one with ``baselines.nfq.epochs=5``.
        policy: symmetric (one network for both speakers) or asymmetric (one per role).
        eval: evaluators (``evaluation.EvalConfig``).

    Job settings:
        name: the experiment's name, shown in the report (set by ``experiment=...``).
        seed: seed of training, the behaviour index and the bootstrap. The corpus has its
            own seed (``corpus.seed`` on simulated data), so ``seed=0,1,2`` sweeps vary the
            learning, not the data.
        train_baselines: ``true``/``false`` to train the baselines or not; ``null`` (default)
            trains them unless ``algorithm`` was chosen on the command line, so
            ``dyad run -m algorithm=batch_dqn,nfq`` trains exactly one algorithm per job.
        folds: the LOSO folds to run (``null`` = all ``mdp.n_folds``).
        cache_dir: where corpora, features, datasets and behaviour indexes are cached by
            config hash; share it between the jobs of a sweep (on a cluster: a shared
            filesystem). ``~`` is expanded; relative paths are relative to the launch dir.
        overwrite: rerunning a job in a directory that holds a finished job's results is
            refused unless this is true. An unfinished job in the same directory resumes:
            its finished folds are kept.
        progress: progress bars per stage.
        torch_threads: torch intra-op threads (``null`` = torch's default).
        timeline_fold: fold whose test dialog is drawn in the timeline figure.
        timeline_seconds: length of the timeline window (s).
        ground_truth_folds: on a simulated corpus, the folds whose policies also get their
            true value by simulator rollouts (``eval.ground_truth`` sizes it); ``null`` = every
            fold, ``[]`` = none. Rollouts step the simulator with streaming features (a few
            hundred frames per second), so the default limits them to fold 0.
        plugins: Python modules imported before anything else, so that their registrations
            (``register_reader``, ``register_action_space``, ``register_corpus_schema``)
            take effect, e.g. ``plugins=[my_lab.backchannels]`` (see ``docs/recipes/``).
    """

    corpus: Any = MISSING
    features: _typed(FeatureConfig) = _field(FeatureConfig)  # type: ignore[valid-type]
    reward: _typed(RewardConfig) = _field(RewardConfig)  # type: ignore[valid-type]
    action_space: _typed(ActionSpaceConfig) = _field(ActionSpaceConfig)  # type: ignore[valid-type]
    mdp: _typed(MdpConfig) = _field(MdpConfig)  # type: ignore[valid-type]
    algorithm: _typed(AlgorithmConfig) = _field(AlgorithmConfig)  # type: ignore[valid-type]
    baselines: dict[str, _typed(AlgorithmConfig)] = field(default_factory=dict)  # type: ignore[valid-type]
    policy: _typed(PolicyConfig) = _field(PolicyConfig)  # type: ignore[valid-type]
    eval: _typed(EvalConfig) = _field(EvalConfig)  # type: ignore[valid-type]
    name: str = "default"
    seed: int = 0
    train_baselines: Optional[bool] = None
    folds: Optional[list[int]] = None
    cache_dir: str = "~/.cache/dyad"
    overwrite: bool = False
    progress: bool = True
    torch_threads: Optional[int] = None
    timeline_fold: int = 0
    timeline_seconds: float = 60.0
    ground_truth_folds: Optional[list[int]] = None
    plugins: list[str] = field(default_factory=list)


def register_configs() -> None:
    """Register :class:`RunConfig` as ``run_schema`` in Hydra's ConfigStore (idempotent)."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="run_schema", node=RunConfig)


register_configs()


class ConfigError(ValueError):
    """A composed config that is well-typed but invalid (the message names the key)."""


def validate_corpus(corpus: Any) -> DictConfig:
    """Check the corpus node against its reader's schema; return it typed.

    Raises:
        ConfigError: no ``reader`` key, an unknown reader, an unknown key or a wrong type.
    """
    node = corpus if isinstance(corpus, DictConfig) else OmegaConf.create(corpus)
    reader = node.get("reader") if node is not None else None
    if reader is None:
        raise ConfigError("corpus: no 'reader' key; choose a corpus with corpus=simulated|iemocap|generic")
    schema = CORPUS_SCHEMAS.get(str(reader))
    if schema is None:
        from dyad.corpus.registry import available_readers

        readers = available_readers()
        if str(reader) not in readers:
            raise ConfigError(f"corpus.reader={reader!r}: no such reader; registered: {readers}")
        return node  # a user reader without a declared schema: passed through unchecked
    try:
        return OmegaConf.merge(OmegaConf.structured(schema), node)
    except Exception as exc:  # omegaconf's errors name the key; prefix the group
        raise ConfigError(f"corpus ({reader} reader): {_first_line(exc)}") from exc


def _first_line(exc: BaseException) -> str:
    msg = str(exc).strip()
    return " ".join(line.strip() for line in msg.splitlines() if line.strip() and not line.strip().startswith(("reference_type", "object_type")))


def import_plugins(modules: Sequence[str]) -> None:
    """Import the user's plugin modules (their import registers readers, spaces, schemas)."""
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise ConfigError(f"plugins: cannot import {name!r} ({exc}); is it on PYTHONPATH?") from exc


def to_run_config(cfg: DictConfig) -> RunConfig:
    """Resolve and instantiate the composed config, running every stage's own value checks.

    Returns a :class:`RunConfig` whose groups are the stages' dataclass instances (the corpus
    stays an OmegaConf node checked by :func:`validate_corpus`).

    Raises:
        ConfigError: naming the group and the stage's message.
    """
    import_plugins(list(cfg.get("plugins") or []))
    corpus = validate_corpus(cfg.corpus)
    groups: dict[str, Any] = {}
    for group, schema in GROUP_SCHEMAS.items():
        node = cfg.get(group)
        groups[group] = _instantiate(group, schema, node)
    baselines = {name: _instantiate(f"baselines.{name}", AlgorithmConfig, node) for name, node in (cfg.get("baselines") or {}).items()}
    rest = {f.name: OmegaConf.to_container(cfg[f.name], resolve=True) if OmegaConf.is_config(cfg[f.name]) else cfg[f.name]
            for f in dataclasses.fields(RunConfig) if f.name not in GROUP_SCHEMAS and f.name not in ("corpus", "baselines")}
    return RunConfig(corpus=corpus, baselines=baselines, **groups, **rest)


def _instantiate(group: str, schema: Any, node: Any) -> Any:
    if schema is None:
        return node
    try:
        obj = OmegaConf.to_object(node) if OmegaConf.is_config(node) else schema(**(node or {}))
    except Exception as exc:
        raise ConfigError(f"{group}: {_first_line(exc)}") from exc
    return obj


def compose_run_config(overrides: Sequence[str] = (), *, config_name: str = "run") -> DictConfig:
    """Compose ``conf/run.yaml`` with overrides, outside a Hydra app (tests, notebooks).

    Args:
        overrides: Hydra override strings, e.g. ``["experiment=smoke", "algorithm=nfq"]``.
        config_name: the primary config.
    """
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        return compose(config_name=config_name, overrides=list(overrides))
    with initialize_config_module(config_module="dyad.conf", version_base="1.3"):
        return compose(config_name=config_name, overrides=list(overrides))


def algorithms_to_train(cfg: RunConfig, *, algorithm_on_command_line: bool = False) -> dict[str, Any]:
    """The algorithms one job trains, keyed by name: ``cfg.algorithm`` first, then baselines.

    Args:
        cfg: the instantiated run config.
        algorithm_on_command_line: whether ``algorithm=...`` was an override of this job
            (decides ``train_baselines=null``).
    """
    primary = cfg.algorithm
    name = getattr(primary, "name", None) or (primary.get("name") if isinstance(primary, dict) else "algorithm")
    out: dict[str, Any] = {str(name): primary}
    train_baselines = cfg.train_baselines if cfg.train_baselines is not None else not algorithm_on_command_line
    if train_baselines:
        for key, algo in cfg.baselines.items():
            out.setdefault(key, algo)
    return out


__all__: list[str] = [
    "RunConfig", "ConfigError", "register_configs", "register_corpus_schema", "validate_corpus", "to_run_config",
    "compose_run_config", "algorithms_to_train", "import_plugins", "GROUP_SCHEMAS", "CORPUS_SCHEMAS",
]

_: Callable[..., Any] = register_configs  # keep a reference for linters
