"""The deployable Listener: audio chunks in, the same actions as batch features -> saved
normaliser -> greedy, for every chunk size; refuses models it cannot run faithfully."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from algorithms import PolicyConfig, algorithm_preset, build_qnetwork
from algorithms.checkpoint import load_qfunction, save_qfunction
from algorithms.listener import Listener
from algorithms.networks import QFunction
from algorithms.train import TrainResult
from dyad.features import FeatureConfig, Standardizer, extract_features
from dyad.mdp.config import MdpConfig
from dyad.mdp.tuples import own_action_features

SR = 16000
ACTIONS = ["none", "laugh"]


def _voice(seconds: float, seed: int = 0) -> np.ndarray:
    """Speech-like audio: voiced syllables with pitch glides and loudness changes, pauses, noise."""
    rng = np.random.default_rng(seed)
    n = int(seconds * SR)
    x = np.zeros(n)
    t0 = 0
    while t0 < n:
        dur = int(rng.uniform(0.15, 0.6) * SR)
        if rng.random() < 0.7:
            tt = np.arange(min(dur, n - t0)) / SR
            f0 = rng.uniform(100, 260) * (1 + rng.uniform(-0.3, 0.3) * tt / max(tt[-1], 1e-3))
            phase = 2 * np.pi * np.cumsum(f0) / SR
            syl = sum(np.sin(k * phase) / k for k in range(1, 8)) * np.hanning(len(tt)) * rng.uniform(0.05, 0.5)
            x[t0 : t0 + len(tt)] = syl
        t0 += dur + int(rng.uniform(0.0, 0.3) * SR)
    return (x + rng.normal(0, 1e-3, n)).astype(np.float32)


def _model_file(tmp_path: Path, audio: np.ndarray, *, name: str = "batch_dqn", own: bool = False,
                group_key: str | None = None, cfg: FeatureConfig | None = None, seed: int = 0) -> Path:
    """A model file whose network is fresh (the Listener's job does not depend on training), with
    the output bias set so that both actions are chosen on ``audio`` (a constant policy would
    make the comparison with the batch reference vacuous)."""
    cfg = cfg or FeatureConfig()
    feats = extract_features(audio, cfg)
    own_cols = own_action_features(np.arange(len(feats)) % 3 == 0, 2, cfg.hop_s, 2.0) if own else None
    obs = feats if own_cols is None else np.concatenate([feats, own_cols], 1)
    norm = Standardizer().fit(obs)
    kw = dict(batch_size=48, seq_len=6, burn_in=2, rnn_hidden=16) if name == "drqn" else {}
    acfg = algorithm_preset(name, hidden=[32, 16], logger="none", progress=False, **kw)
    torch.manual_seed(seed)
    n_groups = 1 if group_key is None else 2
    net = build_qnetwork(acfg, obs.shape[1], 2, n_groups)
    net.trained_groups.fill_(True)
    qf = QFunction(net, group_key, 2)
    with torch.no_grad():
        x = norm.transform(torch.as_tensor(obs))
        base = net.nets[0]
        if name == "drqn":
            q, _ = base(x[None])
            q = q[0]
            bias = base.head[-1].bias
        else:
            q = base(x)
            bias = base[-1].bias
        # threshold in the widest gap between sorted Q-differences near the median: about half
        # the frames pick each action and no frame is a near-tie (whose argmax rounding could flip)
        d = torch.sort(q[:, 0] - q[:, 1]).values
        lo, hi = int(0.35 * len(d)), int(0.65 * len(d))
        j = lo + int(torch.argmax(d[lo + 1 : hi + 1] - d[lo:hi]))
        bias[1] += float(d[j] + d[j + 1]) / 2
    policy = PolicyConfig() if group_key is None else PolicyConfig(kind="asymmetric", group_key=group_key)
    res = TrainResult(qnet=qf, history=[], config=acfg, policy=dataclasses.replace(policy, n_groups=n_groups),
                      steps=0, steps_per_epoch=1)
    mdp = MdpConfig(own_action_state=own, own_action_max_run_s=2.0)
    return save_qfunction(tmp_path / f"{name}-{own}-{group_key}.pt", res, normalizer=norm, feature_config=cfg,
                          action_names=ACTIONS, mdp_config=mdp)


def _stream(listener: Listener, audio: np.ndarray, sizes: list[int]) -> tuple[np.ndarray, np.ndarray]:
    acts, qs, pos, i = [], [], 0, 0
    while pos < len(audio):
        step = sizes[i % len(sizes)]
        acts.append(listener.push(audio[pos : pos + step]))
        qs.append(listener.last_q_values)
        pos, i = pos + step, i + 1
    return np.concatenate(acts), np.concatenate(qs)


@pytest.fixture(scope="module")
def audio():
    return _voice(12.0)


@pytest.fixture(scope="module")
def mlp_file(tmp_path_factory, audio):
    return _model_file(tmp_path_factory.mktemp("mlp"), audio)


def _batch_reference(path: Path, audio: np.ndarray, group=None) -> tuple[np.ndarray, np.ndarray]:
    """batch features -> saved normaliser -> greedy, through the loaded model."""
    qf = load_qfunction(path)
    q = qf.q_from_observations(extract_features(audio, qf.feature_config), group).numpy()
    return q.argmax(-1), q


@pytest.mark.parametrize("sizes", [[400], [4000, 37, 401], [SR * 10]])
def test_listener_chunks_give_the_batch_actions(mlp_file, audio, sizes):
    ref_a, ref_q = _batch_reference(mlp_file, audio)
    assert 0.2 < ref_a.mean() < 0.8                          # both actions occur
    listener = Listener(mlp_file)
    acts, qs = _stream(listener, audio, sizes)
    assert len(acts) == len(ref_a) == listener.frames_emitted
    np.testing.assert_allclose(qs, ref_q, rtol=0, atol=1e-5)
    np.testing.assert_array_equal(acts, ref_a)


def test_listener_one_sample_at_a_time(mlp_file, audio):
    clip = audio[: int(1.5 * SR)]
    ref_a, ref_q = _batch_reference(mlp_file, audio)
    listener = Listener(mlp_file)
    acts, qs = _stream(listener, clip, [1])
    n = len(acts)
    assert n == int(1.5 / 0.025)
    np.testing.assert_allclose(qs, ref_q[:n], rtol=0, atol=1e-5)
    np.testing.assert_array_equal(acts, ref_a[:n])
    listener.reset()                                          # a new conversation starts from time 0
    again, _ = _stream(listener, clip, [SR])
    np.testing.assert_array_equal(again, acts)


def test_listener_applies_the_saved_normalisation(mlp_file, audio):
    """Without the standardisation the decisions differ: the comparison above would catch it."""
    qf = load_qfunction(mlp_file)
    feats = extract_features(audio, qf.feature_config)
    with torch.no_grad():
        unstandardised = qf.net(torch.as_tensor(feats), None).numpy()
    listener = Listener(mlp_file)
    acts, qs = _stream(listener, audio, [400])
    assert np.abs(qs - unstandardised).max() > 1.0
    assert (acts != unstandardised.argmax(-1)).mean() > 0.05


def test_own_action_state_is_rebuilt_from_the_listeners_decisions(tmp_path, audio):
    clip = audio[: 6 * SR]
    path = _model_file(tmp_path, clip, own=True)
    qf = load_qfunction(path)
    feats = extract_features(clip, qf.feature_config)
    # reference: decide frame by frame, the own-action columns from the dataset's definition
    acts: list[int] = []
    for t in range(len(feats)):
        own = own_action_features(np.array(acts + [0]), 2, 0.025, 2.0)[t]
        acts.append(int(qf.greedy_actions(np.concatenate([feats[t], own])[None])[0]))
    ref = np.array(acts)
    assert 0.1 < ref.mean() < 0.9
    for sizes in ([400], [SR * 10], [1000, 7]):
        listener = Listener(path)
        got, _ = _stream(listener, clip, sizes)
        np.testing.assert_array_equal(got, ref)
    # and the observations it used carry exactly those columns
    listener = Listener(path)
    obs = []
    for start in range(0, len(clip), 800):
        listener.push(clip[start : start + 800])
        obs.append(listener.last_observations)
    obs = np.concatenate(obs)
    np.testing.assert_array_equal(obs[:, 209:], own_action_features(ref, 2, 0.025, 2.0))
    np.testing.assert_array_equal(obs[:, :209], feats)


def test_recurrent_listener_carries_its_hidden_state(tmp_path, audio):
    from tensordict import TensorDict

    clip = audio[: 6 * SR]
    path = _model_file(tmp_path, clip, name="drqn")
    qf = load_qfunction(path)
    feats = torch.as_tensor(extract_features(clip, qf.feature_config))
    n = feats.shape[0]
    td = TensorDict({"observation": feats, ("next", "observation"): feats, "episode": torch.zeros(n, dtype=torch.long),
                     "frame": torch.arange(n)}, [n])
    ref_q = qf.q_values(td).numpy()                          # one whole sequence from a zero state
    ref_a = ref_q.argmax(-1)
    assert 0.1 < ref_a.mean() < 0.9
    for sizes in ([400], [SR * 10], [1234, 5]):
        acts, qs = _stream(Listener(path), clip, sizes)
        np.testing.assert_allclose(qs, ref_q, rtol=0, atol=1e-5)
        np.testing.assert_array_equal(acts, ref_a)


def test_asymmetric_model_needs_a_trained_group(tmp_path, audio):
    clip = audio[: 3 * SR]
    path = _model_file(tmp_path, clip, group_key="role")
    with pytest.raises(ValueError, match=r"asymmetric model has one network per 'role'.*\[0, 1\]"):
        Listener(path)
    with pytest.raises(ValueError, match="no trained network for role 5"):
        Listener(path, group=5)
    ref_a, ref_q = _batch_reference(path, clip, group=1)
    acts, qs = _stream(Listener(path, group=1), clip, [400])
    np.testing.assert_array_equal(acts, ref_a)
    with pytest.raises(ValueError, match="symmetric"):
        Listener(_model_file(tmp_path, clip), group=0)


def test_mismatched_feature_config_is_refused(tmp_path, audio, mlp_file):
    with pytest.raises(ValueError, match=re.escape(str(mlp_file)) + ".*different config: n_mfcc: saved 13, given 12"):
        Listener(mlp_file, feature_config=FeatureConfig(n_mfcc=12))
    Listener(mlp_file, feature_config=FeatureConfig(block_frames=128))   # does not change the numbers


def _tampered(path: Path, tmp_path: Path, edit) -> Path:
    state = torch.load(path, weights_only=True)
    edit(state)
    out = tmp_path / "tampered.pt"
    torch.save(state, out)
    return out


def test_feature_names_or_definition_that_changed_are_refused(tmp_path, mlp_file):
    def rename(state):
        state["features"]["names"][14] = "mfcc2__old_name"

    with pytest.raises(ValueError, match="tampered.pt: the saved feature names differ.*column 14 is 'mfcc2__old_name'"):
        Listener(_tampered(mlp_file, tmp_path, rename))

    def rehash(state):
        state["features"]["config_hash"] = "0123456789abcdef"

    with pytest.raises(ValueError, match="tampered.pt: the feature definition changed.*FEATURES_VERSION"):
        Listener(_tampered(mlp_file, tmp_path, rehash))

    def unknown_field(state):
        state["features"]["config"]["frobnicate"] = 1

    with pytest.raises(ValueError, match="tampered.pt: the saved feature config is not valid.*frobnicate"):
        load_qfunction(_tampered(mlp_file, tmp_path, unknown_field))

    def no_own_record(state):
        state["own_action"] = None

    own_path = _model_file(tmp_path, _voice(2.0), own=True)
    with pytest.raises(ValueError, match="212 observation columns.*209 features; 3 = n_actions"):
        Listener(_tampered(own_path, tmp_path, no_own_record))


def test_features_that_cannot_stream_are_refused(tmp_path, mlp_file):
    from dyad.features import config_hash

    def pyin(state):
        cfg = {**state["features"]["config"], "pitch_backend": "pyin", "allow_noncausal": True}
        state["features"]["config"] = cfg
        state["features"]["config_hash"] = config_hash(FeatureConfig(**cfg))

    with pytest.raises(ValueError, match="tampered.pt: the model's features cannot be computed on a stream.*pyin"):
        Listener(_tampered(mlp_file, tmp_path, pyin))


def test_files_the_listener_cannot_run_faithfully_are_refused(tmp_path, mlp_file):
    def no_features(state):
        state["features"] = None

    with pytest.raises(ValueError, match="carries no feature config"):
        Listener(_tampered(mlp_file, tmp_path, no_features))

    def first_format(state):
        for key in ("format", "normalizer", "features", "observation_names", "action_names", "own_action"):
            state.pop(key)

    old = _tampered(mlp_file, tmp_path, first_format)
    with pytest.warns(UserWarning, match="first-format"), pytest.raises(ValueError, match="without its normaliser"):
        Listener(old, feature_config=FeatureConfig())
    norm = load_qfunction(mlp_file).normalizer
    with pytest.raises(ValueError, match="no feature config"):
        Listener(old, normalizer=norm)
    listener = Listener(old, normalizer=norm, feature_config=FeatureConfig())
    assert listener.model.normalized


class _Robot:
    def __init__(self) -> None:
        self.done: list[str] = []

    def act(self, name: str) -> None:
        self.done.append(name)


def test_the_robot_recipe_runs(mlp_file, audio):
    """The first code block of docs/recipes/robot_listener.md, run as written."""
    doc = (Path(__file__).resolve().parents[2] / "docs" / "recipes" / "robot_listener.md").read_text()
    block = re.findall(r"```python\n(.*?)```", doc, flags=re.S)[0]
    clip = audio[: 3 * SR]
    robot = _Robot()
    ns = {"model_path": str(mlp_file), "chunks": (clip[i : i + 320] for i in range(0, len(clip), 320)),
          "robot": robot}
    exec(compile(block, "robot_listener.md", "exec"), ns)
    ref_a, _ = _batch_reference(mlp_file, clip)
    assert robot.done == [ACTIONS[a] for a in ref_a]


@pytest.mark.slow
def test_pipeline_fold_model_decides_on_the_partners_audio_as_on_the_dataset(tmp_path):
    """End to end: ``dyad run`` saves checkpoints/<algo>/fold_0/model.pt; on raw dataset rows it
    gives the trained network's Q-values on standardised rows (from the training checkpoint), and
    the Listener fed the partner's recorded audio makes the same decision at every frame."""
    from hydra import compose, initialize_config_module

    from algorithms.checkpoint import load_checkpoint
    from algorithms.config import AlgorithmConfig
    from dyad.config import to_run_config
    from dyad.experiments.cache import ArtifactCache
    from dyad.experiments.pipeline import build_tuples, load_corpus, run_experiment
    from dyad.features.cache import channel_samples
    from dyad.mdp import loso_fold, schema

    overrides = ["experiment=smoke", f"cache_dir={tmp_path / 'cache'}", "folds=[0]", "train_baselines=false",
                 "ground_truth_folds=[]", "progress=false"]
    with initialize_config_module("dyad.conf", version_base=None):
        cfg = compose("run", overrides=overrides)
    run = tmp_path / "run"
    run_experiment(cfg, run)
    ckpt = run / "checkpoints" / "batch_dqn" / "fold_0"
    qf = load_qfunction(ckpt / "model.pt")
    rc = to_run_config(cfg)
    cache = ArtifactCache(rc.cache_dir)
    corpus, _ = load_corpus(rc, cache, progress=False)
    ds = build_tuples(rc, corpus, cache)
    fold = loso_fold(ds, 0, n_folds=rc.mdp.n_folds, normalize=True, eps=rc.mdp.normalize_eps)
    assert qf.normalizer.state_dict() == fold.normalizer.state_dict()
    assert qf.action_names == list(ds.action_names) and qf.observation_names == list(ds.feature_names)

    state = load_checkpoint(ckpt)                          # the network as training left it
    net = build_qnetwork(AlgorithmConfig(**state["identity"]["config"]), qf.in_features, qf.n_actions, 1)
    net.load_state_dict(state["qnet"])
    test = fold.test.to_tensordict()
    std = test.clone()
    std.set(schema.OBSERVATION, fold.normalizer.transform(test.get(schema.OBSERVATION)))
    q = qf.q_values(test)
    assert torch.equal(q, QFunction(net, None, qf.n_actions).q_values(std))

    episode = test.get(schema.EPISODE).reshape(-1)
    rows = torch.nonzero(episode == episode[0]).reshape(-1)
    rows = rows[torch.argsort(test.get(schema.FRAME)[rows])]
    dialog = {d.id: d for d in corpus.dialogs}[ds.tables["dialog"][int(test.get(schema.DIALOG)[rows[0]])]]
    agent = int(test.get(schema.AGENT)[rows[0]])
    audio = channel_samples(dialog, 1 - agent, qf.feature_config)     # what the robot would hear
    listener = Listener(ckpt / "model.pt")
    acts = np.concatenate([listener.push(audio[i : i + 400]) for i in range(0, len(audio), 400)])
    frames = test.get(schema.FRAME)[rows].numpy()
    want = q[rows].argmax(-1).numpy()
    assert len(frames) > 1000 and 0 < want.mean() < 1
    np.testing.assert_array_equal(acts[frames], want)

    # and as the pipeline's own evaluation decided: the timeline figure's greedy actions of the
    # first test episode (computed on the pipeline's standardised test fold)
    import json

    timeline = json.loads((run / "folds" / "timeline_fold_0.json").read_text())
    first = torch.nonzero(episode == episode[0]).reshape(-1)
    times = test.get(schema.TIME).reshape(-1)
    first = first[times[first] <= times[first[0]] + rc.timeline_seconds]
    assert timeline["time"] == test.get(schema.TIME)[first].double().tolist()
    pipeline_actions = np.asarray(timeline["policy_action"]["batch_dqn"])
    assert len(pipeline_actions) > 100
    np.testing.assert_array_equal(acts[test.get(schema.FRAME)[first].numpy()], pipeline_actions)
