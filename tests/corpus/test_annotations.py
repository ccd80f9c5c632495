"""ELAN and TextGrid import: tier maps, '*' tiers, point tiers, unmapped tiers, malformed files."""

import sys

import pytest

from dyad.corpus import CorpusError, ParseError, Speaker
from dyad.corpus.annotations import read_eaf, read_textgrid, tier_target
from dyad.corpus.config import AnnotationConfig
from dyad.corpus.generic import read_generic
from dyad.corpus.skiplog import SkipLog
from dyad.corpus.testing import make_generic_corpus

SPEAKERS = (Speaker("Ses01_F", "F"), Speaker("Ses01_M", "M"))


def _eaf(path, tiers):
    from pympi.Elan import Eaf

    eaf = Eaf()
    for name, anns in tiers.items():
        eaf.add_tier(name)
        for s, e, v in anns:
            eaf.add_annotation(name, s, e, v)
    eaf.remove_tier("default")
    eaf.to_file(str(path))
    return path


TEXTGRID = """File type = "ooTextFile"
Object class = "TextGrid"

xmin = 0
xmax = 5
tiers? <exists>
size = 2
item []:
    item [1]:
        class = "IntervalTier"
        name = "Behaviour F"
        xmin = 0
        xmax = 5
        intervals: size = 4
        intervals [1]:
            xmin = 0
            xmax = 1.5
            text = ""
        intervals [2]:
            xmin = 1.5
            xmax = 2.25
            text = "Smile"
        intervals [3]:
            xmin = 2.25
            xmax = 3
            text = "nod"
        intervals [4]:
            xmin = 3
            xmax = 5
            text = ""
    item [2]:
        class = "TextTier"
        name = "M_nod"
        xmin = 0
        xmax = 5
        points: size = 1
        points [1]:
            number = 3.5
            mark = "n"
"""


def test_tier_targets():
    cfg = AnnotationConfig(tiers={"Smiles (A)": "0:smile", "B": "Ses01_M:*"})
    assert tier_target("Smiles (A)", SPEAKERS, cfg) == (0, "smile")
    assert tier_target("B", SPEAKERS, cfg) == (1, "*")
    assert tier_target("F_smile", SPEAKERS, cfg) == (0, "smile")
    assert tier_target("Ses01_M gaze_at_partner", SPEAKERS, cfg) == (1, "gaze_at_partner")
    assert tier_target("F_transcript", SPEAKERS, cfg) is None  # not an event type
    assert tier_target("F_smile", SPEAKERS, AnnotationConfig(auto_map=False)) is None
    with pytest.raises(CorpusError, match="unknown speaker 'X'"):
        tier_target("t", SPEAKERS, AnnotationConfig(tiers={"t": "X:smile"}))
    with pytest.raises(CorpusError, match="expected 'SPEAKER:TYPE'"):
        tier_target("t", SPEAKERS, AnnotationConfig(tiers={"t": "smile"}))


def test_eaf_tiers(tmp_path):
    p = _eaf(tmp_path / "d.eaf", {
        "F_smile": [(1000, 1500, "")],
        "Behaviour M": [(2000, 2400, "Nod"), (3000, 3100, "Shake"), (3500, 3600, "yawn"), (4000, 4100, "")],
        "Notes": [(0, 100, "whatever")],
    })
    log = SkipLog()
    cfg = AnnotationConfig(tiers={"Behaviour M": "M:*"})
    got = [(i, e.type, e.start, e.end, e.source, e.precision) for i, e, _ in read_eaf(p, SPEAKERS, cfg, log)]
    assert got == [
        (0, "smile", 1.0, 1.5, "elan:F_smile", 0.001),
        (1, "nod", 2.0, 2.4, "elan:Behaviour M", 0.001),
        (1, "shake", 3.0, 3.1, "elan:Behaviour M", 0.001),
    ]
    reasons = [s.reason for s in log.skipped]
    assert any("'yawn' is not an event type" in r for r in reasons)
    assert any("empty annotation" in r for r in reasons)
    assert any("tier 'Notes' is not mapped" in r for r in reasons)
    # skip_empty_values drops the empty smile
    got = read_eaf(p, SPEAKERS, AnnotationConfig(tiers={"Behaviour M": "M:*"}, skip_empty_values=True), SkipLog())
    assert [e.type for _, e, _ in got] == ["nod", "shake"]


def test_textgrid_intervals_and_points(tmp_path):
    p = tmp_path / "d.TextGrid"
    p.write_text(TEXTGRID)
    log = SkipLog()
    got = read_textgrid(p, SPEAKERS, AnnotationConfig(tiers={"Behaviour F": "F:*"}), log)
    assert [(i, e.type, e.start, e.end) for i, e, _ in got] == [(0, "smile", 1.5, 2.25), (0, "nod", 2.25, 3.0), (1, "nod", 3.5, 3.5)]
    assert log.skipped == []  # the empty gap intervals are not events


def test_malformed_eaf_names_line(tmp_path):
    p = _eaf(tmp_path / "d.eaf", {"F_smile": [(1000, 1500, "x")]})
    lines = p.read_text().splitlines()
    lines[4] = lines[4] + " <broken"
    p.write_text("\n".join(lines))
    with pytest.raises(ParseError, match=r"d\.eaf:\d+: expected well-formed ELAN"):
        read_eaf(p, SPEAKERS, AnnotationConfig(), SkipLog(strict=True))
    log = SkipLog()
    assert read_eaf(p, SPEAKERS, AnnotationConfig(), log) == []
    assert len(log.skipped) == 1 and log.skipped[0].line is not None


def test_malformed_textgrid_names_line(tmp_path):
    p = tmp_path / "d.TextGrid"
    p.write_text(TEXTGRID.replace("xmax = 2.25", "xmax = abc"))
    with pytest.raises(ParseError) as err:
        read_textgrid(p, SPEAKERS, AnnotationConfig(), SkipLog(strict=True))
    # line 21 holds the bad value (Praat itself reports line 22)
    assert err.value.line == 21 and "d.TextGrid:21: expected a number for xmax" in str(err.value)


def test_bad_annotation_file_in_corpus_is_counted(tmp_path):
    spec = make_generic_corpus(tmp_path / "c", n_dialogs=2, annotations="textgrid", head=False)
    bad = spec.root / "annotations" / "dyad01.TextGrid"
    bad.write_text(bad.read_text().replace("xmax = 1.25", "xmax = oops", 1))
    with pytest.raises(ParseError, match=r"dyad01\.TextGrid:\d+"):
        read_generic(spec.root, strict=True)
    corpus = read_generic(spec.root)
    assert len(corpus.dialogs[0].speakers[1].events_of("smile")) == 2
    assert corpus.dialogs[1].speakers[1].events_of("smile") == []
    assert [s.file for s in corpus.skipped] == [str(bad)]


def test_missing_annotation_folder_is_an_error(tmp_path):
    spec = make_generic_corpus(tmp_path / "c", n_dialogs=1, head=False)
    with pytest.raises(CorpusError, match=r"nowhere: annotation folder not found"):
        read_generic(spec.root, annotations={"dir": str(tmp_path / "nowhere")})


def test_eaf_reference_tier_takes_parent_times(tmp_path):
    from pympi.Elan import Eaf

    e = Eaf()
    e.add_tier("F_smile")
    e.add_annotation("F_smile", 1000, 1500, "big")
    e.add_linguistic_type("sub", "Symbolic_Association")
    e.add_tier("M_nod", ling="sub", parent="F_smile")
    e.add_ref_annotation("M_nod", "F_smile", 1200, "x")
    e.remove_tier("default")
    e.to_file(str(tmp_path / "r.eaf"))
    got = read_eaf(tmp_path / "r.eaf", SPEAKERS, AnnotationConfig(), SkipLog())
    assert [(i, ev.type, ev.start, ev.end) for i, ev, _ in got] == [(0, "smile", 1.0, 1.5), (1, "nod", 1.0, 1.5)]


def _tg_lines():
    return TEXTGRID.splitlines()


def _with(line_no, text):
    """TEXTGRID with 1-based line ``line_no`` replaced."""
    lines = _tg_lines()
    lines[line_no - 1] = text
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("line_no, text, expected, at", [
    (12, "        xmin = abc", "a number for xmin (tier 1 'Behaviour F')", 12),  # Praat: "Wrong xmin", no line
    (4, "xmin = abc", "a number for xmin (start of the grid)", 4),              # Praat: line 6
    (14, "        intervals: size = 3", "(a quoted string: tier 2 of 2", 27),   # Praat: silently reads 3 of 4
    (14, "        intervals: size = 5", "interval 5 of 5", 31),
    (13, "        xmax = 9", "tier 1 'Behaviour F' inside the grid [0.0, 5.0]", 13),  # Praat: accepted
    (16, "            xmin 0", "'xmin = '", 16),                                 # Praat: accepted
    (7, "size = 3", "tier 3 of 3", 39),
    (20, "            xmin = 1.25", "xmin >= the previous interval's xmax (1.5)", 20),  # overlapping intervals
    (38, "            number = 7", "a time in order inside the tier", 38),
    (32, "        class = \"Tier\"", 'class "IntervalTier" or "TextTier"', 32),
    (18, '            text = "unterminated', "expected", None),
])
def test_textgrid_prescan_names_the_line(tmp_path, line_no, text, expected, at):
    p = tmp_path / "d.TextGrid"
    p.write_text(_with(line_no, text))
    with pytest.raises(ParseError) as err:
        read_textgrid(p, SPEAKERS, AnnotationConfig(tiers={"Behaviour F": "F:*"}), SkipLog(strict=True))
    assert expected in str(err.value), str(err.value)
    assert err.value.line is not None and err.value.file == str(p)
    if at is not None:
        assert err.value.line == at, str(err.value)
    log = SkipLog()  # default mode: the file is a counted skip, with its line
    assert read_textgrid(p, SPEAKERS, AnnotationConfig(tiers={"Behaviour F": "F:*"}), log) == []
    assert len(log.skipped) == 1 and log.skipped[0].line == err.value.line


def test_textgrid_short_format_is_scanned(tmp_path):
    from dyad.corpus.textgrid import scan_textgrid

    import parselmouth

    src = tmp_path / "long.TextGrid"
    src.write_text(TEXTGRID)
    short = tmp_path / "short.TextGrid"
    parselmouth.read(str(src)).save(str(short), parselmouth.Data.FileFormat.SHORT_TEXT)
    grid = scan_textgrid(short)
    assert not grid.long_format and [len(t.items) for t in grid.tiers] == [4, 1]
    lines = short.read_text().splitlines()
    i = lines.index("2.25")  # the smile's xmax
    lines[i] = "abc"
    short.write_text("\n".join(lines) + "\n")
    with pytest.raises(ParseError, match=rf"short\.TextGrid:{i + 1}: expected a number for xmax"):
        scan_textgrid(short)


def test_textgrid_events_carry_their_line(tmp_path):
    p = tmp_path / "d.TextGrid"
    p.write_text(TEXTGRID)
    got = read_textgrid(p, SPEAKERS, AnnotationConfig(tiers={"Behaviour F": "F:*"}), SkipLog())
    assert [line for _, _, line in got] == [20, 24, 38]  # the xmin of each interval, the point's time


def test_inverted_elan_annotation_names_its_line(tmp_path):
    p = _eaf(tmp_path / "d.eaf", {"F_smile": [(1000, 1500, "x"), (3000, 3500, "y")]})
    text = p.read_text()
    # swap the second annotation's time slots: end before start
    import re
    ids = re.findall(r'ANNOTATION_ID="([^"]+)" TIME_SLOT_REF1="([^"]+)" TIME_SLOT_REF2="([^"]+)"', text)
    aid, ts1, ts2 = ids[1]
    text = text.replace(f'TIME_SLOT_REF1="{ts1}" TIME_SLOT_REF2="{ts2}"', f'TIME_SLOT_REF1="{ts2}" TIME_SLOT_REF2="{ts1}"')
    p.write_text(text)
    line = next(i for i, ln in enumerate(text.splitlines(), start=1) if f'ANNOTATION_ID="{aid}"' in ln)
    with pytest.raises(ParseError) as err:
        read_eaf(p, SPEAKERS, AnnotationConfig(), SkipLog(strict=True))
    assert err.value.line == line and "0 <= start <= end" in str(err.value)
    log = SkipLog()
    got = read_eaf(p, SPEAKERS, AnnotationConfig(), log)
    first = next(i for i, ln in enumerate(text.splitlines(), start=1) if f'ANNOTATION_ID="{ids[0][0]}"' in ln)
    assert [(e.start, e.end, ln) for _, e, ln in got] == [(1.0, 1.5, first)]
    assert [(s.line, "0 <= start <= end" in s.reason) for s in log.skipped] == [(line, True)]


@pytest.mark.parametrize("module, kind", [("pympi", "eaf"), ("parselmouth", "textgrid")])
def test_missing_parser_names_the_extra(tmp_path, monkeypatch, module, kind):
    spec = make_generic_corpus(tmp_path / "c", n_dialogs=1, annotations=kind, head=False)
    for name in [m for m in sys.modules if m == module or m.startswith(module + ".")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, module, None)  # import raises ImportError
    for strict in (False, True):  # never a malformed-file skip
        with pytest.raises(CorpusError, match=r'pip install "dyad\[annotations\]"') as err:
            read_generic(spec.root, strict=strict)
        assert "dyad00." in str(err.value)
