"""Numeric head-motion tables: the vectorised path never shifts columns; bad rows are named."""

from pathlib import Path

import numpy as np
import pytest

from dyad.corpus import ParseError
from dyad.corpus.headmotion import parse_numeric_rows
from dyad.corpus.skiplog import SkipLog


@pytest.mark.parametrize("delim", ["\t", ",", None])
def test_compensating_rows_are_not_misparsed(delim):
    sep = " " if delim is None else delim
    rows = [sep.join(["1", "2", "3", "4", "5"]), sep.join(["6", "7", "8"]), sep.join(["9", "10", "11", "12"])]
    log = SkipLog()
    x = parse_numeric_rows(Path("h.tsv"), rows, 2, 4, delimiter=delim, log=log)
    np.testing.assert_array_equal(x, [[6, 7, 8, np.nan], [9, 10, 11, 12]])
    assert [(s.line, "4 numeric columns" in s.reason) for s in log.skipped] == [(2, True)]
    with pytest.raises(ParseError, match=r"h\.tsv:2: expected 4 numeric columns"):
        parse_numeric_rows(Path("h.tsv"), rows, 2, 4, delimiter=delim, log=SkipLog(strict=True))


def test_empty_cells_are_dropouts_and_fast_path_matches():
    rows = ["0.0\t1\t2\t3", "0.1\t\t\t", "\t1\t2\t3", "0.3\t1\t2\t3"]
    x = parse_numeric_rows(Path("h.tsv"), rows, 2, 4, delimiter="\t", log=SkipLog())
    assert np.isnan(x[1, 1:]).all() and np.isnan(x[2, 0]) and x[3, 0] == 0.3
    good = ["0.0\t1\t2\t3", "0.1\tNaN\t5\t6"]
    y = parse_numeric_rows(Path("h.tsv"), good, 2, 4, delimiter="\t", log=SkipLog())
    np.testing.assert_array_equal(y, [[0, 1, 2, 3], [0.1, np.nan, 5, 6]])


def _mocap(path, rows):
    head = ["Frame# Time pitch roll yaw tra_x tra_y tra_z", "  (units) deg deg deg mm mm mm"]
    path.write_text("\n".join(head + rows) + "\n")
    return path


def _read(path, strict):
    from dyad.corpus.headmotion import read_mocap_head

    log = SkipLog(strict=strict)
    head = read_mocap_head(path, log, angle_names=["pitch", "roll", "yaw"], angle_columns=[2, 3, 4], time_column=1, rate=120.0)
    return head, log


@pytest.mark.parametrize("blank", [False, True])
def test_mocap_time_errors_name_the_file_line(tmp_path, blank):
    rows = [f"{i + 1} {(i + 1) / 120:.5f} 1.0 2.0 3.0 0 0 0" for i in range(10)]
    rows[6] = "7 0.02000 1.0 2.0 3.0 0 0 0"  # goes back in time
    if blank:
        rows.insert(3, "")  # blank lines shift every later line
    p = _mocap(tmp_path / "m.txt", rows)
    line = 2 + rows.index("7 0.02000 1.0 2.0 3.0 0 0 0") + 1
    with pytest.raises(ParseError, match=rf"m\.txt:{line}: expected strictly increasing times, got 'time 0.02 after 0.05 \(line {line - 1}\)'"):
        _read(p, True)
    head, log = _read(p, False)
    assert [s.line for s in log.skipped] == [line] and len(head.times) == 9


def test_mocap_row_without_time_names_its_line(tmp_path):
    rows = [f"{i + 1} {(i + 1) / 120:.5f} 1.0 2.0 3.0 0 0 0" for i in range(10)]
    rows[4] = "5 NaN 1.0 2.0 3.0 0 0 0"
    rows[8] = "9 NaN 1.0 2.0 3.0 0 0 0"
    p = _mocap(tmp_path / "m.txt", rows)
    with pytest.raises(ParseError, match=r"m\.txt:7: expected a finite time in every row, got 'no time \(and 1 more rows\)'"):
        _read(p, True)


def test_head_table_time_error_names_its_line(tmp_path):
    from dyad.corpus.headmotion import read_head_table

    p = tmp_path / "h.tsv"
    p.write_text("# comment\ntime\tpitch\troll\tyaw\n0.0\t1\t2\t3\n0.1\t1\t2\t3\n0.1\t1\t2\t3\n")
    with pytest.raises(ParseError, match=r"h\.tsv:5: expected strictly increasing times"):
        read_head_table(p, SkipLog(strict=True))
