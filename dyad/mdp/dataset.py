"""The tuple dataset: a memory-mapped TensorDict on disk, keyed and checked by config hash.

Layout of one dataset directory ``<cache_dir>/<hash>/``::

    meta.json, observation.memmap, action.memmap, ..., next/...   tensordict's memmap format
    dyad_meta.json                                                 our metadata (see below)

Rows are ordered by (session, dialog, agent, frame), so every session, dialog and
(dialog, agent) episode is a contiguous row range: a leave-one-session-out test split is a
slice of the memmap (no copy), and so is every episode.

``dyad_meta.json`` holds the config hash and the configs it was computed from, the feature
and action names, the corpus provenance and fingerprint, counts, the id tables (speaker,
role, dialog, session) and the row range of every session and episode. A directory is
published atomically with :func:`dyad.atomic.atomic_dir` (built under ``.<hash>.*.tmp`` in
the same parent, every file fsynced, then renamed in), so a build killed half-way is never
visible; a directory whose metadata does not match the
request is rebuilt, never reused.

Two layers:

- :func:`build_dataset_from_arrays` builds from per-dialog arrays (:class:`DialogArrays`),
  testable without any upstream stage;
- :func:`build_dataset` wires a :class:`~dyad.corpus.model.Corpus` and the feature, reward
  and action-space configs to those arrays through the upstream stages.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import shutil
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch
from filelock import FileLock
from tensordict import TensorDict

from dyad.atomic import atomic_dir
from dyad.mdp import schema
from dyad.mdp.config import DATASET_FIELDS, MdpConfig
from dyad.mdp.tuples import DialogArrays, MdpError, TrackIds, own_action_names, schema_row_spec, track_columns

log = logging.getLogger(__name__)

#: Version of the on-disk layout; a different version on disk is rebuilt.
FORMAT = "dyad.mdp.dataset/1"
META_FILE = "dyad_meta.json"


@dataclass(frozen=True)
class DialogHeader:
    """What the builder must know about a dialog before loading its arrays."""

    dialog: str
    session: str
    speakers: tuple[str, str]
    roles: tuple[str, str]
    n_frames: int
    #: digest of the dialog's arrays (:func:`arrays_fingerprint`), or ``None`` when the
    #: caller identifies the content through ``config`` instead (``build_dataset`` hashes a
    #: corpus fingerprint there, so it need not load every dialog before the cache check).
    fingerprint: str | None = None

    def describe(self) -> dict[str, Any]:
        """What of the header enters the dataset hash."""
        return {"dialog": self.dialog, "session": self.session, "speakers": list(self.speakers),
                "roles": list(self.roles), "n_frames": int(self.n_frames), "fingerprint": self.fingerprint}


#: Rows sampled (evenly strided) from each array for :func:`arrays_fingerprint`.
FINGERPRINT_SAMPLE_ROWS = 64


def arrays_fingerprint(a: DialogArrays) -> str:
    """A cheap digest of a dialog's content: every array's shape and dtype, an evenly strided
    sample of its rows and its float64 sum (one streamed pass, no copy of the arrays).

    Catches changed features, actions or rewards behind an unchanged dialog id; an edit that
    keeps every sum and misses every sampled row would go unseen (pass ``force=True``).

    Examples:
        >>> from dyad.mdp.synthetic import synthetic_dialog
        >>> a = synthetic_dialog("d", "s", n_frames=20, n_features=3)
        >>> b = synthetic_dialog("d", "s", n_frames=20, n_features=3)
        >>> b.rewards[1, 7] += 1.0
        >>> arrays_fingerprint(a) == arrays_fingerprint(a), arrays_fingerprint(a) == arrays_fingerprint(b)
        (True, False)
    """
    h = hashlib.sha256()
    for name, x in (("f0", a.features[0]), ("f1", a.features[1]), ("actions", a.actions), ("rewards", a.rewards)):
        x = np.asarray(x)
        h.update(f"{name}|{x.shape}|{x.dtype.str}|".encode())
        rows = x if x.ndim == 1 else x.reshape(x.shape[0], -1) if name.startswith("f") else x.T
        idx = np.unique(np.linspace(0, rows.shape[0] - 1, num=min(FINGERPRINT_SAMPLE_ROWS, rows.shape[0])).astype(np.int64))
        h.update(np.ascontiguousarray(rows[idx]).tobytes())
        h.update(repr(float(np.sum(x, dtype=np.float64))).encode())
    return h.hexdigest()[:16]


@dataclass
class DyadDataset:
    """A built tuple dataset.

    Attributes:
        td: memory-mapped TensorDict [N] in the schema of :mod:`dyad.mdp.schema`.
        meta: the metadata (see module docstring).
        path: the dataset directory.
        reused: whether it was loaded from an existing directory rather than built now.

    Examples:
        >>> ds = DyadDataset.load(path)                                   # doctest: +SKIP
        >>> ds.td["observation"].shape, ds.action_names                   # doctest: +SKIP
        (torch.Size([2996, 209]), ('none', 'laugh'))
    """

    td: TensorDict
    meta: dict[str, Any]
    path: Path
    reused: bool = False

    @classmethod
    def load(cls, path: str | Path, *, reused: bool = True) -> "DyadDataset":
        """Open a dataset directory (zero-copy: the arrays stay memory-mapped)."""
        path = Path(path)
        meta = read_meta(path)
        if meta is None:
            raise MdpError(f"{path}: not a dyad dataset (no readable {META_FILE})")
        bad = verify_files(path, meta.get("files", {}))
        if bad:
            raise MdpError(f"{path}: damaged dataset files: {bad}")
        # Copy-on-write mapping: an in-place edit of a loaded dataset (say, normalising
        # observations) stays in that process's memory and never reaches the shared cache.
        td = TensorDict.load_memmap(path, mode="r")
        if td.batch_size != torch.Size([meta["counts"]["tuples"]]):
            raise MdpError(f"{path}: {META_FILE} says {meta['counts']['tuples']} tuples, the arrays hold {td.batch_size}")
        return cls(td=td, meta=meta, path=path, reused=reused)

    def __len__(self) -> int:
        return int(self.td.batch_size[0])

    def __repr__(self) -> str:
        c = self.meta["counts"]
        return (
            f"DyadDataset({str(self.path)!r}, tuples={c['tuples']}, dialogs={c['dialogs']}, "
            f"sessions={c['sessions']}, features={self.meta['n_features']}, actions={self.action_names}, "
            f"own_action_state={self.meta.get('own_action_state', False)}, reused={self.reused})"
        )

    @property
    def feature_names(self) -> tuple[str, ...]:
        """Names of the ``observation`` columns (own-action columns last, when on)."""
        return tuple(self.meta["feature_names"])

    @property
    def n_partner_features(self) -> int:
        """How many leading ``observation`` columns are the partner's speech features."""
        return int(self.meta.get("n_partner_features", self.meta["n_features"]))

    @property
    def partner_feature_names(self) -> tuple[str, ...]:
        """Names of the partner's speech features (``feature_names`` without own-action columns)."""
        return self.feature_names[: self.n_partner_features]

    @property
    def action_names(self) -> tuple[str, ...]:
        return tuple(self.meta["action_names"])

    @property
    def n_actions(self) -> int:
        return len(self.meta["action_names"])

    @property
    def tables(self) -> dict[str, list[str]]:
        """Id tables: ``{"speaker": [...], "role": [...], "dialog": [...], "session": [...]}``."""
        return self.meta["tables"]

    @property
    def sessions(self) -> list[str]:
        return list(self.meta["tables"]["session"])

    def session_rows(self, session: str) -> slice:
        """Row range of a session (contiguous by construction)."""
        start, stop = self.meta["session_rows"][session]
        return slice(start, stop)

    def episodes(self) -> list[dict[str, Any]]:
        """One record per (dialog, agent) trajectory: ids and its row range."""
        return [dict(e) for e in self.meta["episodes"]]

    def dialog_arrays(self, dialog: str) -> DialogArrays:
        """The per-dialog arrays of one stored dialog (to replay it in the env).

        Agent ``i``'s trajectory holds its partner's features at frames ``0..T-1`` (the
        observations plus the last next observation), its actions at ``0..T-2`` and its
        rewards at ``1..T-1``. The two values a dataset does not store, the action at the
        last frame and the reward at frame 0, are set to 0: replay never uses them (no
        decision follows the last frame; ``reset`` returns no reward).
        """
        eps = [e for e in self.meta["episodes"] if e["dialog"] == dialog]
        if len(eps) != 2:
            raise KeyError(f"dataset {self.path} has no dialog {dialog!r}")
        eps.sort(key=lambda e: e["agent"])
        T = eps[0]["stop"] - eps[0]["start"] + 1
        feats: list[np.ndarray] = [np.empty(0), np.empty(0)]
        actions = np.zeros((2, T), dtype=np.int64)
        rewards = np.zeros((2, T), dtype=np.float32)
        for e in eps:
            rows = self.td[e["start"] : e["stop"]]
            i = e["agent"]
            F = self.n_partner_features  # drop the own-action columns: they derive from actions
            obs = rows.get(schema.OBSERVATION)[:, :F].numpy()
            last = rows.get(schema.NEXT_OBSERVATION)[-1:, :F].numpy()
            feats[1 - i] = np.concatenate([obs, last])  # agent i observes speaker 1 - i
            actions[i, :-1] = rows.get(schema.ACTION).numpy()
            rewards[i, 1:] = rows.get(schema.REWARD)[:, 0].numpy()
        return DialogArrays(
            dialog=dialog, session=eps[0]["session"], speakers=(eps[0]["speaker"], eps[1]["speaker"]),
            roles=(eps[0]["role"], eps[1]["role"]), features=(feats[0], feats[1]), actions=actions,
            rewards=rewards, hop_s=float(self.meta["hop_s"]),
        )

    def index_of(self, table: str, name: str) -> int:
        """Integer id of ``name`` in ``table`` ("speaker", "role", "dialog", "session")."""
        try:
            return self.meta["tables"][table].index(name)
        except ValueError:
            raise KeyError(f"no {table} {name!r}; known: {self.meta['tables'][table]}") from None


# ---------------------------------------------------------------------------------------
# hashing and metadata


def plain(obj: Any) -> Any:
    """Turn a config (dataclass, OmegaConf node, mapping, path, enum) into plain JSON data."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf

        if isinstance(obj, (DictConfig, ListConfig)):
            return plain(OmegaConf.to_container(obj, resolve=True))
    except ImportError:  # pragma: no cover
        pass
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    if hasattr(type(obj), "__members__") and hasattr(obj, "value"):
        return obj.value
    return obj


def stable_hash(obj: Any, length: int = 16) -> str:
    """Hex digest of canonical JSON (sorted keys): the same values give the same hash."""
    blob = json.dumps(plain(obj), sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:length]


def mdp_dataset_config(mdp: MdpConfig) -> dict[str, Any]:
    """The fields of :class:`MdpConfig` that change stored tuples (and so the hash)."""
    return {name: getattr(mdp, name) for name in DATASET_FIELDS}


def read_meta(path: Path) -> dict[str, Any] | None:
    try:
        with open(path / META_FILE) as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


#: Bytes read at each end of a memmap file for its integrity digest.
_DIGEST_BLOCK = 1 << 16


def file_digest(path: Path) -> dict[str, Any]:
    """Size plus a digest of the first and last 64 KiB: catches truncated, extended or
    rewritten files without reading gigabytes on every load."""
    size = path.stat().st_size
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        h.update(fh.read(_DIGEST_BLOCK))
        if size > _DIGEST_BLOCK:
            fh.seek(max(_DIGEST_BLOCK, size - _DIGEST_BLOCK))
            h.update(fh.read(_DIGEST_BLOCK))
    return {"size": size, "ends_sha256": h.hexdigest()[:16]}


def verify_files(path: Path, expected: Mapping[str, Any]) -> list[str]:
    """Relative paths of the memmap files that are missing or differ from the metadata."""
    if not expected:
        return ["(no file table in the metadata)"]
    bad = []
    for rel, want in expected.items():
        f = path / rel
        try:
            if file_digest(f) != want:
                bad.append(rel)
        except OSError:
            bad.append(rel)
    return bad


def _mismatch(meta: Mapping[str, Any] | None, expected: Mapping[str, Any]) -> str | None:
    """Why a stored dataset cannot be reused for ``expected`` (``None`` if it can)."""
    if meta is None:
        return "no readable metadata"
    for key, value in expected.items():
        if plain(meta.get(key)) != plain(value):
            return f"metadata {key!r} differs"
    return None


# ---------------------------------------------------------------------------------------
# the core builder


def build_dataset_from_arrays(
    arrays: Sequence[DialogArrays] | None = None,
    *,
    headers: Sequence[DialogHeader] | None = None,
    load: Callable[[int], DialogArrays] | None = None,
    feature_names: Sequence[str],
    action_names: Sequence[str],
    mdp: MdpConfig | None = None,
    cache_dir: str | Path | None = None,
    config: Mapping[str, Any] | None = None,
    provenance: Mapping[str, Any] | None = None,
    force: bool = False,
) -> DyadDataset:
    """Build (or reuse) a dataset from per-dialog arrays.

    Either pass ``arrays`` (all in memory or memory-mapped), or ``headers`` plus a
    ``load(i) -> DialogArrays`` callback so that only one dialog is loaded at a time.

    Args:
        arrays: the dialogs.
        headers: per-dialog header (ids, roles, frame count, optional content fingerprint), in
            any order; all of it is hashed. Without a fingerprint, ``config`` must identify the
            content (``build_dataset`` puts a corpus fingerprint there).
        load: loads dialog ``i`` of ``headers``.
        feature_names: names of the F feature columns.
        action_names: the action space's names (index 0 = "none").
        mdp: MDP config (own-action state, cache dir, chunking).
        cache_dir: where datasets live (default ``mdp.cache_dir``).
        config: everything else that determines the tuples (feature/reward/action configs,
            corpus fingerprint); hashed together with the dataset fields of ``mdp``.
        provenance: the corpus provenance, stored in the metadata (not hashed separately).
        force: rebuild even if a matching dataset exists.

    Returns:
        The dataset; ``reused`` tells whether an existing directory was opened.

    Examples:
        >>> ds = build_dataset_from_arrays([arrays], feature_names=names,      # doctest: +SKIP
        ...                                action_names=("none", "laugh"), cache_dir="/tmp/ds")
    """
    mdp = mdp or MdpConfig()
    if arrays is not None:
        if headers is not None or load is not None:
            raise ValueError("pass either arrays or headers+load, not both")
        seq = list(arrays)
        headers = [DialogHeader(a.dialog, a.session, a.speakers, a.roles, a.n_frames, arrays_fingerprint(a))
                   for a in seq]
        load = seq.__getitem__
    if headers is None or load is None:
        raise ValueError("build_dataset_from_arrays needs arrays, or headers and load")
    if not headers:
        raise MdpError("no dialogs to build a dataset from")
    ids = [h.dialog for h in headers]
    if len(set(ids)) != len(ids):
        dup = sorted({d for d in ids if ids.count(d) > 1})
        raise MdpError(f"duplicate dialog ids: {dup}")
    for h in headers:
        if h.n_frames < 2:
            raise MdpError(
                f"dialog {h.dialog!r} (session {h.session!r}): needs at least 2 frames, has {h.n_frames}"
            )

    expected = {
        "format": FORMAT,
        "config": {"mdp": mdp_dataset_config(mdp), **plain(dict(config or {}))},
        # the names of the observation columns: the partner's features, then (option on)
        # the own-action columns, so that ``feature_names`` always describes ``observation``
        "feature_names": list(feature_names)
        + (own_action_names(action_names) if mdp.own_action_state else []),
        "n_partner_features": len(feature_names),
        "action_names": list(action_names),
        # every header field (ids, session, speakers, roles, frame count, content digest):
        # a changed dialog behind an unchanged id gives another hash, never a silent reuse
        "dialogs": [h.describe() for h in sorted(headers, key=lambda h: h.dialog)],
    }
    digest = stable_hash(expected)
    expected["config_hash"] = digest
    root = Path(cache_dir if cache_dir is not None else mdp.cache_dir)
    root.mkdir(parents=True, exist_ok=True)
    final = root / digest
    if mdp.orphan_max_age_h is not None:
        remove_orphans(root, mdp.orphan_max_age_h * 3600.0)
    with FileLock(str(root / f"{digest}.lock")):
        if final.exists() and not force:
            why = _mismatch(read_meta(final), expected)
            if why is None:
                try:
                    return DyadDataset.load(final, reused=True)
                except Exception as exc:  # unreadable arrays: rebuild rather than fail later
                    why = f"arrays unreadable ({exc})"
            log.warning("dataset %s does not match the request (%s): rebuilding", final, why)
        # dyad.atomic.atomic_dir: built in ``.<hash>.*.tmp`` next to ``final`` (every file
        # fsynced by ``_write``), renamed in (a stale ``final`` moved aside first, deleted
        # after), the parent fsynced; an exception removes the temporary folder.
        with atomic_dir(final, durable=True) as tmp:
            # mkdtemp makes the folder private (0700): give it the cache root's permissions,
            # so a cache shared by a group stays readable after the rename
            os.chmod(tmp, stat.S_IMODE(root.stat().st_mode))
            meta = _write(tmp, headers, load, expected, mdp, provenance or {})
    ds = DyadDataset.load(final, reused=False)
    assert ds.meta["config_hash"] == meta["config_hash"]
    return ds


def _is_build_leftover(name: str) -> bool:
    """A folder name a dataset build can leave behind when killed: :func:`dyad.atomic.atomic_dir`'s
    ``.<hash>.*.tmp`` / ``.<hash>.*.old``, or this module's former ``.tmp-*`` / ``.stale-*``."""
    return name.startswith((".tmp-", ".stale-")) or (name.startswith(".") and name.endswith((".tmp", ".old")))


def remove_orphans(root: Path, max_age_s: float, *, now: float | None = None) -> list[str]:
    """Delete build leftovers under ``root`` unchanged for ``max_age_s``: the ``.<hash>.*.tmp``
    and ``.<hash>.*.old`` folders of :func:`dyad.atomic.atomic_dir` (and ``.tmp-*`` /
    ``.stale-*`` of earlier versions).

    A build that is killed (SIGKILL, power loss) cannot remove its temporary directory, and
    those can be gigabytes. A live build creates all its files when it starts and then only
    writes into them, so its directory's mtime stays at the start; the age is taken as the
    newest mtime of the directory and its files, so only a directory nobody has touched for
    ``max_age_s`` is deleted. Returns the names removed.
    """
    import time

    now = time.time() if now is None else now
    removed = []
    for entry in root.iterdir():
        if not _is_build_leftover(entry.name) or not entry.is_dir():
            continue
        try:
            newest = max([entry.stat().st_mtime] + [p.stat().st_mtime for p in entry.rglob("*")])
        except OSError:  # vanished meanwhile (its build finished or another cleaner got it)
            continue
        if now - newest > max_age_s:
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry.name)
            log.warning("removed orphaned dataset build %s (unchanged for %.1f h)", entry, (now - newest) / 3600)
    return removed


def id_tables(headers: Sequence[DialogHeader]) -> dict[str, list[str]]:
    """The id tables of a set of dialogs: sorted speakers, roles, sessions; dialogs as given."""
    return {
        "speaker": sorted({s for h in headers for s in h.speakers}),
        "role": sorted({r for h in headers for r in h.roles}),
        "dialog": [h.dialog for h in headers],
        "session": sorted({h.session for h in headers}),
    }


def _write(
    tmp: Path,
    headers: Sequence[DialogHeader],
    load: Callable[[int], DialogArrays],
    expected: Mapping[str, Any],
    mdp: MdpConfig,
    provenance: Mapping[str, Any],
) -> dict[str, Any]:
    order = sorted(range(len(headers)), key=lambda i: (headers[i].session, headers[i].dialog))
    sorted_headers = [headers[i] for i in order]
    tables = id_tables(sorted_headers)
    index = {name: {v: k for k, v in enumerate(vals)} for name, vals in tables.items()}
    n_features = int(expected["n_partner_features"])  # columns of each speaker's own features
    n_actions = len(expected["action_names"])
    n_total = sum(2 * (h.n_frames - 1) for h in sorted_headers)

    row = schema_row_spec(n_features, own_action=mdp.own_action_state, n_actions=n_actions)
    # memmap_like on a zero-stride expansion creates the (sparse) files without allocating.
    created = row.expand(n_total).memmap_like(tmp, num_threads=0)
    files = {key: Path(created.get(key).filename) for key in created.keys(True, True)}
    row_bytes = {key: int(np.prod(row.get(key).shape, dtype=np.int64)) * row.get(key).element_size() for key in files}
    dtypes = {key: row.get(key).numpy().dtype for key in files}
    del created  # unmap: the rows are written with pwrite so they never count against RSS

    fds = {key: os.open(path, os.O_WRONLY) for key, path in files.items()}
    episodes: list[dict[str, Any]] = []
    session_rows: dict[str, list[int]] = {}
    action_counts = np.zeros(n_actions, dtype=np.int64)
    reward_sum = 0.0
    cursor = 0
    hop: float | None = None
    try:
        for k, i in enumerate(order):
            h = headers[i]
            arrays = load(i)
            _check_matches(arrays, h, n_features, n_actions)
            if hop is None:
                hop = float(arrays.hop_s)
            elif not np.isclose(hop, arrays.hop_s):
                raise MdpError(f"dialog {h.dialog!r}: hop {arrays.hop_s} s differs from the corpus' {hop} s")
            for agent in (0, 1):
                ids = TrackIds(
                    agent=agent,
                    speaker=index["speaker"][h.speakers[agent]],
                    role=index["role"][h.roles[agent]],
                    dialog=k,
                    session=index["session"][h.session],
                    episode=2 * k + agent,
                )
                n = h.n_frames - 1
                episodes.append(
                    {
                        "episode": ids.episode, "dialog": h.dialog, "session": h.session, "agent": agent,
                        "speaker": h.speakers[agent], "role": h.roles[agent], "start": cursor, "stop": cursor + n,
                    }
                )
                for lo in range(0, n, mdp.build_chunk_frames):
                    hi = min(n, lo + mdp.build_chunk_frames)
                    cols = track_columns(
                        arrays, agent, ids, own_action=mdp.own_action_state, n_actions=n_actions,
                        max_run_s=mdp.own_action_max_run_s, rows=slice(lo, hi),
                    )
                    for key, fd in fds.items():
                        buf = np.ascontiguousarray(cols[key], dtype=dtypes[key])
                        os.pwrite(fd, buf.data, (cursor + lo) * row_bytes[key])
                    action_counts += np.bincount(cols[schema.ACTION], minlength=n_actions)[:n_actions]
                    reward_sum += float(cols[schema.REWARD].sum(dtype=np.float64))
                cursor += n
            span = session_rows.setdefault(h.session, [cursor - 2 * (h.n_frames - 1), cursor])
            span[1] = cursor
        for fd in fds.values():
            os.fsync(fd)
    finally:
        for fd in fds.values():
            os.close(fd)
    assert cursor == n_total

    meta = dict(expected)
    meta.update(
        {
            "provenance": plain(dict(provenance)),
            "hop_s": hop,
            "n_features": len(expected["feature_names"]),  # observation width
            "n_actions": n_actions,
            "own_action_state": bool(mdp.own_action_state),
            "tables": tables,
            "session_rows": session_rows,
            "episodes": episodes,
            "counts": {
                "tuples": n_total,
                "dialogs": len(sorted_headers),
                "episodes": len(episodes),
                "sessions": len(tables["session"]),
                "speakers": len(tables["speaker"]),
                "frames": int(sum(h.n_frames for h in sorted_headers)),
                "actions": {name: int(c) for name, c in zip(expected["action_names"], action_counts)},
                "tuples_per_session": {s: b - a for s, (a, b) in session_rows.items()},
                "mean_reward": reward_sum / max(n_total, 1),
            },
        }
    )
    meta["files"] = {str(p.relative_to(tmp)): file_digest(p) for p in sorted(files.values())}
    with open(tmp / META_FILE, "w") as fh:
        json.dump(meta, fh, indent=1, sort_keys=True)
        fh.flush()
        os.fsync(fh.fileno())
    return meta


def _check_matches(a: DialogArrays, h: DialogHeader, n_features: int, n_actions: int) -> None:
    where = f"dialog {h.dialog!r} (session {h.session!r})"
    if a.dialog != h.dialog:
        raise MdpError(f"{where}: loader returned dialog {a.dialog!r}")
    if a.n_frames != h.n_frames:
        raise MdpError(f"{where}: expected {h.n_frames} frames, the arrays have {a.n_frames}")
    if a.n_features != n_features:
        raise MdpError(f"{where}: features have {a.n_features} columns, the feature names list {n_features}")
    top = int(a.actions.max())
    if top >= n_actions:
        raise MdpError(f"{where}: action label {top} outside the {n_actions}-action space")
