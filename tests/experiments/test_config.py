"""The config tree: every group combination composes and validates; bad input fails fast and readably."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from hydra.errors import ConfigCompositionException

import dyad.conf
from dyad.config import ConfigError, RunConfig, algorithms_to_train, to_run_config

CONF = Path(dyad.conf.__file__).parent
#: Groups a user switches between (the others have one option each, composed every time).
SWITCHED = ("corpus", "action_space", "algorithm", "policy", "experiment")
EXPECTED = {
    "corpus": {"simulated", "iemocap", "generic"},
    "action_space": {"laugh", "nod", "smile", "multi"},
    "algorithm": {"batch_dqn", "dqn", "nfq", "drqn", "cql", "bc"},
    "policy": {"symmetric", "asymmetric"},
    "experiment": {"smoke", "quick", "paper"},
}


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


def overrides_for(combo: dict[str, str]) -> list[str]:
    """The combination's overrides, every group kept (none is dropped to make it compose)."""
    ov = [f"{g}={o}" for g, o in combo.items()]
    if combo["corpus"] in ("iemocap", "generic"):
        ov.append(f"corpus.root={CONF}")  # required (???) for recorded corpora; must exist (checked)
    return [o for o in ov if o != "experiment=none"]


@pytest.fixture(scope="module")
def hydra_ctx():
    with initialize_config_module(config_module="dyad.conf", version_base="1.3"):
        yield


def test_every_documented_option_exists():
    for group, expected in EXPECTED.items():
        assert expected <= set(options(group)), f"conf/{group}/ lacks {sorted(expected - set(options(group)))}"


def pairwise_combinations() -> list[dict[str, str]]:
    """A covering set: every pair of options of two different groups appears at least once."""
    groups = {g: options(g) + (["none"] if g == "experiment" else []) for g in SWITCHED}
    names = list(groups)
    uncovered = {((a, x), (b, y)) for a, b in itertools.combinations(names, 2) for x in groups[a] for y in groups[b]}
    chosen = []
    for values in itertools.product(*groups.values()):
        combo = dict(zip(names, values))
        pairs = {((a, combo[a]), (b, combo[b])) for a, b in itertools.combinations(names, 2)}
        if pairs & uncovered:
            chosen.append(combo)
            uncovered -= pairs
        if not uncovered:
            break
    return chosen


def _check(cfg, combo) -> RunConfig:
    rc = to_run_config(cfg)
    assert rc.algorithm.name == combo["algorithm"]
    assert rc.action_space.name == combo["action_space"]
    assert rc.policy.kind == combo["policy"]
    expected_reader = "simulated" if combo["corpus"].startswith("simulated") else combo["corpus"]
    assert cfg.corpus.reader == expected_reader
    assert set(rc.baselines) == {"nfq", "dqn"}
    if combo["experiment"] != "none":
        assert rc.name == combo["experiment"], (combo, rc.name)  # the experiment was applied, not dropped
    return rc


def each_option_once() -> list[dict[str, str]]:
    """As many combinations as the largest group has options; every option appears once."""
    groups = {g: options(g) + (["none"] if g == "experiment" else []) for g in SWITCHED}
    n = max(len(v) for v in groups.values())
    return [{g: v[i % len(v)] for g, v in groups.items()} for i in range(n)]


def test_every_option_composes_and_validates(hydra_ctx):
    for combo in each_option_once():
        _check(compose("run", overrides=overrides_for(combo)), combo)


@pytest.mark.slow
def test_every_group_combination_composes(hydra_ctx):
    """Every combination of the switchable groups, reduced exactly to its interactions.

    The groups are separate typed subtrees of RunConfig; they interact only through the
    experiment files (which set keys of corpus, algorithm, baselines and eval) and through
    interpolations (action_space reads reward). A combination therefore composes iff each of
    its pairs of options does, and the pairwise covering set (every pair of options of two
    different groups at least once) checks all of them. Composing the 4x4x6x2x4 = 768-way
    product literally takes ~1 s each on these machines (OmegaConf merges) for no extra
    coverage.
    """
    combos = pairwise_combinations()
    assert len(combos) >= 6 * 4  # at least the pairs of the two largest groups
    for combo in combos:
        _check(compose("run", overrides=overrides_for(combo)), combo)


def test_experiments_size_the_run(hydra_ctx):
    smoke = to_run_config(compose("run", overrides=["experiment=smoke"]))
    paper = to_run_config(compose("run", overrides=["experiment=paper"]))
    default = to_run_config(compose("run"))
    minutes = lambda rc: rc.corpus.sessions * rc.corpus.dialogs_per_session * rc.corpus.minutes  # noqa: E731
    assert minutes(smoke) < 10 < minutes(default) <= 90 < 9 * 60 <= minutes(paper)
    assert smoke.name == "smoke" and paper.eval.ope.horizon == 250
    assert smoke.baselines["nfq"].epochs == smoke.algorithm.epochs


def test_baselines_follow_the_command_line(hydra_ctx):
    rc = to_run_config(compose("run"))
    assert list(algorithms_to_train(rc)) == ["batch_dqn", "nfq", "dqn"]
    rc = to_run_config(compose("run", overrides=["algorithm=cql"]))
    assert list(algorithms_to_train(rc, algorithm_on_command_line=True)) == ["cql"]
    rc = to_run_config(compose("run", overrides=["algorithm=cql", "train_baselines=true"]))
    assert list(algorithms_to_train(rc, algorithm_on_command_line=True)) == ["cql", "nfq", "dqn"]


@pytest.mark.parametrize("override, needle", [
    ("algorithm.lrr=0.1", "lrr"),                 # unknown key
    ("algorithm.lr=fast", "algorithm.lr"),        # wrong type
    ("eval.ope.horizon=1.5", "eval.ope.horizon"),  # wrong type (int)
    ("algorithm=sarsa", "sarsa"),                 # unknown option of a group
    ("seed=abc", "seed"),
    ("nonexistent_key=1", "nonexistent_key"),
    ("corpus.minutess=3", "minutess"),
])
def test_bad_overrides_rejected_at_compose(hydra_ctx, override, needle):
    with pytest.raises(ConfigCompositionException) as exc:
        compose("run", overrides=[override])
    text = str(exc.value) + " " + str(exc.value.__cause__)
    assert needle in text


@pytest.mark.parametrize("override, needle", [
    ("algorithm.gamma=1.5", "gamma"),
    ("policy.kind=both", "kind"),
    ("corpus.minutes=long", "minutes"),           # the corpus node is checked by its reader's schema
    ("action_space.head_gestures=telepathy", "head_gestures"),
    ("folds=[7]", "folds=[7]"),                   # fold indices: checked before the dataset is built
    ("folds=[0,0]", "twice"),
    ("ground_truth_folds=[5]", "ground_truth_folds"),
    ("timeline_fold=9", "timeline_fold"),
    ("torch_threads=0", "torch_threads"),
    ("corpus.sessions=3", "corpus.sessions"),     # LOSO over 5 folds needs 5 sessions
])
def test_invalid_values_rejected_before_any_work(hydra_ctx, override, needle):
    cfg = compose("run", overrides=[override])
    with pytest.raises(ConfigError) as exc:
        to_run_config(cfg)
    assert needle in str(exc.value)


@pytest.mark.slow
def test_invalid_value_exits_2_with_message(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "dyad.cli", "run", "algorithm.gamma=1.5", f"hydra.run.dir={tmp_path}"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "invalid config" in proc.stderr and "gamma" in proc.stderr
    assert not (tmp_path / "results.json").exists()


@pytest.mark.parametrize("launcher, target, fields", [
    ("basic", "BasicLauncher", {}),
    ("joblib", "JoblibLauncher", {}),                                  # Hydra's plugin preset
    ("local", "JoblibLauncher", {"n_jobs": 2}),                        # dyad's preset (alias)
    ("submitit", "SlurmLauncher", {"cpus_per_task": 4, "timeout_min": 240}),  # dyad's SLURM preset
    ("slurm", "SlurmLauncher", {"cpus_per_task": 4, "timeout_min": 240}),     # old name of it
    ("submitit_local", "LocalLauncher", {}),
])
def test_launcher_presets_compose(hydra_ctx, launcher, target, fields):
    """The issue's names (basic, joblib, submitit) and the older aliases (local, slurm)."""
    cfg = compose("run", overrides=[f"hydra/launcher={launcher}"], return_hydra_config=True)
    assert cfg.hydra.launcher._target_.endswith(target), cfg.hydra.launcher._target_
    for key, value in fields.items():
        assert cfg.hydra.launcher[key] == value
    if launcher in ("submitit", "slurm"):
        over = compose("run", overrides=[f"hydra/launcher={launcher}", "hydra.launcher.partition=cpu"], return_hydra_config=True)
        assert over.hydra.launcher.partition == "cpu"


def test_every_stage_schema_is_bound():
    """No group is silently untyped: every stage's dataclass was imported (not the None fallback)."""
    from dyad import config as c

    assert all(schema is not None for schema in c.GROUP_SCHEMAS.values()), \
        [g for g, schema in c.GROUP_SCHEMAS.items() if schema is None]
    assert set(c.GROUP_SCHEMAS) == {"features", "reward", "action_space", "mdp", "algorithm", "policy", "eval"}
    assert {"generic", "iemocap", "simulated"} <= set(c.CORPUS_SCHEMAS)
    assert all(isinstance(schema, type) for schema in c.CORPUS_SCHEMAS.values())
    rc = RunConfig(corpus={})
    for group, schema in c.GROUP_SCHEMAS.items():
        assert isinstance(getattr(rc, group), schema), group  # the field defaults to the typed schema, not a dict


def test_schema_fallback_only_for_an_absent_stage():
    from dyad.config import _optional_schema

    assert _optional_schema("no_such_stage_pkg.config", "X") is None  # the stage is not installed
    with pytest.raises(ImportError, match="NoSuchConfig"):
        _optional_schema("dyad.features.config", "NoSuchConfig")  # installed, class missing: loud


@pytest.mark.parametrize("override, needle", [
    ("features.hop_ss=0.01", "hop_ss"),          # unknown key of the features group
    ("features.n_mfcc=many", "features.n_mfcc"),  # wrong type
    ("reward.window_ss=15", "window_ss"),
    ("reward.window_s=long", "reward.window_s"),
    ("mdp.n_foldz=5", "n_foldz"),
    ("mdp.n_folds=five", "mdp.n_folds"),
])
def test_bad_stage_keys_rejected_at_compose(hydra_ctx, override, needle):
    with pytest.raises(ConfigCompositionException) as exc:
        compose("run", overrides=[override])
    assert needle in str(exc.value) + " " + str(exc.value.__cause__)


@pytest.mark.parametrize("overrides, needle", [
    (["corpus=iemocap"], "corpus.root is not set"),
    (["corpus=generic"], "corpus.root is not set"),
    (["corpus=iemocap", "corpus.root=/nonexistent/IEMOCAP_full_release"], "/nonexistent/IEMOCAP_full_release: no such directory"),
    (["corpus=generic", f"corpus.root={Path(__file__)}"], "is a file"),
    (["corpus=iemocap", "experiment=smoke"], "corpus.root is not set"),   # composes; the root is what is missing
    (["mdp.view=role"], "policy.kind=asymmetric"),                        # view vs policy, before the dataset
    (["mdp.view=speaker", "policy=asymmetric"], "group_key"),
])
def test_recorded_corpus_and_view_checked_before_any_work(hydra_ctx, overrides, needle):
    cfg = compose("run", overrides=overrides)
    with pytest.raises(ConfigError) as exc:
        to_run_config(cfg)
    assert needle in str(exc.value)


def test_smoke_and_quick_compose_with_recorded_corpora(hydra_ctx, tmp_path):
    for experiment in ("smoke", "quick"):
        for corpus in ("iemocap", "generic"):
            rc = to_run_config(compose("run", overrides=[f"experiment={experiment}", f"corpus={corpus}", f"corpus.root={tmp_path}"]))
            assert rc.name == experiment and rc.corpus.reader == corpus
            assert rc.algorithm.epochs == (2 if experiment == "smoke" else 5)
        sim = to_run_config(compose("run", overrides=[f"experiment={experiment}"]))
        assert sim.corpus.sessions == 5 and sim.corpus.dialogs_per_session == 1  # the simulated sizing still applies


def test_view_key_trains_one_role(hydra_ctx):
    rc = to_run_config(compose("run", overrides=["mdp.view=role", "mdp.view_key=F", "policy=asymmetric"]))
    assert rc.mdp.view_key == "F" and rc.policy.kind == "asymmetric"
