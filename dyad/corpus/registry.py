"""Registry of corpus readers, selected by config (``corpus.reader``).

The built-in readers are imported on demand, one at a time: asking for ``iemocap`` imports
only ``dyad.corpus.iemocap``. A reader module that fails to import (a sibling stage being
edited, a missing optional dependency) therefore never breaks another reader; asking for
that reader raises a :class:`~dyad.corpus.errors.CorpusError` naming the module and the
cause, and :func:`available_readers` leaves it out.

Examples:
    >>> "generic" in available_readers()
    True
    >>> corpus = read_corpus("generic", root="my_corpus")  # doctest: +SKIP
"""

from __future__ import annotations

import importlib
import logging
from typing import Any, Callable

from dyad.corpus.errors import CorpusError
from dyad.corpus.model import Corpus

__all__ = ["BUILTIN_READERS", "available_readers", "load_reader", "read_corpus", "reader_error", "register_reader"]

log = logging.getLogger("dyad.corpus")

Reader = Callable[..., Corpus]
_READERS: dict[str, Reader] = {}

#: Built-in reader name -> the module whose import registers it.
BUILTIN_READERS: dict[str, str] = {
    "generic": "dyad.corpus.generic",
    "iemocap": "dyad.corpus.iemocap",
    "simulated": "dyad.simulate.reader",
}

#: Built-in readers whose module failed to import: name -> the exception.
_FAILED: dict[str, BaseException] = {}


def register_reader(name: str) -> Callable[[Reader], Reader]:
    """Register ``fn(**options) -> Corpus`` under ``name``."""

    def deco(fn: Reader) -> Reader:
        if name in _READERS and _READERS[name] is not fn:
            raise ValueError(f"a corpus reader named {name!r} is already registered")
        _READERS[name] = fn
        return fn

    return deco


def _import_builtin(name: str) -> None:
    """Import the module of built-in reader ``name``; remember (not raise) a failure."""
    module = BUILTIN_READERS[name]
    try:
        importlib.import_module(module)
    except Exception as exc:  # ImportError, or a SyntaxError/NameError of a module mid-edit
        _FAILED[name] = exc
        log.debug("corpus reader %r unavailable: importing %s failed: %r", name, module, exc)
    else:
        _FAILED.pop(name, None)


def reader_error(name: str) -> BaseException | None:
    """Why built-in reader ``name`` could not be loaded (``None`` if it loads)."""
    load_reader(name, required=False)
    return _FAILED.get(name)


def load_reader(name: str, *, required: bool = True) -> Reader | None:
    """The reader registered as ``name``, importing only its own module if needed.

    Args:
        name: reader name.
        required: raise when the reader is unknown or does not load (else return ``None``).

    Raises:
        CorpusError: ``name`` is unknown, or its module fails to import (the message names
            the module and the cause).
    """
    if name not in _READERS and name in BUILTIN_READERS:
        _import_builtin(name)
    reader = _READERS.get(name)
    if reader is None and required:
        if name in _FAILED:
            exc = _FAILED[name]
            raise CorpusError(
                f"corpus reader {name!r} is unavailable: importing {BUILTIN_READERS[name]} failed "
                f"({type(exc).__name__}: {exc})"
            ) from exc
        known = sorted(set(_READERS) | set(BUILTIN_READERS))
        raise CorpusError(f"unknown corpus reader {name!r}; known: {', '.join(known)}")
    return reader


def available_readers() -> list[str]:
    """Names of the readers that load (registered ones plus built-ins that import)."""
    for name in BUILTIN_READERS:
        if name not in _READERS:
            _import_builtin(name)
    return sorted(_READERS)


def read_corpus(name: str, **options: Any) -> Corpus:
    """Read a corpus with the reader registered as ``name``.

    Args:
        name: ``"generic"``, ``"iemocap"``, ``"simulated"`` or a plugin's reader.
        **options: the reader's keyword arguments (``root``, ``strict``, ...).

    Raises:
        CorpusError: unknown or unavailable reader, or bad input (see the reader).
    """
    reader = load_reader(name)
    assert reader is not None
    return reader(**options)
