"""Rewards, labels and the nod detector on the simulator's corpus (dyad.simulate, upstream)."""

from __future__ import annotations

import numpy as np
import pytest

from dyad.actions import get_action_space
from dyad.rewards import agent_rewards, connection_events, detect_head_gestures
from dyad.timebase import n_frames

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    from dyad.corpus.registry import read_corpus
    from dyad.simulate import SimConfig, simulate_corpus

    # 6 min per dialog: on the recalibrated simulator (3b371db: engagement baselines 0.20-0.34,
    # rate exponent 4) a speaker nods 0.3-1.3 times a minute, so 3 min left one speaker without
    # any nod (auto labels then fall back to the detector) and 6 gestures in all; 6 min gives
    # every speaker 2-8 annotated nods and 38 nods and shakes in all.
    root = simulate_corpus(SimConfig(sessions=3, dialogs_per_session=1, minutes=6.0, seed=11),
                           tmp_path_factory.mktemp("sim") / "c", progress=False)
    return read_corpus("simulated", root=root)


def test_rewards_and_labels_on_simulated_dialogs(corpus):
    for d in corpus:
        T = n_frames(d.duration)
        r = agent_rewards(d)
        assert r.shape == (2, T) and r.dtype == np.float32 and np.all(np.isfinite(r)) and r.min() >= 0
        ces = connection_events(d)
        assert {c.type for c in ces} >= {"adjacency_pair", "backchannel"}
        assert all(0.0 <= c.time <= d.duration for c in ces)
        multi = get_action_space("multi")
        for i in (0, 1):
            lab = multi.labels(d, i)
            assert lab.shape == (T,) and lab.min() >= 0 and lab.max() < multi.n
            # the simulator annotates nods, so auto mode uses them, not the detector
            assert multi.label_sources(d, i)["nod"] in ("annotations", "none")


def test_detector_finds_the_simulators_gestures(corpus):
    found = total = unmatched = 0
    minutes = 0.0
    for d in corpus:
        for sp in d.speakers:
            if sp.head is None:
                continue
            events = detect_head_gestures(sp.head)
            used: set[int] = set()
            for a in sp.events_of("nod", "shake"):
                hit = [i for i, e in enumerate(events) if i not in used and e.type == a.type
                       and e.start < a.end + 0.15 and e.end > a.start - 0.15]
                if hit:
                    used.add(hit[0])
                total += 1
            found += len(used)
            unmatched += len(events) - len(used)
            minutes += d.duration / 60.0
    assert total >= 10
    assert found / total >= 0.85, f"{found}/{total}"
    assert unmatched / minutes <= 1.0
