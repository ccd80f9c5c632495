"""Errors and skip reporting shared by all corpus readers."""

from __future__ import annotations

from pathlib import Path


class CorpusError(ValueError):
    """Bad corpus input. The message names the file, the line and what was expected."""


class ParseError(CorpusError):
    """A line of an input file does not have the expected form.

    Args:
        file: the file being read.
        line: 1-based line number (``None`` for whole-file problems).
        expected: what the reader expected to find.
        got: what it found instead (shortened).
    """

    def __init__(self, file: str | Path, line: int | None, expected: str, got: str = "") -> None:
        self.file = str(file)
        self.line = line
        self.expected = expected
        self.got = got
        where = self.file if line is None else f"{self.file}:{line}"
        msg = f"{where}: expected {expected}"
        if got:
            shown = got if len(got) <= 80 else got[:77] + "..."
            msg += f", got {shown!r}"
        super().__init__(msg)


class AudioError(CorpusError):
    """A truncated, corrupt or unreadable audio file."""


class MissingDependencyError(CorpusError):
    """An optional dependency needed for this input is not installed (names the extra).

    Never a malformed-file skip: it is raised whatever ``strict`` says.
    """
