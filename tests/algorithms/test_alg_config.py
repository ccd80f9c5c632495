"""The YAML files under conf/algorithm and conf/policy are exactly the dataclass fields."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from algorithms import AlgorithmConfig, PolicyConfig, algorithm_preset
from algorithms.presets import PRESETS

CONF = Path(__file__).resolve().parents[2] / "conf"


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_algorithm_yaml_matches_preset_and_fields(name):
    raw = OmegaConf.to_container(OmegaConf.load(CONF / "algorithm" / f"{name}.yaml"))
    assert set(raw) == {f.name for f in dataclasses.fields(AlgorithmConfig)}
    assert AlgorithmConfig(**raw) == algorithm_preset(name)
    # and it validates as a structured config (what the experiments app binds)
    merged = OmegaConf.merge(OmegaConf.structured(AlgorithmConfig), raw)
    assert OmegaConf.to_object(merged) == algorithm_preset(name)


@pytest.mark.parametrize("name", ["symmetric", "asymmetric"])
def test_policy_yaml_matches_fields(name):
    raw = OmegaConf.to_container(OmegaConf.load(CONF / "policy" / f"{name}.yaml"))
    assert set(raw) == {f.name for f in dataclasses.fields(PolicyConfig)}
    assert PolicyConfig(**raw).kind == name


def test_the_ablation_differs_only_in_its_parts():
    nfq, dqn, bdqn = (dataclasses.asdict(algorithm_preset(n)) for n in ("nfq", "dqn", "batch_dqn"))
    diff = lambda a, b: {k for k in a if a[k] != b[k]} - {"name"}
    assert diff(nfq, dqn) == {"target", "sampling"}
    assert diff(dqn, bdqn) == {"sampling"}


def test_unknown_preset():
    with pytest.raises(ValueError, match="unknown algorithm"):
        algorithm_preset("sac")
