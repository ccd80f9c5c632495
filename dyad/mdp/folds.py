r"""Leave-one-session-out folds, per-agent views and train-only normalisation.

Sessions (sorted) are split into ``n_folds`` contiguous groups; fold ``k`` tests on group
``k`` and trains on the rest. With as many sessions as folds (IEMOCAP's 5 sessions, the
simulated default) each fold holds out exactly one session. Because the dataset stores rows
in session order, the test part is one slice of the memmap and the training part one or two
slices: nothing is copied when a fold is loaded.

Which access copies:

- zero-copy for every fold: ``Fold.test``, ``Fold.train_parts``, ``Fold.train_rows`` (a lazy
  concatenation of the parts; indexing it gathers only the rows asked for) and
  ``Fold.replay_buffer`` (a torchrl buffer over the memmap sampling the fold's row ids;
  each ``sample()`` gathers its batch only);
- ``Fold.train``: the memmap slice itself for the first and last fold; for a middle fold the
  two slices concatenated on first access, **a copy** of the training rows (kept for
  learners that want one TensorDict);
- role / speaker ``view``\ s gather their rows (a copy); the pooled view does not.

The standardisation of observations is fitted on the training rows only and exposed as
``Fold.normalizer`` (a ``dyad.features.Standardizer``); ``observation_norm`` turns it into a
torchrl ``ObservationNorm`` for replay buffers. It is the exact combination of per-session
statistics (mean, sum of squared deviations, count; computed once per dataset in one streamed
pass and cached next to it) over the training sessions, so no fold needs its own pass.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement

from dyad.atomic import write_json_atomic
from dyad.features import Standardizer
from dyad.mdp import schema
from dyad.mdp.config import VIEW_KINDS
from dyad.mdp.dataset import DyadDataset


def fit_normalizer(parts: Sequence[torch.Tensor], *, eps: float = 1e-6) -> Standardizer:
    """Fit ``dyad.features.Standardizer`` over row blocks without concatenating them.

    Examples:
        >>> fit_normalizer([torch.tensor([[0.0], [2.0]])]).transform(torch.tensor([[2.0]]))
        tensor([[1.]])
    """
    std = Standardizer(min_std=eps)
    for x in parts:
        std.partial_fit(x)
    if std.n_samples == 0:
        raise ValueError("cannot fit a normalisation on zero rows")
    return std


def normalize_td(norm: Standardizer, td: TensorDict) -> TensorDict:
    """A shallow copy of ``td`` with both observations standardised (the memmap is untouched)."""
    out = td.copy()
    out.set(schema.OBSERVATION, norm.transform(td.get(schema.OBSERVATION)))
    out.set(schema.NEXT_OBSERVATION, norm.transform(td.get(schema.NEXT_OBSERVATION)))
    return out


def observation_norm(norm: Standardizer) -> Any:
    """The same standardisation as a torchrl ``ObservationNorm`` on both observation keys."""
    from torchrl.envs.transforms import ObservationNorm

    return ObservationNorm(
        loc=torch.as_tensor(norm.mean, dtype=torch.float32),
        scale=torch.as_tensor(norm.scale, dtype=torch.float32),
        in_keys=[schema.OBSERVATION, schema.NEXT_OBSERVATION],
        standard_normal=True,
    )


@dataclass
class Fold:
    """One leave-one-session-out split of a :class:`DyadDataset`.

    Attributes:
        fold: fold index ``k``.
        n_folds: number of folds.
        test_sessions: the held-out sessions (one when sessions == folds).
        train_sessions: the others.
        test: zero-copy view [N_test] of the memmap.
        train_parts: zero-copy views whose concatenation is the training set.
        train_index / test_index: row ids into ``dataset.td``.
        normalizer: ``dyad.features.Standardizer`` fitted on the training observations only
            (``None`` with ``normalize=False``); save its ``state_dict()`` with a model.
        dataset: the dataset the fold views.
    """

    fold: int
    n_folds: int
    test_sessions: tuple[str, ...]
    train_sessions: tuple[str, ...]
    test: TensorDict
    train_parts: tuple[TensorDict, ...]
    train_index: torch.Tensor
    test_index: torch.Tensor
    dataset: DyadDataset
    normalizer: Standardizer | None = None
    _train: TensorDict | None = field(default=None, repr=False)

    def __repr__(self) -> str:
        return (
            f"Fold({self.fold}/{self.n_folds}, test={self.test_session!r}, n_train={len(self.train_index)}, "
            f"n_test={len(self.test_index)}, train_is_view={self.train_is_view}, "
            f"normalized={self.normalizer is not None})"
        )

    @property
    def test_session(self) -> str:
        """The held-out session (sessions joined with ``+`` when a fold holds out several)."""
        return "+".join(self.test_sessions)

    @property
    def train(self) -> TensorDict:
        """The training rows as one TensorDict: the memmap slice itself when contiguous (first
        and last fold); for a middle fold the two slices concatenated on first access, which
        **copies** the training rows into memory. Zero-copy for every fold: ``train_rows``,
        ``replay_buffer`` or ``train_parts``."""
        if self._train is None:
            self._train = self.train_parts[0] if len(self.train_parts) == 1 else torch.cat(list(self.train_parts), 0)
        return self._train

    @property
    def train_rows(self) -> "ConcatRows":
        """The training rows as a lazy concatenation of ``train_parts`` (zero-copy, every fold).

        Row ``i`` is row ``i`` of ``fold.train``; indexing with an int, a slice, an index or
        a boolean mask gathers only the rows asked for, straight from the memmap.

        Examples:
            >>> batch = fold.train_rows[torch.randint(len(fold.train_rows), (256,))]  # doctest: +SKIP
        """
        return ConcatRows(self.train_parts)

    @property
    def train_is_view(self) -> bool:
        return len(self.train_parts) == 1

    def replay_buffer(self, batch_size: int, *, shuffle: bool = True, drop_last: bool = False,
                      normalize: bool = True, split: str = "train") -> Any:
        """A torchrl replay buffer over this fold's rows of the memmap, without copying them.

        Each ``sample()`` gathers only its batch. Sampling is without replacement, so one
        pass over ``len(fold.train_index) / batch_size`` samples is exactly one epoch.

        Args:
            batch_size: rows per sample.
            shuffle: random order (else dataset order).
            drop_last: drop the last incomplete batch of an epoch.
            normalize: apply the fold's train-fitted ``ObservationNorm`` to samples.
            split: ``"train"`` or ``"test"``.
        """
        from torchrl.data import TensorDictReplayBuffer, TensorStorage

        index = {"train": self.train_index, "test": self.test_index}[split]
        transform = observation_norm(self.normalizer) if (normalize and self.normalizer is not None) else None
        return TensorDictReplayBuffer(
            storage=TensorStorage(self.dataset.td),
            sampler=SubsetSampler(index, shuffle=shuffle, drop_last=drop_last),
            batch_size=batch_size,
            transform=transform,
        )


class ConcatRows:
    """A read-only, lazy concatenation of TensorDict row blocks ``[n_0], [n_1], ...``.

    Nothing is copied when it is made; ``view[idx]`` gathers the requested rows only (a
    slice inside one block stays a view of it). ``to_tensordict()`` concatenates everything
    (a copy).

    Examples:
        >>> a = TensorDict({"x": torch.arange(3)}, [3]); b = TensorDict({"x": torch.arange(10, 12)}, [2])
        >>> rows = ConcatRows([a, b])
        >>> len(rows), rows[torch.tensor([4, 0, 3])]["x"].tolist(), rows[2:4]["x"].tolist()
        (5, [11, 0, 10], [2, 10])
    """

    def __init__(self, parts: Sequence[TensorDict]) -> None:
        self.parts = tuple(parts)
        if not self.parts:
            raise ValueError("ConcatRows needs at least one block")
        self.offsets = torch.tensor([0] + [int(p.shape[0]) for p in self.parts]).cumsum(0)

    def __len__(self) -> int:
        return int(self.offsets[-1])

    @property
    def batch_size(self) -> torch.Size:
        return torch.Size([len(self)])

    def keys(self, *args: Any, **kwargs: Any) -> Any:
        return self.parts[0].keys(*args, **kwargs)

    def __getitem__(self, idx: Any) -> TensorDict:
        n = len(self)
        if isinstance(idx, int):
            idx = idx + n if idx < 0 else idx
            if not 0 <= idx < n:
                raise IndexError(f"row {idx} outside [0, {n})")
            k = int(torch.searchsorted(self.offsets, idx, right=True)) - 1
            return self.parts[k][idx - int(self.offsets[k])]
        if isinstance(idx, slice):
            start, stop, step = idx.indices(n)
            if step == 1:
                k0 = int(torch.searchsorted(self.offsets, start, right=True)) - 1
                if k0 < len(self.parts) and stop <= int(self.offsets[k0 + 1]):  # inside one block: a view
                    o = int(self.offsets[k0])
                    return self.parts[k0][start - o : stop - o]
            idx = torch.arange(start, stop, step)
        idx = torch.as_tensor(idx)
        if idx.dtype == torch.bool:
            if idx.shape != (n,):
                raise IndexError(f"boolean mask of shape {tuple(idx.shape)} for {n} rows")
            idx = idx.nonzero().squeeze(1)
        idx = idx.long()
        idx = torch.where(idx < 0, idx + n, idx)
        if idx.numel() and (int(idx.min()) < 0 or int(idx.max()) >= n):
            raise IndexError(f"row index outside [0, {n})")
        block = torch.searchsorted(self.offsets, idx, right=True) - 1
        pieces, order = [], []
        for k, part in enumerate(self.parts):
            sel = (block == k).nonzero().squeeze(1)
            if sel.numel():
                pieces.append(part[idx[sel] - self.offsets[k]])
                order.append(sel)
        if not pieces:
            return self.parts[0][idx]  # empty selection, right keys and shapes
        out = torch.cat(pieces, 0) if len(pieces) > 1 else pieces[0]
        perm = torch.cat(order)
        if len(pieces) > 1 or not torch.equal(perm, torch.arange(perm.numel())):
            out = out[torch.argsort(perm)]
        return out

    def to_tensordict(self) -> TensorDict:
        """Everything as one in-memory TensorDict (a copy)."""
        return torch.cat([p.to_tensordict() for p in self.parts], 0)


def fold_sessions(sessions: Sequence[str], n_folds: int) -> list[tuple[str, ...]]:
    """Split sorted sessions into ``n_folds`` contiguous groups (the held-out group per fold).

    Examples:
        >>> fold_sessions(["s1", "s0", "s2"], 3)
        [('s0',), ('s1',), ('s2',)]
        >>> fold_sessions(["a", "b", "c", "d", "e", "f"], 4)
        [('a', 'b'), ('c', 'd'), ('e',), ('f',)]
    """
    ordered = sorted(sessions)
    if len(ordered) < n_folds:
        raise ValueError(f"{n_folds} leave-one-session-out folds need at least {n_folds} sessions, got {len(ordered)}: {ordered}")
    return [tuple(g.tolist()) for g in np.array_split(np.array(ordered, dtype=object), n_folds)]


def loso_fold(ds: DyadDataset, fold: int, *, n_folds: int = 5, normalize: bool = True, eps: float = 1e-6) -> Fold:
    """Leave-one-session-out fold ``fold`` of ``n_folds``.

    Args:
        ds: the dataset.
        fold: which fold, ``0 <= fold < n_folds``.
        n_folds: number of folds (sessions are grouped contiguously when there are more).
        normalize: fit the observation standardisation on the training rows.
        eps: floor on the fitted standard deviation.

    Examples:
        >>> f = loso_fold(ds, 0)                                             # doctest: +SKIP
        >>> f.test_session, len(f.train), len(f.test)                        # doctest: +SKIP
        ('Ses01', 2412880, 587120)
    """
    groups = fold_sessions(ds.sessions, n_folds)
    if not 0 <= fold < n_folds:
        raise ValueError(f"fold must be in [0, {n_folds}), got {fold}")
    test_sessions = groups[fold]
    train_sessions = tuple(s for g in groups for s in g if s not in test_sessions)
    test_rows = _merge([ds.session_rows(s) for s in test_sessions])
    train_rows = _merge([ds.session_rows(s) for s in train_sessions])
    if len(test_rows) != 1:
        raise AssertionError("test sessions must be contiguous in the dataset")  # by construction
    td = ds.td
    train_parts = tuple(td[r] for r in train_rows)
    norm = None
    if normalize:
        norm = combine_session_stats([session_stats(ds)[s] for s in train_sessions], eps=eps)
    return Fold(
        fold=fold,
        n_folds=n_folds,
        test_sessions=test_sessions,
        train_sessions=train_sessions,
        test=td[test_rows[0]],
        train_parts=train_parts,
        train_index=torch.cat([torch.arange(r.start, r.stop) for r in train_rows]),
        test_index=torch.arange(test_rows[0].start, test_rows[0].stop),
        dataset=ds,
        normalizer=norm,
    )


#: Sidecar of a dataset directory holding per-session observation statistics.
SESSION_STATS_FILE = "session_stats.json"


def session_stats(ds: DyadDataset) -> dict[str, dict[str, Any]]:
    """Per-session ``Standardizer`` states of the observations (mean, m2, count), cached.

    Computed in one streamed pass over the dataset on first use and stored next to it
    (atomically; skipped if the directory is read-only), so each fold's train-only
    normalisation is an exact combination of its training sessions' statistics instead of
    another pass over millions of rows. The statistics of a session use only its own rows.
    """
    path = ds.path / SESSION_STATS_FILE
    try:
        cached = json.loads(path.read_text())
        if cached.get("config_hash") == ds.meta["config_hash"] and set(cached["sessions"]) == set(ds.sessions):
            return cached["sessions"]
    except (OSError, ValueError, KeyError):
        pass
    obs = ds.td.get(schema.OBSERVATION)
    stats = {s: fit_normalizer([obs[ds.session_rows(s)]]).state_dict() for s in ds.sessions}
    try:
        write_json_atomic(path, {"config_hash": ds.meta["config_hash"], "sessions": stats})
    except OSError:  # a read-only dataset: keep the statistics in memory only
        pass
    return stats


def combine_session_stats(states: Sequence[Mapping[str, Any]], *, eps: float = 1e-6) -> Standardizer:
    """One ``Standardizer`` from per-part states (Chan et al.'s parallel mean/variance update).

    Equal, to float64 rounding, to fitting on the concatenated rows.

    Examples:
        >>> a, b = np.array([[0.0], [2.0]]), np.array([[4.0]])
        >>> parts = [Standardizer().fit(x).state_dict() for x in (a, b)]
        >>> combine_session_stats(parts).mean.tolist(), Standardizer().fit(np.vstack([a, b])).mean.tolist()
        ([2.0], [2.0])
    """
    if not states:
        raise ValueError("cannot fit a normalisation on zero sessions")
    n = 0
    mean = m2 = None
    for st in states:
        nb = int(st["n_samples"])
        mb, m2b = np.asarray(st["mean"], dtype=np.float64), np.asarray(st["m2"], dtype=np.float64)
        if mean is None:
            n, mean, m2 = nb, mb, m2b
            continue
        tot = n + nb
        delta = mb - mean
        mean = mean + delta * (nb / tot)
        m2 = m2 + m2b + delta**2 * (n * nb / tot)
        n = tot
    return Standardizer.from_state_dict({"mean": mean.tolist(), "m2": m2.tolist(), "n_samples": n, "min_std": eps})


def _merge(rows: Sequence[slice]) -> list[slice]:
    """Merge touching slices (sessions adjacent in the dataset become one slice)."""
    out: list[slice] = []
    for r in sorted(rows, key=lambda r: r.start):
        if out and out[-1].stop == r.start:
            out[-1] = slice(out[-1].start, r.stop)
        else:
            out.append(r)
    return out


# ---------------------------------------------------------------------------------------
# views for per-agent learning


def view_mask(td: TensorDict, kind: str = "pooled", key: int | str | None = None, *,
              tables: Mapping[str, Sequence[str]] | None = None) -> torch.Tensor | None:
    """Boolean row mask of a view (``None`` for the pooled view: every row)."""
    if kind not in VIEW_KINDS:
        raise ValueError(f"view kind must be one of {VIEW_KINDS}, got {kind!r}")
    if kind == "pooled":
        return None
    if key is None:
        raise ValueError(f"a {kind!r} view needs key= (a {kind} name or index)")
    column = schema.VIEW_GROUP_KEYS[kind]  # the same column an asymmetric policy routes on
    if isinstance(key, str):
        if tables is None:
            raise ValueError(f"key {key!r} is a name: pass tables= (dataset.tables) to resolve it")
        names = list(tables[kind])
        if key not in names:
            raise KeyError(f"no {kind} {key!r}; known: {names}")
        key = names.index(key)
    return td.get(column) == int(key)


def view(td: TensorDict, kind: str = "pooled", key: int | str | None = None, *,
         tables: Mapping[str, Sequence[str]] | None = None) -> TensorDict:
    """Rows of ``td`` one policy learns from.

    - ``"pooled"``: every row (one symmetric policy for both speakers; the role swap);
      returned as is, no copy.
    - ``"role"``: rows whose acting agent has role ``key`` (asymmetric policies, e.g. "F").
    - ``"speaker"``: rows whose acting agent is speaker ``key``.

    Role and speaker views gather their rows (a copy); ``key`` is an index or, with
    ``tables=dataset.tables``, a name.

    Examples:
        >>> female = view(fold.train, "role", "F", tables=ds.tables)        # doctest: +SKIP
    """
    mask = view_mask(td, kind, key, tables=tables)
    return td if mask is None else td[mask]


def views(td: TensorDict, kind: str, *, tables: Mapping[str, Sequence[str]]) -> dict[str, TensorDict]:
    """Every non-empty view of one kind, by name (``{"pooled": td}`` for the pooled kind)."""
    if kind == "pooled":
        return {"pooled": td}
    out = {}
    for i, name in enumerate(tables[kind]):
        part = view(td, kind, i)
        if part.shape[0]:
            out[name] = part
    return out


# ---------------------------------------------------------------------------------------
# a torchrl sampler over a fixed subset of a storage


class SubsetSampler(SamplerWithoutReplacement):
    """torchrl's ``SamplerWithoutReplacement`` restricted to ``indices`` of the storage.

    One pass of ``ceil(len(indices) / batch_size)`` samples visits every index once (an
    exact epoch); the storage itself (the dataset memmap) is never copied.

    Examples:
        >>> from torchrl.data import TensorStorage
        >>> s = SubsetSampler(torch.tensor([3, 5, 7]), shuffle=False)
        >>> s.sample(TensorStorage(torch.arange(10)), 2)[0].tolist()
        [3, 5]
    """

    def __init__(self, indices: torch.Tensor, *, shuffle: bool = True, drop_last: bool = False) -> None:
        super().__init__(drop_last=drop_last, shuffle=shuffle)
        self.indices = torch.as_tensor(indices, dtype=torch.int64)
        if self.indices.numel() == 0:
            raise ValueError("SubsetSampler needs at least one index")

    def _storage_len(self, storage: Any) -> int:
        return int(self.indices.numel())

    def can_sample(self, storage: Any, batch_size: int) -> bool:
        n = int(self.indices.numel())
        return n >= batch_size if self.drop_last else n > 0

    def sample(self, storage: Any, batch_size: int) -> tuple[Any, dict]:
        index, info = super().sample(storage, batch_size)
        return self.indices[index], info
