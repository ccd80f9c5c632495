"""Action spaces: names, counts, labels per 40 Hz frame, overlap precedence, segments, config."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from dyad.actions import ActionSpaceConfig, get_action_space, registered_action_spaces
from dyad.corpus.model import Dialog, Event, HeadMotion, Speaker
from dyad.rewards import RewardConfig, connection_events
from dyad.timebase import n_frames

HOP = 0.025
CONF = Path(__file__).resolve().parents[2] / "conf"


def dialog_with(events, *, head=None, duration=3.0):
    return Dialog("d", "s", (Speaker("a", "F", events=events, head=head), Speaker("b", "M")), duration)


@pytest.mark.parametrize(
    "name, names",
    [
        ("laugh", ("none", "laugh")),
        ("nod", ("none", "nod")),
        ("smile", ("none", "smile")),
        ("multi", ("none", "laugh", "nod", "smile")),
    ],
)
def test_registered_spaces(name, names):
    space = get_action_space(name)
    assert space.action_names == names and space.n == len(names) and space.backchannels == names[1:]
    assert space.gym_space().n == space.n
    assert space.describe()["action_names"] == list(names)
    assert name in registered_action_spaces()


def test_binary_labels_use_frame_midpoints():
    d = dialog_with([Event("laugh", 1.0, 1.1), Event("laugh", 2.0, 2.0), Event("smile", 0.0, 3.0)])
    lab = get_action_space("laugh").labels(d, 0)
    assert lab.dtype == np.int64 and lab.shape == (n_frames(3.0, HOP),)
    # [1.0, 1.1): midpoints 1.0125 .. 1.0875 -> frames 40..43; the point event marks frame 80
    assert np.flatnonzero(lab).tolist() == [40, 41, 42, 43, 80]
    assert get_action_space("smile").labels(d, 0).sum() == 120
    assert get_action_space("laugh").labels(d, 1).sum() == 0  # the other speaker has no events


def test_multi_precedence_laugh_over_nod_over_smile():
    d = dialog_with([
        Event("smile", 0.0, 2.0),
        Event("laugh", 0.5, 0.6),  # inside the smile
        Event("nod", 1.0, 1.2),
        Event("laugh", 1.1, 1.3),  # overlaps the end of the nod
    ])
    space = get_action_space("multi")
    lab = space.labels(d, 0)
    expected = np.zeros(120, dtype=np.int64)
    expected[0:80] = 3  # smile
    expected[20:24] = 1  # laugh beats smile
    expected[40:44] = 2  # nod beats smile
    expected[44:52] = 1  # laugh beats nod where they overlap
    np.testing.assert_array_equal(lab, expected)
    seg = space.segments(lab, HOP)
    np.testing.assert_allclose(seg["laugh"], [[0.5, 0.6], [1.1, 1.3]])
    np.testing.assert_allclose(seg["nod"], [[1.0, 1.1]])
    # the smile resumes after the laugh: split into runs
    np.testing.assert_allclose(seg["smile"], [[0.0, 0.5], [0.6, 1.0], [1.3, 2.0]])
    # a different precedence is a config change
    smile_first = get_action_space(ActionSpaceConfig(name="multi", precedence=["smile", "laugh", "nod"]))
    assert set(smile_first.labels(d, 0)[:80].tolist()) == {3}


def test_nod_labels_come_from_the_detector_without_annotations():
    rate = 120.0
    t = np.arange(0, 6, 1 / rate)
    pitch = np.where((t >= 2) & (t < 3), 6 * np.sin(2 * np.pi * 2 * (t - 2)), 0.0)
    head = HeadMotion(t, np.c_[pitch, np.zeros_like(t), np.zeros_like(t)], rate=rate)
    d = dialog_with([Event("laugh", 4.0, 4.5)], head=head, duration=6.0)
    space = get_action_space("nod")
    lab = space.labels(d, 0)
    # extrema of a 2 Hz, 2-cycle burst from 2 s: 2.125 .. 2.875
    seg = space.segments(lab, HOP)["nod"]
    assert seg.shape == (1, 2)
    assert seg[0, 0] == pytest.approx(2.125, abs=0.05) and seg[0, 1] == pytest.approx(2.875, abs=0.05)
    assert space.label_sources(d, 0) == {"nod": "detector"}
    # the same nod is the backchannel CE the reward sees (config shared through the YAML)
    assert get_action_space(ActionSpaceConfig(name="nod", head_gestures="annotations")).labels(d, 0).sum() == 0
    annotated = dialog_with([Event("nod", 0.5, 0.7)], head=head, duration=6.0)
    assert np.flatnonzero(space.labels(annotated, 0)).tolist() == list(range(20, 28))
    assert space.label_sources(annotated, 0) == {"nod": "annotations"}
    multi = get_action_space("multi")
    assert multi.label_sources(d, 0) == {"laugh": "annotations", "nod": "detector", "smile": "none"}
    assert set(np.unique(multi.labels(d, 0)).tolist()) == {0, 1, 2}


def test_segments_round_trip_and_errors():
    space = get_action_space("multi")
    rng = np.random.default_rng(0)
    a = rng.integers(0, space.n, size=500)
    seg = space.segments(a, HOP)
    rebuilt = np.zeros_like(a)
    for name, runs in seg.items():
        for s, e in runs:
            rebuilt[int(round(s / HOP)) : int(round(e / HOP))] = space.index(name)
    np.testing.assert_array_equal(rebuilt, a)
    assert space.segments(np.zeros(10, dtype=np.int64))["laugh"].shape == (0, 2)
    with pytest.raises(ValueError, match="one trajectory"):
        space.segments(np.zeros((2, 3), dtype=np.int64))
    with pytest.raises(ValueError, match=r"\[0, 4\)"):
        space.segments(np.array([0, 4]))
    with pytest.raises(KeyError, match="no action 'wink'"):
        space.index("wink")


def test_config_errors():
    with pytest.raises(ValueError, match="unknown; registered"):
        get_action_space("wink")
    with pytest.raises(ValueError, match="precedence"):
        get_action_space(ActionSpaceConfig(name="multi", precedence=["laugh", "nod"]))
    with pytest.raises(ValueError, match="implicitly"):
        get_action_space(ActionSpaceConfig(name="laugh", actions=["none", "laugh"]))
    with pytest.raises(ValueError, match="head_gestures"):
        ActionSpaceConfig(head_gestures="maybe")


def test_custom_event_types():
    d = dialog_with([Event("shake", 1.0, 1.2), Event("nod", 2.0, 2.2)])
    space = get_action_space(ActionSpaceConfig(name="nod", event_types={"nod": ["nod", "shake"]}))
    assert space.segments(space.labels(d, 0), HOP)["nod"].tolist() == [[1.0, 1.2], [2.0, 2.2]]


def compose(space: str, **reward_overrides):
    """conf/reward/default.yaml + conf/action_space/<space>.yaml on their schemas, as Hydra does."""
    reward = OmegaConf.merge(OmegaConf.structured(RewardConfig), OmegaConf.load(CONF / "reward" / "default.yaml"))
    for k, v in reward_overrides.items():
        OmegaConf.update(reward, k, v)
    action = OmegaConf.merge(OmegaConf.structured(ActionSpaceConfig), OmegaConf.load(CONF / "action_space" / f"{space}.yaml"))
    root = OmegaConf.create({"reward": reward, "action_space": action})
    return root


@pytest.mark.parametrize("space", ["laugh", "nod", "smile", "multi"])
def test_switching_the_space_is_a_config_change(space):
    root = compose(space)
    s = get_action_space(root.action_space)
    assert s.name == space and s.action_names[0] == "none"
    obj = OmegaConf.to_object(root.action_space)
    assert isinstance(obj, ActionSpaceConfig)
    assert get_action_space(obj).action_names == s.action_names


def test_action_space_follows_the_reward_detector_config():
    root = compose("nod", **{"detector.causal": True, "detector.min_swing_deg": 4.0, "head_gestures": "annotations"})
    s = get_action_space(root.action_space)
    assert s.detector.causal and s.detector.min_swing_deg == 4.0 and s.head_gestures == "annotations"


def test_labels_and_reward_see_the_same_detected_nods():
    rate = 120.0
    t = np.arange(0, 10, 1 / rate)
    pitch = np.where((t >= 3) & (t < 4), 6 * np.sin(2 * np.pi * 2 * (t - 3)), 0.0)
    head = HeadMotion(t, np.c_[pitch, np.zeros_like(t), np.zeros_like(t)], rate=rate)
    from dyad.corpus.model import Turn

    d = Dialog("d", "s", (Speaker("a", "F", head=head), Speaker("b", "M", turns=[Turn(0, 9)])), 10.0)
    nod_ces = [c for c in connection_events(d) if c.kind == "nod"]
    runs = get_action_space("nod").segments(get_action_space("nod").labels(d, 0), HOP)["nod"]
    assert len(nod_ces) == 1 and runs.shape == (1, 2)
    # the CE completes at the end of the labelled run (within one frame)
    assert abs(nod_ces[0].time - runs[0, 1]) <= HOP


def test_labels_from_masks_applies_the_precedence_for_other_label_producers():
    """The public helper a simulator can call with frame masks: laugh > nod > smile in multi."""
    space = get_action_space("multi")
    T = 6
    masks = {
        "smile": np.array([1, 1, 1, 1, 0, 0], bool),
        "nod": np.array([0, 1, 1, 0, 0, 0], bool),
        "laugh": np.array([0, 0, 1, 1, 1, 0], bool),  # listed last: must still win
    }
    np.testing.assert_array_equal(space.labels_from_masks(masks), [3, 2, 1, 1, 1, 0])
    # both speakers at once, and a missing action covers nothing
    both = space.labels_from_masks({"laugh": np.zeros((2, T), bool) | (np.arange(T) == 2), "smile": np.ones((2, T), bool)})
    assert both.shape == (2, T) and both.dtype == np.int64 and both[:, 2].tolist() == [1, 1] and both[0, 0] == 3
    with pytest.raises(KeyError, match="shrug"):
        space.labels_from_masks({"shrug": np.ones(T, bool)})
    with pytest.raises(ValueError, match="shape"):
        space.labels_from_masks({"laugh": np.ones(T, bool), "nod": np.ones(T + 1, bool)})
    # the same rule as labels() from events
    d = dialog_with([Event("smile", 0.0, 0.15), Event("laugh", 0.05, 0.1)], duration=0.15)
    from dyad.timebase import interval_mask
    ev = space.events(d, 0)
    m = {a: interval_mask([(e.start, e.end) for e in ev[a]], T, HOP) for a in space.backchannels}
    np.testing.assert_array_equal(space.labels_from_masks(m), space.labels(d, 0))
