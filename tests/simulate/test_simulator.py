"""The simulated dyad: determinism, restore + replay, interactive rollouts, corpus round trips."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from dyad.corpus import read_corpus
from dyad.simulate import InteractivePartner, SimConfig, simulate_corpus
from dyad.simulate.config import sim_config_from
from dyad.simulate.model import DyadModel, frame_time
from dyad.simulate.recording import EVENT_TYPES, Recording, record_dialog
from dyad.simulate.rng import FrameStream, Stream
from dyad.simulate.synthesis import Synthesizer

#: 1 min dialogs: at the calibrated (low) engagement a 30 s dialog can leave a speaker without any event
SMALL = dict(sessions=1, dialogs_per_session=2, minutes=1.0, seed=11)


@pytest.fixture(scope="module")
def generic_corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "generic"
    return simulate_corpus(SimConfig(**SMALL), out, layout="generic", progress=False)


@pytest.fixture(scope="module")
def iemocap_corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "iemocap"
    return simulate_corpus(SimConfig(**SMALL), out, layout="iemocap", progress=False)


def _tree_digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


def _int16(x: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(x, dtype=np.float64) * 32768.0).astype(np.int16)


# ---------------------------------------------------------------- randomness and synthesis
def test_frame_stream_is_counter_based() -> None:
    s = FrameStream(5, 2, 1, Stream.CONTROL, width=8)
    block = s.block(100, 20)
    assert np.array_equal(s.frame(107), block[7])
    assert np.array_equal(FrameStream(5, 2, 1, Stream.CONTROL, width=8).raw_block(110, 3), s.raw_block(100, 20)[10:13])
    other = FrameStream(5, 2, 0, Stream.CONTROL, width=8).block(100, 20)
    assert not np.array_equal(block, other)
    with pytest.raises(ValueError, match="multiple of 4"):
        FrameStream(0, 0, 0, Stream.AUDIO, width=6)


def test_synthesis_is_chunk_invariant() -> None:
    cfg = SimConfig(minutes=0.2)
    m = DyadModel(cfg, 3, 1, 0)
    ctrl = np.stack([m.step((-1, -1)).controls for _ in range(300)])
    syn = Synthesizer(cfg, m.traits, 3, 1)
    whole, head_w, carry_w = syn.render(0, ctrl, syn.initial_carry())
    carry = syn.initial_carry()
    parts, heads = [], []
    for a, b in ((0, 1), (1, 37), (37, 38), (38, 200), (200, 300)):
        au, he, carry = syn.render(a, ctrl[a:b], carry)
        parts.append(au)
        heads.append(he)
    assert np.array_equal(np.concatenate(parts, axis=1), whole)
    assert np.array_equal(np.concatenate(heads, axis=1), head_w)
    assert np.array_equal(carry, carry_w)
    assert whole.dtype == np.float32 and np.all(np.abs(whole) <= 1.0)
    # samples sit on the int16 grid, so the wav stores them exactly
    assert np.array_equal((_int16(whole) / 32768.0).astype(np.float32), whole)
    # voices are audible, and both channels differ (own voice + crosstalk)
    rms = np.sqrt(np.mean(whole.astype(np.float64) ** 2, axis=1))
    assert np.all(rms > 1e-3) and not np.array_equal(whole[0], whole[1])


# ---------------------------------------------------------------------------- determinism
@pytest.mark.parametrize("layout", ["generic", "iemocap"])
def test_same_seed_gives_byte_identical_corpus(tmp_path: Path, layout: str) -> None:
    cfg = SimConfig(sessions=1, dialogs_per_session=1, minutes=0.25, seed=4)
    a = _tree_digest(simulate_corpus(cfg, tmp_path / "a", layout=layout, progress=False))
    b = _tree_digest(simulate_corpus(cfg, tmp_path / "b", layout=layout, progress=False))
    assert a == b and len(a) > 5
    c = _tree_digest(simulate_corpus(SimConfig(sessions=1, dialogs_per_session=1, minutes=0.25, seed=5),
                                     tmp_path / "c", layout=layout, progress=False))
    wav = next(k for k in a if k.endswith(".wav"))
    assert c[wav] != a[wav]


def test_writer_is_atomic_and_refuses_to_overwrite(tmp_path: Path) -> None:
    cfg = SimConfig(sessions=1, dialogs_per_session=1, minutes=0.1)
    out = simulate_corpus(cfg, tmp_path / "c", progress=False)
    with pytest.raises(FileExistsError):
        simulate_corpus(cfg, out, progress=False)
    simulate_corpus(cfg, out, progress=False, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c"]  # no temp folders left behind
    with pytest.raises(ValueError, match="layout"):
        simulate_corpus(cfg, tmp_path / "d", layout="elan", progress=False)
    with pytest.raises(ValueError, match="at most 5 sessions"):
        simulate_corpus(SimConfig(sessions=6, dialogs_per_session=1, minutes=0.1), tmp_path / "e", layout="iemocap", progress=False)
    both = sim_config_from({"sessions": 1, "dialogs_per_session": 1, "minutes": 0.1, "head": {"wearer": "both"}})
    with pytest.raises(ValueError, match="wearer=both is not possible with layout=iemocap"):
        simulate_corpus(both, tmp_path / "f", layout="iemocap", progress=False)
    assert not (tmp_path / "f").exists()


# ------------------------------------------------------------------ restore and replay
def test_restore_then_replay_reproduces_recorded_frames(generic_corpus: Path) -> None:
    corpus = read_corpus("simulated", root=generic_corpus)
    dialog = corpus.dialogs[1]
    partner = InteractivePartner.from_dialog(dialog)
    labels = partner.recorded_actions()
    wav, rate = sf.read(str(generic_corpus / "audio" / f"{dialog.id}.wav"), dtype="int16", always_2d=True)
    assert rate == 16000 and wav.shape[1] == 2
    T = partner.n_frames
    events_by_end: dict[int, list[tuple[int, str, float]]] = {}
    events_by_start: dict[int, list[tuple[int, str]]] = {}
    for s, c, a, b in partner.recording.events.tolist():
        events_by_end.setdefault(b, []).append((s, EVENT_TYPES[c], frame_time(a, 0.025)))  # the step API's decimal frame times
        events_by_start.setdefault(a, []).append((s, EVENT_TYPES[c]))
    turn_starts = {(s, a) for s, a, b, _, _ in partner.recording.turns.tolist()}
    turn_ends = {(s, b) for s, a, b, _, _ in partner.recording.turns.tolist() if b < T}
    n_started = 0
    for f in (0, 1, 39, 40, 517, T - 30):
        partner.restore(f)
        assert partner.frame == f
        for t in range(f, min(T, f + 30)):
            step = partner.step(labels[:, t])
            assert step.frame == t
            assert np.array_equal(_int16(step.audio).T, wav[t * 400 : (t + 1) * 400]), f"audio differs at frame {t}"
            got = sorted((i, e.type, e.start) for i, e in step.ended)
            want = sorted(x for x in events_by_end.get(t, []))
            assert got == want, f"ended events differ at frame {t}"
            assert sorted((i, e.type) for i, e in step.started) == sorted(events_by_start.get(t, [])), f"started events at {t}"
            assert {(i, t) for i, _ in step.turn_started} == {x for x in turn_starts if x[1] == t}, f"turn starts at {t}"
            assert {(i, t) for i, _ in step.turn_ended} == {x for x in turn_ends if x[1] == t}, f"turn ends at {t}"
            n_started += len(step.started) + len(step.turn_started) + len(step.turn_ended)
            np.testing.assert_array_equal(step.engagement.astype(np.float32), partner.recording.engagement[t])
    assert n_started > 0  # the checks above saw starts and turns


def test_interactive_rollout_with_recorded_actions_reproduces_dialog(generic_corpus: Path) -> None:
    corpus = read_corpus("simulated", root=generic_corpus)
    dialog = corpus.dialogs[0]
    partner = InteractivePartner.from_dialog(dialog)
    labels = partner.recorded_actions()
    assert labels.shape == (2, partner.n_frames) and labels.max() == 1  # the corpus has laughs
    # the platform's action space labels the read-back dialog identically
    from dyad.actions import ActionSpaceConfig, get_action_space

    np.testing.assert_array_equal(partner.recorded_actions(get_action_space(ActionSpaceConfig())), labels)
    partner.restore(0)
    audio = [partner.step(labels[:, t]).audio for t in range(partner.n_frames)]
    rolled = partner.dialog_so_far(include_open=True)
    wav, _ = sf.read(str(generic_corpus / "audio" / f"{dialog.id}.wav"), dtype="int16", always_2d=True)
    assert np.array_equal(_int16(np.concatenate(audio, axis=1)).T, wav)
    for i in (0, 1):
        # exact: the step API's times are the decimal frame times the corpus files store
        want = sorted((e.type, e.start, e.end) for e in dialog.speakers[i].events)
        got = sorted((e.type, e.start, e.end) for e in rolled.speakers[i].events)
        assert got == want
        assert [(t.start, t.end) for t in rolled.speakers[i].turns] == [(t.start, t.end) for t in dialog.speakers[i].turns]


def test_actions_change_the_future_with_common_random_numbers() -> None:
    cfg = SimConfig(minutes=2.0)
    p = InteractivePartner(cfg, seed=0, dialog_index=3, audio=False)
    cues = p.recording.laughable_cues(1)
    cue = int(next(c for c in cues if c > 200))
    labels = p.recorded_actions()
    # a timed laugh by speaker 0 at speaker 1's cue raises speaker 1's engagement
    p.restore(cue)
    base = [p.step([0, -1]).engagement[1] for _ in range(10)][-1]
    p.restore(cue)
    timed = [p.step([1, -1]).engagement[1] for _ in range(10)][-1]
    assert timed > base + 0.1
    # a mistimed laugh (far from any cue of the partner, while the partner speaks and does not
    # laugh: joining its speech-laugh would be laughing along; the agent not laughing already, or
    # the action would only prolong that laugh) lowers it
    turns = p.recording.turns
    speaking = lambda i, t: bool(np.any((turns[:, 0] == i) & (turns[:, 1] <= t) & (t < turns[:, 2])))  # noqa: E731
    quiet = int(next(t for t in range(400, p.n_frames - 100)
                     if np.all(np.abs(cues - t) > 160) and labels[0, t - 2 : t + 1].max() == 0 and labels[1, t - 40 : t + 10].max() == 0
                     and p.recording.engagement[t, 1] > 0.3
                     and speaking(1, t) and not speaking(0, t)))
    p.restore(quiet)
    base = [p.step([0, -1]).engagement[1] for _ in range(5)][-1]
    p.restore(quiet)
    bad = [p.step([1, -1]).engagement[1] for _ in range(5)][-1]
    assert bad < base - 0.02
    # exact common-random-numbers checks: tests/simulate/test_response.py


def test_step_api_contract() -> None:
    p = InteractivePartner(SimConfig(minutes=0.5), seed=1, dialog_index=2, action_names=("none", "laugh", "nod", "smile"))
    s = p.step([2, -1])
    assert s.audio.shape == (2, 400) and s.audio.dtype == np.float32
    assert s.head.shape == (2, 3, 3) and s.engagement.shape == (2,)
    assert (0, "nod") in [(i, e.type) for i, e in s.started]
    assert s.actions[0] == 2
    s = p.step([0, -1])
    assert [(i, e.type, e.start, e.end) for i, e in s.ended if i == 0] == [(0, "nod", 0.0, 0.025)]
    assert p.history_events()[0][0].type == "nod"
    # event times are decimal frame times (101 * 0.025 would be 2.5250000000000004)
    p.restore(101)
    s = p.step([3, -1])
    assert [e.start for i, e in s.started if i == 0] == [2.525]
    with pytest.raises(ValueError, match="out of range"):
        p.step([7, -1])
    with pytest.raises(ValueError, match="outside the recording"):
        p.restore(10**6)
    with pytest.raises(ValueError, match="not simulated backchannels"):
        InteractivePartner(SimConfig(minutes=0.5), action_names=("none", "wink"))


# --------------------------------------------------------------------------- round trips
def test_generic_round_trip_reads_back_the_same_events(generic_corpus: Path) -> None:
    corpus = read_corpus("simulated", root=generic_corpus)
    assert corpus.name == "simulated" and not corpus.skipped
    assert [d.id for d in corpus.dialogs] == ["Ses01F_impro01", "Ses01M_impro01"]
    for d in corpus.dialogs:
        rec = Recording.load(d.metadata["sim_state"])
        assert d.duration == pytest.approx(rec.n_frames * 0.025)
        assert [s.id for s in d.speakers] == ["Ses01_F", "Ses01_M"] and d.session == "Session1"
        for i in (0, 1):
            want = sorted((e.type, round(e.start, 6), round(e.end, 6)) for e in rec.event_objects(i))
            got = sorted((e.type, round(e.start, 6), round(e.end, 6)) for e in d.speakers[i].events)
            assert got == want and len(want) > 0
            assert len(d.speakers[i].turns) == len(rec.turn_objects(i)) > 0
        wearer = d.metadata["mocap_wearer"]
        heads = {s.id: s.head for s in d.speakers}
        assert [k for k, h in heads.items() if h is not None] == wearer
        h = heads[wearer[0]]
        assert h.angles.shape == (rec.n_frames * 3, 3) and h.rate == pytest.approx(120.0, rel=1e-3)


def test_iemocap_round_trip_reads_back_the_same_laughs(generic_corpus: Path, iemocap_corpus: Path) -> None:
    ie = read_corpus("simulated", root=iemocap_corpus)
    assert ie.provenance["layout"] == "iemocap"
    ge = read_corpus("iemocap", root=iemocap_corpus)  # the IEMOCAP reader on its own
    assert [d.id for d in ge.dialogs] == [d.id for d in ie.dialogs]
    n_laughs = 0
    for d in ie.dialogs:
        rec = Recording.load(d.metadata["sim_state"])
        assert d.metadata["channel_map"] == {"Ses01_F": 0, "Ses01_M": 1}
        for i in (0, 1):
            want = [(e.start, e.end) for e in rec.event_objects(i) if e.type == "laugh"]
            got = [(e.start, e.end) for e in d.speakers[i].events if e.type == "laugh"]
            assert len(got) == len(want)
            assert np.allclose(np.array(got).reshape(-1, 2), np.array(want).reshape(-1, 2), atol=0.0101)
            assert all(e.source == "forced_alignment" for e in d.speakers[i].events)
            n_laughs += len(want)
            # every simulated turn lies inside one utterance of its speaker
            utts = [(t.start, t.end) for t in d.speakers[i].turns]
            for t in rec.turn_objects(i):
                assert any(a - 1e-6 <= t.start and t.end <= b + 1e-6 for a, b in utts)
        wearer = d.id[5]
        sp = d.speaker(wearer)
        assert sp.head is not None and sp.head.angles.shape[0] == rec.n_frames * 3
    assert n_laughs > 0


def test_simulated_reader_generates_once_and_caches(tmp_path: Path) -> None:
    opts = dict(cache_dir=str(tmp_path), sessions=1, dialogs_per_session=1, minutes=0.1, seed=2, progress=False)
    c1 = read_corpus("simulated", **opts)
    root = Path(c1.dialogs[0].metadata["sim_state"]).parent.parent
    stamp = (root / "corpus.json").stat().st_mtime_ns
    c2 = read_corpus("simulated", **opts)
    assert (root / "corpus.json").stat().st_mtime_ns == stamp
    assert [d.id for d in c2.dialogs] == [d.id for d in c1.dialogs] == ["Ses01F_impro01"]
    with pytest.raises(Exception, match="not generated"):
        read_corpus("simulated", cache_dir=str(tmp_path), minutes=0.2, generate=False)
    with pytest.raises(Exception, match="not a simulated corpus"):
        read_corpus("simulated", root=str(tmp_path / "nothing"))
    with pytest.raises(TypeError, match="reader_options"):
        read_corpus("simulated", root=str(root), strict=True)
    assert len(read_corpus("simulated", root=str(root), reader_options={"strict": True})) == 1


def test_fresh_partner_records_lazily_and_matches_writer() -> None:
    cfg = SimConfig(minutes=0.2)
    rec, audio, _ = record_dialog(cfg, 9, 4, 2)
    p = InteractivePartner(cfg, seed=9, dialog_index=4, session_index=2)
    p.restore(100)
    out = np.concatenate([p.step([-1, -1]).audio for _ in range(20)], axis=1)
    assert np.array_equal(out, audio[:, 100 * 400 : 120 * 400])
    assert np.array_equal(p.recording.events, rec.events)


def test_laughable_turns_end_with_an_audible_cue() -> None:
    """The last 0.25 s of a laughable turn is louder and higher than the turn's body (the cue the
    speech features must carry); plain turns fall (declination)."""
    librosa = pytest.importorskip("librosa")
    # the acoustics, not the rate, are tested: enough plain turns in 3 min need fewer laughable ones
    # (and turns as long as before the 2026-12-13 recalibration, so each has a body to compare with)
    cfg = SimConfig(minutes=3.0, turns={"p_laughable": 0.5, "p_question": 0.2, "median_s": 3.0})
    rec, audio, _ = record_dialog(cfg, 0, 0, 0)
    hop = 400
    by_kind: dict[str, list[tuple[float, float]]] = {"laughable": [], "plain": []}
    for i in (0, 1):
        x = audio[i].astype(np.float64)
        f0 = librosa.yin(x, fmin=70, fmax=600, sr=16000, frame_length=1024, hop_length=hop, center=False)
        level = 10 * np.log10(np.convolve(x**2, np.ones(hop) / hop, mode="valid")[::hop] + 1e-12)
        laughs = rec.events[(rec.events[:, 0] == i) & (rec.events[:, 1] == EVENT_TYPES.index("laugh"))]
        for _, a, b, laughable, question in rec.turns[rec.turns[:, 0] == i].tolist():
            if b - a < 40 or b >= rec.n_frames or question:
                continue
            if np.any((laughs[:, 2] < b) & (laughs[:, 3] > a)):
                continue  # a (speech-)laugh replaces the voice: no prosody to measure
            end, body = slice(b - 10, b), slice(a + 5, b - 25)
            ok_end, ok_body = (f0[end] > 70) & (f0[end] < 590), (f0[body] > 70) & (f0[body] < 590)
            if ok_end.sum() < 3 or ok_body.sum() < 3:
                continue
            d_level = np.percentile(level[end], 90) - np.percentile(level[body], 90)
            ratio = np.median(f0[end][ok_end]) / np.median(f0[body][ok_body])
            by_kind["laughable" if laughable else "plain"].append((d_level, ratio))
    lf, pl = np.array(by_kind["laughable"]), np.array(by_kind["plain"])
    assert len(lf) >= 10 and len(pl) >= 5
    assert np.median(lf[:, 0]) > np.median(pl[:, 0]) + 5.0  # dB
    assert np.median(lf[:, 1]) > 1.15 * np.median(pl[:, 1])  # pitch rise


def test_laughs_are_breathy_bursts_at_4_to_5_hz_and_raised_pitch() -> None:
    librosa = pytest.importorskip("librosa")
    cfg = SimConfig(minutes=1.0, audio={"crosstalk": 0.0})
    p = InteractivePartner(cfg, seed=0, dialog_index=1, action_names=("none", "laugh"))
    p.restore(0)
    # speaker 0 laughs for 3 s while both are otherwise silent at the dialog start (first turn at 0.5 s
    # belongs to one of them: use the channel of the laugher and compare with its later speech)
    laugh = np.concatenate([p.step([1, 0]).audio[0] for _ in range(120)])
    speech = np.concatenate([p.step([0, 0]).audio[0] for _ in range(1200)])
    env = np.sqrt(np.convolve(laugh.astype(np.float64) ** 2, np.ones(160) / 160, mode="same"))[::160]  # 100 Hz
    spec = np.abs(np.fft.rfft(env[20:] - env[20:].mean()))
    freqs = np.fft.rfftfreq(len(env[20:]), 0.01)
    assert 4.0 <= freqs[np.argmax(spec[1:]) + 1] <= 5.0
    f0_l = librosa.yin(laugh.astype(np.float64), fmin=70, fmax=600, sr=16000, frame_length=1024, hop_length=400, center=False)
    f0_s = librosa.yin(speech.astype(np.float64), fmin=70, fmax=600, sr=16000, frame_length=1024, hop_length=400, center=False)
    voiced_s = f0_s[(f0_s > 80) & (f0_s < 590)]
    assert np.median(f0_l[(f0_l > 80) & (f0_l < 590)]) > 1.3 * np.median(voiced_s)


def test_iemocap_round_trip_carries_head_gestures_and_gaze_as_motion(generic_corpus: Path, iemocap_corpus: Path) -> None:
    """The IEMOCAP layout has no nod/shake/gaze annotations (only laughs); they travel as the
    wearer's head motion, which reads back equal to the generic layout's (4-decimal text)."""
    ge = {d.id: d for d in read_corpus("simulated", root=generic_corpus).dialogs}
    n_gestures = 0
    for d in read_corpus("iemocap", root=iemocap_corpus).dialogs:
        rec = Recording.load(ge[d.id].metadata["sim_state"])
        wearer = d.speaker(d.id[5])
        i = [s.id for s in d.speakers].index(wearer.id)
        g = ge[d.id].speakers[i].head
        assert g is not None and wearer.head is not None
        np.testing.assert_allclose(wearer.head.angles, g.angles, atol=2e-4)
        kinds = [EVENT_TYPES.index(k) for k in ("nod", "shake", "gaze_at_partner")]
        n_gestures += int(np.sum((rec.events[:, 0] == i) & np.isin(rec.events[:, 1], kinds)))
    assert n_gestures > 0  # the compared motion contains simulated gestures or gaze turns
