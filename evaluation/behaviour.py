"""The behaviour policy pi_b estimated by nearest neighbours (paper Sec. IV-B).

Following Raghu et al. (2018), as the paper does, ``pi_b(a|s)`` is the smoothed fraction of the
k nearest *training-fold* states, in standardised feature space, whose logged action is ``a``:

    pi_b(a|s) = (#{j in kNN(s) : a_j = a} + alpha) / (k + alpha * A),

then floored at ``min_prob`` and renormalised, so it is never 0 on any action (importance
sampling divides by it). The index is built on the training fold only.

Search backends, one interface (:class:`ExactIndex`, :class:`PyNNDescentIndex`):

* below ``exact_threshold`` training states: exact brute-force search with torch (blocked
  matrix products), so small runs and the fast tests never pay pynndescent's numba
  compilation (minutes on a fresh machine);
* otherwise pynndescent (approximate), cached on disk by a hash of the training states and
  the index parameters. Its recall@k against exact search is measured on a sample.

The estimate is itself checked: :meth:`NearestNeighbourBehaviour.calibration` (reliability
table and expected calibration error on the test fold) and
:meth:`NearestNeighbourBehaviour.log_likelihood` (test-fold log-likelihood against a
constant-rate baseline with the training fold's action frequencies).
"""

from __future__ import annotations

import hashlib
import os
import pickle
import tempfile
import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import Tensor

from dyad.mdp import schema
from evaluation.config import BehaviourConfig

__all__ = ["NearestNeighbourBehaviour", "ExactIndex", "PyNNDescentIndex", "exact_knn", "smoothed_action_probs"]


class NeighbourIndex(Protocol):
    """What the behaviour model needs from a k-NN backend."""

    method: str

    def query(self, x: np.ndarray, k: int) -> np.ndarray:  # [n, k] int64 training-row indices
        ...


def exact_knn(train: np.ndarray | Tensor, queries: np.ndarray | Tensor, k: int, *, block_elems: int = 1 << 24) -> np.ndarray:
    """Exact Euclidean k nearest neighbours by blocked ``|q|^2 - 2 q.x + |x|^2``.

    Memory is bounded by ``block_elems`` distances at a time (query block x train chunk).

    Args:
        train: ``[n, d]`` indexed points.
        queries: ``[m, d]`` query points.
        k: neighbours per query (``k <= n``).
        block_elems: max entries of one distance block.

    Returns:
        ``[m, k]`` int64 indices into ``train``, nearest first.

    Examples:
        >>> exact_knn(np.array([[0.0], [1.0], [5.0]]), np.array([[0.9]]), 2).tolist()
        [[1, 0]]
    """
    x = torch.as_tensor(np.asarray(train, dtype=np.float32))
    q = torch.as_tensor(np.asarray(queries, dtype=np.float32))
    n, m = x.shape[0], q.shape[0]
    if not 1 <= k <= n:
        raise ValueError(f"k must be in [1, {n}] (training states), got {k}")
    x_sq = (x * x).sum(1)
    q_block = max(1, min(m, block_elems // max(n, 1)))
    t_chunk = n if q_block > 1 or n <= block_elems else block_elems
    out = np.empty((m, k), dtype=np.int64)
    for i in range(0, m, q_block):
        qb = q[i : i + q_block]
        qb_sq = (qb * qb).sum(1, keepdim=True)
        best_d = best_i = None
        for j in range(0, n, t_chunk):
            d = qb_sq - 2.0 * qb @ x[j : j + t_chunk].T + x_sq[j : j + t_chunk]
            kk = min(k, d.shape[1])
            dv, di = torch.topk(d, kk, dim=1, largest=False)
            di = di + j
            if best_d is None:
                best_d, best_i = dv, di
            else:
                cd, ci = torch.cat([best_d, dv], 1), torch.cat([best_i, di], 1)
                best_d, pos = torch.topk(cd, k, dim=1, largest=False)
                best_i = ci.gather(1, pos)
        order = torch.argsort(best_d, dim=1, stable=True)
        out[i : i + q_block] = best_i.gather(1, order).numpy()
    return out


class ExactIndex:
    """Exact search behind the index interface (used below ``exact_threshold``)."""

    method = "exact"

    def __init__(self, data: np.ndarray, block_elems: int) -> None:
        self._data = data
        self._block = block_elems

    def query(self, x: np.ndarray, k: int) -> np.ndarray:
        return exact_knn(self._data, x, k, block_elems=self._block)


class PyNNDescentIndex:
    """pynndescent's NNDescent graph index (approximate), prepared for querying."""

    method = "pynndescent"

    def __init__(self, data: np.ndarray, cfg: BehaviourConfig) -> None:
        import pynndescent  # imported here: numba start-up is paid only when this backend is used

        self._nnd = pynndescent.NNDescent(
            data,
            metric="euclidean",
            n_neighbors=cfg.n_neighbors,
            n_trees=cfg.n_trees,
            random_state=cfg.seed,
            low_memory=cfg.low_memory,
            n_jobs=cfg.n_jobs,
        )
        self._nnd.prepare()
        self.query_epsilon: float | None = cfg.query_epsilon

    # query_epsilon is a search-time setting, not part of the cached graph: it is left out of
    # the pickle, and NearestNeighbourBehaviour.fit sets it from the current config after a
    # cache load (otherwise a cached index would keep the epsilon it was built with).
    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state.pop("query_epsilon", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.query_epsilon = None

    def query(self, x: np.ndarray, k: int) -> np.ndarray:
        if self.query_epsilon is None:
            raise RuntimeError("PyNNDescentIndex.query_epsilon is unset (a loaded index must get it from the config)")
        idx, _ = self._nnd.query(np.ascontiguousarray(x, dtype=np.float32), k=k, epsilon=self.query_epsilon)
        return idx.astype(np.int64)


def smoothed_action_probs(neighbour_actions: Tensor, n_actions: int, smoothing: float, min_prob: float) -> Tensor:
    """``[n, k]`` neighbour actions -> ``[n, A]`` smoothed, floored, renormalised probabilities.

    Examples:
        >>> smoothed_action_probs(torch.tensor([[1, 1, 0]]), 2, 0.5, 0.0).tolist()  # (1.5, 2.5) / 4
        [[0.375, 0.625]]
    """
    n, k = neighbour_actions.shape
    counts = torch.zeros(n, n_actions, dtype=torch.float64)
    counts.scatter_add_(1, neighbour_actions.long(), torch.ones(n, k, dtype=torch.float64))
    p = (counts + smoothing) / (k + smoothing * n_actions)
    if min_prob > 0:
        p = p.clamp(min=min_prob)
        p = p / p.sum(1, keepdim=True)
    return p


def _atomic_pickle(obj: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _as_numpy(x: Any, what: str) -> np.ndarray:
    arr = x.numpy() if isinstance(x, Tensor) else np.asarray(x)
    if arr.ndim != 2:
        raise ValueError(f"{what} must be [N, F], got shape {arr.shape}")
    return arr


class NearestNeighbourBehaviour:
    """Nearest-neighbour estimate of the behaviour policy (the dataset's human listener).

    Args:
        cfg: :class:`~evaluation.config.BehaviourConfig`.

    Examples:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"observation": torch.tensor([[0.0], [0.1], [5.0], [5.1]]),
        ...                  "action": torch.tensor([0, 0, 1, 1])}, batch_size=[4])
        >>> nn = NearestNeighbourBehaviour(BehaviourConfig(k=2, smoothing=0.5, min_prob=0.0)).fit(td, 2)
        >>> nn.probs(td[:1]).tolist()  # neighbours: both action 0 -> (2.5, 0.5) / 3
        [[0.8333333333333334, 0.16666666666666666]]
    """

    def __init__(self, cfg: BehaviourConfig | None = None) -> None:
        self.cfg = cfg or BehaviourConfig()
        if self.cfg.k < 1:
            raise ValueError(f"behaviour.k must be >= 1, got {self.cfg.k}")
        if self.cfg.smoothing < 0 or self.cfg.min_prob < 0 or (self.cfg.smoothing == 0 and self.cfg.min_prob == 0):
            raise ValueError(
                "behaviour.smoothing and behaviour.min_prob must be >= 0 and not both 0: "
                "pi_b must never be 0 on a logged action"
            )
        self.index: NeighbourIndex | None = None
        self.n_actions = 0
        self.build_seconds = 0.0
        self.from_cache = False

    # -- fitting ---------------------------------------------------------------------------
    def _standardise(self, x: np.ndarray) -> np.ndarray:
        out = np.asarray(x, dtype=np.float32)
        if self.cfg.standardise:
            out = (out - self.mean) / self.std
        return np.ascontiguousarray(out, dtype=np.float32)

    def _cache_path(self, x: np.ndarray, a: np.ndarray) -> Path | None:
        if self.cfg.cache_dir is None:
            return None
        h = hashlib.blake2b(digest_size=16)
        index_fields = ("standardise", "std_floor", "n_neighbors", "n_trees", "low_memory", "seed")
        h.update(repr({f: getattr(self.cfg, f) for f in index_fields}).encode())
        h.update(str(x.shape).encode())
        h.update(np.ascontiguousarray(x).data)
        h.update(np.ascontiguousarray(a).data)
        return Path(self.cfg.cache_dir) / f"nn_behaviour_{h.hexdigest()}.pkl"

    def fit(self, train_td: TensorDictBase, n_actions: int) -> "NearestNeighbourBehaviour":
        """Build the index on the training fold's ``observation`` and ``action``.

        Args:
            train_td: training-fold TensorDict in the tuple schema.
            n_actions: size of the action space.

        Returns:
            self.
        """
        x = _as_numpy(train_td.get(schema.OBSERVATION), "train observation")
        a = np.asarray(train_td.get(schema.ACTION)).reshape(-1).astype(np.int64)
        if len(a) != len(x):
            raise ValueError(f"train fold has {len(x)} observations but {len(a)} actions")
        if len(x) < self.cfg.k:
            raise ValueError(f"behaviour.k={self.cfg.k} exceeds the {len(x)} training states")
        if a.min() < 0 or a.max() >= n_actions:
            raise ValueError(f"training actions must be in [0, {n_actions}), got [{a.min()}, {a.max()}]")
        if not np.isfinite(x).all():
            raise ValueError("training observations contain NaN or inf")
        self.n_actions = int(n_actions)
        self.mean = x.mean(0, dtype=np.float64).astype(np.float32)
        self.std = np.maximum(x.std(0, dtype=np.float64), self.cfg.std_floor).astype(np.float32)
        self.train_actions = torch.from_numpy(a)
        counts = np.bincount(a, minlength=n_actions).astype(np.float64)
        self.constant_probs = torch.from_numpy((counts + self.cfg.smoothing) / (len(a) + self.cfg.smoothing * n_actions))
        xs = self._standardise(x)
        self._train_std = xs
        t0 = time.perf_counter()
        if len(xs) < self.cfg.exact_threshold:
            self.index = ExactIndex(xs, block_elems=self.cfg.exact_batch_size * 8192)
        else:
            path = self._cache_path(x, a)
            if path is not None and path.exists():
                with open(path, "rb") as f:
                    self.index = pickle.load(f)
                self.index.query_epsilon = self.cfg.query_epsilon  # search setting comes from cfg, not the cache
                self.from_cache = True
            else:
                self.index = PyNNDescentIndex(xs, self.cfg)
                if path is not None:
                    _atomic_pickle(self.index, path)
        self.build_seconds = time.perf_counter() - t0
        return self

    def _require_fit(self) -> NeighbourIndex:
        if self.index is None:
            raise RuntimeError("NearestNeighbourBehaviour.fit(train_td, n_actions) must be called first")
        return self.index

    # -- querying --------------------------------------------------------------------------
    def neighbours(self, observation: Tensor | np.ndarray) -> np.ndarray:
        """``[N, k]`` indices of the k nearest training states of raw observations."""
        index = self._require_fit()
        return index.query(self._standardise(_as_numpy(observation, "observation")), self.cfg.k)

    def probs(self, td: TensorDictBase) -> Tensor:
        """``[N, A]`` float64 pi_b(.|s) for the rows of ``td`` (reads ``observation``)."""
        idx = torch.from_numpy(self.neighbours(td.get(schema.OBSERVATION)))
        return smoothed_action_probs(self.train_actions[idx], self.n_actions, self.cfg.smoothing, self.cfg.min_prob)

    # -- checks ----------------------------------------------------------------------------
    def recall(self, td: TensorDictBase, n_sample: int | None = None) -> dict[str, float]:
        """recall@k of the index against exact search on a seeded sample of ``td``'s rows.

        Returns:
            ``{"recall_at_k", "k", "n_sample", "method"}``; recall is the mean fraction of the
            exact k nearest neighbours that the index returns.
        """
        index = self._require_fit()
        x = _as_numpy(td.get(schema.OBSERVATION), "observation")
        n = min(len(x), n_sample or self.cfg.recall_sample)
        rows = np.sort(np.random.default_rng(self.cfg.seed).choice(len(x), size=n, replace=False))
        q = self._standardise(x[rows])
        got = index.query(q, self.cfg.k)
        truth = exact_knn(self._train_std, q, self.cfg.k, block_elems=self.cfg.exact_batch_size * 8192)
        hits = [len(np.intersect1d(g, t, assume_unique=True)) for g, t in zip(got, truth)]
        return {
            "recall_at_k": float(np.mean(hits) / self.cfg.k),
            "k": int(self.cfg.k),
            "n_sample": int(n),
            "method": index.method,
        }

    def log_likelihood(self, td: TensorDictBase, probs: Tensor | None = None) -> dict[str, float]:
        """Mean test log-likelihood (nats/frame) of the logged actions, model vs constant rate.

        Args:
            td: test fold (``observation``, ``action``).
            probs: precomputed :meth:`probs` of ``td`` (avoids a second search).
        """
        p = self.probs(td) if probs is None else probs
        a = torch.as_tensor(td.get(schema.ACTION)).reshape(-1).long()
        ll_model = torch.log(p.gather(1, a[:, None]).squeeze(1)).mean()
        ll_const = torch.log(self.constant_probs[a]).mean()
        return {
            "loglik_model": float(ll_model),
            "loglik_constant": float(ll_const),
            "loglik_gain": float(ll_model - ll_const),
            "n": int(a.numel()),
        }

    def calibration(self, td: TensorDictBase, probs: Tensor | None = None) -> dict[str, Any]:
        """Reliability table and expected calibration error (ECE) per action on ``td``.

        For action a, test rows are binned by predicted pi_b(a|s) into
        ``calibration_bins`` equal-width bins; each bin reports its count, mean prediction and
        the observed frequency of a. ECE = sum_bins (count / N) |mean_pred - freq|.
        """
        p = self.probs(td) if probs is None else probs
        a = torch.as_tensor(td.get(schema.ACTION)).reshape(-1).long()
        nb = self.cfg.calibration_bins
        out: dict[str, Any] = {}
        for act in range(self.n_actions):
            pred = p[:, act]
            hit = (a == act).to(torch.float64)
            b = torch.clamp((pred * nb).long(), max=nb - 1)
            cnt = torch.bincount(b, minlength=nb).to(torch.float64)
            sp = torch.bincount(b, weights=pred, minlength=nb)
            sh = torch.bincount(b, weights=hit, minlength=nb)
            safe = torch.where(cnt > 0, cnt, torch.ones_like(cnt))
            mean_pred, freq = sp / safe, sh / safe
            ece = float(((cnt / cnt.sum()) * (mean_pred - freq).abs()).sum())
            out[str(act)] = {
                "ece": ece,
                "bins": [
                    {"lo": i / nb, "hi": (i + 1) / nb, "count": int(cnt[i]), "mean_pred": float(mean_pred[i]), "freq": float(freq[i])}
                    for i in range(nb)
                    if cnt[i] > 0
                ],
            }
        return out
