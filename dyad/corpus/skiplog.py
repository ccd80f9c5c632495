"""The strict-or-skip policy every reader applies to bad input, and its record.

A reader hands each problem to a :class:`SkipLog`:

- :meth:`SkipLog.bad` for malformed input (a :class:`ParseError`): raised when ``strict``,
  otherwise counted in ``skipped`` and logged;
- :meth:`SkipLog.skip` for things that are skipped by design whatever ``strict`` says (IEMOCAP
  transcription lines that are not utterances, a dialog without motion capture);
- :meth:`SkipLog.warn` for input that was repaired (an interval clipped to the audio end):
  a :class:`CorpusWarning` plus a record in ``warnings``.

``Corpus.skipped`` and ``Corpus.warnings`` are these two lists; ``dyad inspect`` prints them.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path
from typing import Callable

from dyad.corpus.errors import CorpusError, ParseError
from dyad.corpus.model import Skip

log = logging.getLogger("dyad.corpus")

__all__ = ["CorpusWarning", "SkipLog"]


class CorpusWarning(UserWarning):
    """Input was repaired while reading (e.g. an interval clipped to the audio end)."""


class SkipLog:
    """Collects skips and warnings for one read; raises instead when ``strict``.

    Args:
        strict: raise on malformed input instead of skipping it.

    Examples:
        >>> log = SkipLog(strict=False)
        >>> log.bad(ParseError("turns.tsv", 3, "a number in column 'start'", "abc"))
        >>> len(log.skipped)
        1
    """

    def __init__(self, strict: bool = False) -> None:
        self.strict = bool(strict)
        self.skipped: list[Skip] = []
        self.warnings: list[Skip] = []

    def bad(self, err: CorpusError, *, file: str | Path | None = None, line: int | None = None) -> None:
        """Malformed input: raise ``err`` when strict, else record it as a skip."""
        if self.strict:
            raise err
        if isinstance(err, ParseError):
            f, ln = err.file, err.line
        else:
            f, ln = (str(file) if file is not None else "?"), line
        reason = str(err)
        # The message already starts with "file:line: "; keep only the reason part.
        prefix = f if ln is None else f"{f}:{ln}"
        if reason.startswith(prefix + ": "):
            reason = reason[len(prefix) + 2 :]
        self.skip(f, ln, reason)

    def skip(self, file: str | Path, line: int | None, reason: str) -> None:
        """Record a skip that never raises (by-design skips)."""
        s = Skip(str(file), line, reason)
        self.skipped.append(s)
        log.info("skipped %s", s)

    def warn(self, file: str | Path, line: int | None, message: str) -> None:
        """Record a repair and emit a :class:`CorpusWarning`."""
        s = Skip(str(file), line, message)
        self.warnings.append(s)
        warnings.warn(str(s), CorpusWarning, stacklevel=3)

    def warner(self, file: str | Path, line: int | None = None) -> Callable[[str], None]:
        """A ``warn(message)`` callable bound to one file (for ``clip_events``)."""
        return lambda message: self.warn(file, line, message)
