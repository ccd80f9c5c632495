"""Reader configs: YAML keys are exactly the dataclass fields; configs drive the readers."""

from dataclasses import fields
from pathlib import Path

import pytest
from omegaconf import OmegaConf

import dyad
from dyad.corpus.config import AnnotationConfig, GenericConfig, IemocapConfig, coerce_config, read_corpus_from_config
from dyad.corpus.testing import make_mini_iemocap

CONF = Path(dyad.__file__).parent / "conf" / "corpus"


@pytest.mark.parametrize("name,cls", [("generic", GenericConfig), ("iemocap", IemocapConfig)])
def test_yaml_matches_dataclass(name, cls):
    y = OmegaConf.load(CONF / f"{name}.yaml")
    # the defaults list pulls in the typed schema (dyad.corpus.config.register_corpus_schemas)
    assert list(y.pop("defaults")) == [f"/schema/corpus/{name}@_here_", "_self_"]
    assert list(y.keys()) == [f.name for f in fields(cls)]
    assert list(y.annotations.keys()) == [f.name for f in fields(AnnotationConfig)]
    merged = OmegaConf.to_container(OmegaConf.merge(OmegaConf.structured(cls), y))
    defaults = OmegaConf.to_container(OmegaConf.structured(cls))
    assert merged == defaults  # the YAML states the dataclass defaults, nothing else
    assert y.reader == name


def test_hydra_compose_and_read(tmp_path):
    from hydra import compose, initialize_config_dir

    mini = make_mini_iemocap(tmp_path / "IEMOCAP_full_release")
    with initialize_config_dir(config_dir=str(CONF.parent), version_base="1.3"):
        cfg = compose(overrides=["+corpus=iemocap", f"corpus.root={mini.root}", "corpus.sessions=[Session2]"])
    corpus = read_corpus_from_config(cfg.corpus)
    assert [d.id for d in corpus] == ["Ses02F_impro02"]
    typed = coerce_config(IemocapConfig, cfg.corpus)
    assert isinstance(typed.annotations, AnnotationConfig) and typed.sessions == ["Session2"]


def test_unknown_option_rejected():
    with pytest.raises(TypeError, match=r"IemocapConfig: unknown option\(s\) \['chanel_map'\]"):
        coerce_config(IemocapConfig, {"chanel_map": "FM"})


@pytest.fixture(scope="module")
def run_ctx():
    import dyad.config  # noqa: F401
    from hydra import initialize_config_module

    with initialize_config_module("dyad.conf", version_base="1.3"):
        yield


def _compose_run(overrides):
    from hydra import compose

    return compose(config_name="run", overrides=overrides)


@pytest.mark.parametrize("override", [
    "corpus.channel_overrides={Ses01M_script01_1: FM}",   # docs/data.md
    "corpus.channel_overrides.Ses01M_script01_1=FM",      # what the ambiguity warning says
    "+corpus.channel_overrides.Ses01M_script01_1=FM",
])
def test_channel_override_in_composed_run_config(run_ctx, tmp_path_factory, override):
    from dyad.config import to_run_config

    mini = make_mini_iemocap(tmp_path_factory.mktemp("iemocap") / "IEMOCAP_full_release")
    cfg = _compose_run(["corpus=iemocap", f"corpus.root={mini.root}", "corpus.sessions=[Session1]", override])
    rc = to_run_config(cfg)
    corpus = read_corpus_from_config(rc.corpus)
    d = corpus.dialog("Ses01M_script01_1")
    assert d.metadata["channel_decision"]["method"] == "config"
    assert d.metadata["channel_map"] == {"Ses01_F": 0, "Ses01_M": 1}  # FM, against the energy's MF
    assert corpus.dialog("Ses01F_impro01").metadata["channel_decision"]["method"] == "energy"


@pytest.mark.parametrize("reader, override, key, expected", [
    ("iemocap", "corpus.annotations.tiers.Smile=0:smile", ("annotations", "tiers"), {"Smile": "0:smile"}),
    ("generic", "corpus.annotations.tiers={Smile A: '0:smile'}", ("annotations", "tiers"), {"Smile A": "0:smile"}),
    ("iemocap", "corpus.mocap_aliases.Ses01F_impro01b=Ses01F_impro01", ("mocap_aliases",),
     {"Ses05M_script01_1b": "Ses05M_script01_1", "Ses01F_impro01b": "Ses01F_impro01"}),
])
def test_user_keyed_maps_extendable(run_ctx, reader, override, key, expected):
    cfg = _compose_run([f"corpus={reader}", "corpus.root=/data", override])
    node = OmegaConf.to_container(cfg.corpus)
    for k in key:
        node = node[k]
    assert node == expected


def test_corpus_node_typed_at_compose(run_ctx):
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException):
        _compose_run(["corpus=iemocap", "corpus.root=/data", "corpus.chanel_map=FM"])  # typo: still closed
    with pytest.raises(ConfigCompositionException):
        _compose_run(["corpus=iemocap", "corpus.root=/data", "corpus.channel_probe_s=long"])


def test_override_of_unknown_dialog_warns(tmp_path):
    from dyad.corpus.skiplog import CorpusWarning

    mini = make_mini_iemocap(tmp_path / "IEMOCAP_full_release")
    with pytest.warns(CorpusWarning, match=r"channel_overrides names 'Ses01M_script1_1', which is not a dialog"):
        corpus = read_corpus_from_config(IemocapConfig(root=str(mini.root), sessions=["Session2"],
                                                       channel_overrides={"Ses01M_script1_1": "FM", "Ses01F_impro01": "MF"}))
    # a dialog of the release that is not selected is known: no warning for it
    assert [w.reason for w in corpus.warnings if "channel_overrides" in w.reason] == [
        "corpus.channel_overrides names 'Ses01M_script1_1', which is not a dialog of this corpus: "
        "the override has no effect (check the id, e.g. Ses01M_script01_1)"]
