"""The generic reader: exact round trip of the layout, and every kind of bad input."""

import shutil

import numpy as np
import pytest

from dyad.corpus import AudioError, CorpusError, ParseError, read_corpus
from dyad.corpus.config import GenericConfig, read_corpus_from_config
from dyad.corpus.generic import read_generic
from dyad.corpus.skiplog import CorpusWarning
from dyad.corpus.testing import make_generic_corpus


def _check(corpus, spec):
    assert [d.id for d in corpus] == list(spec.dialogs)
    for d in corpus:
        exp = spec.dialogs[d.id]
        assert d.session == exp.session and d.duration == pytest.approx(exp.duration)
        assert tuple(s.id for s in d.speakers) == exp.speakers
        assert tuple(s.role for s in d.speakers) == exp.roles
        for s in d.speakers:
            assert [(t.start, t.end) for t in s.turns] == exp.turns[s.id]
            got = sorted((e.type, e.start, e.end) for e in s.events)
            assert got == sorted(exp.events[s.id])


@pytest.mark.parametrize("fmt", ["tsv", "csv"])
def test_round_trip_mono(tmp_path, fmt):
    spec = make_generic_corpus(tmp_path / "c", fmt=fmt, n_dialogs=3)
    corpus = read_corpus("generic", root=spec.root)
    _check(corpus, spec)
    assert corpus.skipped == [] and corpus.warnings == []
    assert corpus.name == "mini-generic" and corpus.sessions == ["S1", "S2"]
    d = corpus.dialogs[0]
    assert d.metadata["topic"] == "test"  # corpus.json metadata merged
    a, b = d.speakers
    assert not a.audio.loaded and a.audio.duration == pytest.approx(4.0)  # lazy
    assert a.turns[0].text == "turn 0 of dyad00_A" and a.turns[0].utterance_id == "dyad00_A_000"
    laugh = a.events_of("laugh")[0]
    assert (laugh.source, laugh.precision) == ("annotator", 0.01)
    # head motion: 400 rows at 100 Hz, one dropout row of NaN
    assert a.head is not None and b.head is None
    assert a.head.angles.shape == (spec.dialogs["dyad00"].head["dyad00_A"], 3)
    assert np.isnan(a.head.angles[5]).all() and np.isfinite(a.head.angles[6]).all()
    assert a.head.rate == pytest.approx(100.0)
    assert a.head.column("pitch")[10] == pytest.approx(np.sin(0.1), abs=1e-6)


def test_stereo_channel_map_and_resampling(tmp_path):
    spec = make_generic_corpus(tmp_path / "c", stereo=True, rate=22050, head=False)
    corpus = read_generic(spec.root)
    _check(corpus, spec)
    d = corpus.dialogs[0]
    a, b = d.speakers
    assert (a.audio.channel, b.audio.channel) == (1, 0)
    assert d.metadata["channel_map"] == {"dyad00_A": 1, "dyad00_B": 0}
    assert a.audio.original_rate == 22050 and d.metadata["original_rate"] == [22050, 22050]
    xa, xb = a.audio.samples, b.audio.samples
    assert len(xa) == len(xb) == 64000  # 4 s at 16 kHz: both channels on one clock
    # speaker A talks in [0.25, 1.5): its own channel must be the loud one there
    seg = slice(int(0.5 * 16000), int(1.4 * 16000))
    assert np.mean(xa[seg] ** 2) > 20 * np.mean(xb[seg] ** 2)


@pytest.mark.parametrize("kind,source", [("eaf", "elan:dyad00_B_smile"), ("textgrid", "textgrid:dyad00_B_smile")])
def test_annotation_tiers_merged(tmp_path, kind, source):
    spec = make_generic_corpus(tmp_path / "c", annotations=kind, head=False)
    corpus = read_generic(spec.root)
    _check(corpus, spec)
    smiles = corpus.dialogs[0].speakers[1].events_of("smile")
    assert [(e.start, e.end, e.source) for e in smiles] == [(0.75, 1.25, source), (3.5, 3.625, source)]
    assert corpus.skipped == []


def test_config_and_registry_paths(tmp_path):
    spec = make_generic_corpus(tmp_path / "c", n_dialogs=1, head=False)
    via_cfg = read_corpus_from_config(GenericConfig(root=str(spec.root)))
    via_dict = read_corpus_from_config({"reader": "generic", "root": str(spec.root), "strict": True})
    _check(via_cfg, spec)
    _check(via_dict, spec)
    with pytest.raises(TypeError, match="unknown option.*'bogus'"):
        read_generic(spec.root, bogus=1)
    with pytest.raises(CorpusError, match="not a generic corpus"):
        read_generic(tmp_path)


# ----------------------------------------------------------------------------- bad input
@pytest.fixture
def corpus_dir(tmp_path):
    return make_generic_corpus(tmp_path / "c", n_dialogs=2, head=False).root


def _append(path, line):
    with open(path, "a", encoding="utf-8") as f:
        f.write(line + "\n")


@pytest.mark.parametrize(
    "table,line,expected",
    [
        ("events.tsv", "dyad00\tdyad00_A\tlaugh\tabc\t1.0\tx\t0.01", "a number in column 'start'"),
        ("events.tsv", "dyad00\tdyad00_A\tlaugh\t2.0\t1.0\tx\t0.01", "'end' >= 'start'"),
        ("events.tsv", "dyad00\tdyad00_A\tlaugh\t-0.5\t1.0\tx\t0.01", "non-negative 'start'"),
        ("events.tsv", "nodialog\tdyad00_A\tlaugh\t0.5\t1.0\tx\t0.01", "a dialog listed in the corpus"),
        ("events.tsv", "dyad00\tnobody\tlaugh\t0.5\t1.0\tx\t0.01", "a speaker of dialog dyad00"),
        ("events.tsv", "dyad00\tdyad00_A\tlaugh\t0.5\t1.0\tx\t0.01\textra", "7 fields"),
        ("events.tsv", "dyad00\tdyad00_A", "7 fields"),
        ("turns.tsv", "dyad00\tdyad00_A\t3.0\t2.0\tu\tt", "'end' >= 'start'"),
        ("turns.tsv", "dyad00\tdyad00_A\tnan\t2.0\tu\tt", "a finite number in column 'start'"),
    ],
)
def test_malformed_line_strict_raises_else_counted(corpus_dir, table, line, expected):
    path = corpus_dir / table
    n_lines = len(path.read_text().splitlines())
    _append(path, line)
    with pytest.raises(ParseError) as err:
        read_generic(corpus_dir, strict=True)
    assert err.value.file == str(path) and err.value.line == n_lines + 1
    assert f"{table}:{n_lines + 1}: expected" in str(err.value) and expected in str(err.value)
    corpus = read_generic(corpus_dir)
    assert len(corpus.skipped) == 1
    skip = corpus.skipped[0]
    assert skip.file == str(path) and skip.line == n_lines + 1 and expected in skip.reason
    assert len(corpus) == 2  # the rest of the corpus is intact


def test_bad_header_is_reported_for_the_file(corpus_dir):
    p = corpus_dir / "events.tsv"
    lines = p.read_text().splitlines()
    lines[0] = lines[0].replace("type", "kind")
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ParseError, match=r"events\.tsv:1: expected a TAB-separated header with distinct columns"):
        read_generic(corpus_dir, strict=True)
    corpus = read_generic(corpus_dir)
    assert [(s.line, "header" in s.reason) for s in corpus.skipped] == [(1, True)]
    assert all(not s.events for d in corpus for s in d.speakers)


def test_dialog_needs_exactly_two_speakers(corpus_dir):
    _append(corpus_dir / "speakers.tsv", "dyad01\tS2\tdyad01_C\tX\taudio/dyad01_A.wav")
    with pytest.raises(ParseError, match=r"speakers\.tsv:4: expected exactly 2 speaker rows for dialog 'dyad01'"):
        read_generic(corpus_dir, strict=True)
    with pytest.warns(CorpusWarning, match="dialog dyad01 skipped"):
        corpus = read_generic(corpus_dir)
    assert [d.id for d in corpus] == ["dyad00"]
    # the skipped dialog's turns and events are reported too, not silently lost
    assert corpus.skipped[0].reason.startswith("expected exactly 2 speaker rows")
    assert all("dyad01" in s.reason for s in corpus.skipped[1:]) and len(corpus.skipped) > 1


def test_truncated_wav_in_corpus(corpus_dir):
    wav = corpus_dir / "audio" / "dyad01_B.wav"
    data = wav.read_bytes()
    wav.write_bytes(data[: len(data) // 3])
    with pytest.raises(AudioError, match=r"dyad01_B\.wav: truncated WAV.*speakers\.tsv:5"):
        read_generic(corpus_dir, strict=True)
    with pytest.warns(CorpusWarning, match="dialog dyad01 skipped"):
        corpus = read_generic(corpus_dir)
    assert [d.id for d in corpus] == ["dyad00"]
    assert "dyad01_B.wav: truncated WAV" in corpus.skipped[0].reason


def test_missing_wav_in_corpus(corpus_dir):
    (corpus_dir / "audio" / "dyad00_A.wav").unlink()
    with pytest.raises(AudioError, match=r"dyad00_A\.wav: audio file not found"):
        read_generic(corpus_dir, strict=True)


def test_interval_past_audio_end_is_clipped_with_warning(corpus_dir):
    _append(corpus_dir / "events.tsv", "dyad00\tdyad00_B\tsmile\t3.5\t9.0\tx\t0.01")
    _append(corpus_dir / "events.tsv", "dyad00\tdyad00_B\tsmile\t5.0\t6.0\tx\t0.01")
    _append(corpus_dir / "turns.tsv", "dyad00\tdyad00_A\t3.8\t4.5\tu9\tlate")
    with pytest.warns(CorpusWarning) as rec:
        corpus = read_generic(corpus_dir, strict=True)  # repairs are not errors, even strict
    assert sum("clipped to the audio end 4.000" in str(w.message) for w in rec) == 2
    b = corpus.dialogs[0].speakers[1]
    assert (3.5, 4.0) in [(e.start, e.end) for e in b.events_of("smile")]
    assert all(e.start < 4.0 for e in b.events)  # the one starting after the end is dropped
    a = corpus.dialogs[0].speakers[0]
    assert a.turns[-1].end == 4.0
    assert len(corpus.warnings) == 3
    # each warning names the file and line of the repaired row (both tables have 9 lines before)
    assert sorted((w.file.rsplit("/", 1)[-1], w.line) for w in corpus.warnings) == [
        ("events.tsv", 10), ("events.tsv", 11), ("turns.tsv", 10)]
    assert any("dropped" in w.reason for w in corpus.warnings)


def test_channel_column_validated(tmp_path):
    spec = make_generic_corpus(tmp_path / "c", n_dialogs=1, stereo=True, head=False)
    p = spec.root / "speakers.tsv"
    p.write_text(p.read_text().replace("\t1\n", "\t5\n"))
    with pytest.raises(ParseError, match=r"speakers\.tsv:2: expected a channel < 2"):
        read_generic(spec.root, strict=True)
    p.write_text(p.read_text().replace("\t5\n", "\t\n"))
    with pytest.raises(ParseError, match=r"speakers\.tsv:2: expected a 'channel' value"):
        read_generic(spec.root, strict=True)


def test_bad_head_file_and_corpus_json(corpus_dir, tmp_path):
    hd = corpus_dir / "head" / "dyad00"
    hd.mkdir(parents=True)
    (hd / "dyad00_A.tsv").write_text("time\tpitch\troll\tyaw\n0.0\t1\t2\t3\n0.01\tx\t2\t3\n0.02\t1\t2\t3\n")
    (corpus_dir / "corpus.json").write_text('{"name": "x",\n "dialogs": }')
    with pytest.raises(ParseError, match=r"corpus\.json:2: expected valid JSON"):
        read_generic(corpus_dir, strict=True)
    corpus = read_generic(corpus_dir)
    reasons = [str(s) for s in corpus.skipped]
    assert any("dyad00_A.tsv:3: expected 4 numeric columns" in r for r in reasons)
    assert corpus.dialogs[0].speakers[0].head.angles.shape == (2, 3)


def test_reader_leaves_no_files_behind(corpus_dir):
    before = sorted(p.relative_to(corpus_dir) for p in corpus_dir.rglob("*"))
    read_generic(corpus_dir)
    _append(corpus_dir / "events.tsv", "garbage")
    with pytest.raises(ParseError):
        read_generic(corpus_dir, strict=True)
    assert sorted(p.relative_to(corpus_dir) for p in corpus_dir.rglob("*")) == before


def test_corpus_pickles_with_lazy_audio(tmp_path):
    import pickle

    spec = make_generic_corpus(tmp_path / "c", n_dialogs=1, stereo=True)
    corpus = read_generic(spec.root)
    clone = pickle.loads(pickle.dumps(corpus))  # e.g. to send dialogs to worker processes
    a = clone.dialogs[0].speakers[0]
    assert not a.audio.loaded and a.head is not None
    np.testing.assert_array_equal(a.audio.samples, corpus.dialogs[0].speakers[0].audio.samples)


def test_unknown_column_is_reported_not_fatal(corpus_dir):
    p = corpus_dir / "events.tsv"
    lines = p.read_text().splitlines()
    p.write_text("\n".join([lines[0] + "\tannotator"] + [ln + "\tAB" for ln in lines[1:]]) + "\n")
    corpus = read_generic(corpus_dir, strict=True)
    assert sum(len(s.events) for d in corpus for s in d.speakers) == 8
    assert [(s.line, "unknown column(s) ['annotator'] ignored" in s.reason) for s in corpus.skipped] == [(1, True)]


def test_two_speakers_on_one_channel_rejected(tmp_path):
    spec = make_generic_corpus(tmp_path / "c", n_dialogs=1, stereo=True, head=False)
    p = spec.root / "speakers.tsv"
    p.write_text(p.read_text().replace("\t1\n", "\t0\n"))
    with pytest.raises(ParseError, match=r"speakers\.tsv:3: expected a different audio file or channel"):
        read_generic(spec.root, strict=True)


def test_dropped_dialog_warns_and_its_rows_point_at_it(corpus_dir, caplog):
    from dyad.corpus.skiplog import CorpusWarning

    wav = corpus_dir / "audio" / "dyad01_B.wav"
    wav.write_bytes(wav.read_bytes()[:500])
    with caplog.at_level("INFO", logger="dyad.corpus"):
        with pytest.warns(CorpusWarning, match=r"dialog dyad01 skipped: .*dyad01_B\.wav: truncated WAV"):
            corpus = read_generic(corpus_dir)
    assert [d.id for d in corpus] == ["dyad00"]
    # the dropped dialog's turns and events are counted skips naming why, not malformed rows
    rows = corpus.skipped[1:]
    assert rows and all("row of dialog dyad01, which was not read" in s.reason for s in rows)
    assert corpus.provenance["skips"]["malformed"] == 1
    summary = [r for r in caplog.records if "read 1 dialogs; skipped" in r.getMessage()]
    assert len(summary) == 1 and summary[0].levelname == "WARNING"
    assert f"skipped {len(corpus.skipped)} items (1 malformed; dialogs dropped: dyad01)" in summary[0].getMessage()


def test_clean_read_logs_an_info_summary(corpus_dir, caplog):
    with caplog.at_level("INFO", logger="dyad.corpus"):
        read_generic(corpus_dir)
    msgs = [(r.levelname, r.getMessage()) for r in caplog.records if "read 2 dialogs" in r.getMessage()]
    assert msgs == [("INFO", f"{corpus_dir}: read 2 dialogs; skipped 0 items; 0 repairs")]


def test_corrupt_wav_header_intact_in_corpus(corpus_dir):
    wav = corpus_dir / "audio" / "dyad00_A.wav"
    data = bytearray(wav.read_bytes())
    data[22:24] = b"\x00\x00"  # 0 channels: the RIFF structure and data size are intact
    wav.write_bytes(bytes(data))
    with pytest.raises(AudioError, match=r"dyad00_A\.wav: unreadable or corrupt audio file .*speakers\.tsv:2"):
        read_generic(corpus_dir, strict=True)
