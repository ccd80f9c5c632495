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


# --- own-action state (mdp.own_action_state): rebuilt from the rollout's own actions ----------
def _actions(n: int, seed: int) -> np.ndarray:
    # runs of random length and label, so runs cross the cap and labels change without "none"
    rng = np.random.default_rng(seed)
    out: list[int] = []
    while len(out) < n:
        out += [int(rng.integers(0, 3))] * int(rng.integers(1, 14))
    return np.asarray(out[:n], dtype=np.int64)


def test_own_action_state_matches_mdp_definition():
    from dyad.mdp.tuples import own_action_features
    from evaluation.ground_truth import OwnActionState

    acts = _actions(300, 0)
    hop, cap = 0.025, 0.2  # cap = 8 frames, runs up to 13
    feats = own_action_features(acts, 3, hop, cap)
    for start in (0, 1, 7, 40, 123, 250):
        s = OwnActionState(feats[start], hop_s=hop, max_run_s=cap)
        for t in range(start, 299):
            np.testing.assert_array_equal(s.state(), feats[t], err_msg=f"start {start}, frame {t}")
            s.push(int(acts[t]))


class _FakeStep:
    audio = np.zeros((2, 4), dtype=np.float32)


class _FakePartner:
    def restore(self, f: int) -> None:
        self.t = f

    def step(self, acts):
        self.t += 1
        return _FakeStep()

    def dialog_so_far(self, include_open: bool = True):
        return None


class _FakeExtractor:
    """Two partner 'features' per frame; rows carry the frame they describe."""

    n_features = 2

    def __init__(self, cfg=None) -> None:
        self.reset()

    def reset(self) -> None:
        self.n = 0

    def push(self, chunk):
        self.n += 1
        return np.array([[float(self.n), 0.5]], dtype=np.float32)


def test_ground_truth_appends_own_action_columns_from_rollout_actions(monkeypatch):
    import dyad.features
    import dyad.rewards
    from dyad.mdp import schema
    from dyad.mdp.config import MdpConfig
    from dyad.mdp.tuples import own_action_features
    from evaluation.ground_truth import ground_truth_value

    monkeypatch.setattr(dyad.features, "StreamingExtractor", _FakeExtractor)
    monkeypatch.setattr(dyad.rewards, "agent_rewards", lambda dialog, cfg, hop_s: np.zeros((2, 1000)))
    hop, n, T = 0.025, 200, 12
    mdp = MdpConfig(own_action_state=True, own_action_max_run_s=0.1)  # cap = 4 frames
    recorded = _actions(n + 1, 1)
    own = own_action_features(recorded, 3, hop, mdp.own_action_max_run_s)
    policy = lambda f: (f // 5) % 3 if f % 11 else 0  # noqa: E731  the greedy action at frame f
    td = TensorDict({
        schema.OBSERVATION: torch.cat([torch.zeros(n, 2), torch.from_numpy(own[:n])], 1),
        schema.OWN_ACTION_STATE: torch.from_numpy(own[:n]),
        schema.ACTION: torch.from_numpy(recorded[:n]),
        schema.AGENT: torch.zeros(n, dtype=torch.long), schema.DIALOG: torch.zeros(n, dtype=torch.long),
        schema.EPISODE: torch.zeros(n, dtype=torch.long), schema.FRAME: torch.arange(n),
        schema.REWARD: torch.zeros(n, 1),
    }, batch_size=[n])
    seen: list[tuple[int, np.ndarray]] = []

    def q_fn(t):
        f = int(t.get(schema.FRAME)[0])
        seen.append((f, t.get(schema.OBSERVATION)[0].numpy().copy()))
        return torch.nn.functional.one_hot(torch.tensor([policy(f)]), 3).float()

    w = make_windows(td.get(schema.EPISODE), td.get(schema.FRAME), T)
    cfg = GroundTruthConfig(n_windows=4, n_rollouts=1, seed=3, warmup_s=0.1, tail_s=0.0)
    with pytest.raises(ValueError, match="mdp_cfg"):
        ground_truth_value(q_fn, td, w, lambda d: _FakePartner(), cfg, gamma=0.9, greedy_prob=1.0, hop_s=hop)
    seen.clear()
    ground_truth_value(q_fn, td, w, lambda d: _FakePartner(), cfg, gamma=0.9, greedy_prob=1.0, hop_s=hop, mdp_cfg=mdp)
    assert len(seen) == 4 * 2 * T  # greedy + one evaluation rollout per window, T decisions each
    for i in range(0, len(seen), T):
        start = seen[i][0]
        acts = np.concatenate([recorded[:start], [policy(f) for f in range(start, start + T)]])
        expect = own_action_features(acts, 3, hop, mdp.own_action_max_run_s)
        for k in range(T):
            f, obs = seen[i + k]
            assert f == start + k and obs.shape == (2 + 4,)
            np.testing.assert_array_equal(obs[2:], expect[start + k], err_msg=f"window at {start}, step {k}")
    # extra columns with no own_action_state key to explain them: a clear error
    bad = td.exclude(schema.OWN_ACTION_STATE)
    with pytest.raises(ValueError, match="own_action_state"):
        ground_truth_value(q_fn, bad, w, lambda d: _FakePartner(), cfg, gamma=0.9, greedy_prob=1.0, hop_s=hop, mdp_cfg=mdp)
