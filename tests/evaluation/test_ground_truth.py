"""Ground truth on the simulated partner: restore + rollout reproduces the recording exactly,
and the true values are reproducible Monte-Carlo estimates with standard errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from evaluation.config import GroundTruthConfig
from evaluation.ground_truth import estimator_errors, sample_windows
from evaluation.ope import make_windows


def test_sample_windows_and_estimator_errors():
    w = make_windows(torch.zeros(50, dtype=torch.long), torch.arange(50), 10)
    assert sample_windows(w, None, 0).tolist() == list(range(41))
    s = sample_windows(w, 5, 3)
    assert len(set(s.tolist())) == 5 and (np.diff(s) > 0).all()
    assert sample_windows(w, 5, 3).tolist() == s.tolist()
    # bias = V - truth; rmse with replicates = sqrt(mean (V_b - truth)^2): reps 1, 3 -> sqrt((1 + 1) / 2) = 1
    err = estimator_errors({"step_wis": {"value": 2.5}}, 2.0, {"step_wis": torch.tensor([1.0, 3.0])})
    assert err["step_wis"] == {"bias": 0.5, "rmse": 1.0}
    assert estimator_errors({"ordinary_is": {"value": 1.0}}, 2.0)["ordinary_is"] == {"bias": -1.0, "rmse": 1.0}


def _builtin_td():
    from dyad.mdp.builtin import builtin_dialog

    b = builtin_dialog()
    a = b.arrays
    T = a.features[0].shape[0]
    parts = []
    for agent in (0, 1):
        parts.append(TensorDict({
            "observation": torch.from_numpy(a.features[1 - agent][:-1]),
            "action": torch.from_numpy(a.actions[agent][:-1]),
            "agent": torch.full((T - 1,), agent), "speaker": torch.full((T - 1,), agent),
            "dialog": torch.zeros(T - 1, dtype=torch.long), "episode": torch.full((T - 1,), agent),
            "frame": torch.arange(T - 1),
            "next": {"reward": torch.from_numpy(a.rewards[agent][1:])[:, None]},
        }, batch_size=[T - 1]))
    return b, torch.cat(parts)


@pytest.mark.slow
def test_ground_truth_on_builtin_simulated_dialog():
    from dyad.features import FeatureConfig, StreamingExtractor
    from dyad.mdp.builtin import BUILTIN_DIALOG_INDEX
    from dyad.mdp.simulated import builtin_partner
    from dyad.rewards import RewardConfig
    from evaluation.ground_truth import ground_truth_value, rollout_rewards

    b, td = _builtin_td()
    partner = builtin_partner(BUILTIN_DIALOG_INDEX, action_names=b.action_names)
    # (1) restore + behaviour replay through the policy path reproduces states and rewards
    ex = StreamingExtractor(FeatureConfig())
    for agent, start in ((0, 300), (1, 20)):
        r, acts, rows = rollout_rewards(partner, agent, start, 30, lambda o, f: -1, extractor=ex, warmup_frames=60,
                                        tail_frames=80, reward_cfg=RewardConfig(), hop_s=0.025)
        np.testing.assert_array_equal(rows, b.arrays.features[1 - agent][start : start + 30])
        np.testing.assert_allclose(r, b.arrays.rewards[agent][start + 1 : start + 31], rtol=0, atol=1e-6)
    # (2) true values on 2 sampled windows, 2 rollouts each
    med = float(td.get("observation")[:, 0].median())
    q_fn = lambda t: torch.stack([torch.zeros(t.batch_size[0]), t.get("observation")[:, 0] - med], 1)  # noqa: E731
    w = make_windows(td.get("episode"), td.get("frame"), 30, group=td.get("dialog"))
    cfg = GroundTruthConfig(n_windows=2, n_rollouts=2, seed=0)
    make = lambda d: builtin_partner(BUILTIN_DIALOG_INDEX, action_names=b.action_names)  # noqa: E731
    gt = ground_truth_value(q_fn, td, w, make, cfg, gamma=0.99, greedy_prob=0.9)
    assert gt["behaviour_replay_max_abs_error"] < 1e-6  # exact restore, common random numbers
    assert gt["n_windows"] == 2 and gt["n_rollouts"] == 2 and gt["n_windows_total"] == w.n_windows
    assert math.isfinite(gt["value"]) and gt["se"] >= 0 and math.isfinite(gt["se_mc"])
    assert gt["greedy_gain"] == pytest.approx(gt["greedy_value"] - gt["behaviour_value"])
    again = ground_truth_value(q_fn, td, w, make, cfg, gamma=0.99, greedy_prob=0.9)
    assert again["value"] == gt["value"] and again["greedy_value"] == gt["greedy_value"]
