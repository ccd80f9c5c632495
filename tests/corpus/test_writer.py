"""write_generic is the inverse of read_generic: IEMOCAP -> generic -> read back is lossless."""

import numpy as np
import pytest

from dyad.corpus import CorpusError, Dialog, Speaker, AudioChannel
from dyad.corpus.generic import read_generic
from dyad.corpus.iemocap import read_iemocap
from dyad.corpus.testing import make_generic_corpus, make_mini_iemocap
from dyad.corpus.writer import write_generic


def _same(a, b, *, atol_audio=1.5 / 32768):
    assert [(d.id, d.session, d.duration) for d in a] == [(d.id, d.session, d.duration) for d in b]
    for da, db in zip(a, b):
        for sa, sb in zip(da.speakers, db.speakers):
            assert (sa.id, sa.role) == (sb.id, sb.role)
            assert sa.turns == sb.turns
            assert sa.events == sb.events
            assert (sa.head is None) == (sb.head is None)
            if sa.head is not None:
                np.testing.assert_array_equal(sa.head.times, sb.head.times)
                np.testing.assert_array_equal(sa.head.angles, sb.head.angles)
            np.testing.assert_allclose(sa.audio.samples, sb.audio.samples, atol=atol_audio)


@pytest.mark.parametrize("fmt,stereo", [("tsv", False), ("csv", True)])
def test_iemocap_to_generic_round_trip(tmp_path, fmt, stereo):
    mini = make_mini_iemocap(tmp_path / "IEMOCAP_full_release")
    src = read_iemocap(mini.root)
    out = write_generic(src, tmp_path / "out", fmt=fmt, stereo=stereo)
    back = read_generic(out, strict=True)
    _same(src, back)
    assert back.skipped == [] and back.name == "iemocap"
    d = back.dialog("Ses01F_impro01")
    assert d.metadata["emotions"]["Ses01F_impro01_F000"] == "neu"  # metadata travels in corpus.json
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp dirs left


def test_generic_round_trip_with_commas_and_tabs_in_text(tmp_path):
    spec = make_generic_corpus(tmp_path / "c", n_dialogs=1)
    src = read_generic(spec.root)
    t = src.dialogs[0].speakers[0].turns[0]
    src.dialogs[0].speakers[0].turns[0] = type(t)(t.start, t.end, 'He said, "hi"\tthere', t.utterance_id)
    back = read_generic(write_generic(src, tmp_path / "o", fmt="csv"), strict=True)
    assert back.dialogs[0].speakers[0].turns[0].text == 'He said, "hi" there'


def test_refuses_to_clobber_and_needs_audio(tmp_path):
    spec = make_generic_corpus(tmp_path / "c", n_dialogs=1, head=False)
    src = read_generic(spec.root)
    with pytest.raises(FileExistsError):
        write_generic(src, spec.root)
    with pytest.raises(ValueError, match="cannot overwrite the folder the corpus's audio is read from"):
        write_generic(src, spec.root, overwrite=True)
    out = write_generic(src, tmp_path / "out")
    (out / "stale.txt").write_text("old")
    write_generic(src, out, overwrite=True, stereo=True)  # replacing works and reads back
    assert not (out / "stale.txt").exists()
    _same(src, read_generic(out))
    mute = Dialog("x", "s", (Speaker("a", "A", audio=AudioChannel.from_array(np.zeros(160))), Speaker("b", "B")), 0.01)
    with pytest.raises(CorpusError, match="speaker b has no audio"):
        write_generic([mute], tmp_path / "mute")
    assert not (tmp_path / "mute").exists() and [p for p in tmp_path.iterdir() if p.name.startswith(".mute")] == []
