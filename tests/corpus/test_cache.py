"""The optional parsed-corpus cache: identical content, invalidated by any input or option change."""

import os

import numpy as np
import pytest

from dyad.corpus import CorpusError
from dyad.corpus.generic import read_generic
from dyad.corpus.iemocap import read_iemocap
from dyad.corpus.testing import make_generic_corpus, make_mini_iemocap


def _canon(corpus):
    out = []
    for d in corpus:
        row = [d.id, d.session, d.duration, {k: v for k, v in d.metadata.items()}]
        for s in d.speakers:
            row += [s.id, s.role, s.turns, s.events, s.audio.source, s.audio.channel, s.audio.original_rate,
                    None if s.head is None else (s.head.times.tolist(), np.nan_to_num(s.head.angles, nan=-999).tolist())]
        out.append(row)
    return out, corpus.skipped, corpus.warnings


def test_iemocap_cache_hit_is_identical_and_invalidated(tmp_path):
    mini = make_mini_iemocap(tmp_path / "IEMOCAP_full_release")
    cache = tmp_path / "cache"
    fresh = read_iemocap(mini.root)
    first = read_iemocap(mini.root, cache_dir=str(cache))
    second = read_iemocap(mini.root, cache_dir=str(cache))
    assert first.provenance["cache"]["hit"] is False and second.provenance["cache"]["hit"] is True
    assert _canon(second) == _canon(first) == _canon(fresh)
    assert not second.dialogs[0].speakers[0].audio.loaded  # audio is never cached
    np.testing.assert_array_equal(second.dialogs[0].speakers[0].audio.samples, fresh.dialogs[0].speakers[0].audio.samples)
    assert [p.name for p in cache.iterdir() if p.name.startswith(".")] == []  # no temp files
    # an edited input file is read afresh
    t = mini.root / "Session2/dialog/transcriptions/Ses02F_impro02.txt"
    t.write_text(t.read_text() + "Ses02F_impro02_M001 [4.6000-4.9000]: late\n")
    os.utime(t, ns=(t.stat().st_atime_ns, t.stat().st_mtime_ns + 10**9))
    third = read_iemocap(mini.root, cache_dir=str(cache))
    assert third.provenance["cache"]["hit"] is False
    assert len(third.dialog("Ses02F_impro02").speaker("M").turns) == 2
    # so is a different option
    fourth = read_iemocap(mini.root, cache_dir=str(cache), channel_map="MF")
    assert fourth.provenance["cache"]["hit"] is False
    assert fourth.dialogs[0].metadata["channel_decision"]["order"] == "MF"


def test_damaged_cache_entry_is_rebuilt(tmp_path):
    spec = make_generic_corpus(tmp_path / "c", n_dialogs=1)
    cache = tmp_path / "cache"
    read_generic(spec.root, cache_dir=str(cache))
    (entry,) = list(cache.iterdir())
    entry.write_bytes(b"not a pickle")
    again = read_generic(spec.root, cache_dir=str(cache))
    assert again.provenance["cache"]["hit"] is False and len(again) == 1
    assert read_generic(spec.root, cache_dir=str(cache)).provenance["cache"]["hit"] is True


def test_generic_cache_replays_warning(tmp_path):
    from dyad.corpus.skiplog import CorpusWarning

    spec = make_generic_corpus(tmp_path / "c", n_dialogs=1, head=False)
    with open(spec.root / "events.tsv", "a") as f:
        f.write("dyad00\tdyad00_A\tlaugh\t3.5\t9.0\tx\t0.01\n")
    cache = str(tmp_path / "cache")
    with pytest.warns(CorpusWarning, match="clipped"):
        read_generic(spec.root, cache_dir=cache)
    with pytest.warns(CorpusWarning, match="1 repairs recorded when this corpus was first read"):
        hit = read_generic(spec.root, cache_dir=cache)
    assert hit.provenance["cache"]["hit"] and len(hit.warnings) == 1


def test_cache_inside_the_corpus_folder_still_hits(tmp_path):
    spec = make_generic_corpus(tmp_path / "c", n_dialogs=1, head=False)
    cache = str(spec.root / ".dyad_cache")
    assert read_generic(spec.root, cache_dir=cache).provenance["cache"]["hit"] is False
    assert read_generic(spec.root, cache_dir=cache).provenance["cache"]["hit"] is True


@pytest.mark.parametrize("where", ["pickle", "replace"])
def test_failed_cache_write_leaves_nothing_behind(tmp_path, monkeypatch, where):
    import dyad.corpus.cache as cache_mod

    spec = make_generic_corpus(tmp_path / "g", n_dialogs=1, head=False)
    cache = tmp_path / "cache"

    def boom(*args, **kwargs):
        raise OSError("disk full")

    if where == "pickle":
        monkeypatch.setattr(cache_mod.pickle, "dump", boom)
    else:
        monkeypatch.setattr(cache_mod.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        read_generic(spec.root, cache_dir=str(cache))
    assert list(cache.iterdir()) == []  # no temp file, no half-written entry
    monkeypatch.undo()
    corpus = read_generic(spec.root, cache_dir=str(cache))  # and the next read caches normally
    assert corpus.provenance["cache"]["hit"] is False and len(list(cache.glob("*.pkl"))) == 1


def test_failed_read_writes_no_cache_entry(tmp_path):
    spec = make_generic_corpus(tmp_path / "g", n_dialogs=1, head=False)
    (spec.root / "events.tsv").write_text("dialog\tspeaker\ttype\tstart\tend\ndyad00\tdyad00_A\tlaugh\tx\t1\n")
    with pytest.raises(CorpusError):
        read_generic(spec.root, strict=True, cache_dir=str(tmp_path / "cache"))
    assert not (tmp_path / "cache").exists() or list((tmp_path / "cache").iterdir()) == []
