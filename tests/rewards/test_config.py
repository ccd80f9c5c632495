"""conf/reward/default.yaml and conf/action_space/*.yaml hold exactly the dataclass fields and defaults."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from dyad.actions import ActionSpaceConfig
from dyad.rewards import GazeProxyConfig, HeadGestureConfig, RewardConfig

CONF = Path(__file__).resolve().parents[2] / "conf"


def _as_plain(obj):
    if dataclasses.is_dataclass(obj):
        return {f.name: _as_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    return obj


def test_reward_yaml_equals_the_dataclass_defaults():
    data = yaml.safe_load((CONF / "reward" / "default.yaml").read_text())
    assert data == _as_plain(RewardConfig())


@pytest.mark.parametrize("space", ["laugh", "nod", "smile", "multi"])
def test_action_space_yaml_keys_are_the_fields(space):
    data = yaml.safe_load((CONF / "action_space" / f"{space}.yaml").read_text())
    assert set(data) == {f.name for f in dataclasses.fields(ActionSpaceConfig)}
    assert set(data["detector"]) == {f.name for f in dataclasses.fields(HeadGestureConfig)}
    # the detector is the reward's, field by field (one source of truth)
    assert all(v == f"${{reward.detector.{k}}}" for k, v in data["detector"].items())
    assert data["name"] == space


def test_every_field_is_documented():
    for cls in (RewardConfig, HeadGestureConfig, GazeProxyConfig, ActionSpaceConfig):
        for f in dataclasses.fields(cls):
            assert f"{f.name}:" in (cls.__doc__ or ""), f"{cls.__name__}.{f.name} is not in the docstring"
    docs = (CONF.parent / "docs" / "rewards.md").read_text()
    for cls in (RewardConfig, HeadGestureConfig, GazeProxyConfig):
        for f in dataclasses.fields(cls):
            assert f"`{f.name}`" in docs, f"{cls.__name__}.{f.name} is not in docs/rewards.md"
