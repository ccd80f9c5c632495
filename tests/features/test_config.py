"""Config, YAML twin, names and hash."""

from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
import yaml

from dyad.features import FeatureConfig, config_hash, descriptor_names, extract_features, feature_names

YAML = Path(__file__).resolve().parents[2] / "conf" / "features" / "default.yaml"


def test_yaml_keys_and_values_are_the_dataclass_defaults():
    data = yaml.safe_load(YAML.read_text())
    assert list(data) == [f.name for f in fields(FeatureConfig)]
    assert FeatureConfig.from_dict(data) == FeatureConfig()


def test_209_names_in_order():
    names = feature_names()
    assert len(names) == len(set(names)) == 209
    assert names[:11] == [f"mfcc1__{f}" for f in ("mean", "std", "skewness", "kurtosis", "range", "min", "max", "q1", "q3", "median", "iqr")]
    assert descriptor_names() == [f"mfcc{k}" for k in range(1, 14)] + [
        "intensity_db", "pitch_st", "pitch_conf", "d_intensity_db", "d_pitch_st", "d_pitch_conf"]
    assert descriptor_names(FeatureConfig(include_c0=True))[0] == "mfcc0"


def test_c0_option_changes_the_first_descriptor(signals):
    x = signals.speechlike(2.0, seed=30)
    a, b = extract_features(x), extract_features(x, FeatureConfig(include_c0=True))
    np.testing.assert_array_equal(a[:, 11:22], b[:, 22:33])  # c1 moves one slot right
    assert not np.allclose(a[:, :11], b[:, :11])


def test_hash_is_stable_and_sensitive():
    assert config_hash(FeatureConfig()) == config_hash(FeatureConfig())
    assert config_hash(FeatureConfig()) != config_hash(FeatureConfig(silence_db=-60.0))
    assert config_hash(FeatureConfig()) == config_hash(FeatureConfig(block_frames=1))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"hop_s": 0.0251}, "whole number"),
        ({"n_fft": 512}, "n_fft"),
        ({"f0_min_hz": 30.0}, "must fit twice"),
        ({"pitch_scale": "mel"}, "pitch_scale"),
        ({"nonfinite": "ignore"}, "nonfinite"),
        ({"summary_s": 1.01}, "summary_s"),
        ({"power_floor_db": -400.0}, "power_floor_db"),
        ({"min_valid_frames": 41}, "min_valid_frames"),
        ({"pitch_backend": "praat", "f0_min_hz": 70.0}, "praat backend"),
    ],
)
def test_bad_configs_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FeatureConfig(**kwargs)


def test_unknown_keys_are_rejected():
    with pytest.raises(ValueError, match="unknown feature config keys"):
        FeatureConfig.from_dict({"n_mfccs": 13})


def test_omegaconf_nodes_and_mappings_are_accepted(signals):
    from omegaconf import OmegaConf

    from dyad.features import StreamingExtractor

    node = OmegaConf.structured(FeatureConfig(pitch_scale="log"))
    x = signals.speechlike(1.0, seed=31)
    want = extract_features(x, FeatureConfig(pitch_scale="log"))
    np.testing.assert_array_equal(extract_features(x, node), want)
    np.testing.assert_array_equal(extract_features(x, {"pitch_scale": "log"}), want)
    np.testing.assert_array_equal(StreamingExtractor(node).push(x), want)
    assert config_hash(node) == config_hash(FeatureConfig(pitch_scale="log"))
    assert feature_names(node)[14 * 11] == "pitch_logHz__mean"
    with pytest.raises(TypeError, match="FeatureConfig or a mapping"):
        extract_features(x, 3)


def test_hash_does_not_depend_on_int_vs_float_spelling():
    from omegaconf import OmegaConf

    default = config_hash(FeatureConfig())
    assert config_hash(FeatureConfig(f0_min_hz=75, pitch_ref_hz=27.5, silence_db=-70)) == default
    assert config_hash({"f0_min_hz": 75, "mel_fmax": 8000, "sample_rate": 16000.0}) == default
    # The YAML twin with a command-line override that YAML parses as an int.
    node = OmegaConf.load(YAML)
    node.merge_with_dotlist(["f0_min_hz=75", "f0_max_hz=600", "hop_s=0.025"])
    assert isinstance(node.f0_min_hz, int)
    assert config_hash(node) == default
    cfg = FeatureConfig.coerce(node)
    assert type(cfg.f0_min_hz) is float and type(cfg.sample_rate) is int
    # A different value still changes the hash.
    node.merge_with_dotlist(["f0_min_hz=80"])
    assert config_hash(node) != default


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_mfcc": 12.5}, "n_mfcc must be a whole number"),
        ({"block_frames": float("nan")}, "block_frames must be a whole number"),
        ({"f0_min_hz": "75"}, "f0_min_hz must be a number"),
        ({"include_c0": "yes"}, "include_c0 must be true or false"),
        ({"remove_dc": 1}, "remove_dc must be true or false"),
        ({"sample_rate": True}, "sample_rate must be a number"),
        ({"pitch_scale": 1}, "pitch_scale must be a string"),
    ],
)
def test_field_types_are_enforced(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FeatureConfig(**kwargs)
