"""The strict-or-skip policy every reader applies to bad input, and its record.

A reader hands each problem to a :class:`SkipLog`:

- :meth:`SkipLog.bad` for malformed input (a :class:`ParseError`): raised when ``strict``,
  otherwise counted in ``skipped`` and logged;
- :meth:`SkipLog.skip` for things that are skipped by design whatever ``strict`` says (IEMOCAP
  transcription lines that are not utterances, a dialog without motion capture);
- :meth:`SkipLog.warn` for input that was repaired (an interval clipped to the audio end):
  a :class:`CorpusWarning` plus a record in ``warnings``.

``Corpus.skipped`` and ``Corpus.warnings`` are these two lists; ``dyad inspect`` prints them.
A whole dialog dropped in default mode (a truncated or corrupt wav, a broken speakers row)
also emits a :class:`CorpusWarning`, and every read ends with one log line counting the
skips by kind (:func:`log_read_summary`; WARNING level when input was malformed or a dialog
was dropped), so a pipeline run shows what was left out without ``dyad inspect``.
"""

from __future__ import annotations

import logging
import re
import warnings
from collections import Counter
from pathlib import Path
from typing import Any, Callable, Sequence

from dyad.corpus.errors import AudioError, CorpusError, ParseError
from dyad.corpus.model import Corpus, Skip

log = logging.getLogger("dyad.corpus")

__all__ = ["CorpusWarning", "SkipLog", "log_read_summary", "record_read_summary", "skip_kind", "skips_by_kind"]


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
        #: skips that were malformed input (``bad``), as opposed to skips by design
        self.n_malformed = 0
        #: dialogs dropped entirely, id -> reason
        self.dropped: dict[str, str] = {}

    def bad(
        self, err: CorpusError, *, file: str | Path | None = None, line: int | None = None, dropped: str | None = None
    ) -> None:
        """Malformed input: raise ``err`` when strict, else record it as a skip.

        Args:
            err: the error (its message names the file and line).
            file, line: where, for errors that are not a :class:`ParseError`.
            dropped: the dialog this skip drops entirely, if any. A dropped dialog, or any
                unreadable audio (:class:`AudioError`), also emits a :class:`CorpusWarning`:
                losing a whole dialog must not pass as a log line.
        """
        if self.strict:
            raise err
        self.n_malformed += 1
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
        if dropped is not None or isinstance(err, AudioError):
            what = f"dialog {dropped} skipped" if dropped is not None else "skipped"
            if dropped is not None:
                self.dropped[dropped] = reason
            warnings.warn(f"{what}: {err} (strict=true makes this an error)", CorpusWarning, stacklevel=3)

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


_QUOTED = re.compile(r"'[^']*'|\"[^\"]*\"")
_NUMBER = re.compile(r"\d+(?:\.\d+)?")
_DIALOG = re.compile(r"Ses\d{2}[MF]_\S+?(?=[\s:,)]|$)")


def skip_kind(reason: str) -> str:
    """A skip reason with its specifics (dialog ids, quoted values, numbers) removed.

    Examples:
        >>> skip_kind("not an utterance line of Ses01F_impro01 (...): 'M: hi'")
        "not an utterance line of <dialog> (...): '…'"
    """
    r = _DIALOG.sub("<dialog>", reason)
    r = _QUOTED.sub("'…'", r)
    return _NUMBER.sub("N", r)


def skips_by_kind(items: Sequence[Skip]) -> dict[str, int]:
    """Counts of :func:`skip_kind`, most common first."""
    return dict(Counter(skip_kind(s.reason) for s in items).most_common())


def record_read_summary(corpus: Corpus, log: SkipLog) -> Corpus:
    """Store the skip counts of a read in ``corpus.provenance["skips"]`` (kept by the cache)."""
    corpus.provenance["skips"] = {
        "skipped": len(corpus.skipped),
        "malformed": log.n_malformed,
        "dropped_dialogs": dict(log.dropped),
        "warnings": len(corpus.warnings),
        "by_kind": skips_by_kind(corpus.skipped),
    }
    return corpus


def log_read_summary(corpus: Corpus, where: str | Path, *, top: int = 5) -> dict[str, Any]:
    """Log one line saying how many dialogs were read and how many items were skipped, and why.

    WARNING level when input was malformed or a dialog was dropped, INFO otherwise (skips by
    design only, e.g. IEMOCAP's note lines). Returns the counts (``provenance["skips"]``).
    """
    counts = corpus.provenance.get("skips") or {
        "skipped": len(corpus.skipped), "malformed": 0, "dropped_dialogs": {}, "warnings": len(corpus.warnings),
        "by_kind": skips_by_kind(corpus.skipped),
    }
    msg = f"{where}: read {len(corpus.dialogs)} dialogs; skipped {counts['skipped']} items"
    if counts["skipped"]:
        msg += f" ({counts['malformed']} malformed"
        if counts["dropped_dialogs"]:
            msg += f"; dialogs dropped: {', '.join(sorted(counts['dropped_dialogs']))}"
        kinds = list(counts["by_kind"].items())
        shown = "; ".join(f"{n} x {k}" for k, n in kinds[:top])
        more = f"; {len(kinds) - top} more kinds" if len(kinds) > top else ""
        msg += f"): {shown}{more}"
    msg += f"; {counts['warnings']} repairs"
    if counts["skipped"] or counts["warnings"]:
        msg += f". `dyad inspect {where}` lists each with its file and line"
    level = logging.WARNING if counts["malformed"] or counts["dropped_dialogs"] else logging.INFO
    log.log(level, msg)
    return counts
