"""Head-rotation files: the generic ``head/<dialog>/<speaker>.tsv`` and IEMOCAP ``MOCAP_head``.

Both are numeric tables of up to hundreds of thousands of rows (120 Hz for an hour), so rows
are parsed in one vectorised pass; only when that fails is the file walked line by line, to
name the first bad line. Empty cells and ``NaN`` are marker dropouts and become NaN.
"""

from __future__ import annotations

import math
import warnings
from operator import methodcaller
from pathlib import Path
from typing import Sequence

import numpy as np

from dyad.corpus.errors import CorpusError, ParseError
from dyad.corpus.model import HeadMotion
from dyad.corpus.skiplog import SkipLog

__all__ = ["parse_numeric_rows", "read_head_table", "read_mocap_head"]


def _to_float(tok: str) -> float:
    return math.nan if tok == "" else float(tok)


def parse_numeric_rows(
    path: Path,
    lines: Sequence[str],
    first_line: int,
    ncol: int,
    *,
    delimiter: str | None,
    log: SkipLog,
    with_lines: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Parse data lines into a float64 (n, ncol) array.

    Args:
        path: the file (for messages).
        lines: the data lines (no header).
        first_line: 1-based line number of ``lines[0]``.
        ncol: expected number of columns; shorter rows are padded with NaN (dropouts at the
            end of a row), longer rows and non-numeric cells are malformed.
        delimiter: ``None`` for whitespace, else the cell separator (empty cells are NaN).
        log: skip policy for malformed rows.
        with_lines: also return the 1-based file line of each parsed row (int64 (n,)).
    """
    data, rows_at = _parse_numeric_rows(path, lines, first_line, ncol, delimiter=delimiter, log=log)
    return (data, rows_at) if with_lines else data


def _parse_numeric_rows(
    path: Path, lines: Sequence[str], first_line: int, ncol: int, *, delimiter: str | None, log: SkipLog
) -> tuple[np.ndarray, np.ndarray]:
    nonblank = [bool(ln.strip()) for ln in lines]
    body = [ln for ln, keep in zip(lines, nonblank) if keep]
    joined = "\n".join(body)
    # Fast path: one vectorised parse, valid only if every row has exactly ncol cells (rows
    # with too few and too many cells could otherwise compensate and shift the columns).
    if delimiter is None:
        consistent = set(map(len, map(str.split, body))) == {ncol}
    else:
        consistent = (
            set(map(methodcaller("count", delimiter), body)) == {ncol - 1}
            and delimiter * 2 not in joined  # no empty cell inside a row,
            and f"\n{delimiter}" not in joined and f"{delimiter}\n" not in joined  # nor at either end
            and not joined.startswith(delimiter) and not joined.endswith(delimiter)
        )
    if consistent and body:
        text = joined if delimiter is None else joined.replace(delimiter, " ")
        try:
            with warnings.catch_warnings():
                # older numpy warns (instead of raising) when the text does not parse to its end
                warnings.simplefilter("error", DeprecationWarning)
                flat = np.fromstring(text, dtype=np.float64, sep=" ")
            if flat.size == len(body) * ncol:
                at = first_line + np.flatnonzero(nonblank)
                return flat.reshape(len(body), ncol), at.astype(np.int64)
        except (ValueError, DeprecationWarning):
            pass
    rows: list[list[float]] = []
    rows_at: list[int] = []
    for i, raw in enumerate(lines, start=first_line):
        if not raw.strip():
            continue
        toks = raw.split() if delimiter is None else [t.strip() for t in raw.rstrip("\r\n").split(delimiter)]
        if len(toks) > ncol:
            log.bad(ParseError(path, i, f"{ncol} numeric columns", raw))
            continue
        try:
            vals = [_to_float(t) for t in toks]
        except ValueError:
            log.bad(ParseError(path, i, f"{ncol} numeric columns (NaN or empty for a dropout)", raw))
            continue
        rows.append(vals + [math.nan] * (ncol - len(vals)))
        rows_at.append(i)
    return np.asarray(rows, dtype=np.float64).reshape(-1, ncol), np.asarray(rows_at, dtype=np.int64)


def _check_times(path: Path, times: np.ndarray, row_lines: np.ndarray, log: SkipLog) -> np.ndarray:
    """Keep rows with finite, strictly increasing times; report the others at their file line."""
    keep = np.isfinite(times)
    if not keep.all():
        bad = np.flatnonzero(~keep)
        more = f" (and {bad.size - 1} more rows)" if bad.size > 1 else ""
        log.bad(ParseError(path, int(row_lines[bad[0]]), "a finite time in every row", f"no time{more}"))
    t = times[keep]
    if t.size > 1 and not np.all(np.diff(t) > 0):
        at = row_lines[keep]
        first = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        log.bad(ParseError(path, int(at[first]), "strictly increasing times",
                           f"time {t[first]} after {t[first - 1]} (line {int(at[first - 1])})"))
        inc = np.concatenate([[True], np.diff(np.maximum.accumulate(t)) > 0])
        mask = np.flatnonzero(keep)
        keep2 = np.zeros_like(keep)
        keep2[mask[inc]] = True
        keep = keep2
    return keep


def _nominal_rate(times: np.ndarray, default: float) -> float:
    if times.size < 2:
        return default
    dt = float(np.median(np.diff(times)))
    return 1.0 / dt if dt > 0 else default


def read_head_table(path: Path, log: SkipLog, *, default_rate: float = 120.0) -> HeadMotion | None:
    """A generic-layout head file: header ``time pitch roll yaw`` (any order, TAB or comma).

    Returns ``None`` (after reporting) if the file is unusable in non-strict mode.
    """
    delim = "," if path.suffix.lower() == ".csv" else "\t"
    lines = path.read_text(encoding="utf-8-sig").splitlines()
    hdr_i = next((i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")), None)
    want = ("time", "pitch", "roll", "yaw")
    if hdr_i is None:
        log.bad(ParseError(path, None, "a header 'time pitch roll yaw'", "an empty file"))
        return None
    header = [h.strip().lower() for h in lines[hdr_i].split(delim)]
    if any(w not in header for w in want):
        log.bad(ParseError(path, hdr_i + 1, "a header with columns time, pitch, roll, yaw", lines[hdr_i]))
        return None
    data, row_lines = _parse_numeric_rows(path, lines[hdr_i + 1 :], hdr_i + 2, len(header), delimiter=delim, log=log)
    cols = [header.index(w) for w in want]
    times = data[:, cols[0]]
    keep = _check_times(path, times, row_lines, log)
    return HeadMotion(times[keep], data[keep][:, cols[1:]], ("pitch", "roll", "yaw"), _nominal_rate(times[keep], default_rate), path)


def read_mocap_head(
    path: Path,
    log: SkipLog,
    *,
    angle_names: Sequence[str],
    angle_columns: Sequence[int],
    time_column: int,
    rate: float,
) -> HeadMotion | None:
    """An IEMOCAP ``MOCAP_head/<dialog>.txt``: two header lines, then space-separated rows.

    Column names come from the first header line when it names the angles (case-insensitive),
    else from ``angle_columns``. Rows shorter than the header (dropouts) are NaN-padded.
    """
    if len(angle_names) != 3 or len(angle_columns) != 3:
        raise CorpusError("mocap_angle_names and mocap_angle_columns need 3 entries (pitch, roll, yaw)")
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    if len(lines) < 3:
        log.bad(ParseError(path, len(lines) or None, "two header lines followed by data rows", "too few lines"))
        return None
    names = [t.lower() for t in lines[0].split()]
    wanted = [n.lower() for n in angle_names]
    if all(n in names for n in wanted):
        cols = [names.index(n) for n in wanted]
        t_col = names.index("time") if "time" in names else time_column
    else:
        cols, t_col = list(angle_columns), time_column
    first_data = lines[2].split()
    ncol = max(len(names), len(first_data), max(cols) + 1, t_col + 1)
    data, row_lines = _parse_numeric_rows(path, lines[2:], 3, ncol, delimiter=None, log=log)
    if data.shape[0] == 0:
        log.bad(ParseError(path, 3, "numeric data rows", "none"))
        return None
    times = data[:, t_col]
    keep = _check_times(path, times, row_lines, log)
    return HeadMotion(times[keep], data[keep][:, cols], ("pitch", "roll", "yaw"), float(rate), path)
