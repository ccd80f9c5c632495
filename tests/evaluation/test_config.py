"""conf/eval/default.yaml mirrors evaluation.config.EvalConfig exactly (keys and defaults)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from omegaconf import OmegaConf

from evaluation.config import EvalConfig

YAML = Path(__file__).resolve().parents[2] / "conf" / "eval" / "default.yaml"


def test_yaml_matches_dataclass():
    loaded = OmegaConf.to_container(OmegaConf.load(YAML))
    want = dataclasses.asdict(EvalConfig())
    assert loaded == want
    merged = OmegaConf.merge(OmegaConf.structured(EvalConfig), OmegaConf.load(YAML))  # typed: fails on a wrong type
    assert OmegaConf.to_object(merged) == EvalConfig()
