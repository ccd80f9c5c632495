"""Simulator config: YAML files mirror the dataclasses; bad values fail with the field's name; the app runs."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import pytest
import yaml

from dyad.simulate.config import SimConfig, SimulateAppConfig, SimulatedCorpusConfig, config_hash, sim_config_from

CONF = Path(__file__).resolve().parents[2] / "conf"


def _load(path: Path) -> dict:
    data = yaml.safe_load(path.read_text())
    data.pop("defaults", None)
    data.pop("hydra", None)
    return data


@pytest.mark.parametrize(
    "path, cls, overrides",
    [
        ("simulate.yaml", SimulateAppConfig, {}),
        ("corpus/simulated.yaml", SimulatedCorpusConfig, {}),
        ("corpus/simulated_paper.yaml", SimulatedCorpusConfig, {"dialogs_per_session": 24, "minutes": 5.0}),
    ],
)
def test_yaml_keys_and_defaults_are_the_dataclass(path: str, cls: type, overrides: dict) -> None:
    want = {**asdict(cls()), **overrides}
    got = _load(CONF / path)
    if "out" in got:
        assert got["out"] == "???"
        got["out"] = want["out"]
    assert got == want


def test_paper_scale_option_is_about_ten_hours() -> None:
    cfg = sim_config_from(_load(CONF / "corpus/simulated_paper.yaml"))
    hours = cfg.sessions * cfg.dialogs_per_session * cfg.minutes / 60
    assert hours == pytest.approx(10.0)
    assert cfg.sessions * cfg.dialogs_per_session * cfg.frames_per_dialog == pytest.approx(1.44e6, rel=0.05)


def test_bad_values_name_the_field() -> None:
    with pytest.raises(ValueError, match="minutes"):
        SimConfig(minutes=0)
    with pytest.raises(ValueError, match="action_names"):
        SimConfig(action_names=["laugh"])
    with pytest.raises(ValueError, match="wearer"):
        sim_config_from({"head": {"wearer": "left"}})
    with pytest.raises(TypeError, match="unknown option"):
        sim_config_from({"lol": 1})
    with pytest.raises(TypeError, match=r"SimConfig\.laugh: unknown"):
        sim_config_from({"laugh": {"mean": 1.0}})


def test_config_hash_is_stable_and_sensitive() -> None:
    assert config_hash(SimConfig()) == config_hash(sim_config_from({}))
    assert config_hash(SimConfig(seed=1)) != config_hash(SimConfig())


def test_dyad_simulate_app_writes_a_corpus(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from dyad.cli import main

    monkeypatch.chdir(tmp_path)
    out = tmp_path / "corpus"
    main(["simulate", f"out={out}", "sessions=1", "dialogs_per_session=1", "minutes=0.1", "seed=3", "progress=false"])
    assert (out / "speakers.tsv").is_file() and (out / "sim" / "Ses01F_impro01.npz").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["corpus"]  # no Hydra output folders
