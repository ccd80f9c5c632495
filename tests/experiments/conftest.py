"""Fixtures for the experiments tests: a synthetic RunResults with known numbers."""

from __future__ import annotations

import numpy as np
import pytest

from dyad.experiments.results import (
    BEHAVIOUR, HUMAN, METRIC_BELLMAN, RunResults, naturalness_metric, ope_metric, truth_metric,
)


def make_results(seed: int = 0, shift: float = 0.0, algorithms=("nfq", "dqn", "batch_dqn"), n_folds: int = 5) -> RunResults:
    rng = np.random.default_rng(seed)
    r = RunResults(meta={"action_names": ["none", "laugh"], "ope_horizon": 250})
    for k in range(n_folds):
        b = r.fold(BEHAVIOUR, k, test_session=f"s{k}", seed=seed)
        b.metrics[ope_metric("behaviour")] = 23.0 + rng.normal()
        b.metrics[truth_metric()] = 23.5
        b.metrics["ground_truth.ope.behaviour.value"] = 23.5  # recorded return on the truth's windows
        h = r.fold(HUMAN, k, test_session=f"s{k}", seed=seed)
        h.durations["laugh"] = list(rng.lognormal(-0.3, 0.7, size=20))
        for i, a in enumerate(algorithms):
            f = r.fold(a, k, test_session=f"s{k}", seed=seed)
            f.metrics[METRIC_BELLMAN] = 0.05 - 0.01 * i + shift + 0.001 * rng.normal()
            for est in ("step_wis", "per_decision_is", "ordinary_is"):
                v = 24.0 + i + rng.normal()
                f.metrics[ope_metric(est)] = v
                f.metrics[ope_metric(est, "ci_low")] = v - 1.0
                f.metrics[ope_metric(est, "ci_high")] = v + 1.0
                f.metrics[f"ground_truth.ope.{est}.value"] = 24.4 + i  # recomputed on the truth's windows
                f.metrics[ope_metric(est, "bias")] = -0.1
                f.metrics[ope_metric(est, "rmse")] = 0.3
            f.metrics[truth_metric()] = 24.5 + i
            f.metrics[truth_metric("se")] = 0.1
            f.metrics[naturalness_metric("laugh", "kl")] = 0.2 + 0.01 * i
            f.durations["laugh"] = list(rng.lognormal(-0.2, 0.8, size=15))
            f.history = [{"epoch": e, "train_bellman_residual": 0.1 / (e + 1), "test_bellman_residual": 0.12 / (e + 1)}
                         for e in range(5)]
    t = np.arange(1, 401) * 0.025
    r.timeline = {"dialog": "d0", "agent": 0, "time": t.tolist(), "reward": (0.2 + 0.05 * np.sin(t)).tolist(),
                  "recorded_action": (np.sin(t) > 0.9).astype(int).tolist(),
                  "policy_action": {"batch_dqn": (np.sin(t) > 0.8).astype(int).tolist()},
                  "action_names": ["none", "laugh"], "partner_turns": [[0.5, 3.0], [5.0, 8.0]],
                  "partner_events": {"laugh": [[3.0, 3.8]]}, "cues": [2.9]}
    return r


@pytest.fixture
def fake_results() -> RunResults:
    return make_results()
