"""The IEMOCAP reader on the generated miniature release: exact intervals at 10 ms, every quirk."""

import numpy as np
import pytest

from dyad.corpus import CorpusError, ParseError, read_corpus
from dyad.corpus.iemocap import detect_channel_map, parse_wdseg, read_iemocap
from dyad.corpus.skiplog import CorpusWarning, SkipLog
from dyad.corpus.testing import make_mini_iemocap


@pytest.fixture(scope="module")
def mini(tmp_path_factory):
    return make_mini_iemocap(tmp_path_factory.mktemp("iemocap") / "IEMOCAP_full_release")


@pytest.fixture(scope="module")
def corpus(mini):
    return read_corpus("iemocap", root=mini.root)


@pytest.fixture
def fresh(tmp_path):
    return make_mini_iemocap(tmp_path / "IEMOCAP_full_release")


def test_sessions_dialogs_and_speakers(corpus, mini):
    assert [d.id for d in corpus] == list(mini.dialogs)
    assert corpus.sessions == ["Session1", "Session2", "Session5"]
    for d in corpus:
        exp = mini.dialogs[d.id]
        assert d.session == exp.session
        assert d.duration == pytest.approx(exp.duration)
        assert tuple(s.id for s in d.speakers) == exp.speakers  # ("Ses01_F", "Ses01_M")
        assert tuple(s.role for s in d.speakers) == ("F", "M")


def test_turns_exact(corpus, mini):
    for d in corpus:
        for s in d.speakers:
            assert [(t.start, t.end) for t in s.turns] == mini.dialogs[d.id].turns[s.role]
    f = corpus.dialog("Ses01F_impro01").speaker("M")
    xx = [t for t in f.turns if t.utterance_id.endswith("XX0")]
    assert [(t.start, t.end, t.text) for t in xx] == [(3.6, 4.0, "[LAUGHTER]")]


def test_laughs_exact_at_10ms(corpus, mini):
    for d in corpus:
        for s in d.speakers:
            got = [(e.start, e.end, e.source, e.precision) for e in s.events_of("laugh")]
            assert got == mini.dialogs[d.id].laughs[s.role], (d.id, s.role)
    # spelled out once, independent of the generator's arithmetic:
    d = corpus.dialog("Ses01F_impro01")
    assert [(e.start, e.end, e.source) for e in d.speaker("F").events] == [
        (0.8, 1.1, "forced_alignment"),  # frames 30..59 after 0.5 s, two touching rows merged
        (4.1, 5.7, "transcription"),  # [LAUGHTER] tag, alignment missing
    ]
    m = d.speaker("M").events
    assert [(e.start, e.end, e.source, e.precision) for e in m] == [
        (3.6, 4.0, "transcription", 0.4),  # XX line: no alignment exists, coarse
        (6.8, 7.1, "forced_alignment", 0.01),  # not tagged, found in the alignment
    ]
    two = corpus.dialog("Ses02F_impro02").speaker("F").events
    assert [(e.start, e.end) for e in two] == [(1.2, 1.4), (1.45, 1.6)]  # a 5-frame gap is kept


def test_unmatched_lines_are_counted(corpus, mini):
    for did, n in mini.unmatched_lines.items():
        hits = [s for s in corpus.skipped if s.file.endswith(f"transcriptions/{did}.txt")]
        assert len(hits) == n and all("not an utterance line" in s.reason for s in hits)
        assert all(s.line is not None for s in hits)


def test_channel_map_detected_in_both_orders(corpus, mini):
    orders = set()
    for d in corpus:
        exp = mini.dialogs[d.id].channel_map  # role -> channel
        assert d.metadata["channel_map"] == {s.id: exp[s.role] for s in d.speakers}
        dec = d.metadata["channel_decision"]
        assert dec["method"] == "energy" and not dec["ambiguous"] and dec["margin_db"] > 10
        assert [s.audio.channel for s in d.speakers] == [exp["F"], exp["M"]]
        orders.add(dec["order"])
    assert orders == {"FM", "MF"}


def test_loaded_channel_is_the_speakers_own(corpus):
    d = corpus.dialog("Ses01M_script01_1")  # M on channel 0
    f, m = (s.audio.samples for s in d.speakers)
    assert len(f) == len(m) == int(d.duration * 16000)
    seg = slice(int(0.5 * 16000), int(2.0 * 16000))  # M talks in [0.3, 2.1)
    assert np.mean(m[seg] ** 2) > 10 * np.mean(f[seg] ** 2)
    for s in d.speakers:
        s.audio.release()


def test_channel_map_override(mini):
    c = read_iemocap(mini.root, channel_map="FM", channel_overrides={"Ses01M_script01_1": "FM", "Ses05M_script01_1b": "MF"})
    maps = {d.id: (d.metadata["channel_decision"]["order"], d.metadata["channel_decision"]["method"]) for d in c}
    assert maps == {"Ses01F_impro01": ("FM", "config"), "Ses01M_script01_1": ("FM", "config"),
                    "Ses02F_impro02": ("FM", "config"), "Ses05M_script01_1b": ("MF", "config")}
    assert c.dialog("Ses01M_script01_1").speaker("F").audio.channel == 0
    with pytest.raises(CorpusError, match="'auto', 'FM' or 'MF'"):
        read_iemocap(mini.root, channel_map="LR")


def test_ambiguous_channel_map_is_flagged(tmp_path):
    mini = make_mini_iemocap(tmp_path / "r", leak=1.0)  # both microphones equally loud
    with pytest.warns(CorpusWarning, match="ambiguous"):
        c = read_iemocap(mini.root, dialogs=["Ses01F_impro01"])
    dec = c.dialogs[0].metadata["channel_decision"]
    assert dec["ambiguous"] and dec["margin_db"] < 1.0
    assert any("ambiguous" in w.reason for w in c.warnings)


def test_mocap_for_the_marker_wearer(corpus, mini):
    for d in corpus:
        exp = mini.dialogs[d.id]
        heads = {s.id: s.head for s in d.speakers}
        if d.id in mini.no_mocap:
            assert all(h is None for h in heads.values())
            assert any("no motion capture" in s.reason and d.id in s.reason for s in corpus.skipped)
            continue
        (wearer, rows), = exp.head.items()
        assert d.metadata["mocap_wearer"] == wearer == d.speakers["FM".index(d.id[5])].id
        h = heads[wearer]
        assert h.angles.shape == (rows, 3) and h.rate == 120.0
        assert int(np.isnan(h.angles).any(axis=1).sum()) == exp.extra["mocap_nan_rows"]
        assert h.angles[0, 0] == pytest.approx(exp.extra["mocap_first_pitch"])
        assert h.times[0] == pytest.approx(1 / 120, abs=1e-5)
        others = [v for k, v in heads.items() if k != wearer]
        assert others == [None]
    # the release quirk: Ses05M_script01_1b's motion capture is stored as Ses05M_script01_1
    assert corpus.dialog("Ses05M_script01_1b").metadata["mocap_source"].endswith("MOCAP_head/Ses05M_script01_1.txt")
    # header without names: columns by position give the same angles
    pos = corpus.dialog("Ses01M_script01_1").speaker("M").head
    named = corpus.dialog("Ses01F_impro01").speaker("F").head
    np.testing.assert_allclose(pos.angles[:700], named.angles[:700], equal_nan=True)


def test_emotions_metadata(corpus):
    emo = corpus.dialog("Ses01F_impro01").metadata["emotions"]
    assert emo["Ses01F_impro01_F000"] == "neu" and "Ses01F_impro01_MXX0" not in emo


def test_filters(mini):
    c = read_iemocap(mini.root, sessions=["Session1"])
    assert [d.id for d in c] == ["Ses01F_impro01", "Ses01M_script01_1"]
    assert [d.id for d in read_iemocap(mini.root, sessions=[2, "5"])] == ["Ses02F_impro02", "Ses05M_script01_1b"]
    c = read_iemocap(mini.root, dialogs=["Ses05M_script01_1b"])
    assert [d.id for d in c] == ["Ses05M_script01_1b"]
    single = read_iemocap(mini.root / "Session2")  # a Session folder on its own
    assert [d.id for d in single] == ["Ses02F_impro02"]
    with pytest.raises(CorpusError, match="Session9"):
        read_iemocap(mini.root, sessions=["Session9"])
    with pytest.raises(CorpusError, match="not an IEMOCAP release"):
        read_iemocap(mini.root / "Documentation")


def test_extra_annotations_merged(fresh, tmp_path):
    from dyad.corpus.testing import _write_annotation

    ann = tmp_path / "my_annotations"
    ann.mkdir()
    (ann / "smiles.tsv").write_text(
        "dialog\tspeaker\ttype\tstart\tend\n"
        "Ses01F_impro01\tSes01_F\tsmile\t1.0\t1.5\n"
        "Ses01F_impro01\tM\tgaze_at_partner\t2.0\t3.0\n"
        "Ses02F_impro02\t1\tsmile\t4.5\t6.0\n"  # past the 5 s audio end: clipped
    )
    _write_annotation(ann, "Ses05M_script01_1b", "eaf", {"Ses05_M_nod": [(0.5, 0.7)], "Camera": [(0.0, 1.0)]}, 5.0)
    with pytest.warns(CorpusWarning, match="clipped"):
        c = read_iemocap(fresh.root, annotations={"dir": str(ann)})
    d1 = c.dialog("Ses01F_impro01")
    assert [(e.type, e.start, e.end) for e in d1.speaker("F").events_of("smile")] == [("smile", 1.0, 1.5)]
    assert [(e.start, e.end) for e in d1.speaker("M").events_of("gaze_at_partner")] == [(2.0, 3.0)]
    assert [(e.start, e.end) for e in c.dialog("Ses02F_impro02").speaker("M").events_of("smile")] == [(4.5, 5.0)]
    nods = c.dialog("Ses05M_script01_1b").speaker("M").events_of("nod")
    assert [(e.start, e.end, e.source) for e in nods] == [(0.5, 0.7, "elan:Ses05_M_nod")]
    assert any("tier 'Camera' is not mapped" in s.reason for s in c.skipped)


# ----------------------------------------------------------------------------- bad input
def _trans(mini, did):
    return mini.root / f"Session{int(did[3:5])}" / "dialog" / "transcriptions" / f"{did}.txt"


def test_malformed_times_strict_or_counted(fresh):
    p = _trans(fresh, "Ses01F_impro01")
    lines = p.read_text().splitlines()
    lines.append("Ses01F_impro01_F002 [7.5-abc]: broken times")
    lines.append("Ses01F_impro01_M002 [7.9-7.6]: inverted")
    p.write_text("\n".join(lines) + "\n")
    n = len(lines)
    with pytest.raises(ParseError) as err:
        read_iemocap(fresh.root, strict=True)
    assert err.value.line == n - 1 and "Ses01F_impro01.txt:%d: expected utterance times" % (n - 1) in str(err.value)
    c = read_iemocap(fresh.root)
    bad = [s for s in c.skipped if s.file == str(p) and s.line in (n - 1, n)]
    assert len(bad) == 2 and "inverted" in bad[1].reason
    assert len(c.dialog("Ses01F_impro01").speaker("F").turns) == 2  # the broken line is not a turn


def test_malformed_alignment_row(fresh):
    wd = fresh.root / "Session1/sentences/ForcedAlignment/Ses01F_impro01/Ses01F_impro01_F000.wdseg"
    lines = wd.read_text().splitlines()
    lines.insert(3, "\t   xx    47   -1234567 ++LAUGHTER++")
    wd.write_text("\n".join(lines) + "\n")
    with pytest.raises(ParseError, match=r"F000\.wdseg:4: expected integer SFrm, EFrm and SegAScr"):
        read_iemocap(fresh.root, strict=True)
    c = read_iemocap(fresh.root)
    # the good rows are still used
    assert (0.8, 1.1) in [(e.start, e.end) for e in c.dialog("Ses01F_impro01").speaker("F").events]


def test_utterance_past_audio_end_is_clipped(fresh):
    p = _trans(fresh, "Ses02F_impro02")
    p.write_text(p.read_text() + "Ses02F_impro02_M001 [4.6000-5.4000]: too long [LAUGHTER]\n")
    with pytest.warns(CorpusWarning) as rec:
        c = read_iemocap(fresh.root, dialogs=["Ses02F_impro02"])
    assert sum("clipped to the audio end 5.000" in str(w.message) for w in rec) == 2  # the turn and its laugh
    m = c.dialogs[0].speaker("M")
    assert m.turns[-1].end == 5.0 and m.events[-1].end == 5.0
    assert all(w.file == str(p) for w in c.warnings)
    n = len(p.read_text().splitlines())
    assert [w.line for w in c.warnings] == [n, n]  # the turn and the coarse laugh name the line


def test_truncated_dialog_wav(fresh):
    wav = fresh.root / "Session2/dialog/wav/Ses02F_impro02.wav"
    data = wav.read_bytes()
    wav.write_bytes(data[:1000])
    from dyad.corpus import AudioError

    with pytest.raises(AudioError, match=r"Ses02F_impro02\.wav: truncated"):
        read_iemocap(fresh.root, strict=True)
    with pytest.warns(CorpusWarning, match="Ses02F_impro02 skipped"):
        c = read_iemocap(fresh.root)
    assert "Ses02F_impro02" not in [d.id for d in c]
    assert any(s.file == str(wav) and "truncated" in s.reason for s in c.skipped)


def test_parse_wdseg_variants(tmp_path):
    p = tmp_path / "u.wdseg"
    p.write_text("\t SFrm  EFrm    SegAScr Word\n\t 0 9 -1 <s>\n\t 10 19 -1 ++laughter++(2)\n\t 20 24 -1 <sil>\n"
                 "\t 25 30 -1 ++LAUGHTER++\n Total score: -5\n")
    log = SkipLog()
    assert parse_wdseg(p, "++LAUGHTER++", log, frame_s=0.01, offset=1.0, merge_gap_s=0.0) == [(1.1, 1.2), (1.25, 1.31)]
    # a merge gap of 50 ms joins rows 5 frames apart
    assert parse_wdseg(p, "++LAUGHTER++", log, frame_s=0.01, offset=1.0, merge_gap_s=0.05) == [(1.1, 1.31)]
    assert log.skipped == []


def test_detect_channel_map_without_solo_speech(fresh):
    from dyad.corpus.audio import wav_info

    info = wav_info(fresh.root / "Session1/dialog/wav/Ses01F_impro01.wav")
    dec = detect_channel_map(info, [(0.5, 2.0)], [(0.5, 2.0)], probe_s=60, ambiguous_db=1.0)
    assert dec.ambiguous and dec.margin_db is None and dec.probed_s == (0.0, 0.0)
    dec = detect_channel_map(info, [(0.5, 2.0)], [], probe_s=0.5, ambiguous_db=1.0)
    assert dec.order == "FM" and dec.probed_s[0] == pytest.approx(0.5) and dec.ambiguous  # one-sided evidence
    assert dec.evidence == "F" and dec.as_dict()["evidence"] == "F"


def test_strict_still_skips_non_utterance_lines(mini):
    c = read_iemocap(mini.root, strict=True)  # the release has such lines: never an error
    assert sum("not an utterance line" in s.reason for s in c.skipped) == sum(mini.unmatched_lines.values())
    assert len(c) == 4


def test_alignment_of_an_xx_line_is_used_when_present(fresh):
    fa = fresh.root / "Session1/sentences/ForcedAlignment/Ses01F_impro01/Ses01F_impro01_MXX0.wdseg"
    fa.write_text("\t SFrm  EFrm    SegAScr Word\n\t 10 29 -1 ++LAUGHTER++\n Total score: -1\n")
    c = read_iemocap(fresh.root, dialogs=["Ses01F_impro01"])
    m = c.dialogs[0].speaker("M").events
    assert (3.7, 3.9, "forced_alignment") in [(e.start, e.end, e.source) for e in m]


@pytest.mark.parametrize("order", ["FM", "MF"])
def test_channel_map_is_gain_invariant(tmp_path, order):
    """A microphone 20 dB hotter than the other must not decide the map (the contrast cancels gains)."""
    from dyad.corpus.audio import wav_info, write_wav
    from dyad.corpus.testing import speech_like

    f_turns, m_turns = [(0.5, 2.0), (4.0, 5.0)], [(2.2, 3.8), (5.2, 6.5)]
    own = [f_turns, m_turns] if order == "FM" else [m_turns, f_turns]
    sig = speech_like(7.0, own, leak=0.3, seed=3)
    sig[:, 0] *= 4.0  # channel 0 much hotter
    sig[:, 1] *= 0.4
    p = write_wav(tmp_path / "d.wav", sig / np.abs(sig).max())
    dec = detect_channel_map(wav_info(p), f_turns, m_turns, probe_s=60, ambiguous_db=1.0)
    assert dec.order == order and not dec.ambiguous
    assert dec.margin_db == pytest.approx(-20 * np.log10(0.3), abs=1.0)  # own voice vs 0.3 leak


# ------------------------------------------------------------------ review fixes (A2)
def test_truncated_dialog_wav_warns_and_is_counted_in_the_log(fresh, caplog):
    wav = fresh.root / "Session2/dialog/wav/Ses02F_impro02.wav"
    wav.write_bytes(wav.read_bytes()[:1000])
    with caplog.at_level("INFO", logger="dyad.corpus"):
        with pytest.warns(CorpusWarning, match=r"dialog Ses02F_impro02 skipped: .*Ses02F_impro02\.wav: truncated"):
            c = read_iemocap(fresh.root)
    assert c.provenance["skips"]["dropped_dialogs"].keys() == {"Ses02F_impro02"}
    summary = [r for r in caplog.records if "read 3 dialogs; skipped" in r.getMessage()]
    assert len(summary) == 1 and summary[0].levelname == "WARNING"
    msg = summary[0].getMessage()
    assert f"skipped {len(c.skipped)} items (1 malformed; dialogs dropped: Ses02F_impro02)" in msg
    assert "truncated WAV" in msg and "dyad inspect" in msg


def test_corrupt_dialog_wav_header_intact(fresh):
    from dyad.corpus import AudioError

    wav = fresh.root / "Session2/dialog/wav/Ses02F_impro02.wav"
    data = bytearray(wav.read_bytes())
    data[20:22] = b"\x55\x00"  # format tag 0x55 (MP3) inside an intact RIFF header and data size
    wav.write_bytes(bytes(data))
    with pytest.raises(AudioError, match=r"Ses02F_impro02\.wav: unreadable or corrupt audio file"):
        read_iemocap(fresh.root, strict=True)
    with pytest.warns(CorpusWarning, match="Ses02F_impro02 skipped"):
        c = read_iemocap(fresh.root)
    assert "Ses02F_impro02" not in [d.id for d in c]


def test_non_16k_dialog_wav_is_resampled_and_recorded(tmp_path):
    import soundfile as sf

    from dyad.corpus.audio import write_wav
    from dyad.corpus.testing import speech_like

    mini = make_mini_iemocap(tmp_path / "IEMOCAP_full_release")
    wav = mini.root / "Session2/dialog/wav/Ses02F_impro02.wav"
    exp = mini.dialogs["Ses02F_impro02"]
    sig = speech_like(exp.duration, [exp.turns["F"], exp.turns["M"]], rate=44100, leak=0.15)
    write_wav(wav, sig, 44100)
    assert sf.info(str(wav)).samplerate == 44100
    d = read_iemocap(mini.root, dialogs=["Ses02F_impro02"]).dialogs[0]
    assert d.metadata["original_rate"] == [44100, 44100]
    assert d.duration == pytest.approx(exp.duration)
    assert d.metadata["channel_map"] == {"Ses02_F": 0, "Ses02_M": 1}  # decided on the 44.1 kHz file
    f = d.speaker("F").audio
    assert f.original_rate == 44100
    x = f.samples
    assert x.dtype == np.float32 and len(x) == round(exp.duration * 16000)


def test_negative_time_is_rejected(fresh):
    p = _trans(fresh, "Ses01F_impro01")
    lines = p.read_text().splitlines() + ["Ses01F_impro01_F002 [-0.5000-1.0000]: before the start"]
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ParseError, match=r"Ses01F_impro01\.txt:%d: expected non-negative utterance times" % len(lines)):
        read_iemocap(fresh.root, strict=True)
    c = read_iemocap(fresh.root)
    assert [s.line for s in c.skipped if s.file == str(p) and "non-negative" in s.reason] == [len(lines)]


def test_own_utterance_id_without_times_is_malformed(fresh):
    p = _trans(fresh, "Ses01F_impro01")
    lines = p.read_text().splitlines() + ["Ses01F_impro01_F002: the times went missing"]
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ParseError, match=r"Ses01F_impro01\.txt:%d: expected utterance times '\[start-end\]' after the utterance id" % len(lines)):
        read_iemocap(fresh.root, strict=True)
    # a line of another dialog's utterance, or a note, is still skipped by design in strict mode
    p.write_text("\n".join(lines[:-1] + ["Ses02F_impro02_F000 [1.0-2.0]: wrong file"]) + "\n")
    read_iemocap(fresh.root, strict=True)


def test_annotations_of_unselected_dialogs_are_counted_not_errors(fresh, tmp_path):
    from dyad.corpus.testing import _write_annotation

    ann = tmp_path / "ann"
    ann.mkdir()
    (ann / "smiles.tsv").write_text(
        "dialog\tspeaker\ttype\tstart\tend\n"
        "Ses01F_impro01\tF\tsmile\t1.0\t1.5\n"
        "Ses02F_impro02\tF\tsmile\t1.0\t1.5\n"   # exists, not selected
        "Ses09F_impro01\tF\tsmile\t1.0\t1.5\n"   # no such dialog: malformed
    )
    _write_annotation(ann, "Ses05M_script01_1b", "eaf", {"M_nod": [(0.5, 0.7)]}, 5.0)       # not selected
    _write_annotation(ann, "Ses05M_script01_1b", "textgrid", {"M_nod": [(0.5, 0.7)]}, 5.0)  # not selected
    with pytest.raises(ParseError, match=r"smiles\.tsv:4: expected a dialog listed in the corpus, got 'Ses09F_impro01'"):
        read_iemocap(fresh.root, sessions=["Session1"], strict=True, annotations={"dir": str(ann)})
    (ann / "smiles.tsv").write_text("\n".join((ann / "smiles.tsv").read_text().splitlines()[:3]) + "\n")
    c = read_iemocap(fresh.root, sessions=["Session1"], strict=True, annotations={"dir": str(ann)})
    assert [(e.start, e.end) for e in c.dialog("Ses01F_impro01").speaker("F").events_of("smile")] == [(1.0, 1.5)]
    not_selected = [s for s in c.skipped if "is not selected" in s.reason]
    assert sorted((s.file.rsplit("/", 1)[-1], s.line) for s in not_selected) == [
        ("Ses05M_script01_1b.TextGrid", None), ("Ses05M_script01_1b.eaf", None), ("smiles.tsv", 3)]
    assert c.provenance["skips"]["malformed"] == 0
    # an annotation file for no dialog of the release is malformed, like a table row
    _write_annotation(ann, "Ses04F_impro09", "eaf", {"F_smile": [(0.5, 0.7)]}, 5.0)
    with pytest.raises(CorpusError, match=r"Ses04F_impro09\.eaf: expected an annotation file named after a dialog"):
        read_iemocap(fresh.root, sessions=["Session1"], strict=True, annotations={"dir": str(ann)})
