"""Nearest-neighbour behaviour policy: exact path (fast) and pynndescent (slow tier)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

import pickle

import evaluation.behaviour as behaviour_mod
from evaluation.behaviour import NearestNeighbourBehaviour, PyNNDescentIndex, exact_knn, smoothed_action_probs
from evaluation.config import BehaviourConfig


def _td(x: np.ndarray, a: np.ndarray) -> TensorDict:
    return TensorDict({"observation": torch.from_numpy(x.astype(np.float32)), "action": torch.from_numpy(a)}, batch_size=[len(a)])


def _clustered(n: int, seed: int, d: int = 8):
    # Two clusters; in cluster 1 the listener backchannels 80 % of the time, in cluster 0 10 %.
    rng = np.random.default_rng(seed)
    c = rng.integers(0, 2, n)
    x = rng.standard_normal((n, d)) * 0.5 + c[:, None] * 3.0
    a = (rng.random(n) < np.where(c == 1, 0.8, 0.1)).astype(np.int64)
    return x, a, c


def test_exact_knn_matches_brute_force():
    rng = np.random.default_rng(0)
    x, q = rng.standard_normal((300, 5)), rng.standard_normal((40, 5))
    d = ((q[:, None, :] - x[None]) ** 2).sum(-1)
    want = np.argsort(d, axis=1)[:, :7]
    assert (exact_knn(x, q, 7) == want).all()
    # tiny blocks force query blocking and train chunking: same answer
    assert (exact_knn(x, q, 7, block_elems=50) == want).all()


def test_smoothing_golden_and_never_zero():
    # k = 4 neighbours with actions [0, 0, 0, 0], A = 3, alpha = 0.5: (4.5, 0.5, 0.5) / 5.5
    p = smoothed_action_probs(torch.tensor([[0, 0, 0, 0]]), 3, 0.5, 0.0)
    assert p[0].tolist() == pytest.approx([4.5 / 5.5, 0.5 / 5.5, 0.5 / 5.5])
    # no smoothing, floor 0.01 then renormalise: (1, .01, .01) / 1.02
    p = smoothed_action_probs(torch.tensor([[0, 0, 0, 0]]), 3, 0.0, 0.01)
    assert p[0].tolist() == pytest.approx([1 / 1.02, 0.01 / 1.02, 0.01 / 1.02])
    with pytest.raises(ValueError, match="never be 0"):
        NearestNeighbourBehaviour(BehaviourConfig(smoothing=0.0, min_prob=0.0))


def test_behaviour_fit_probs_calibration_and_loglik():
    x, a, _ = _clustered(2000, 1)
    xt, at, ct = _clustered(500, 2)
    nn = NearestNeighbourBehaviour(BehaviourConfig(k=25, exact_threshold=10**9)).fit(_td(x, a), 2)
    assert nn.index.method == "exact"
    test = _td(xt, at)
    p = nn.probs(test)
    assert p.shape == (500, 2) and torch.allclose(p.sum(1), torch.ones(500, dtype=torch.float64))
    assert (p > 0).all()
    # cluster rates recovered: 0.8 and 0.1 (+- sampling noise of 25 neighbours)
    assert float(p[torch.from_numpy(ct == 1), 1].mean()) == pytest.approx(0.8, abs=0.05)
    assert float(p[torch.from_numpy(ct == 0), 1].mean()) == pytest.approx(0.1, abs=0.05)
    ll = nn.log_likelihood(test, p)
    # the state carries information about the action: beats the constant rate clearly
    assert ll["loglik_gain"] > 0.1
    cal = nn.calibration(test, p)
    assert cal["1"]["ece"] < 0.08
    assert sum(b["count"] for b in cal["1"]["bins"]) == 500
    rec = nn.recall(test, 100)
    assert rec["recall_at_k"] == 1.0 and rec["method"] == "exact"


def test_constant_state_gives_no_gain():
    # Uninformative state: pi_b ~ constant rate, log-likelihood gain ~ 0 (not > 0.05).
    rng = np.random.default_rng(3)
    x, a = rng.standard_normal((3000, 4)), (rng.random(3000) < 0.3).astype(np.int64)
    xt, at = rng.standard_normal((1000, 4)), (rng.random(1000) < 0.3).astype(np.int64)
    nn = NearestNeighbourBehaviour(BehaviourConfig(k=50)).fit(_td(x, a), 2)
    assert nn.log_likelihood(_td(xt, at))["loglik_gain"] < 0.05


def test_constant_rate_baseline_gets_the_same_min_prob_floor():
    """A rare action: pi_b is floored at min_prob, and so is the constant-rate baseline (the
    log-likelihood gain must not reward pi_b for a floor the baseline lacks)."""
    rng = np.random.default_rng(4)
    x = rng.standard_normal((2000, 3))
    a = np.zeros(2000, dtype=np.int64)
    a[:2] = 1  # 2 of 2000 frames: smoothed rate (2 + 0.01) / (2000 + 0.02) ~ 0.001 < min_prob
    cfg = BehaviourConfig(k=10, smoothing=0.01, min_prob=0.05)
    nn = NearestNeighbourBehaviour(cfg).fit(_td(x, a), 2)
    const = nn.constant_probs
    assert float(const.sum()) == pytest.approx(1.0)
    assert float(const[1]) == pytest.approx(0.05 / (0.05 + float((2000 - 2 + 0.01) / 2000.02)), rel=1e-9)
    assert float(const.min()) >= 0.047  # floored (then renormalised), as pi_b is
    assert float(nn.probs(_td(x[:50], a[:50])).min()) >= 0.047


def test_fit_rejects_bad_input():
    x, a, _ = _clustered(50, 0)
    with pytest.raises(ValueError, match="exceeds"):
        NearestNeighbourBehaviour(BehaviourConfig(k=100)).fit(_td(x, a), 2)
    with pytest.raises(ValueError, match="training actions"):
        NearestNeighbourBehaviour(BehaviourConfig(k=5)).fit(_td(x, a + 1), 2)
    with pytest.raises(RuntimeError, match="fit"):
        NearestNeighbourBehaviour().probs(_td(x, a))


class _StandInIndex:
    """Picklable stand-in for PyNNDescentIndex (exact search, no numba), recording its epsilon."""

    method = "pynndescent"

    def __init__(self, data: np.ndarray, cfg: BehaviourConfig) -> None:
        self._data = data
        self.query_epsilon = cfg.query_epsilon
        self.used_epsilon: list[float | None] = []

    def query(self, x: np.ndarray, k: int) -> np.ndarray:
        self.used_epsilon.append(self.query_epsilon)
        return exact_knn(self._data, x, k)


def test_cached_index_takes_query_epsilon_from_config(tmp_path, monkeypatch):
    # A cached index must search with the configured epsilon, not the one it was built with.
    monkeypatch.setattr(behaviour_mod, "PyNNDescentIndex", _StandInIndex)
    x, a, _ = _clustered(300, 11, d=4)
    mk = lambda eps: BehaviourConfig(k=5, exact_threshold=10, cache_dir=str(tmp_path), query_epsilon=eps)
    first = NearestNeighbourBehaviour(mk(0.05)).fit(_td(x, a), 2)
    assert not first.from_cache and first.index.query_epsilon == 0.05
    second = NearestNeighbourBehaviour(mk(0.4)).fit(_td(x, a), 2)
    assert second.from_cache
    second.probs(_td(x[:3], a[:3]))
    assert second.index.used_epsilon[-1] == 0.4


def test_pynndescent_index_pickle_drops_query_epsilon():
    # The real wrapper (built without pynndescent: only its pickling is under test).
    idx = object.__new__(PyNNDescentIndex)
    idx._nnd = {"graph": [1, 2, 3]}
    idx.query_epsilon = 0.05
    back = pickle.loads(pickle.dumps(idx))
    assert back._nnd == {"graph": [1, 2, 3]} and back.query_epsilon is None
    with pytest.raises(RuntimeError, match="query_epsilon"):
        back.query(np.zeros((1, 2), dtype=np.float32), 1)


@pytest.mark.slow
def test_pynndescent_backend_recall_and_cache(tmp_path):
    # Bounded: 6000 x 16 points; includes numba compilation on a fresh machine.
    x, a, _ = _clustered(6000, 5, d=16)
    xt, at, _ = _clustered(300, 6, d=16)
    cfg = BehaviourConfig(k=10, exact_threshold=1000, cache_dir=str(tmp_path), n_jobs=1)
    nn = NearestNeighbourBehaviour(cfg).fit(_td(x, a), 2)
    assert nn.index.method == "pynndescent" and not nn.from_cache
    rec = nn.recall(_td(xt, at), 200)
    assert rec["recall_at_k"] >= 0.9
    p = nn.probs(_td(xt, at))
    exact = NearestNeighbourBehaviour(BehaviourConfig(k=10)).fit(_td(x, a), 2).probs(_td(xt, at))
    assert float((p - exact).abs().mean()) < 0.02
    again = NearestNeighbourBehaviour(cfg).fit(_td(x, a), 2)
    assert again.from_cache and torch.equal(again.probs(_td(xt, at)), p)
    assert len(list(tmp_path.glob("*.pkl"))) == 1 and not list(tmp_path.glob("*.tmp"))


# -- projection, re-ranking, temporal subsampling, cache key (fast: exact stand-in, no numba) --


def _autocorrelated(n: int, seed: int, d: int = 12, n_latent: int = 3, window: int = 40):
    """Realistic-shaped states: 1 s moving averages (40 frames) of a few latent factors mixed
    into d features plus a little noise, so consecutive rows are nearly identical and the
    intrinsic dimension is low, like dyad's 1 s summary statistics at 40 Hz."""
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((n + window, n_latent))
    c = np.cumsum(z, 0)
    smooth = (c[window:] - c[:-window]) / np.sqrt(window)
    x = smooth @ rng.standard_normal((n_latent, d)) + 0.05 * rng.standard_normal((n, d))
    a = (rng.random(n) < 1 / (1 + np.exp(-2 * smooth[:, 0] + 2))).astype(np.int64)
    return x.astype(np.float32), a


def test_pca_projection_full_dims_is_a_rotation():
    x, _ = _autocorrelated(3000, 0)
    p = behaviour_mod.pca_projection(x, x.shape[1])
    assert np.allclose(p.T @ p, np.eye(x.shape[1]), atol=1e-5)
    q, _ = _autocorrelated(200, 1)
    # same neighbours in the rotated space (ties aside: continuous data)
    assert (exact_knn(x @ p, q @ p, 10) == exact_knn(x, q, 10)).mean() > 0.999
    # deterministic, sign-fixed; the first component carries the most variance
    assert np.array_equal(behaviour_mod.pca_projection(x, 3), behaviour_mod.pca_projection(x.copy(), 3))
    var = (x @ behaviour_mod.pca_projection(x, 3)).var(0)
    assert var[0] >= var[1] >= var[2]
    with pytest.raises(ValueError, match="projection_dims"):
        behaviour_mod.pca_projection(x, 13)


def test_rerank_exact_keeps_the_nearest_candidates():
    rng = np.random.default_rng(2)
    x, q = rng.standard_normal((100, 4)).astype(np.float32), rng.standard_normal((5, 4)).astype(np.float32)
    all_rows = np.tile(np.arange(100), (5, 1))[:, ::-1]  # every row, in the wrong order
    assert (behaviour_mod.rerank_exact(x, q, all_rows, 6) == exact_knn(x, q, 6)).all()
    cand = np.full((5, 8), -1)
    cand[:, :6] = all_rows[:, :6]  # -1 (no candidate) ranks last
    assert (behaviour_mod.rerank_exact(x, q, cand, 6) >= 0).all()
    with pytest.raises(ValueError, match="candidates"):
        behaviour_mod.rerank_exact(x, q, all_rows[:, :3], 6)


def _stand_in(monkeypatch):
    monkeypatch.setattr(behaviour_mod, "PyNNDescentIndex", _StandInIndex)


def test_projection_full_dims_reproduces_unprojected_neighbours(monkeypatch):
    _stand_in(monkeypatch)
    x, a = _autocorrelated(4000, 3)
    xq, aq = _autocorrelated(300, 4)
    base = NearestNeighbourBehaviour(BehaviourConfig(k=10, exact_threshold=10**9)).fit(_td(x, a), 2)
    want = base.neighbours(xq)
    for dims in (12, 50, None):  # >= d or None: no projection at all
        nn = NearestNeighbourBehaviour(BehaviourConfig(k=10, exact_threshold=100, projection_dims=dims)).fit(_td(x, a), 2)
        assert nn.projection is None and nn.index.method == "pynndescent"
        assert np.array_equal(nn.neighbours(xq), want)


def test_low_projection_loses_neighbours_and_rerank_restores_them(monkeypatch):
    _stand_in(monkeypatch)
    x, a = _autocorrelated(4000, 5, d=12, n_latent=6)
    xq, aq = _autocorrelated(300, 6, d=12, n_latent=6)
    mk = lambda **kw: NearestNeighbourBehaviour(BehaviourConfig(k=10, exact_threshold=100, projection_dims=2, **kw))
    plain = mk().fit(_td(x, a), 2)
    assert plain.projection.shape == (12, 2)
    r_plain = plain.recall(_td(xq, aq), 300)["recall_at_k"]
    r_rerank = mk(rerank_candidates=60).fit(_td(x, a), 2).recall(_td(xq, aq), 300)["recall_at_k"]
    # recall is measured in the full space: 2 of 6 latent directions miss neighbours, and
    # exact re-ranking of a wider candidate list recovers many of them
    assert r_plain < 0.8 and r_rerank > r_plain + 0.1
    # candidates = every training row: re-ranking is exact search
    full = mk(rerank_candidates=4000).fit(_td(x, a), 2)
    assert full.recall(_td(xq, aq), 300)["recall_at_k"] == 1.0


def test_query_batches_do_not_change_the_answer(monkeypatch):
    _stand_in(monkeypatch)
    x, a = _autocorrelated(2000, 7)
    xq, _ = _autocorrelated(100, 8)
    mk = lambda b: NearestNeighbourBehaviour(BehaviourConfig(k=5, exact_threshold=10, projection_dims=4,
                                                             rerank_candidates=20, query_batch_size=b))
    assert np.array_equal(mk(7).fit(_td(x, a), 2).neighbours(xq), mk(10_000).fit(_td(x, a), 2).neighbours(xq))


def test_train_stride_keeps_every_sth_training_row():
    x, a = _autocorrelated(3000, 9)
    xq, _ = _autocorrelated(50, 10)
    nn = NearestNeighbourBehaviour(BehaviourConfig(k=5, train_stride=3)).fit(_td(x, a), 2)
    assert torch.equal(nn.train_actions, torch.from_numpy(a[::3]))
    assert np.array_equal(nn.neighbours(xq), NearestNeighbourBehaviour(BehaviourConfig(k=5)).fit(_td(x[::3], a[::3]), 2).neighbours(xq))
    with pytest.raises(ValueError, match="train_stride"):
        NearestNeighbourBehaviour(BehaviourConfig(train_stride=0))
    with pytest.raises(ValueError, match="exceeds"):
        NearestNeighbourBehaviour(BehaviourConfig(k=20, train_stride=200)).fit(_td(x, a), 2)


def test_config_rejects_bad_index_settings():
    with pytest.raises(ValueError, match="rerank_candidates"):
        NearestNeighbourBehaviour(BehaviourConfig(k=20, rerank_candidates=10))
    with pytest.raises(ValueError, match="projection_dims"):
        NearestNeighbourBehaviour(BehaviourConfig(projection_dims=0))
    with pytest.raises(ValueError, match="query_batch_size"):
        NearestNeighbourBehaviour(BehaviourConfig(query_batch_size=0))


def test_cache_key_changes_with_every_index_parameter():
    x, a = _autocorrelated(500, 11)
    key = lambda **kw: NearestNeighbourBehaviour(BehaviourConfig(**kw))._index_key(x, a)
    base = key()
    changed = {
        "standardise": False, "std_floor": 1e-3, "train_stride": 2, "projection_dims": 8, "n_neighbors": 12,
        "n_trees": 4, "n_iters": 3, "max_candidates": 7, "diversify_prob": 0.5, "low_memory": False,
        "parallel_batch_queries": not BehaviourConfig().parallel_batch_queries, "seed": 1,
    }
    assert set(changed) == set(NearestNeighbourBehaviour.INDEX_FIELDS)
    keys = {f: key(**{f: v}) for f, v in changed.items()}
    assert base not in keys.values() and len(set(keys.values())) == len(keys)
    # search-time settings do not rebuild the index
    for f, v in {"query_epsilon": 0.1, "rerank_candidates": 40, "query_batch_size": 99, "k": 7, "recall_sample": 5}.items():
        assert key(**{f: v}) == base, f
    # nor does the data stay out of it
    assert NearestNeighbourBehaviour()._index_key(x[:-1], a[:-1]) != base
    assert NearestNeighbourBehaviour()._index_key(x, 1 - a) != base


def test_cached_projected_index_reloads_with_its_projection(tmp_path, monkeypatch):
    _stand_in(monkeypatch)
    x, a = _autocorrelated(2000, 12)
    xq, aq = _autocorrelated(100, 13)
    cfg = BehaviourConfig(k=5, exact_threshold=10, projection_dims=4, rerank_candidates=20, cache_dir=str(tmp_path))
    first = NearestNeighbourBehaviour(cfg).fit(_td(x, a), 2)
    again = NearestNeighbourBehaviour(cfg).fit(_td(x, a), 2)
    assert again.from_cache and np.array_equal(again.projection, first.projection)
    assert torch.equal(again.probs(_td(xq, aq)), first.probs(_td(xq, aq)))
    other = NearestNeighbourBehaviour(BehaviourConfig(k=5, exact_threshold=10, projection_dims=6, cache_dir=str(tmp_path))).fit(_td(x, a), 2)
    assert not other.from_cache and len(list(tmp_path.glob("*.pkl"))) == 2
    assert not [p for p in tmp_path.iterdir() if p.suffix == ".tmp"]


def _smoke_corpus_fold(cache_dir):
    """Fold 0 of the smoke-scale simulated corpus: real dyad states (dyad.simulate +
    dyad.features through the pipeline's cached stages), ~14 k train + ~3.6 k test rows."""
    from hydra import compose, initialize_config_module

    from dyad.config import to_run_config
    from dyad.experiments.pipeline import ArtifactCache, build_tuples, load_corpus
    from dyad.mdp import loso_fold

    with initialize_config_module(config_module="dyad.conf", version_base="1.3"):
        rc = to_run_config(compose("run", overrides=["experiment=smoke", f"cache_dir={cache_dir}"]))
    cache = ArtifactCache(str(cache_dir))
    corpus, _ = load_corpus(rc, cache, progress=False)
    fold = loso_fold(build_tuples(rc, corpus, cache), 0, n_folds=int(rc.mdp.n_folds), normalize=False)
    pick = lambda td: _td(np.asarray(td["observation"]), np.asarray(td["action"]).reshape(-1))
    return pick(fold.train), pick(fold.test)


@pytest.mark.slow
def test_configured_pynndescent_index_recall_on_real_states(tmp_path):
    # The shipped defaults (graph parameters; projection and re-ranking are off by default),
    # only exact_threshold lowered so that pynndescent serves; recall is against exact search
    # in the full space.
    train, test = _smoke_corpus_fold(tmp_path / "cache")
    cfg = BehaviourConfig(exact_threshold=1000, cache_dir=str(tmp_path / "index"))
    nn = NearestNeighbourBehaviour(cfg).fit(train, 2)
    assert nn.index.method == "pynndescent"
    rec = nn.recall(test, 500)
    assert rec["recall_at_k"] >= 0.9, rec
    assert rec["pi_b_mean_abs_diff"] < 0.02, rec
    again = NearestNeighbourBehaviour(cfg).fit(train, 2)
    assert again.from_cache and torch.equal(again.probs(test[:200]), nn.probs(test[:200]))


def test_nan_query_rows_are_rejected_with_the_count_and_first_row():
    x, a, _ = _clustered(200, 0)
    nn = NearestNeighbourBehaviour(BehaviourConfig(k=5)).fit(_td(x, a), 2)
    q = x[:10].copy()
    q[3, 2] = np.nan
    q[7, 0] = np.inf
    with pytest.raises(ValueError, match=r"query observations contain NaN or inf in 2 of 10 rows \(first: row 3, feature column\(s\) \[2\]\)"):
        nn.probs(_td(q, a[:10]))
    with pytest.raises(ValueError, match="2 of 10 rows"):
        nn.recall(_td(q, a[:10]), 5)
    xt = x.copy()
    xt[11, 1] = np.nan
    with pytest.raises(ValueError, match=r"training observations contain NaN or inf in 1 of 200 rows \(first: row 11"):
        NearestNeighbourBehaviour(BehaviourConfig(k=5)).fit(_td(xt, a), 2)


def test_exact_search_block_budget_comes_from_config():
    x, a, _ = _clustered(300, 0)
    ref = NearestNeighbourBehaviour(BehaviourConfig(k=5)).fit(_td(x, a), 2)
    small = NearestNeighbourBehaviour(BehaviourConfig(k=5, exact_batch_size=3, exact_train_chunk=7)).fit(_td(x, a), 2)
    assert small.index._block == 21 and ref.index._block == 2048 * 8192
    np.testing.assert_array_equal(small.neighbours(x[:50]), ref.neighbours(x[:50]))
