"""The worked example of docs/data.md, built from the doc's own tables, reads as documented."""

import re
from pathlib import Path

import numpy as np
import pytest

import dyad
from dyad.corpus import read_corpus
from dyad.corpus.audio import write_wav
from dyad.corpus.testing import _write_annotation, speech_like

DOC = Path(dyad.__file__).resolve().parent.parent / "docs" / "data.md"


def _blocks(text):
    """{file name: contents} of the code blocks introduced by a line starting `name`."""
    out = {}
    for m in re.finditer(r"^`([^`]+)`[^\n]*:\n```\n(.*?)```", text, flags=re.S | re.M):
        out[m.group(1)] = m.group(2)
    return out


@pytest.mark.skipif(not DOC.is_file(), reason="docs are not shipped in this install")
def test_worked_example(tmp_path):
    text = DOC.read_text(encoding="utf-8")
    section = text[text.index("### Worked example"):text.index("### ELAN and Praat")]
    blocks = _blocks(section)
    assert set(blocks) >= {"speakers.tsv", "turns.csv", "events.tsv", "head/p01/P01.tsv"}
    root = tmp_path / "study"
    for name, body in blocks.items():
        p = root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(body, encoding="utf-8")
    for did in ("p01", "p02"):
        write_wav(root / "audio" / f"{did}.wav", speech_like(8.0, [[(0.52, 2.1)], [(2.4, 3.95)]], rate=44100), 44100)
    _write_annotation(root / "annotations", "p01", "eaf", {"P01_smile": [(1.0, 1.5)], "OP_smile": [(3.0, 3.2)]}, 8.0)

    c = read_corpus("generic", root=root)
    assert c.skipped == [] and c.warnings == []
    assert [(d.id, d.session) for d in c] == [("p01", "day1"), ("p02", "day2")]
    p01 = c.dialog("p01")
    p = p01.speaker("P01")
    assert [(e.type, e.start, e.end, e.source) for e in p.events_of("laugh", "smile")] == [
        ("smile", 1.0, 1.5, "elan:P01_smile"), ("laugh", 4.2, 5.05, "annotator1")]
    assert p01.speaker("OP").events_of("smile")[0].start == 3.0
    assert p.turns[0].text == "Hi, is this the robot?"
    assert c.dialog("p02").speaker("participant").events[0].type == "gaze_at_partner"
    assert p.head.angles.shape == (3, 3) and np.isnan(p.head.angles[2]).all()
    x = p01.speaker(0).audio.samples
    assert x.dtype == np.float32 and len(x) == 8 * 16000 and p01.speaker(0).audio.original_rate == 44100
