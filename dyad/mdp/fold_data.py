"""A fold's learner data: LOSO split -> :class:`DatasetCollector` -> torchrl storages.

:func:`collect_fold` is the one call that gives the learners a fold's tuples. It splits the
dataset leave-one-session-out (:func:`~dyad.mdp.folds.loso_fold`: zero-copy slices of the
memmap, train-only normalisation), then a :class:`~dyad.mdp.collector.DatasetCollector`
streams the training rows (and, separately, the test rows) batch by batch from the memmap
into a torchrl ``TensorStorage`` allocated once at exactly the split's size, standardising
the observations on the way in. So each split is copied once, from the memmap into the storage;
no intermediate concatenation or second copy (what slicing the memmap, concatenating and
normalising used to cost).

``FoldData.train`` / ``.test`` are the storages' TensorDicts (what ``algorithms.train.train``
and the evaluators read); ``FoldData.replay_buffer()`` wraps the same storage in a torchrl
``TensorDictReplayBuffer`` without copying. A view (``mdp.view`` + ``mdp.view_key``) keeps one
group's rows only (e.g. the female-role agents); the learner's group ids are the view's
column (``schema.VIEW_GROUP_KEYS``), checked against the policy by :func:`check_policy_view`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import torch
from tensordict import TensorDict

from dyad.features import Standardizer
from dyad.mdp import schema
from dyad.mdp.collector import DatasetCollector
from dyad.mdp.config import MdpConfig, check_policy_view
from dyad.mdp.dataset import DyadDataset
from dyad.mdp.folds import Fold, fit_normalizer, loso_fold
from dyad.mdp.tuples import MdpError


@dataclass
class FoldData:
    """The learner data of one fold, collected into torchrl storages (lazily, on first access).

    Attributes:
        fold: the :class:`~dyad.mdp.folds.Fold` (sessions, zero-copy memmap views, row ids).
        normalizer: the train-only standardisation applied to both observations of ``train``
            and ``test`` (``None`` with ``normalize=False``); save its ``state_dict()`` with
            a model.
        view / view_key: the view the rows were selected with.
        group_key: the id column of the view's groups (``None`` for pooled).
        train_collector / test_collector: the :class:`DatasetCollector` of each split.
    """

    fold: Fold
    normalizer: Standardizer | None
    view: str
    view_key: str | int | None
    group_key: str | None
    train_collector: DatasetCollector
    test_collector: DatasetCollector
    _storages: dict[str, Any] = field(default_factory=dict, repr=False)

    # -- what the pipeline reads -------------------------------------------------------------
    @property
    def train(self) -> TensorDict:
        """The training rows the learner receives (the storage's TensorDict, standardised)."""
        return self.storage("train").get(slice(None))

    @property
    def test(self) -> TensorDict:
        """The held-out rows (the storage's TensorDict, standardised with the train fit)."""
        return self.storage("test").get(slice(None))

    @property
    def test_session(self) -> str:
        return self.fold.test_session

    @property
    def test_sessions(self) -> tuple[str, ...]:
        return self.fold.test_sessions

    @property
    def train_sessions(self) -> tuple[str, ...]:
        return self.fold.train_sessions

    def row_index(self, split: str = "train") -> torch.Tensor:
        """Dataset row ids of ``train`` / ``test``, row for row."""
        return self._collector(split).row_index()

    # -- torchrl ------------------------------------------------------------------------------
    def storage(self, split: str = "train") -> Any:
        """The filled torchrl ``TensorStorage`` of a split (collected on first call)."""
        if split not in self._storages:
            self._storages[split] = self._collect(self._collector(split))
        return self._storages[split]

    def replay_buffer(self, batch_size: int, *, split: str = "train", shuffle: bool = True,
                      drop_last: bool = False) -> Any:
        """A ``TensorDictReplayBuffer`` over the split's storage (no copy), sampling without
        replacement: ``ceil(n / batch_size)`` samples are one epoch."""
        from torchrl.data import TensorDictReplayBuffer
        from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement

        return TensorDictReplayBuffer(storage=self.storage(split), batch_size=batch_size,
                                      sampler=SamplerWithoutReplacement(shuffle=shuffle, drop_last=drop_last))

    def _collector(self, split: str) -> DatasetCollector:
        if split not in ("train", "test"):
            raise ValueError(f"split must be 'train' or 'test', got {split!r}")
        return self.train_collector if split == "train" else self.test_collector

    def _collect(self, collector: DatasetCollector) -> Any:
        """Stream the collector's batches into a storage allocated once, of exactly its size.

        Each batch is copied once, key by key, into its rows of the storage; the observations
        are standardised on the way (``torch.sub(src, mean, out=rows)`` then ``div_`` in
        place: the float32 operations of ``Standardizer.transform``, so bitwise the same
        values, without a raw copy first)."""
        from torchrl.data import TensorStorage

        n = collector.n_rows
        collector.reset()
        rows = _empty_like_rows(self.fold.dataset.td, n)
        keys = list(rows.keys(True, True))
        norm = self.normalizer
        obs_keys = {schema.OBSERVATION, schema.NEXT_OBSERVATION} if norm is not None else set()
        if norm is not None:
            mean = torch.as_tensor(norm.mean, dtype=torch.float32)
            scale = torch.as_tensor(norm.scale, dtype=torch.float32)
        cursor = 0
        for batch in collector:
            k = batch.shape[0]
            if cursor + k > n:  # pragma: no cover - a changed dataset under a running fold
                raise MdpError(f"fold {self.fold.fold}: the collector yields more than its {n} rows")
            for key in keys:
                dst = rows.get(key)[cursor : cursor + k]
                if key in obs_keys:
                    torch.sub(batch.get(key), mean, out=dst)
                    dst.div_(scale)
                else:
                    dst.copy_(batch.get(key))
            cursor += k
        if cursor != n:  # pragma: no cover
            raise MdpError(f"fold {self.fold.fold}: collected {cursor} rows, expected {n}")
        return TensorStorage(rows)


def _empty_like_rows(td: TensorDict, n: int) -> TensorDict:
    """An uninitialised in-memory TensorDict [n] with ``td``'s keys, per-row shapes and dtypes."""
    out = TensorDict({}, batch_size=[n])
    for key in td.keys(True, True):
        x = td.get(key)
        out.set(key, torch.empty((n, *x.shape[1:]), dtype=x.dtype))
    return out


def collect_fold(
    ds: DyadDataset,
    fold: int,
    *,
    mdp: MdpConfig | None = None,
    n_folds: int | None = None,
    normalize: bool | None = None,
    eps: float | None = None,
    view: str | None = None,
    view_key: str | int | None = None,
    policy: Any = None,
    frames_per_batch: int | None = None,
) -> FoldData:
    """The learner data of LOSO fold ``fold``, through the collector into torchrl storages.

    Args:
        ds: the dataset.
        fold: the fold index, ``0 <= fold < n_folds``.
        mdp: the MDP config; its ``n_folds``, ``normalize``, ``normalize_eps``, ``view``,
            ``view_key`` and ``collector_frames_per_batch`` are the defaults of the arguments
            below.
        n_folds, normalize, eps: as :func:`~dyad.mdp.folds.loso_fold`.
        view, view_key: keep one group's rows (``view="role", view_key="F"``: only the
            female-role agents), in train and test alike.
        policy: the learner's policy config (duck-typed ``kind`` / ``group_key``), checked
            against the view by :func:`check_policy_view`.
        frames_per_batch: rows per collector batch.

    Returns:
        :class:`FoldData`; its ``train`` / ``test`` are collected on first access.

    Normalisation is fitted on the training rows only: for every group from the cached
    per-session statistics (the fold's ``normalizer``), for a ``view_key`` on that group's
    training rows (one pass over the collected rows).

    Raises:
        MdpError: an empty split (e.g. a ``speaker`` view whose speaker is not in the
            held-out session), or a policy whose groups are not the view's.

    Examples:
        >>> data = collect_fold(ds, 2, mdp=rc.mdp, policy=rc.policy)          # doctest: +SKIP
        >>> res = train(data.train, algo_cfg, rc.policy, n_actions=2, eval_td=data.test)  # doctest: +SKIP
    """
    mdp = mdp or MdpConfig()
    n_folds = int(mdp.n_folds if n_folds is None else n_folds)
    normalize = bool(mdp.normalize if normalize is None else normalize)
    eps = float(mdp.normalize_eps if eps is None else eps)
    view = mdp.view if view is None else view
    view_key = mdp.view_key if view_key is None else view_key
    if view_key is not None and view == "pooled":
        raise MdpError(f"view_key={view_key!r} selects one group of a view: pass view='role' or 'speaker'")
    check_policy_view(view, view_key, policy)
    # the single-group normalisation is fitted below, on the group's own training rows
    f = loso_fold(ds, fold, n_folds=n_folds, normalize=normalize and view_key is None, eps=eps)
    kw = dict(view=view, view_key=view_key, frames_per_batch=frames_per_batch, mdp=mdp)
    train_c = DatasetCollector(ds, _slices(f.train_index), **kw)
    test_c = DatasetCollector(ds, _slices(f.test_index), **kw)
    where = f"fold {fold} (test session {f.test_session!r})"
    group = "" if view_key is None else f" of {view} {view_key!r}"
    if train_c.n_rows == 0:
        raise MdpError(f"{where}: no training rows{group}")
    if test_c.n_rows == 0:
        raise MdpError(f"{where}: no test rows{group}"
                       + (" (speakers are not shared across sessions: use mdp.view=role)" if view == "speaker" else ""))
    norm = f.normalizer
    if normalize and view_key is not None:
        norm = fit_normalizer(_observation_blocks(train_c), eps=eps)
    return FoldData(fold=f, normalizer=norm, view=view, view_key=view_key, group_key=schema.VIEW_GROUP_KEYS[view],
                    train_collector=train_c, test_collector=test_c)


def _observation_blocks(collector: DatasetCollector):
    """The raw observations of a collector's rows, batch by batch (a separate pass)."""
    probe = DatasetCollector(collector.ds, collector.rows, view=collector.view, view_key=collector.view_key,
                             frames_per_batch=collector.frames_per_batch, mdp=collector.mdp)
    for batch in probe:
        yield batch.get(schema.OBSERVATION)


def _slices(index: torch.Tensor) -> list[slice]:
    """Contiguous runs of sorted row ids as slices (a fold's parts).

    Examples:
        >>> _slices(torch.tensor([0, 1, 2, 7, 8]))
        [slice(0, 3, None), slice(7, 9, None)]
    """
    n = int(index.numel())
    if n == 0:
        return []
    cut = (torch.nonzero(index[1:] != index[:-1] + 1).squeeze(1) + 1).tolist()
    starts, stops = [0] + cut, cut + [n]
    return [slice(int(index[a]), int(index[b - 1]) + 1) for a, b in zip(starts, stops)]


__all__: Sequence[str] = ("FoldData", "check_policy_view", "collect_fold")
