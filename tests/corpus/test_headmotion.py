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
