"""action_space.while_speaking: keep every event (the paper) or drop those starting in the speaker's own turn."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from dyad.actions import (
    ActionSpace,
    ActionSpaceConfig,
    get_action_space,
    starts_in_turns,
    while_speaking_counts,
)
from dyad.corpus.model import SAMPLE_RATE, AudioChannel, Corpus, Dialog, Event, Speaker, Turn

HOP = 0.025
CONF = Path(__file__).resolve().parents[2] / "conf"


def frames(*ranges: tuple[int, int], n: int = 200, value: int = 1) -> np.ndarray:
    """Expected labels written out by hand: ``value`` on each [a, b) frame range."""
    out = np.zeros(n, dtype=np.int64)
    for a, b in ranges:
        out[a:b] = value
    return out


def laughing_dialog() -> Dialog:
    """Speaker 0 talks in [1, 2) and [3, 4); its laughs sit inside, outside and across those turns.

    Frame t covers [t * 25 ms, (t + 1) * 25 ms) and is labelled when its midpoint is in the event.
    """
    a = Speaker("a", "F", turns=[Turn(1.0, 2.0), Turn(3.0, 4.0)], events=[
        Event("laugh", 1.5, 1.7),  # inside a turn: a speech-laugh, frames 60..67
        Event("laugh", 2.0, 2.1),  # starts exactly at the turn's end: listening, frames 80..83
        Event("laugh", 2.2, 2.4),  # between turns (the partner talks): listening, frames 88..95
        Event("laugh", 2.8, 3.3),  # starts before a turn, runs into it: listening, frames 112..131
        Event("laugh", 3.9, 4.3),  # starts in a turn, runs past its end: speaking, frames 156..171
    ])
    b = Speaker("b", "M", turns=[Turn(2.0, 3.0)], events=[Event("laugh", 2.5, 2.6)])  # the partner's own turn
    return Dialog("d", "s", (a, b), 5.0)


def test_keep_labels_every_laugh_and_is_the_default():
    d = laughing_dialog()
    assert ActionSpaceConfig().while_speaking == "keep" and get_action_space("laugh").while_speaking == "keep"
    expected = frames((60, 68), (80, 84), (88, 96), (112, 132), (156, 172))
    np.testing.assert_array_equal(get_action_space("laugh").labels(d, 0), expected)
    np.testing.assert_array_equal(get_action_space({"name": "laugh", "while_speaking": "keep"}).labels(d, 0), expected)


def test_drop_labels_only_the_laughs_that_start_while_listening():
    d = laughing_dialog()
    space = get_action_space(ActionSpaceConfig(name="laugh", while_speaking="drop"))
    # the laugh across a turn start keeps its frames inside the turn; the one across a turn
    # end loses its frames after the turn: the event's start decides, the whole event follows
    np.testing.assert_array_equal(space.labels(d, 0), frames((80, 84), (88, 96), (112, 132)))
    assert [e.start for e in space.events(d, 0)["laugh"]] == [2.0, 2.2, 2.8]
    assert [e.start for e in space.events_while_speaking(d, 0)["laugh"]] == [1.5, 3.9]
    # the partner laughs in its own turn [2, 3): dropped; speaker 0's turns do not matter to it
    assert space.labels(d, 1).sum() == 0
    assert get_action_space("laugh").labels(d, 1).sum() == 4
    assert space.describe()["while_speaking"] == "drop"


def test_drop_applies_to_every_backchannel_of_the_space():
    a = Speaker("a", "F", turns=[Turn(1.0, 2.0)], events=[
        Event("nod", 1.2, 1.4),  # nod while talking: dropped
        Event("nod", 2.5, 2.7),  # listening nod: frames 100..107
        Event("smile", 0.0, 1.5),  # smile starting before the turn: frames 0..59 (where no laugh)
        Event("smile", 1.6, 1.9),  # smile starting in the turn: dropped
        Event("laugh", 0.5, 0.6),  # listening laugh inside the first smile: frames 20..23
    ])
    d = Dialog("d", "s", (a, Speaker("b", "M", turns=[Turn(2.0, 3.0)])), 5.0)
    drop = get_action_space(ActionSpaceConfig(name="multi", while_speaking="drop"))
    expected = frames((0, 60), value=3)
    expected[20:24] = 1
    expected[100:108] = 2
    np.testing.assert_array_equal(drop.labels(d, 0), expected)
    keep = get_action_space("multi").labels(d, 0)
    assert (keep == 2).sum() == 16 and (keep == 3).sum() == 60 - 4 - 8 + 12  # smile loses the laugh and the nod frames
    assert {a: [e.start for e in ev] for a, ev in drop.events_while_speaking(d, 0).items()} == {
        "laugh": [], "nod": [1.2], "smile": [1.6]}


def test_boundaries_turn_start_is_speaking_turn_end_is_listening():
    turns = [Turn(1.0, 2.0), Turn(3.0, 3.0), Turn(4.0, 4.5), Turn(4.4, 5.0)]  # a zero-length and two overlapping
    starts = [0.999, 1.0, 1.999, 2.0, 3.0, 4.0, 4.5, 4.99, 5.0]
    inside = starts_in_turns([Event("laugh", s, s) for s in starts], turns)
    assert inside.tolist() == [False, True, True, False, False, True, True, True, False]
    assert starts_in_turns([], turns).shape == (0,) and not starts_in_turns([Event("laugh", 1.5, 1.6)], []).any()
    # the same rule through labels: a point laugh at a turn's end is labelled, one at its start is not
    a = Speaker("a", "F", turns=[Turn(1.0, 2.0)], events=[Event("laugh", 1.0, 1.0), Event("laugh", 2.0, 2.0)])
    d = Dialog("d", "s", (a, Speaker("b", "M")), 3.0)
    space = get_action_space({"name": "laugh", "while_speaking": "drop"})
    assert np.flatnonzero(space.labels(d, 0)).tolist() == [80]
    assert np.flatnonzero(get_action_space("laugh").labels(d, 0)).tolist() == [40, 80]


@pytest.mark.parametrize("make", [
    lambda: ActionSpaceConfig(while_speaking="sometimes"),
    lambda: get_action_space({"name": "laugh", "while_speaking": "Drop"}),
    lambda: ActionSpace("laugh", ("none", "laugh"), ("laugh",), {"laugh": ("laugh",)}, while_speaking=True),
])
def test_invalid_value_names_the_field(make):
    with pytest.raises(ValueError, match=r"action_space\.while_speaking=.*expected one of keep, drop"):
        make()


@pytest.mark.parametrize("name", ["laugh", "nod", "smile", "multi"])
def test_yaml_default_is_keep_and_drop_is_an_override(name):
    from dyad.rewards import RewardConfig

    reward = OmegaConf.merge(OmegaConf.structured(RewardConfig), OmegaConf.load(CONF / "reward" / "default.yaml"))
    action = OmegaConf.merge(OmegaConf.structured(ActionSpaceConfig), OmegaConf.load(CONF / "action_space" / f"{name}.yaml"))
    root = OmegaConf.create({"reward": reward, "action_space": action})
    assert get_action_space(root.action_space).while_speaking == "keep"
    OmegaConf.update(root, "action_space.while_speaking", "drop")
    assert get_action_space(root.action_space).while_speaking == "drop"
    assert OmegaConf.to_object(root.action_space).while_speaking == "drop"


def test_simulated_dialogs_drop_exactly_the_laughs_starting_in_own_turns():
    """On the simulator's (latent-only) dialogs: drop removes the speech-laughs, and there are some."""
    from dyad.simulate import SimConfig, record_corpus
    from dyad.timebase import interval_mask, n_frames

    dialogs = [r.to_dialog() for r in record_corpus(SimConfig(sessions=1, dialogs_per_session=2, minutes=4.0))]
    keep = get_action_space("laugh")
    drop = get_action_space({"name": "laugh", "while_speaking": "drop"})
    n_speaking = n_listening = 0
    for d in dialogs:
        T = n_frames(d.duration, HOP)
        for i, sp in enumerate(d.speakers):
            laughs = sp.events_of("laugh")
            # the definition, written out independently of starts_in_turns
            speaking = [e for e in laughs if any(t.start <= e.start < t.end for t in sp.turns)]
            listening = [e for e in laughs if e not in speaking]
            n_speaking, n_listening = n_speaking + len(speaking), n_listening + len(listening)
            assert drop.events(d, i)["laugh"] == listening
            assert drop.events_while_speaking(d, i)["laugh"] == speaking == keep.events_while_speaking(d, i)["laugh"]
            np.testing.assert_array_equal(drop.labels(d, i), interval_mask([(e.start, e.end) for e in listening], T, HOP))
            np.testing.assert_array_equal(keep.labels(d, i), interval_mask([(e.start, e.end) for e in laughs], T, HOP))
    assert n_speaking > 0 and n_listening > 0
    assert while_speaking_counts(dialogs, drop) == {
        "laugh": {"events": n_speaking + n_listening, "while_speaking": n_speaking, "labelled": n_listening}}
    assert while_speaking_counts(dialogs, keep)["laugh"]["labelled"] == n_speaking + n_listening


def test_changing_it_rebuilds_the_dataset_and_the_drop_is_reported(tmp_path):
    """The dataset hash covers while_speaking (build_dataset hashes every field of the space)."""
    from dyad.mdp import schema
    from dyad.mdp.wiring import build_dataset

    rng = np.random.default_rng(0)

    def speaker(sid, role, turns, events):
        audio = AudioChannel.from_array((0.05 * rng.standard_normal(2 * SAMPLE_RATE)).astype(np.float32))
        return Speaker(sid, role, audio=audio, turns=turns, events=events)

    a = speaker("a", "F", [Turn(0.2, 1.0)], [Event("laugh", 0.5, 0.7), Event("laugh", 1.2, 1.4)])
    b = speaker("b", "M", [Turn(1.0, 1.9)], [Event("laugh", 0.3, 0.4)])
    corpus = Corpus("tiny", [Dialog("d0", "Ses01", (a, b), 2.0)])
    kept = build_dataset(corpus, action_space="laugh", cache_dir=tmp_path)
    dropped = build_dataset(corpus, action_space={"name": "laugh", "while_speaking": "drop"}, cache_dir=tmp_path)
    assert not dropped.reused and dropped.path != kept.path
    assert dropped.meta["provenance"]["dropped_while_speaking"] == {"laugh": 1}
    assert "dropped_while_speaking" not in kept.meta["provenance"]
    for ds, agent0 in ((kept, [(20, 28), (48, 56)]), (dropped, [(48, 56)])):
        ep = next(e for e in ds.episodes() if e["agent"] == 0)
        np.testing.assert_array_equal(ds.td[ep["start"]:ep["stop"]][schema.ACTION].numpy(), frames(*agent0, n=80)[:-1])
    again = build_dataset(corpus, action_space=ActionSpaceConfig(name="laugh", while_speaking="drop"), cache_dir=tmp_path)
    assert again.reused and again.path == dropped.path
