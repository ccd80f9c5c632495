"""Ground truth on the simulated partner: restore + rollout reproduces the recording exactly,
and the true values are reproducible Monte-Carlo estimates with standard errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from evaluation.config import GroundTruthConfig
from evaluation.ground_truth import estimator_errors, sample_windows
from evaluation.ope import make_windows

from .fake_partners import FakeExtractor, FakePartner, action_reward_setup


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
    return b, b.transitions()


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
    # (1b) the warm-up-once path (_WindowStart: extractor snapshot + restore(start + 1)) gives
    # exactly the rollout of the warm-up-every-time path, for a policy that laughs
    from evaluation.ground_truth import _WindowStart

    med0 = float(np.median(b.arrays.features[1][:, 0]))
    choose = lambda o, f: int((f // 7) % 2 == 0 or o[0] > med0)  # noqa: E731  laughs in runs, reads the state
    for agent, start in ((0, 300), (1, 20)):
        r_old, a_old, _ = rollout_rewards(partner, agent, start, 30, choose, extractor=ex, warmup_frames=60,
                                          tail_frames=80, reward_cfg=RewardConfig(), hop_s=0.025)
        ws = _WindowStart(partner, agent, start, ex, 60)
        for _ in range(2):  # twice: the snapshot is not consumed
            r_new, a_new = ws.rollout(30, choose, tail_frames=80, reward_cfg=RewardConfig(), hop_s=0.025)
            np.testing.assert_array_equal(a_new, a_old)
            np.testing.assert_array_equal(r_new, r_old)
        assert a_old.min() == 0 and a_old.max() == 1
    # (2) true values on 2 sampled windows, 2 rollouts each
    med = float(td.get("observation")[:, 0].median())
    q_fn = lambda t: torch.stack([torch.zeros(t.batch_size[0]), t.get("observation")[:, 0] - med], 1)  # noqa: E731
    w = make_windows(td.get("episode"), td.get("frame"), 30, group=td.get("dialog"))
    cfg = GroundTruthConfig(n_windows=2, n_rollouts=2, seed=0)
    make = lambda d: builtin_partner(BUILTIN_DIALOG_INDEX, action_names=b.action_names)  # noqa: E731
    gt = ground_truth_value(q_fn, td, w, make, cfg, gamma=0.99, greedy_prob=0.9, hop_s=0.025)
    assert gt["behaviour_replay_max_abs_error"] < 1e-6  # exact restore, common random numbers
    assert gt["n_windows"] == 2 and gt["n_rollouts"] == 2 and gt["n_windows_total"] == w.n_windows
    assert math.isfinite(gt["value"]) and gt["se"] >= 0 and math.isfinite(gt["se_mc"])
    assert gt["greedy_gain"] == pytest.approx(gt["greedy_value"] - gt["behaviour_value"])
    again = ground_truth_value(q_fn, td, w, make, cfg, gamma=0.99, greedy_prob=0.9, hop_s=0.025)
    assert again["value"] == gt["value"] and again["greedy_value"] == gt["greedy_value"]


@pytest.mark.slow
def test_lockstep_rollouts_on_the_builtin_simulated_dialog_give_the_sequential_values():
    """The real chain: simulated partners rendering audio, the multi-stream feature extractor
    and a Q-function that reads the streamed state: rollouts run together give exactly the
    one-by-one values (3 windows x (greedy + 2 rollouts) in groups of 4: a group holds
    rollouts of two windows, and a window's rollouts are split across groups)."""
    from dyad.mdp.builtin import BUILTIN_DIALOG_INDEX
    from dyad.mdp.simulated import builtin_partner
    from evaluation.ground_truth import ground_truth_value

    b, td = _builtin_td()
    med = float(td.get("observation")[:, 0].median())
    q_fn = lambda t: torch.stack([torch.zeros(t.batch_size[0]), t.get("observation")[:, 0] - med], 1)  # noqa: E731
    w = make_windows(td.get("episode"), td.get("frame"), 30, group=td.get("dialog"))
    first = builtin_partner(BUILTIN_DIALOG_INDEX, action_names=b.action_names)

    def make(d):  # partners sharing one recording, as from_dialog partners share a state file
        from dyad.simulate import InteractivePartner

        return InteractivePartner(first.cfg, first.seed, first.dialog_index, first.duration_s, session_index=first.session_index,
                                  action_names=first.action_names, recording=first.recording)

    base = dict(n_windows=3, n_rollouts=2, seed=1, replay_check_windows=1, max_relative_se=1.0)
    ref = ground_truth_value(q_fn, td, w, make, GroundTruthConfig(**base, batch_rollouts=1), gamma=0.99, greedy_prob=0.9, hop_s=0.025)
    got = ground_truth_value(q_fn, td, w, make, GroundTruthConfig(**base, batch_rollouts=4), gamma=0.99, greedy_prob=0.9, hop_s=0.025)
    assert got["window_positions"] == ref["window_positions"]
    assert got["window_values"] == ref["window_values"] and got["window_greedy"] == ref["window_greedy"]
    assert got["value"] == ref["value"] and got["gain"] == ref["gain"]
    assert len(set(ref["window_values"])) == 3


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


@pytest.mark.parametrize("batch_rollouts", [1, 3, 8])
def test_ground_truth_appends_own_action_columns_from_rollout_actions(monkeypatch, batch_rollouts):
    import dyad.features
    import dyad.rewards
    from dyad.mdp import schema
    from dyad.mdp.config import MdpConfig
    from dyad.mdp.tuples import own_action_features
    from evaluation.ground_truth import ground_truth_value

    monkeypatch.setattr(dyad.features, "StreamingExtractor", FakeExtractor)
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
    calls: list[tuple[np.ndarray, np.ndarray]] = []  # per q_fn call: frames [B], observations [B, 6]

    def q_fn(t):
        f = t.get(schema.FRAME)
        calls.append((f.numpy().copy(), t.get(schema.OBSERVATION).numpy().copy()))
        return torch.nn.functional.one_hot(torch.tensor([policy(int(x)) for x in f]), 3).float()

    w = make_windows(td.get(schema.EPISODE), td.get(schema.FRAME), T)
    cfg = GroundTruthConfig(n_windows=4, n_rollouts=1, seed=3, warmup_s=0.1, tail_s=0.0, batch_rollouts=batch_rollouts)
    with pytest.raises(ValueError, match="mdp_cfg"):
        ground_truth_value(q_fn, td, w, lambda d: FakePartner(), cfg, gamma=0.9, greedy_prob=1.0, hop_s=hop)
    calls.clear()
    ground_truth_value(q_fn, td, w, lambda d: FakePartner(), cfg, gamma=0.9, greedy_prob=1.0, hop_s=hop, mdp_cfg=mdp)
    # greedy + one evaluation rollout per window, T decisions each; a call is one step of the
    # rollouts running together (of one rollout with batch_rollouts = 1), so step k = call % T
    assert sum(len(f) for f, _ in calls) == 4 * 2 * T
    assert max(len(f) for f, _ in calls) == min(batch_rollouts, 4 * 2)
    starts = []
    for c, (frames_, obs_) in enumerate(calls):
        k = c % T
        for f, obs in zip(frames_, obs_):
            start = int(f) - k
            starts.append(start)
            acts = np.concatenate([recorded[:start], [policy(x) for x in range(start, start + T)]])
            expect = own_action_features(acts, 3, hop, mdp.own_action_max_run_s)
            assert obs.shape == (2 + 4,)
            np.testing.assert_array_equal(obs[2:], expect[start + k], err_msg=f"window at {start}, step {k}")
    assert len(set(starts)) == 4 and all(starts.count(s) == 2 * T for s in set(starts))
    # extra columns with no own_action_state key to explain them: a clear error
    bad = td.exclude(schema.OWN_ACTION_STATE)
    with pytest.raises(ValueError, match="own_action_state"):
        ground_truth_value(q_fn, bad, w, lambda d: FakePartner(), cfg, gamma=0.9, greedy_prob=1.0, hop_s=hop, mdp_cfg=mdp)


# --- the policy drives the rollouts: exact values on a partner whose reward is the action ------
def test_ground_truth_follows_the_policy_exact_values_and_crn(monkeypatch):
    from evaluation.ground_truth import ground_truth_value

    T, gamma = 10, 0.9
    td, w, make, _ = action_reward_setup(monkeypatch, T=T)
    disc = sum(gamma**k for k in range(T))
    always = lambda t: torch.tensor([[0.0, 1.0]]).expand(t.batch_size[0], 2)  # noqa: E731
    never = lambda t: torch.tensor([[1.0, 0.0]]).expand(t.batch_size[0], 2)  # noqa: E731
    cfg = GroundTruthConfig(n_windows=12, n_rollouts=6, seed=1, warmup_s=0.05, tail_s=0.0, replay_check_windows=None)
    kw = dict(gamma=gamma, greedy_prob=0.9, hop_s=0.025)
    with pytest.warns(RuntimeWarning, match="max_relative_se"):  # 12 x 6 rollouts of a Bernoulli(0.1) reward
        g_never = ground_truth_value(never, td, w, make, cfg, **kw)
    g_always = ground_truth_value(always, td, w, make, cfg, **kw)
    assert g_always["behaviour_replay_max_abs_error"] == 0.0 and g_always["behaviour_replay_windows"] == 12
    # the greedy policy is rolled out exactly: reward 1 at every step vs never
    assert g_always["greedy_value"] == pytest.approx(disc) and g_never["greedy_value"] == 0.0
    assert g_always["gain"] == pytest.approx(disc - g_always["behaviour_value"])
    assert g_never["gain"] == pytest.approx(-g_never["behaviour_value"]) and g_never["gain"] < 0
    # the evaluation policy laughs with prob 0.9 / 0.1: Monte-Carlo values within 4 SE
    assert abs(g_always["value"] - 0.9 * disc) < 4 * g_always["value_se"] and g_always["value_se"] > 0
    assert abs(g_never["value"] - 0.1 * disc) < 4 * g_never["value_se"]
    # common random numbers: the same uniforms make the two policies' actions complementary,
    # so their per-window values sum to the all-laugh return exactly
    np.testing.assert_allclose(np.add(g_always["window_values"], g_never["window_values"]), disc, rtol=1e-12)
    assert g_always["window_positions"] == g_never["window_positions"]
    assert g_always["se"] == g_always["value_se"] == g_always["se_mc"]
    assert g_always["relative_se"] == pytest.approx(g_always["value_se"] / g_always["value"])
    assert g_always["eval_gain"] == pytest.approx(g_always["value"] - g_always["behaviour_value"])
    # a policy laughing on even frames only lands between the two
    half = lambda t: torch.stack([torch.zeros(t.batch_size[0]), (t.get("frame") % 2 == 0).float() - 0.5], 1)  # noqa: E731
    g_half = ground_truth_value(half, td, w, make, cfg, **kw)
    assert g_never["greedy_value"] < g_half["greedy_value"] < g_always["greedy_value"]
    nan_q = lambda t: torch.full((t.batch_size[0], 2), float("nan"))  # noqa: E731
    with pytest.raises(ValueError, match="non-finite"):
        ground_truth_value(nan_q, td, w, make, cfg, **kw)


@pytest.mark.parametrize("batch_rollouts", [2, 5, 7, 40])
def test_lockstep_rollouts_give_the_sequential_values_exactly(monkeypatch, batch_rollouts):
    """Rollouts run together (groups that split a window's rollouts, or hold all of them) give
    every window value of the one-by-one reference path bit for bit, for a state-reading
    stochastic policy; the same seed gives the same numbers, another seed other ones."""
    from evaluation.ground_truth import ground_truth_value

    td, w, make, _ = action_reward_setup(monkeypatch, T=10)
    made: list[int] = []

    def counting_make(d):
        made.append(d)
        return make(d)

    # laughs on some frames, by frame and dialog: rows differ between the rollouts of a group
    q = lambda t: torch.stack([torch.zeros(t.batch_size[0]), ((t.get("frame") * 7 + t.get("dialog")) % 3 == 0).float() - 0.5], 1)  # noqa: E731
    kw = dict(gamma=0.9, greedy_prob=0.8, hop_s=0.025)
    base = dict(n_windows=9, n_rollouts=4, seed=2, warmup_s=0.05, tail_s=0.0, max_relative_se=1.0)
    ref = ground_truth_value(q, td, w, make, GroundTruthConfig(**base, batch_rollouts=1), **kw)
    got = ground_truth_value(q, td, w, counting_make, GroundTruthConfig(**base, batch_rollouts=batch_rollouts), **kw)
    for key in ("window_positions", "window_values", "window_greedy", "window_behaviour"):
        assert got[key] == ref[key], key
    for key in ("value", "value_se", "value_full", "value_full_se", "greedy_value", "gain", "gain_se"):
        assert got[key] == ref[key], key
    assert len(set(got["window_values"])) > 1 and 0 < got["value"] < sum(0.9**k for k in range(10))
    # partners: at most batch_rollouts per dialog at a time (the pool), reused across groups
    per_dialog = np.bincount(made)
    assert per_dialog.max() <= min(batch_rollouts, 9 * 5)
    again = ground_truth_value(q, td, w, make, GroundTruthConfig(**base, batch_rollouts=batch_rollouts), **kw)
    assert again["window_values"] == got["window_values"]
    other = ground_truth_value(q, td, w, make, GroundTruthConfig(**{**base, "seed": 3}, batch_rollouts=batch_rollouts), **kw)
    assert other["window_values"] != got["window_values"]
    with pytest.raises(ValueError, match="batch_rollouts"):
        ground_truth_value(q, td, w, make, GroundTruthConfig(**base, batch_rollouts=0), **kw)
    bad_q = lambda t: torch.zeros(1, 2)  # noqa: E731  ignores the batch
    with pytest.raises(ValueError, match="shape"):
        ground_truth_value(bad_q, td, w, make, GroundTruthConfig(**base, batch_rollouts=batch_rollouts), **kw)


@pytest.mark.parametrize("n_jobs,batch_rollouts", [(2, 1), (3, 4)])
def test_forked_processes_give_the_same_values(monkeypatch, n_jobs, batch_rollouts):
    """Windows split over forked processes (contiguous shards): the numbers of one process."""
    from evaluation.ground_truth import ground_truth_value

    td, w, make, _ = action_reward_setup(monkeypatch, T=10)
    q = lambda t: torch.stack([torch.zeros(t.batch_size[0]), ((t.get("frame") * 5 + t.get("dialog")) % 4 == 0).float() - 0.5], 1)  # noqa: E731
    kw = dict(gamma=0.9, greedy_prob=0.8, hop_s=0.025)
    base = dict(n_windows=7, n_rollouts=3, seed=4, warmup_s=0.05, tail_s=0.0, max_relative_se=1.0)
    ref = ground_truth_value(q, td, w, make, GroundTruthConfig(**base), **kw)
    got = ground_truth_value(q, td, w, make, GroundTruthConfig(**base, batch_rollouts=batch_rollouts, n_jobs=n_jobs), **kw)
    for key in ("window_positions", "window_values", "window_greedy", "value", "value_full", "gain"):
        assert got[key] == ref[key], key
    with pytest.raises(ValueError, match="n_jobs"):
        ground_truth_value(q, td, w, make, GroundTruthConfig(**base, n_jobs=0), **kw)
    nan_q = lambda t: torch.full((t.batch_size[0], 2), float("nan"))  # noqa: E731
    with pytest.raises(ValueError, match="non-finite"):  # a worker's error reaches the caller
        ground_truth_value(nan_q, td, w, make, GroundTruthConfig(**base, n_jobs=n_jobs), **kw)


def test_evaluation_policy_draws():
    from evaluation.ground_truth import evaluation_policy_draws

    u = np.random.default_rng(0).random((20000, 2))
    for greedy in range(3):
        a = np.array([evaluation_policy_draws(x, greedy, 3, 0.9) for x in u])
        freq = np.bincount(a, minlength=3) / a.size
        want = np.where(np.arange(3) == greedy, 0.9, 0.05)
        np.testing.assert_allclose(freq, want, atol=0.01)


def test_compare_with_truth_on_the_truth_windows():
    """Estimators are recomputed on exactly the sampled windows: with pi_e = pi_b and the truth
    equal to the recorded returns every error is 0; otherwise the bias is the pure estimator on
    those windows minus the truth."""
    from dyad.mdp import schema
    from evaluation.bootstrap import dialog_resample_counts
    from evaluation.evaluate import FoldContext, compare_with_truth
    from evaluation.ope import gather_windows, step_wis

    from .helpers import tiny_fold

    td = tiny_fold(3, n_frames=60, seed=4)
    n = td.batch_size[0]
    T, gamma = 8, 0.95
    w = make_windows(td.get("episode"), td.get("frame"), T, group=td.get("dialog"))
    pi_b = torch.full((n,), 0.5, dtype=torch.float64)
    ctx = FoldContext(td, None, torch.full((n, 2), 0.5), pi_b, w, dialog_resample_counts(w.n_groups, 50, 0), {})
    from evaluation.config import EvalConfig, OPEConfig

    cfg = EvalConfig(ope=OPEConfig(horizon=T, gamma=gamma))
    pos = sample_windows(w, 17, 2)
    r_sorted = td.get(schema.REWARD).reshape(-1).double()[w.order]
    disc = gamma ** torch.arange(T, dtype=torch.float64)
    rec = (gather_windows(r_sorted, w)[torch.as_tensor(pos)] * disc).sum(1)
    gt = {"window_positions": pos.tolist(), "window_values": rec.tolist()}
    same = TensorDict({schema.EVAL_PI_E_TAKEN: pi_b[:, None]}, batch_size=[n])
    cmp = compare_with_truth(gt, same, ctx, cfg)
    assert cmp["n_windows"] == 17 and cmp["truth"] == pytest.approx(float(rec.mean()))
    for est, err in cmp["errors"].items():
        assert err["bias"] == pytest.approx(0.0, abs=1e-10), est
        assert err["rmse"] == pytest.approx(0.0, abs=1e-10), est
    pe = torch.where(td.get("action") == 1, 0.9, 0.1).double()
    other = TensorDict({schema.EVAL_PI_E_TAKEN: pe[:, None]}, batch_size=[n])
    cmp = compare_with_truth(gt, other, ctx, cfg)
    p = torch.as_tensor(pos)
    ref = step_wis(gather_windows(r_sorted, w)[p], gather_windows(pe[w.order], w)[p], gather_windows(pi_b[w.order], w)[p], gamma)
    assert cmp["estimates"]["step_wis"] == pytest.approx(float(ref), rel=1e-10)
    assert cmp["errors"]["step_wis"]["bias"] == pytest.approx(float(ref) - float(rec.mean()), rel=1e-9)
    assert cmp["errors"]["step_wis"]["rmse"] > 0


@pytest.mark.slow
def test_ground_truth_on_simulator_follows_the_policy_oracle_always_never():
    """On the real simulated partner the truth follows the policy: on 24 windows of 250 steps of
    the built-in dialog the greedy oracle earns more than never-laughing and more than the
    recorded behaviour, and always-laughing gets other truths than never-laughing. Scored with the dataset's reward rule (``gaze_sides`` resolved
    on the recording, :func:`evaluation.ground_truth.rollout_reward_config`); before that fix
    the oracle's laugh-drawn glance switched its rollouts to two-sided gaze scoring and its
    truth came out below the behaviour's (-0.9 per window on 100-step windows).
    The smoke run's identical *evaluation-policy* values across algorithms are the 0.9-greedy
    policy's random laughs dominating (docs/evaluation.md)."""
    from dyad.mdp import schema
    from dyad.mdp.builtin import BUILTIN_DIALOG_INDEX
    from dyad.mdp.simulated import builtin_partner
    from dyad.simulate.calibration import OraclePolicy
    from evaluation.ground_truth import ground_truth_value

    b, td = _builtin_td()
    w = make_windows(td.get("episode"), td.get("frame"), 250, group=td.get("dialog"))
    live: list = []

    def make(d):
        live[:] = [builtin_partner(BUILTIN_DIALOG_INDEX, action_names=b.action_names)]
        return live[0]

    class OracleQ:
        """The calibration oracle behind the Q-function interface: it reads the live partner."""

        def __init__(self) -> None:
            self.pol, self.last = None, None

        def __call__(self, t):
            p, f = live[0], int(t.get(schema.FRAME)[0])
            self.pol = self.pol or OraclePolicy(p.cfg)
            if self.last is None or f != self.last + 1:
                self.pol.reset()  # a new rollout
            self.last = f
            return torch.nn.functional.one_hot(torch.tensor([self.pol(p, int(t.get(schema.AGENT)[0]))]), 2).float()

    always = lambda t: torch.tensor([[0.0, 1.0]]).expand(t.batch_size[0], 2)  # noqa: E731
    never = lambda t: torch.tensor([[1.0, 0.0]]).expand(t.batch_size[0], 2)  # noqa: E731
    # 24 windows, not 12: on the recalibrated simulator (3b371db: fewer laughable turns, p 0.34)
    # most 250-step windows of a 20 s dialog hold no cue the oracle can use, so its difference
    # to never-laughing is 0 there; 12 windows gave oracle - never +1.92 +- 1.05 (4 of 12
    # windows non-zero) and gain +0.74 +- 0.42, below the 2 SE the test asks (which is kept).
    # batch_rollouts=1 for the oracle: it reads "the live partner", so its rollouts run one at a
    # time; the state-blind policies run in lockstep (the same values, tested above, and faster)
    cfg = GroundTruthConfig(n_windows=24, n_rollouts=1, seed=0, replay_check_windows=2, batch_rollouts=1)
    lockstep = dataclasses.replace(cfg, batch_rollouts=32)
    gt = {}
    for name, q, c in (("oracle", OracleQ(), cfg), ("always", always, lockstep), ("never", never, lockstep)):
        with pytest.warns(RuntimeWarning, match="n_rollouts"):
            gt[name] = ground_truth_value(q, td, w, make, c, gamma=0.99, greedy_prob=0.9, hop_s=0.025)
        assert gt[name]["behaviour_replay_max_abs_error"] < 1e-9  # same reward rule as the dataset
    # measured (built-in dialog 15, simulator 3b371db, 2026-12-13): gains oracle +1.04 +- 0.38,
    # always -2.30, never -0.50; oracle - never +1.53 +- 0.63 (9 of 24 windows non-zero)
    assert gt["oracle"]["window_positions"] == gt["never"]["window_positions"]
    assert gt["oracle"]["behaviour_value"] == gt["always"]["behaviour_value"] == gt["never"]["behaviour_value"]
    diff = np.asarray(gt["oracle"]["window_greedy"]) - np.asarray(gt["never"]["window_greedy"])
    assert diff.mean() > 2 * diff.std(ddof=1) / math.sqrt(diff.size), diff
    assert gt["oracle"]["gain"] > 2 * gt["oracle"]["gain_se"]
    assert not np.allclose(gt["always"]["window_greedy"], gt["never"]["window_greedy"])


def test_rollout_reward_config_resolves_gaze_sides_on_the_recording():
    from dyad.corpus.model import Dialog, Event, Speaker
    from dyad.rewards import RewardConfig
    from evaluation.ground_truth import rollout_reward_config

    look = (Event("gaze_at_partner", 50.0, 51.0, "annotation", 0.0),)
    both = Dialog("d", "S1", (Speaker("a", "F", None, (), look), Speaker("b", "M", None, (), look)), 60.0)
    one = Dialog("d", "S1", (Speaker("a", "F", None, (), look), Speaker("b", "M", None, (), ())), 60.0)

    class Recorded:
        def __init__(self, dialog):
            self.dialog = dialog

    auto = RewardConfig()
    assert rollout_reward_config(Recorded(both), auto).gaze_sides == "two"  # even before anyone's first look
    assert rollout_reward_config(Recorded(one), auto).gaze_sides == "one"  # even after a rollout's glance
    assert rollout_reward_config(Recorded(one), RewardConfig(gaze_sides="two")).gaze_sides == "two"
    assert rollout_reward_config(object(), auto) is auto  # no recording: unchanged
    p = Recorded(both)
    assert rollout_reward_config(p, auto) is rollout_reward_config(p, auto)  # cached per partner


# --- the full-fold truth by control variate -------------------------------------------------
def test_control_variate_value_is_unbiased_with_the_right_se():
    """Synthetic fold with a known per-window truth V_w and recorded return G_w (correlated,
    20 strata): over many stratified samples the estimate's mean is the exact all-window mean
    and its spread matches the reported SE; at n = N it is exact with SE 0."""
    from evaluation.ground_truth import control_variate_value

    rng = np.random.default_rng(0)
    N, n, reps = 600, 12, 3000
    strata = np.repeat(np.arange(20), N // 20)
    G = 20 + 5 * rng.standard_normal(N) + 2 * strata / 20
    V = G + 1.5 + 0.8 * rng.standard_normal(N)  # the truth follows the recording, plus a window-level difference
    exact = float(V.mean())
    w = make_windows(torch.zeros(N + 9, dtype=torch.long), torch.arange(N + 9), 10)
    assert w.n_windows == N
    est, ses = np.empty(reps), np.empty(reps)
    for i in range(reps):
        pos = sample_windows(w, n, i, strata=strata)
        assert len(pos) == n and len(set(pos.tolist())) == n
        est[i], ses[i] = control_variate_value(V[pos], G[pos], float(G.mean()), N)
    # unbiased: the mean of the estimates within 4 Monte-Carlo SEs of the exact value
    assert abs(est.mean() - exact) < 4 * est.std() / math.sqrt(reps), (est.mean(), exact)
    # the SE is right: the spread of the estimates over samples vs the mean reported SE
    ratio = est.std() / math.sqrt((ses**2).mean())
    assert 0.85 < ratio < 1.15, ratio
    # the control variate is the point: the plain sample mean of V is far noisier
    plain = np.array([V[sample_windows(w, n, i, strata=strata)].mean() for i in range(300)])
    assert plain.std() > 3 * est.std()
    v_all, se_all = control_variate_value(V, G, float(G.mean()), N)
    assert v_all == pytest.approx(exact, rel=1e-12) and se_all == 0.0
    # Monte-Carlo noise of the truth is kept at n = N: SE = sqrt(mc_var / N)
    assert control_variate_value(V, G, float(G.mean()), N, mc_var=4.0)[1] == pytest.approx(math.sqrt(4.0 / N))


def test_sample_windows_is_stratified_with_equal_inclusion_probabilities():
    w = make_windows(torch.zeros(109, dtype=torch.long), torch.arange(109), 10)  # 100 windows
    strata = np.repeat([0, 1, 2, 3], [10, 20, 30, 40])
    hits = np.zeros(100)
    for seed in range(4000):
        pos = sample_windows(w, 5, seed, strata=strata)
        hits[pos] += 1
        per = np.bincount(strata[pos], minlength=4)
        assert (np.abs(per - 5 * np.array([0.1, 0.2, 0.3, 0.4])) < 1).all(), per  # floor or ceil of the share
    np.testing.assert_allclose(hits / 4000, 0.05, atol=0.012)  # every window: inclusion probability n / N
    many = np.arange(100)  # more strata than the sample: distinct strata
    assert len(set(many[sample_windows(w, 7, 1, strata=many)].tolist())) == 7


def test_ground_truth_full_fold_value_by_control_variate(monkeypatch):
    """On the action-reward partner with a deterministic policy the per-window truth is known
    exactly (reward 1 on the frames the policy laughs), so the all-window truth is exact: with
    every window the control variate gives it with SE 0; with samples it is unbiased."""
    from evaluation.ground_truth import ground_truth_value
    from evaluation.ope import gather_windows
    from dyad.mdp import schema

    T, gamma = 10, 0.9
    td, w, make, _ = action_reward_setup(monkeypatch, T=T)
    # laugh on even frames: the decision at step k (frame f + k) runs in frame f + k + 1, whose reward is r[k]
    half = lambda t: torch.stack([torch.zeros(t.batch_size[0]), (t.get("frame") % 2 == 0).float() - 0.5], 1)  # noqa: E731
    disc = gamma ** np.arange(T)
    frames_sorted = td.get(schema.FRAME).reshape(-1)[w.order].numpy()
    starts = frames_sorted[w.starts.numpy()]
    exact = np.array([disc @ (((f + np.arange(T)) % 2) == 0) for f in starts])
    rec = (gather_windows(td.get(schema.REWARD).reshape(-1).double()[w.order], w).numpy() * disc).sum(1)
    kw = dict(gamma=gamma, greedy_prob=1.0, hop_s=0.025)
    full = ground_truth_value(half, td, w, make, GroundTruthConfig(n_windows=None, n_rollouts=2, warmup_s=0.05, tail_s=0.0), **kw)
    assert full["n_windows"] == w.n_windows
    np.testing.assert_allclose(full["window_values"], exact, rtol=1e-12)
    assert full["value_full"] == pytest.approx(exact.mean(), rel=1e-12) and full["value_full_se"] == 0.0
    assert full["behaviour_value_full"] == pytest.approx(rec.mean(), rel=1e-12)
    assert full["greedy_value_full"] == pytest.approx(exact.mean(), rel=1e-12)
    z = []
    for seed in range(40):
        g = ground_truth_value(half, td, w, make, GroundTruthConfig(n_windows=6, n_rollouts=2, seed=seed, warmup_s=0.05,
                                                                     tail_s=0.0, replay_check_windows=0), **kw)
        assert g["behaviour_value_full"] == pytest.approx(rec.mean(), rel=1e-12)
        assert g["value_full_se"] > 0
        z.append((g["value_full"] - exact.mean()) / g["value_full_se"])
    z = np.asarray(z)
    assert abs(z.mean()) < 4 / math.sqrt(len(z)) * max(1.0, z.std()), z.mean()  # unbiased
    assert 0.5 < z.std() < 1.6, z.std()  # and the SE is the right size
