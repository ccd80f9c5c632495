"""Which reader a corpus folder needs, decided from its layout alone (no reader is imported).

``dyad inspect PATH`` uses :func:`detect_reader`; it only looks at file names, so it works
(and stays fast) even when a reader's module or its optional dependencies are broken.

Examples:
    >>> detect_reader("/data/IEMOCAP_full_release")  # doctest: +SKIP
    'iemocap'
"""

from __future__ import annotations

import re
from pathlib import Path

from dyad.corpus.errors import CorpusError

__all__ = ["SESSION_RE", "detect_reader", "is_generic_root", "is_iemocap_root", "is_simulated_root"]

#: An IEMOCAP session folder name.
SESSION_RE = re.compile(r"^Session(\d+)$")


def is_iemocap_root(path: str | Path) -> bool:
    """True if ``path`` is an IEMOCAP release folder or one of its ``Session<k>`` folders."""
    p = Path(path)
    candidates = [p] if SESSION_RE.match(p.name) else [c for c in p.glob("Session*") if SESSION_RE.match(c.name)]
    return any((c / "dialog" / "transcriptions").is_dir() for c in candidates)


def is_generic_root(path: str | Path) -> bool:
    """True if ``path`` holds a generic-layout speakers table."""
    p = Path(path)
    return (p / "speakers.tsv").is_file() or (p / "speakers.csv").is_file()


def is_simulated_root(path: str | Path) -> bool:
    """True if ``path`` is a simulated corpus: either layout plus ``sim/`` and ``corpus.json``."""
    p = Path(path)
    return (is_generic_root(p) or is_iemocap_root(p)) and (p / "sim").is_dir() and (p / "corpus.json").is_file()


def detect_reader(path: str | Path) -> str:
    """The reader for a folder: ``simulated``, ``iemocap`` or ``generic``.

    A simulated corpus falls back to the reader of its layout when the ``simulated`` reader
    does not load (only that reader's module is tried).

    Raises:
        CorpusError: the path is not a folder or matches no known layout.
    """
    from dyad.corpus.registry import load_reader

    p = Path(path)
    if not p.is_dir():
        raise CorpusError(f"{p}: not a folder")
    if is_simulated_root(p) and load_reader("simulated", required=False) is not None:
        return "simulated"
    if is_iemocap_root(p):
        return "iemocap"
    if is_generic_root(p):
        return "generic"
    raise CorpusError(
        f"{p}: unknown corpus layout: expected an IEMOCAP release (Session1/dialog/transcriptions/) "
        "or a generic corpus (speakers.tsv); pass --reader to choose one"
    )
