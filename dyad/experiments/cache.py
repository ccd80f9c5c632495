"""Artifacts cached by config hash, safe under parallel sweeps.

A sweep (``dyad run -m ...``) runs many jobs that need the same simulated corpus, the same
features, the same dataset and the same behaviour-policy index. They are built once, keyed by
the hash of the config that determines them, and every later job reuses them.

Two mechanisms keep parallel jobs (joblib workers, SLURM array tasks on a shared filesystem)
from corrupting each other's work:

- a per-key lock file (``filelock``): the first job to ask for a key builds it while the
  others wait, then they find it complete;
- atomic publication: an artifact is built in a temporary directory (or file) next to its
  final place and moved there with ``os.replace`` only once complete, followed by a
  ``_complete.json`` marker. A job killed mid-build leaves only a ``.tmp-*`` directory that
  the next builder removes; a half-written artifact is never visible under its final name.

Examples:
    >>> cache = ArtifactCache("/tmp/dyad-cache")                       # doctest: +SKIP
    >>> key = config_hash({"sessions": 5, "minutes": 12})              # doctest: +SKIP
    >>> root = cache.get_or_build("corpus", key, lambda tmp: write_corpus(tmp))  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, TypeVar

from filelock import FileLock

from dyad import atomic

T = TypeVar("T")

#: Name of the marker written inside a directory artifact once it is complete.
COMPLETE_MARKER = "_complete.json"


def to_plain(obj: Any) -> Any:
    """Turn a config (dataclass, OmegaConf node, mapping, sequence, path) into plain JSON data."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(obj, (DictConfig, ListConfig)):
            return to_plain(OmegaConf.to_container(obj, resolve=True, enum_to_str=True))
    except ImportError:  # pragma: no cover - omegaconf is a hard dependency
        pass
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "value") and type(obj).__module__ != "builtins" and hasattr(type(obj), "__members__"):
        return obj.value  # an Enum
    return obj


def config_hash(*parts: Any, length: int = 16) -> str:
    """Stable hex digest of one or more configs.

    The hash depends only on the values (canonical JSON, sorted keys), never on object
    identity or key order, so two jobs that resolve to the same config get the same key.

    Args:
        *parts: configs (dataclasses, OmegaConf nodes, dicts, scalars), hashed together in order.
        length: number of hex characters kept.

    Examples:
        >>> config_hash({"a": 1, "b": [1, 2]}) == config_hash({"b": [1, 2], "a": 1})
        True
        >>> len(config_hash("x", length=8))
        8
    """
    blob = json.dumps([to_plain(p) for p in parts], sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()[:length]


class ArtifactCache:
    """A directory of artifacts keyed by ``(kind, config hash)``.

    Layout: ``ROOT/<kind>/<key>/`` for directory artifacts (with ``_complete.json``),
    ``ROOT/<kind>/<key>.<suffix>`` for file artifacts, ``ROOT/<kind>/<key>.lock`` for locks.

    Args:
        root: cache directory (created on demand). Share it between jobs of a sweep; on a
            cluster put it on a filesystem every node sees.
        lock_timeout_s: how long a job waits for another job's build before giving up with
            an error naming the lock (``-1`` waits forever).
    """

    def __init__(self, root: str | os.PathLike[str], *, lock_timeout_s: float = -1) -> None:
        self.root = Path(root).expanduser().resolve()
        self.lock_timeout_s = lock_timeout_s

    def dir(self, kind: str) -> Path:
        d = self.root / kind
        d.mkdir(parents=True, exist_ok=True)
        return d

    def path(self, kind: str, key: str, suffix: str = "") -> Path:
        """Final location of an artifact (which may not exist yet)."""
        return self.dir(kind) / f"{key}{suffix}"

    @contextmanager
    def lock(self, kind: str, key: str) -> Iterator[None]:
        """Hold the build lock of ``(kind, key)``.

        Use it around a stage that caches by itself (for example ``build_dataset(cache_dir=...)``)
        so that two parallel jobs never build the same entry at once.
        """
        lock_path = self.dir(kind) / f"{key}.lock"
        lock = FileLock(str(lock_path), timeout=self.lock_timeout_s)
        try:
            lock.acquire()
        except TimeoutError as exc:  # filelock.Timeout subclasses TimeoutError
            raise TimeoutError(
                f"waited {self.lock_timeout_s} s for the cache lock {lock_path}; another job is "
                "building this artifact (or died holding the lock on a filesystem without "
                "lock cleanup: remove the .lock file if no job is running)"
            ) from exc
        try:
            yield
        finally:
            lock.release()

    def is_complete(self, kind: str, key: str) -> bool:
        return (self.path(kind, key) / COMPLETE_MARKER).is_file()

    def get_or_build(
        self,
        kind: str,
        key: str,
        build: Callable[[Path], None],
        *,
        meta: Any = None,
    ) -> Path:
        """Return the directory of ``(kind, key)``, building it once if needed.

        Args:
            kind: artifact family, e.g. ``"corpus"``.
            key: its config hash (see :func:`config_hash`).
            build: ``build(tmp_dir)`` writes the artifact into ``tmp_dir`` (which exists and
                is empty). It is moved to the final place only when ``build`` returns.
            meta: JSON-able description stored in the completion marker (the config that
                produced it), for humans inspecting the cache.

        Returns:
            The final directory, complete.
        """
        final = self.path(kind, key)
        if self.is_complete(kind, key):
            return final
        with self.lock(kind, key):
            if self.is_complete(kind, key):  # built by another job while we waited
                return final
            self._remove_stale(kind, key)
            tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{key}-", dir=self.dir(kind)))
            try:
                build(tmp)
                _write_json_atomic(tmp / COMPLETE_MARKER, {"kind": kind, "key": key, "meta": to_plain(meta), "built_at": time.time()})
                if final.exists():
                    shutil.rmtree(final)
                os.replace(tmp, final)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
        return final

    def get_or_compute(
        self,
        kind: str,
        key: str,
        compute: Callable[[], T],
        *,
        save: Callable[[T, Path], None],
        load: Callable[[Path], T],
        suffix: str,
    ) -> T:
        """Return a value cached as one file, computing and saving it once if needed.

        ``save(value, tmp_path)`` writes to a temporary path in the same directory that is
        then renamed onto ``ROOT/<kind>/<key><suffix>`` (atomic on POSIX filesystems).
        """
        final = self.path(kind, key, suffix)
        if final.is_file():
            return load(final)
        with self.lock(kind, key):
            if final.is_file():
                return load(final)
            value = compute()
            with atomic.atomic_path(final, suffix=suffix) as tmp:
                save(value, tmp)
        return value

    def _remove_stale(self, kind: str, key: str) -> None:
        # Called with the lock held: leftovers of a build that died are ours to clean.
        d = self.dir(kind)
        # ".tmp-<key>-*" are folder builds; ".<key><suffix>.*" are file writes (dyad.atomic)
        for p in [*d.glob(f".tmp-{key}-*"), *d.glob(f".{key}.*")]:
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)
        final = self.path(kind, key)
        if final.exists() and not (final / COMPLETE_MARKER).is_file():
            shutil.rmtree(final, ignore_errors=True)


def _write_json_atomic(path: Path, data: Any) -> None:
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=True, default=str))


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` via a temp file in the same directory and ``os.replace``."""
    atomic.write_text_atomic(path, text)


def write_json_atomic(path: str | os.PathLike[str], data: Any) -> None:
    """Atomically write ``data`` as indented JSON (NaN/inf written as JSON ``null``-safe strings)."""
    write_text_atomic(path, json.dumps(_json_safe(to_plain(data)), indent=2, sort_keys=False))


def _json_safe(obj: Any) -> Any:
    import math

    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_json_safe(v) for v in obj]
    try:
        import numpy as np

        if isinstance(obj, np.generic):
            return _json_safe(obj.item())
        if isinstance(obj, np.ndarray):
            return _json_safe(obj.tolist())
    except ImportError:  # pragma: no cover
        pass
    return obj
