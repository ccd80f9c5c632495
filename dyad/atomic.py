"""Atomic file publication, shared by every stage that writes a cache, a corpus or a checkpoint.

A file is written to a temporary name in the destination's own folder (so the final
``os.replace`` is a same-filesystem rename, which POSIX makes atomic) and moved into place only
once it is complete. A crash, a kill or an exception therefore leaves either the old file or the
new one, never a truncated one, and no temporary file is left behind on an exception.

Examples:
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> write_text_atomic(d / "a.txt", "hello").read_text()
    'hello'
    >>> with atomic_path(d / "b.bin") as tmp:
    ...     _ = tmp.write_bytes(b"xy")
    >>> (d / "b.bin").read_bytes()
    b'xy'
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO, Callable, Iterator

__all__ = ["atomic_path", "atomic_dir", "atomic_write", "write_text_atomic", "write_json_atomic"]


def _fsync_dir(folder: Path) -> None:
    # The rename itself is durable only once the folder entry is flushed; not every
    # filesystem lets a folder be opened, so this is best effort.
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: str | os.PathLike[str], *, suffix: str = ".tmp", durable: bool = False) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on a clean exit, rename it over ``path``.

    For writers that want a file name rather than a handle (``soundfile``, ``savefig``, zip).

    Args:
        path: the destination; its parent folders are created.
        suffix: the temporary name's suffix; some writers pick the format from it.
        durable: also fsync the temporary file and the folder (for checkpoints and caches that
            must survive a power cut, not only a crash of this process).

    Examples:
        >>> import tempfile, pathlib
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "x.txt"
        >>> with atomic_path(p) as tmp:
        ...     _ = tmp.write_text("1")
        >>> p.read_text()
        '1'
    """
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=suffix, dir=dest.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        if durable:
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, dest)
        if durable:
            _fsync_dir(dest.parent)
    finally:
        tmp.unlink(missing_ok=True)


@contextmanager
def atomic_dir(path: str | os.PathLike[str], *, durable: bool = False) -> Iterator[Path]:
    """Yield an empty temporary folder next to ``path``; on a clean exit it becomes ``path``.

    An existing ``path`` is moved aside first and deleted only after the new folder is in
    place, so readers see the old tree or the new one; on an exception the temporary folder
    is removed and ``path`` is untouched. For trees such as a written corpus.

    The temporary folder is named ``.<name>.<random>.tmp`` and the old tree is moved into
    ``.<name>.<random>.old/`` before it is deleted: a process killed outright can leave
    either behind, and a cache may sweep such names (``dyad.mdp.dataset.remove_orphans``).

    Args:
        path: the destination folder; its parent folders are created.
        durable: also fsync the parent folder after the rename (the files inside are the
            caller's to fsync, as it writes them), for caches that must survive a power cut.

    Examples:
        >>> import tempfile, pathlib
        >>> out = pathlib.Path(tempfile.mkdtemp()) / "corpus"
        >>> with atomic_dir(out) as tmp:
        ...     _ = (tmp / "a.txt").write_text("1")
        >>> sorted(x.name for x in out.iterdir())
        ['a.txt']
    """
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent))
    try:
        yield tmp
        if dest.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".old", dir=dest.parent))
            os.replace(dest, old / dest.name)
            os.replace(tmp, dest)
            if durable:
                _fsync_dir(dest.parent)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, dest)
            if durable:
                _fsync_dir(dest.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def atomic_write(path: str | os.PathLike[str], write: Callable[[BinaryIO], object], *,
                 durable: bool = True) -> Path:
    """Call ``write(fh)`` on a binary handle to a temporary file, then publish it as ``path``.

    Args:
        path: the destination; its parent folders are created.
        write: writes the whole content to the handle it is given.
        durable: fsync the file and its folder before returning.

    Returns:
        The destination path.

    Examples:
        >>> import tempfile, pathlib, pickle
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "c.pkl"
        >>> _ = atomic_write(p, lambda fh: pickle.dump({"a": 1}, fh))
        >>> pickle.loads(p.read_bytes())
        {'a': 1}
    """
    dest = Path(path)
    with atomic_path(dest, durable=False) as tmp:
        with open(tmp, "wb") as fh:
            write(fh)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
    if durable:
        _fsync_dir(dest.parent)
    return dest


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Atomically write ``text`` (UTF-8) to ``path`` and return the path."""
    return atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))


def write_json_atomic(path: str | os.PathLike[str], data: Any, **dumps_kwargs: Any) -> Path:
    """Atomically write ``json.dumps(data, **dumps_kwargs)`` to ``path`` and return the path."""
    return write_text_atomic(path, json.dumps(data, **dumps_kwargs))
