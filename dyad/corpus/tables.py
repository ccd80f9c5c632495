"""Delimited tables (CSV or TSV by extension, header row required) with line numbers.

Every problem is a :class:`ParseError` naming the file, the 1-based line and what was
expected; the caller's :class:`SkipLog` decides whether it raises (strict) or is skipped.
Blank lines and lines starting with ``#`` are ignored.

Examples:
    >>> for row in read_table("turns.tsv", ["dialog", "speaker", "start", "end"], log=SkipLog()):  # doctest: +SKIP
    ...     start, end = row.interval()
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

from dyad.corpus.errors import ParseError
from dyad.corpus.skiplog import SkipLog

__all__ = ["Row", "read_table", "delimiter_for", "find_table"]

_DELIMITERS = {".tsv": "\t", ".tab": "\t", ".txt": "\t", ".csv": ","}


def delimiter_for(path: Path) -> str:
    """``\\t`` for .tsv/.tab/.txt, ``,`` for .csv."""
    try:
        return _DELIMITERS[path.suffix.lower()]
    except KeyError:
        raise ParseError(path, None, "a .tsv, .tab, .txt or .csv table") from None


def find_table(root: Path, stem: str) -> Path | None:
    """``root/<stem>.tsv`` or ``root/<stem>.csv`` (the first that exists)."""
    for ext in (".tsv", ".csv"):
        p = root / f"{stem}{ext}"
        if p.is_file():
            return p
    return None


@dataclass(frozen=True, slots=True)
class Row:
    """One data row: its file, 1-based line and values by column name."""

    file: Path
    line: int
    values: dict[str, str]

    def get(self, col: str, default: str = "") -> str:
        v = self.values.get(col)
        return default if v is None or v == "" else v

    def require(self, col: str) -> str:
        v = self.values.get(col, "")
        if v == "":
            raise ParseError(self.file, self.line, f"a value in column {col!r}", self._text())
        return v

    def number(self, col: str, default: float | None = None) -> float:
        raw = self.values.get(col, "")
        if raw == "" and default is not None:
            return default
        try:
            x = float(raw)
        except ValueError:
            raise ParseError(self.file, self.line, f"a number in column {col!r}", raw) from None
        if not math.isfinite(x):
            raise ParseError(self.file, self.line, f"a finite number in column {col!r}", raw)
        return x

    def interval(self, start: str = "start", end: str = "end") -> tuple[float, float]:
        """``(start, end)`` seconds, rejecting negative and inverted intervals."""
        s, e = self.number(start), self.number(end)
        if s < 0:
            raise ParseError(self.file, self.line, f"a non-negative {start!r} (seconds)", f"{start}={s}")
        if e < s:
            raise ParseError(self.file, self.line, f"{end!r} >= {start!r} (not an inverted interval)", f"{start}={s}, {end}={e}")
        return s, e

    def _text(self) -> str:
        return " ".join(f"{k}={v}" for k, v in self.values.items())


def read_table(
    path: str | Path,
    required: Sequence[str],
    optional: Sequence[str] = (),
    *,
    log: SkipLog,
) -> Iterator[Row]:
    """Yield the rows of a delimited table whose header has the ``required`` columns.

    Args:
        path: a .tsv/.csv file.
        required: columns that must be in the header.
        optional: further columns that may be in the header; any other column is ignored
            and reported once as a skip (so a misspelt column is visible, not silent).
        log: skip policy; a bad header is reported once for the whole file.

    Yields:
        :class:`Row` objects; rows with the wrong number of fields are passed to ``log``.
    """
    p = Path(path)
    delim = delimiter_for(p)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        log.bad(ParseError(p, None, "UTF-8 text", str(exc)))
        return
    lines = text.splitlines()
    quoting = csv.QUOTE_MINIMAL if delim == "," else csv.QUOTE_NONE
    header: list[str] | None = None
    allowed = set(required) | set(optional)
    for i, raw in enumerate(lines, start=1):
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        fields = next(csv.reader([raw], delimiter=delim, quoting=quoting))
        fields = [f.strip() for f in fields]
        if header is None:
            header = [h.lower() for h in fields]
            missing = [c for c in required if c not in header]
            if missing or len(set(header)) != len(header) or "" in header:
                sep = "TAB" if delim == "\t" else "comma"
                expected = f"a {sep}-separated header with distinct columns {list(required)}"
                if optional:
                    expected += f" and optionally {list(optional)}"
                log.bad(ParseError(p, i, expected, raw))
                return
            unknown = [c for c in header if c not in allowed]
            if unknown:
                # Kept readable (extra columns such as an annotator id are common) but reported,
                # so a misspelt optional column ("precison") shows up in `dyad inspect`.
                log.skip(p, i, f"unknown column(s) {unknown} ignored; known: {list(required) + list(optional)}")
            continue
        if len(fields) > len(header):
            log.bad(ParseError(p, i, f"{len(header)} fields ({', '.join(header)})", raw))
            continue
        if len(fields) < len(header):
            # Trailing optional columns may be left out (spreadsheets drop empty trailing cells).
            short = header[len(fields):]
            if any(c in required for c in short):
                log.bad(ParseError(p, i, f"{len(header)} fields ({', '.join(header)})", raw))
                continue
            fields = fields + [""] * len(short)
        yield Row(p, i, dict(zip(header, fields)))
    if header is None:
        log.bad(ParseError(p, None, f"a header row with columns {list(required)}", "an empty file"))
