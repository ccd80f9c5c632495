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
* otherwise pynndescent (approximate), optionally on a PCA projection of the standardised
  states (``projection_dims``) with the candidates re-ranked by their exact distance in the
  full standardised space (``rerank_candidates``), cached on disk by a hash of the training
  states and every parameter that changes the index. Its recall@k against exact search in
  the full space is measured on a sample.

``train_stride`` optionally keeps every s-th training row (temporal subsampling; changes pi_b,
so it applies to both backends).

The estimate is itself checked: :meth:`NearestNeighbourBehaviour.calibration` (reliability
table and expected calibration error on the test fold) and
:meth:`NearestNeighbourBehaviour.log_likelihood` (test-fold log-likelihood against a
constant-rate baseline with the training fold's action frequencies).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import pickle
import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from tensordict import TensorDictBase
from torch import Tensor

from dyad.atomic import atomic_write
from dyad.mdp import schema
from evaluation.config import BehaviourConfig

__all__ = [
    "NearestNeighbourBehaviour", "ExactIndex", "PyNNDescentIndex", "exact_knn", "pca_projection", "rerank_exact",
    "smoothed_action_probs",
]

#: Bump when the pickled index layout changes (part of the cache key).
CACHE_FORMAT = 2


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
            n_iters=cfg.n_iters,
            max_candidates=cfg.max_candidates,
            diversify_prob=cfg.diversify_prob,
            random_state=cfg.seed,
            low_memory=cfg.low_memory,
            n_jobs=cfg.n_jobs,
            parallel_batch_queries=cfg.parallel_batch_queries,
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
        idx = self._nnd.query(np.ascontiguousarray(x, dtype=np.float32), k=k, epsilon=self.query_epsilon,
                              return_distances=False)
        return np.asarray(idx, dtype=np.int64)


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


def pca_projection(x: np.ndarray, m: int, *, block_rows: int = 1 << 18) -> np.ndarray:
    """``[d, m]`` orthonormal projection on the top ``m`` principal components of ``x``.

    The covariance is accumulated in float64 over row blocks (``x`` may be millions of rows);
    each component's sign is fixed so that its largest-magnitude loading is positive, so the
    same data always give the same matrix. With ``m = d`` the projection is a rotation: all
    distances, hence all neighbours, are unchanged.

    Args:
        x: ``[n, d]`` states (standardised).
        m: number of components, ``1 <= m <= d``.
        block_rows: rows per covariance block.

    Returns:
        ``[d, m]`` float32 matrix ``P``; project with ``(x - mean) @ P`` or, for distances
        only, ``x @ P`` (a common shift does not change them).

    Examples:
        >>> x = np.array([[0.0, 0.0], [2.0, 0.1], [4.0, -0.1]])
        >>> [round(float(v), 3) for v in pca_projection(x, 1).ravel()]
        [1.0, -0.025]
    """
    n, d = x.shape
    if not 1 <= m <= d:
        raise ValueError(f"behaviour.projection_dims must be in [1, {d}] (features), got {m}")
    s1 = np.zeros(d)
    s2 = np.zeros((d, d))
    for i in range(0, n, block_rows):
        b = np.asarray(x[i : i + block_rows], dtype=np.float64)
        s1 += b.sum(0)
        s2 += b.T @ b
    mean = s1 / n
    cov = s2 / n - np.outer(mean, mean)
    vals, vecs = np.linalg.eigh(cov)
    top = vecs[:, np.argsort(vals)[::-1][:m]]
    signs = np.sign(top[np.abs(top).argmax(0), np.arange(m)])
    return np.ascontiguousarray(top * np.where(signs == 0, 1.0, signs), dtype=np.float32)


def rerank_exact(train: np.ndarray, queries: np.ndarray, candidates: np.ndarray, k: int) -> np.ndarray:
    """Keep, per query, the ``k`` candidates nearest in exact Euclidean distance.

    Args:
        train: ``[n, d]`` indexed points (the full standardised space).
        queries: ``[m, d]`` query points in the same space.
        candidates: ``[m, c]`` candidate rows of ``train`` (``c >= k``; -1 = no candidate,
            ranked last).
        k: neighbours kept.

    Returns:
        ``[m, k]`` int64 indices, nearest first (ties by candidate order).

    Examples:
        >>> rerank_exact(np.array([[0.0], [1.0], [5.0]]), np.array([[4.0]]), np.array([[0, 1, 2]]), 2).tolist()
        [[2, 1]]
    """
    cand = torch.from_numpy(np.ascontiguousarray(candidates, dtype=np.int64))
    if cand.shape[1] < k:
        raise ValueError(f"{cand.shape[1]} candidates per query cannot give k={k} neighbours")
    missing = cand < 0
    x = torch.from_numpy(np.ascontiguousarray(train, dtype=np.float32))
    q = torch.from_numpy(np.ascontiguousarray(queries, dtype=np.float32))
    diff = x[cand.clamp(min=0)] - q[:, None, :]
    dist = (diff * diff).sum(-1).masked_fill(missing, float("inf"))
    order = torch.sort(dist, dim=1, stable=True).indices[:, :k]
    return cand.gather(1, order).numpy()


def _require_finite(x: np.ndarray, what: str) -> None:
    ok = np.isfinite(x).all(axis=1)
    if not ok.all():
        bad = np.flatnonzero(~ok)
        cols = np.flatnonzero(~np.isfinite(x[bad[0]]))
        raise ValueError(f"{what} contain NaN or inf in {bad.size} of {len(x)} rows (first: row {int(bad[0])}, "
                         f"feature column(s) {cols[:5].tolist()}); expected finite features")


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
        c = self.cfg
        if c.k < 1:
            raise ValueError(f"behaviour.k must be >= 1, got {c.k}")
        if c.smoothing < 0 or c.min_prob < 0 or (c.smoothing == 0 and c.min_prob == 0):
            raise ValueError(
                "behaviour.smoothing and behaviour.min_prob must be >= 0 and not both 0: "
                "pi_b must never be 0 on a logged action"
            )
        if c.train_stride < 1:
            raise ValueError(f"behaviour.train_stride must be >= 1, got {c.train_stride}")
        if c.rerank_candidates != 0 and c.rerank_candidates < c.k:
            raise ValueError(f"behaviour.rerank_candidates must be 0 or >= k={c.k}, got {c.rerank_candidates}")
        if c.projection_dims is not None and c.projection_dims < 1:
            raise ValueError(f"behaviour.projection_dims must be None or >= 1, got {c.projection_dims}")
        if c.query_batch_size < 1:
            raise ValueError(f"behaviour.query_batch_size must be >= 1, got {c.query_batch_size}")
        self.index: NeighbourIndex | None = None
        self.projection: np.ndarray | None = None
        self.n_actions = 0
        self.build_seconds = 0.0
        self.from_cache = False

    # -- fitting ---------------------------------------------------------------------------
    def _standardise(self, x: np.ndarray) -> np.ndarray:
        out = np.asarray(x, dtype=np.float32)
        if self.cfg.standardise:
            out = (out - self.mean) / self.std
        return np.ascontiguousarray(out, dtype=np.float32)

    #: Config fields that change the built index (the cache key). parallel_batch_queries is
    #: among them because pynndescent compiles its search function with it at prepare time;
    #: the search-time settings (query_epsilon, rerank_candidates, batch sizes) are not.
    INDEX_FIELDS = (
        "standardise", "std_floor", "train_stride", "projection_dims", "n_neighbors", "n_trees", "n_iters",
        "max_candidates", "diversify_prob", "low_memory", "parallel_batch_queries", "seed",
    )

    def _index_key(self, x: np.ndarray, a: np.ndarray) -> str:
        h = hashlib.blake2b(digest_size=16)
        fields: dict[str, Any] = {f: getattr(self.cfg, f) for f in self.INDEX_FIELDS}
        fields["_format"] = CACHE_FORMAT
        try:  # the pickled graph belongs to one pynndescent version (read without importing numba)
            fields["_pynndescent"] = importlib.metadata.version("pynndescent")
        except importlib.metadata.PackageNotFoundError:
            fields["_pynndescent"] = None
        h.update(repr(sorted(fields.items())).encode())
        h.update(str(x.shape).encode())
        h.update(np.ascontiguousarray(x).data)
        h.update(np.ascontiguousarray(a).data)
        return h.hexdigest()

    def _cache_path(self, x: np.ndarray, a: np.ndarray) -> Path | None:
        if self.cfg.cache_dir is None:
            return None
        return Path(self.cfg.cache_dir) / f"nn_behaviour_{self._index_key(x, a)}.pkl"

    def _project(self, xs: np.ndarray) -> np.ndarray:
        if self.projection is None:
            return xs
        return np.ascontiguousarray(xs @ self.projection, dtype=np.float32)

    def fit(self, train_td: TensorDictBase, n_actions: int) -> "NearestNeighbourBehaviour":
        """Build the index on the training fold's ``observation`` and ``action``.

        Args:
            train_td: training-fold TensorDict in the tuple schema (rows time-ordered within
                each episode, as the dataset stores them; ``train_stride`` relies on it).
            n_actions: size of the action space.

        Returns:
            self.
        """
        c = self.cfg
        x = _as_numpy(train_td.get(schema.OBSERVATION), "train observation")
        a = np.asarray(train_td.get(schema.ACTION)).reshape(-1).astype(np.int64)
        if len(a) != len(x):
            raise ValueError(f"train fold has {len(x)} observations but {len(a)} actions")
        if c.train_stride > 1:
            x, a = x[:: c.train_stride], a[:: c.train_stride]
        if len(x) < c.k:
            raise ValueError(f"behaviour.k={c.k} exceeds the {len(x)} training states (train_stride={c.train_stride})")
        if a.min() < 0 or a.max() >= n_actions:
            raise ValueError(f"training actions must be in [0, {n_actions}), got [{a.min()}, {a.max()}]")
        _require_finite(x, "training observations")
        self.n_actions = int(n_actions)
        self.mean = x.mean(0, dtype=np.float64).astype(np.float32)
        self.std = np.maximum(x.std(0, dtype=np.float64), c.std_floor).astype(np.float32)
        self.train_actions = torch.from_numpy(np.ascontiguousarray(a))
        counts = np.bincount(a, minlength=n_actions).astype(np.float64)
        # the baseline gets the same smoothing *and* min_prob floor as pi_b, so the log-likelihood
        # gain compares the state's information only, not two different regularisations
        const = torch.from_numpy((counts + c.smoothing) / (len(a) + c.smoothing * n_actions))
        if c.min_prob > 0:
            const = const.clamp(min=c.min_prob)
            const = const / const.sum()
        self.constant_probs = const
        xs = self._standardise(x)
        self._train_std = xs
        self.projection = None
        t0 = time.perf_counter()
        if len(xs) < c.exact_threshold:
            # exact search is exact in any rotation: no projection, no re-ranking
            self.index = ExactIndex(xs, block_elems=c.exact_batch_size * c.exact_train_chunk)
        else:
            path = self._cache_path(x, a)
            if path is not None and path.exists():
                with open(path, "rb") as f:
                    cached = pickle.load(f)
                self.index, self.projection = cached["index"], cached["projection"]
                self.index.query_epsilon = c.query_epsilon  # search setting comes from cfg, not the cache
                self.from_cache = True
            else:
                if c.projection_dims is not None and c.projection_dims < xs.shape[1]:
                    self.projection = pca_projection(xs, c.projection_dims)
                self.index = PyNNDescentIndex(self._project(xs), c)
                if path is not None:
                    payload = {"index": self.index, "projection": self.projection}
                    atomic_write(path, lambda fh: pickle.dump(payload, fh, protocol=pickle.HIGHEST_PROTOCOL))
        self.build_seconds = time.perf_counter() - t0
        return self

    def _require_fit(self) -> NeighbourIndex:
        if self.index is None:
            raise RuntimeError("NearestNeighbourBehaviour.fit(train_td, n_actions) must be called first")
        return self.index

    # -- querying --------------------------------------------------------------------------
    def _search(self, qs: np.ndarray) -> np.ndarray:
        """k nearest (strided) training rows of standardised queries, in query batches."""
        index = self._require_fit()
        k = self.cfg.k
        if index.method == "exact":
            return index.query(qs, k)
        n_cand = self.cfg.rerank_candidates
        out = np.empty((len(qs), k), dtype=np.int64)
        step = self.cfg.query_batch_size
        for i in range(0, len(qs), step):
            q = qs[i : i + step]
            if n_cand:
                cand = index.query(self._project(q), min(n_cand, len(self._train_std)))
                out[i : i + step] = rerank_exact(self._train_std, q, cand, k)
            else:
                out[i : i + step] = index.query(self._project(q), k)
        return out

    def neighbours(self, observation: Tensor | np.ndarray) -> np.ndarray:
        """``[N, k]`` indices of the k nearest (strided) training states of raw observations.

        Raises:
            ValueError: when a query row holds NaN or inf (its distances, hence its neighbours
                and pi_b, would be arbitrary), with the count and the first bad row.
        """
        self._require_fit()
        x = _as_numpy(observation, "observation")
        _require_finite(x, "query observations")
        return self._search(self._standardise(x))

    def probs(self, td: TensorDictBase) -> Tensor:
        """``[N, A]`` float64 pi_b(.|s) for the rows of ``td`` (reads ``observation``)."""
        idx = torch.from_numpy(self.neighbours(td.get(schema.OBSERVATION)))
        return self._probs_of(idx)

    def _probs_of(self, idx: Tensor) -> Tensor:
        return smoothed_action_probs(self.train_actions[idx], self.n_actions, self.cfg.smoothing, self.cfg.min_prob)

    # -- checks ----------------------------------------------------------------------------
    def recall(self, td: TensorDictBase, n_sample: int | None = None) -> dict[str, Any]:
        """recall@k of the index against exact search on a seeded sample of ``td``'s rows.

        Exact search is over the same (strided) training states in the full standardised
        space, whatever projection the index uses.

        Returns:
            ``{"recall_at_k", "k", "n_sample", "method", "pi_b_mean_abs_diff",
            "index_seconds", "exact_seconds"}``; recall is the mean fraction of the exact k
            nearest neighbours that the index returns; ``pi_b_mean_abs_diff`` is the mean
            absolute difference of pi_b(a|s) between the two, over the sample and actions;
            the two timings are of the sample's searches.
        """
        self._require_fit()
        x = _as_numpy(td.get(schema.OBSERVATION), "observation")
        _require_finite(x, "query observations")
        n = min(len(x), n_sample or self.cfg.recall_sample)
        rows = np.sort(np.random.default_rng(self.cfg.seed).choice(len(x), size=n, replace=False))
        q = self._standardise(x[rows])
        t0 = time.perf_counter()
        got = self._search(q)
        t1 = time.perf_counter()
        truth = exact_knn(self._train_std, q, self.cfg.k, block_elems=self.cfg.exact_batch_size * self.cfg.exact_train_chunk)
        t2 = time.perf_counter()
        hits = [len(np.intersect1d(g, t, assume_unique=True)) for g, t in zip(got, truth)]
        dp = (self._probs_of(torch.from_numpy(got)) - self._probs_of(torch.from_numpy(truth))).abs().mean()
        return {
            "recall_at_k": float(np.mean(hits) / self.cfg.k),
            "k": int(self.cfg.k),
            "n_sample": int(n),
            "method": self._require_fit().method,
            "pi_b_mean_abs_diff": float(dp),
            "index_seconds": t1 - t0,
            "exact_seconds": t2 - t1,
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
