"""Registry of corpus readers, selected by config (``corpus.reader``)."""

from __future__ import annotations

from typing import Any, Callable

from dyad.corpus.model import Corpus

Reader = Callable[..., Corpus]
_READERS: dict[str, Reader] = {}


def register_reader(name: str) -> Callable[[Reader], Reader]:
    """Register ``fn(**options) -> Corpus`` under ``name``."""

    def deco(fn: Reader) -> Reader:
        if name in _READERS and _READERS[name] is not fn:
            raise ValueError(f"a corpus reader named {name!r} is already registered")
        _READERS[name] = fn
        return fn

    return deco


def available_readers() -> list[str]:
    _load_builtin()
    return sorted(_READERS)


def read_corpus(name: str, **options: Any) -> Corpus:
    """Read a corpus with the reader registered as ``name``."""
    _load_builtin()
    try:
        reader = _READERS[name]
    except KeyError:
        raise ValueError(f"unknown corpus reader {name!r}; known: {', '.join(sorted(_READERS))}") from None
    return reader(**options)


def _load_builtin() -> None:
    # Imported lazily so that `import dyad` stays cheap; each module registers itself.
    import importlib

    for mod in ("dyad.corpus.generic", "dyad.corpus.iemocap", "dyad.simulate.reader"):
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:  # a reader still being written must not break the others
            # Missing = the module or one of its parent packages (dyad.simulate) is absent.
            if exc.name is None or not (mod == exc.name or mod.startswith(exc.name + ".")):
                raise
