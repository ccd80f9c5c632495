"""Optional on-disk cache of a parsed corpus (``cache_dir`` of the reader configs).

Parsing a whole IEMOCAP release (10k alignment files, 120 Hz motion capture) takes seconds to
tens of seconds; a sweep reads it once per job. With ``cache_dir`` set, a reader stores the parsed
:class:`Corpus` (audio stays lazy: only paths are stored) under a key made of the reader, its
options and a manifest of every input file's path, size and modification time, so any change
to the corpus or the options reads afresh. Writes are atomic (temp file in the cache folder,
then ``os.replace``); an unreadable cache entry is rebuilt, never trusted.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import pickle
from pathlib import Path
from typing import Any, Callable, Iterable

from dyad.atomic import atomic_write
from dyad.corpus.model import Corpus

log = logging.getLogger("dyad.corpus")

__all__ = ["CACHE_FORMAT", "cached_corpus", "tree_manifest"]

#: Bump when the corpus model or a reader's output changes, to invalidate old entries.
CACHE_FORMAT = 1


def tree_manifest(paths: Iterable[Path], *, exclude: Path | None = None) -> list[tuple[str, int, int]]:
    """``(path, size, mtime_ns)`` of every file under ``paths`` (files or folders), sorted.

    ``exclude`` (the cache folder itself, if it lives inside the corpus) is not walked.
    """
    out: list[tuple[str, int, int]] = []
    skip = os.path.realpath(exclude) if exclude is not None else None

    def walk(p: str) -> None:
        if skip is not None and os.path.realpath(p) == skip:
            return
        try:
            with os.scandir(p) as it:
                for e in it:
                    if e.is_dir(follow_symlinks=True):
                        walk(e.path)
                    elif e.is_file(follow_symlinks=True):
                        st = e.stat()
                        out.append((e.path, st.st_size, st.st_mtime_ns))
        except FileNotFoundError:
            pass

    for p in paths:
        p = Path(p)
        if p.is_dir():
            walk(str(p))
        elif p.is_file():
            st = p.stat()
            out.append((str(p), st.st_size, st.st_mtime_ns))
    return sorted(set(out))


def cached_corpus(
    cache_dir: str | Path | None,
    reader: str,
    options: dict[str, Any],
    inputs: Iterable[Path],
    build: Callable[[], Corpus],
) -> Corpus:
    """Return ``build()``, from the cache when the reader, options and input files are unchanged.

    Args:
        cache_dir: cache folder; ``None`` disables caching.
        reader: reader name (part of the key).
        options: the reader's options (JSON-serialisable; part of the key).
        inputs: files and folders the reader reads (their manifest is part of the key).
        build: reads the corpus.

    Examples:
        >>> corpus = cached_corpus(".dyad_cache/corpus", "iemocap", {"root": root}, [root], lambda: read(root))  # doctest: +SKIP
    """
    if cache_dir is None:
        return build()
    folder = Path(cache_dir)
    manifest = tree_manifest(inputs, exclude=folder)
    blob = json.dumps({"format": CACHE_FORMAT, "reader": reader, "options": options, "manifest": manifest},
                      sort_keys=True, default=str)
    key = hashlib.sha256(blob.encode()).hexdigest()[:24]
    path = folder / f"{reader}-{key}.pkl"
    if path.is_file():
        try:
            with open(path, "rb") as f:
                corpus = pickle.load(f)
            if isinstance(corpus, Corpus):
                corpus.provenance["cache"] = {"path": str(path), "hit": True}
                return corpus
        except Exception as exc:  # a damaged entry is rebuilt, never trusted
            log.warning("corpus cache %s unreadable (%s); reading the corpus afresh", path, exc)
    corpus = build()
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda f: pickle.dump(corpus, f, protocol=pickle.HIGHEST_PROTOCOL))
    corpus.provenance["cache"] = {"path": str(path), "hit": False}
    return corpus
