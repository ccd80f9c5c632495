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
