"""From a Corpus through the real feature, reward and action stages to the dataset."""

from __future__ import annotations

import numpy as np
import pytest

from dyad.corpus.model import SAMPLE_RATE, AudioChannel, Corpus, Dialog, Event, Speaker, Turn
from dyad.mdp import schema
from dyad.mdp.config import MdpConfig
from dyad.mdp.folds import loso_fold
from dyad.mdp.tuples import MdpError
from dyad.mdp.wiring import build_dataset, dialog_arrays

DURATION = 3.0


def _speaker(sid, role, rng, *, laughs=True, turns=()):
    audio = AudioChannel.from_array((0.05 * rng.standard_normal(int(DURATION * SAMPLE_RATE))).astype(np.float32))
    events = [Event("laugh", 1.0, 1.5, "test")] if laughs else []
    return Speaker(sid, role, audio=audio, turns=[Turn(a, b) for a, b in turns], events=events)


def _dialog(did, session, seed, **kw):
    rng = np.random.default_rng(seed)
    a = _speaker(f"{session}_F", "F", rng, turns=[(0.0, 1.2)], **kw)
    b = _speaker(f"{session}_M", "M", rng, turns=[(1.3, 2.8)])
    return Dialog(did, session, (a, b), DURATION)


@pytest.fixture(scope="module")
def corpus():
    return Corpus("tiny", [_dialog(f"d{s}", f"Ses0{s}", s) for s in range(5)], provenance={"origin": "test"})


@pytest.fixture(scope="module")
def built(corpus, tmp_path_factory):
    root = tmp_path_factory.mktemp("wired")
    return build_dataset(corpus, action_space="laugh", cache_dir=root), root


def test_build_from_corpus(built, corpus):
    from dyad.actions import get_action_space
    from dyad.features import FeatureConfig, cached_features, feature_names
    from dyad.rewards import agent_rewards

    ds, root = built
    T = int(DURATION / 0.025)
    assert len(ds) == 5 * 2 * (T - 1)
    assert ds.feature_names == tuple(feature_names()) and len(ds.feature_names) == 209
    assert ds.action_names == get_action_space("laugh").action_names
    assert ds.meta["provenance"]["corpus"] == "tiny" and ds.meta["provenance"]["origin"] == "test"
    d = corpus.dialogs[2]
    ep = next(e for e in ds.episodes() if e["dialog"] == d.id and e["agent"] == 1)
    rows = ds.td[ep["start"] : ep["stop"]]
    feats0 = cached_features(d, 0, FeatureConfig(), root / "features")
    np.testing.assert_array_equal(rows[schema.OBSERVATION].numpy(), feats0[:-1])  # agent 1 sees speaker 0
    rew = agent_rewards(d, None)
    np.testing.assert_array_equal(rows[schema.REWARD][:, 0].numpy(), rew[1, 1:])
    labels = get_action_space("laugh").labels(d, 1)
    np.testing.assert_array_equal(rows[schema.ACTION].numpy(), labels[:-1])
    # speaker 0 laughs in [1.0, 1.5): its own trajectory carries those labels
    ep0 = next(e for e in ds.episodes() if e["dialog"] == d.id and e["agent"] == 0)
    assert int(ds.td[ep0["start"] : ep0["stop"]][schema.ACTION].sum()) == 20


def test_reused_and_rebuilt_on_config_change(built, corpus):
    ds, root = built
    again = build_dataset(corpus, action_space="laugh", cache_dir=root)
    assert again.reused and again.path == ds.path
    from dyad.rewards import RewardConfig

    other = build_dataset(corpus, action_space="laugh", reward=RewardConfig(window_s=5.0), cache_dir=root)
    assert not other.reused and other.path != ds.path
    # a corpus whose annotations changed gets a different dataset
    changed = Corpus("tiny", list(corpus.dialogs[:4]) + [_dialog("d4", "Ses04", 4, laughs=True)], provenance={"origin": "test"})
    changed.dialogs[4].speakers[1].events.append(Event("laugh", 2.0, 2.2, "test"))
    assert build_dataset(changed, action_space="laugh", cache_dir=root).path != ds.path


def test_loso_on_wired_dataset(built):
    ds, _ = built
    fold = loso_fold(ds, 3)
    assert fold.test_session == "Ses03"
    assert set(fold.train[schema.SESSION].unique().tolist()).isdisjoint(fold.test[schema.SESSION].unique().tolist())


def test_agent_without_events_is_an_error(tmp_path):
    bad = Corpus("bad", [_dialog("silent_dialog", "S0", 0, laughs=False)])
    bad.dialogs[0].speakers[0].turns.clear()  # nothing annotated for agent 0
    with pytest.raises(MdpError, match="silent_dialog.*agent 0 .*no events"):
        build_dataset(bad, cache_dir=tmp_path)
    ds = build_dataset(bad, cache_dir=tmp_path, mdp=MdpConfig(allow_agents_without_events=True))
    assert int(ds.td[schema.ACTION][ds.td[schema.AGENT] == 0].sum()) == 0


def test_agent_with_turns_but_no_events_is_reported(tmp_path):
    quiet = Corpus("quiet", [_dialog("quiet_dialog", "S0", 0, laughs=False)])
    quiet.dialogs[0].speakers[1].events.clear()
    ds = build_dataset(quiet, cache_dir=tmp_path)
    assert ds.meta["provenance"]["agents_without_events"] == ["quiet_dialog:S0_F", "quiet_dialog:S0_M"]


def test_dialog_without_frames_is_an_error(tmp_path):
    d = _dialog("short_dialog", "S0", 0)
    d.duration = 0.01
    with pytest.raises(MdpError, match="short_dialog.*no frames"):
        build_dataset(Corpus("c", [d]), cache_dir=tmp_path)


def test_mismatched_reward_length_is_an_error(monkeypatch):
    import dyad.rewards

    d = _dialog("odd_dialog", "S0", 0)
    monkeypatch.setattr(dyad.rewards, "agent_rewards", lambda dialog, cfg, hop_s=0.025: np.zeros((2, 10), np.float32))
    with pytest.raises(MdpError, match="odd_dialog.*lengths disagree.*'rewards': 10"):
        dialog_arrays(d)


def test_agent_whose_events_are_all_outside_the_action_space_is_reported(tmp_path, caplog):
    import logging

    d = _dialog("nod_dialog", "S0", 0, laughs=False)
    d.speakers[0].events.append(Event("nod", 1.0, 1.4, "test"))  # a nod: not an action of the laugh space
    with caplog.at_level(logging.WARNING, logger="dyad.mdp.wiring"):
        ds = build_dataset(Corpus("nods", [d]), action_space="laugh", cache_dir=tmp_path)
    prov = ds.meta["provenance"]
    assert prov["agents_without_actions"] == ["nod_dialog:S0_F"]  # S0_M laughs (_speaker's default)
    assert prov["agents_without_events"] == []  # it has an event: not the no-events case
    assert int(ds.td[schema.ACTION][ds.td[schema.AGENT] == 0].sum()) == 0
    assert "nod_dialog:S0_F" in caplog.text and "none in the action space" in caplog.text
    # the same agent in a space that has nods is not listed
    ds2 = build_dataset(Corpus("nods", [d]), action_space=("none", "laugh", "nod"), cache_dir=tmp_path)
    assert ds2.meta["provenance"]["agents_without_actions"] == []
    assert int(ds2.td[schema.ACTION][ds2.td[schema.AGENT] == 0].sum()) > 0


def test_features_shorter_than_rewards_is_an_error_naming_the_dialog(tmp_path, monkeypatch):
    import dyad.features

    real = dyad.features.cached_features

    def short(dialog, i, cfg, cache_dir=None):
        f = real(dialog, i, cfg, cache_dir)
        return f[:-3] if dialog.id == "cut_dialog" else f

    monkeypatch.setattr(dyad.features, "cached_features", short)
    T = int(DURATION / 0.025)
    d = _dialog("cut_dialog", "S1", 1)
    with pytest.raises(MdpError, match=rf"cut_dialog.*session 'S1'.*lengths disagree.*'features\[0\]': {T - 3}.*'rewards': {T}"):
        dialog_arrays(d)
    # through the whole build: the same error, and nothing left in the cache
    good = _dialog("fine_dialog", "S0", 0)
    with pytest.raises(MdpError, match="cut_dialog.*lengths disagree"):
        build_dataset(Corpus("c", [good, d]), cache_dir=tmp_path / "ds", feature_cache_dir=tmp_path / "feat")
    assert [p.name for p in (tmp_path / "ds").iterdir() if not p.name.endswith(".lock")] == []
