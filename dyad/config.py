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
import importlib.util
import os
import sys
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, Callable, Optional, Sequence

from omegaconf import MISSING, DictConfig, OmegaConf


#: Config modules loaded without their package's ``__init__`` (see :func:`light_import`).
_LIGHT_LOADED: list[str] = []


def light_import(module: str) -> ModuleType:
    """Import ``pkg.config`` without running ``pkg/__init__.py`` when ``pkg`` is not imported yet.

    The stage packages' ``__init__`` re-export their heavy parts (``algorithms`` imports
    torch, torchrl and tensordict: ~7 s CPU), but their ``config.py`` modules are plain
    dataclasses. Loading only those keeps ``dyad run`` able to compose and validate a config
    (and reject a bad override) in well under a second; the package is imported normally
    later, and ``from pkg.config import X`` then finds this same module in ``sys.modules``
    (so the classes are the same objects). :func:`bind_light_modules` sets the ``pkg.config``
    attribute on the package once it is imported.

    Args:
        module: dotted module name, e.g. ``"algorithms.config"``.

    Raises:
        ModuleNotFoundError: the module does not exist.
    """
    if module in sys.modules:
        return sys.modules[module]
    parent, _, child = module.rpartition(".")
    if not parent or parent in sys.modules:
        return importlib.import_module(module)
    grand = parent.rpartition(".")[0]
    if grand:
        light_import_package_parent(grand)
    spec = importlib.util.find_spec(parent)
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError(f"No module named {parent!r}", name=parent)
    path = None
    for loc in spec.submodule_search_locations:
        candidate = os.path.join(loc, f"{child}.py")
        if os.path.isfile(candidate):
            path = candidate
            break
    if path is None:
        raise ModuleNotFoundError(f"No module named {module!r}", name=module)
    mspec = importlib.util.spec_from_file_location(module, path)
    assert mspec is not None and mspec.loader is not None
    mod = importlib.util.module_from_spec(mspec)
    sys.modules[module] = mod
    try:
        mspec.loader.exec_module(mod)
    except ImportError:
        # the config module imports a sibling, whose package __init__ imports this module back
        # (a cycle only the normal order resolves): import the package the normal way
        sys.modules.pop(module, None)
        return importlib.import_module(module)
    except BaseException:
        sys.modules.pop(module, None)
        raise
    _LIGHT_LOADED.append(module)
    return mod


def light_import_package_parent(package: str) -> None:
    """Import the grand-parent package of a light module (``dyad`` for ``dyad.features.config``)."""
    if package not in sys.modules:
        importlib.import_module(package)


def bind_light_modules() -> None:
    """Set ``pkg.config`` on every package imported since its config module was light-loaded."""
    for module in _LIGHT_LOADED:
        parent, _, child = module.rpartition(".")
        pkg = sys.modules.get(parent)
        if pkg is not None and not hasattr(pkg, child):
            setattr(pkg, child, sys.modules[module])


def _optional_schema(module: str, name: str) -> Any:
    """Import a stage's config dataclass (light: see :func:`light_import`).

    ``None`` only while that stage's package is not installed at all (the group is then
    untyped). A stage that is installed but whose config module fails to import, or lacks
    the class, raises: silently untyping a group would let every typo in it through.
    """
    try:
        mod = light_import(module)
    except ModuleNotFoundError as exc:
        package = module.rpartition(".")[0]  # the stage: "dyad.features", "algorithms"
        if exc.name is not None and (exc.name == package or package.startswith(exc.name + ".")):
            return None  # the stage itself is absent
        raise
    try:
        return getattr(mod, name)
    except AttributeError as exc:
        raise ImportError(f"{module} has no config class {name!r}: the {module.rsplit('.', 1)[0]} stage's schema "
                          "cannot be bound (dyad.config)") from exc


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
        prepare_only: build the caches and stop: the corpus, features, the tuple dataset and,
            for each requested fold, the behaviour-policy index (when it is cached, i.e. above
            ``eval.behaviour.exact_threshold`` training states), then write ``PREPARED.json``
            (what was built, with the cache keys) into the run directory; no training, no
            evaluation, no ``results.json`` / ``DONE.json``. A later run with the same config
            and ``cache_dir`` reads them from the cache (``docs/recipes/slurm_sweep.md``).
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
    prepare_only: bool = False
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
    rc = RunConfig(corpus=corpus, baselines=baselines, **groups, **rest)
    check_job_settings(rc)
    return rc


def _fold_list(key: str, value: Any, n_folds: int) -> list[int]:
    folds = list(value)
    bad = [k for k in folds if not 0 <= int(k) < n_folds]
    if bad:
        raise ConfigError(f"{key}={folds}: fold indices must be in [0, {n_folds}) (mdp.n_folds={n_folds}); bad: {bad}")
    if len(set(folds)) != len(folds):
        raise ConfigError(f"{key}={folds}: a fold is listed twice")
    return folds


def check_job_settings(rc: RunConfig) -> None:
    """The job-level checks that need no data: fold indices, sizes, thread counts.

    Everything that can be checked from the config alone is checked here, before the corpus
    is read, so a typo costs a second, not a dataset build.

    Raises:
        ConfigError: naming the key.
    """
    n_folds = int(getattr(rc.mdp, "n_folds", 5) if not isinstance(rc.mdp, dict) else rc.mdp.get("n_folds", 5))
    if n_folds < 2:
        raise ConfigError(f"mdp.n_folds={n_folds}: leave-one-session-out needs at least 2 folds")
    if rc.folds is not None:
        if not list(rc.folds):
            raise ConfigError("folds=[]: no fold to run (null runs all mdp.n_folds folds)")
        _fold_list("folds", rc.folds, n_folds)
    if rc.ground_truth_folds is not None:
        _fold_list("ground_truth_folds", rc.ground_truth_folds, n_folds)
    if not 0 <= int(rc.timeline_fold) < n_folds:
        raise ConfigError(f"timeline_fold={rc.timeline_fold}: must be in [0, {n_folds}) (mdp.n_folds={n_folds})")
    if not float(rc.timeline_seconds) > 0:
        raise ConfigError(f"timeline_seconds={rc.timeline_seconds}: must be > 0")
    if rc.torch_threads is not None and int(rc.torch_threads) < 1:
        raise ConfigError(f"torch_threads={rc.torch_threads}: must be >= 1 (or null for torch's default)")
    if rc.seed < 0:
        raise ConfigError(f"seed={rc.seed}: must be >= 0")
    mdp = rc.mdp
    if not isinstance(mdp, dict) and hasattr(mdp, "view"):
        # mdp.view / view_key against the policy's groups (light: no torch), before the dataset
        check_policy_view = getattr(light_import("dyad.mdp.config"), "check_policy_view")
        try:
            check_policy_view(mdp.view, getattr(mdp, "view_key", None), rc.policy)
        except ValueError as exc:
            raise ConfigError(str(exc)) from exc
    corpus = rc.corpus
    check_corpus_root(corpus)
    if corpus is not None and corpus.get("reader") == "simulated" and corpus.get("sessions") is not None:
        if int(corpus.sessions) < n_folds:
            raise ConfigError(f"corpus.sessions={corpus.sessions}: leave-one-session-out with mdp.n_folds={n_folds} "
                              f"needs at least {n_folds} sessions")


def check_corpus_root(corpus: Any) -> None:
    """A recorded corpus's ``root`` must name an existing folder: checked before any work.

    Every reader with a ``root`` key but the simulated one (whose root is an output folder).

    Raises:
        ConfigError: ``corpus.root`` unset (``???``) or not an existing directory, naming the
            key, the path and the fix.
    """
    # (``"root" in corpus`` is False for a ``???`` value: look at the keys)
    if corpus is None or not OmegaConf.is_config(corpus) or "root" not in list(corpus.keys()):
        return
    reader = corpus.get("reader", "?")
    if reader == "simulated":  # its root is where it writes the generated corpus (null: the cache)
        return
    if OmegaConf.is_missing(corpus, "root"):
        raise ConfigError(f"corpus.root is not set: corpus={reader} reads a recorded corpus from a folder; "
                          f"pass corpus.root=/path/to/the/corpus")
    root = corpus.get("root")
    if root is None or str(root).strip() == "":
        raise ConfigError(f"corpus.root is empty: corpus={reader} needs the corpus folder (corpus.root=/path/to/the/corpus)")
    path = os.path.abspath(os.path.expanduser(str(root)))
    if not os.path.exists(path):
        raise ConfigError(f"corpus.root={root}: no such directory ({path}); corpus={reader} needs the folder that holds "
                          "the corpus")
    if not os.path.isdir(path):
        raise ConfigError(f"corpus.root={root}: {path} is a file, not the corpus folder")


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
    "check_job_settings", "check_corpus_root", "light_import", "bind_light_modules",
]

_: Callable[..., Any] = register_configs  # keep a reference for linters
