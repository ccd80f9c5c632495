"""The training loop: history/epochs, determinism, exact resume, checkpoints, logging, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from .alg_tabular import all_states, chain_mdp, sample_tuples

from algorithms import TIMING_KEYS, AlgorithmConfig, PolicyConfig, algorithm_preset, train
from algorithms.checkpoint import checkpoint_path

N = 400
BASE = dict(gamma=0.8, hidden=[16], progress=False, batch_size=64, lr=1e-2, logger="none",
            target_update_interval=7, replay_capacity=150, epochs=6, iteration_epochs=2,
            checkpoint_every_steps=5, seq_len=6, burn_in=2, rnn_hidden=8)


@pytest.fixture(scope="module")
def data():
    P, R = chain_mdp(5)
    td = sample_tuples(P, R, np.tile([0.6, 0.4], (5, 1)), N, seed=3, episode_len=40)
    test = sample_tuples(P, R, np.tile([0.6, 0.4], (5, 1)), 120, seed=4, episode_len=40)
    return td, test


def _numbers(res):
    rows = [{k: v for k, v in row.items() if k not in TIMING_KEYS} for row in res.history]
    return rows, res.qnet.q_values(all_states(5)) if not res.qnet.recurrent else None


def _cfg(name, **kw):
    extra = {"batch_size": 48} if name == "drqn" else {}
    return algorithm_preset(name, **{**BASE, **extra, **kw})


def test_history_has_one_row_per_epoch_and_the_figure2_fields(data):
    td, test = data
    res = train(td, _cfg("batch_dqn"), n_actions=2, eval_td=test)
    assert res.steps_per_epoch == math.ceil(N / 64)
    assert [row["epoch"] for row in res.history] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    for key in ("loss", "train_bellman_residual", "test_bellman_residual", "train_q_max_mean",
                "steps_per_s", "samples_per_s", "agreement", "buffer_size", "epsilon"):
        assert all(np.isfinite(row[key]) for row in res.history), key
    assert res.history[-1]["buffer_size"] <= 150
    eps = res.column("epsilon")
    assert eps == sorted(eps, reverse=True) and eps[-1] == pytest.approx(0.1)


def test_nfq_history_counts_iterations(data):
    td, _ = data
    res = train(td, _cfg("nfq"), n_actions=2)
    assert res.column("iteration") == [0.0, 0.0, 1.0, 1.0, 2.0, 2.0]
    res = train(td, _cfg("nfq", optimizer="rprop"), n_actions=2)
    assert res.steps_per_epoch == 1 and res.steps == 6


def test_train_does_not_modify_its_input(data):
    td, test = data
    before, before_test = td.clone(), test.clone()
    train(td, _cfg("batch_dqn", epochs=1), n_actions=2, eval_td=test)
    assert (td == before).all() and set(td.keys(True, True)) == set(before.keys(True, True))
    assert (test == before_test).all()


@pytest.mark.parametrize("name", ["batch_dqn", "nfq"])
def test_same_seed_same_numbers(data, name):
    td, test = data
    a_rows, a_q = _numbers(train(td, _cfg(name), n_actions=2, eval_td=test, seed=5))
    b_rows, b_q = _numbers(train(td, _cfg(name), n_actions=2, eval_td=test, seed=5))
    c_rows, c_q = _numbers(train(td, _cfg(name), n_actions=2, eval_td=test, seed=6))
    assert a_rows == b_rows and torch.equal(a_q, b_q)
    assert not torch.equal(a_q, c_q)


class _Killed(Exception):
    pass


def _kill_at(k):
    def on_step(step):
        if step == k:
            raise _Killed(step)
    return on_step


@pytest.mark.parametrize("name", ["batch_dqn", "dqn", "nfq", "cql", "drqn"])
def test_killed_run_resumes_to_the_same_final_numbers(data, tmp_path, name):
    td, test = data
    cfg = _cfg(name)
    reference = train(td, cfg, n_actions=2, eval_td=test, seed=1)
    # killed after step 13 (last checkpoint at step 10): resumes from 10 and replays 11-13
    with pytest.raises(_Killed):
        train(td, cfg, n_actions=2, eval_td=test, seed=1, ckpt_dir=tmp_path, on_step=_kill_at(13))
    resumed = train(td, cfg, n_actions=2, eval_td=test, seed=1, ckpt_dir=tmp_path)
    assert resumed.resumed_from_step == 10
    assert _numbers(resumed)[0] == _numbers(reference)[0]
    for p, q in zip(resumed.qnet.parameters(), reference.qnet.parameters()):
        assert torch.equal(p, q)
    # a finished run resumed again does nothing and returns the same history
    again = train(td, cfg, n_actions=2, eval_td=test, seed=1, ckpt_dir=tmp_path)
    assert again.resumed_from_step == again.steps and _numbers(again)[0] == _numbers(reference)[0]


def test_checkpoint_refuses_a_different_config(data, tmp_path):
    td, _ = data
    train(td, _cfg("dqn", epochs=1), n_actions=2, ckpt_dir=tmp_path)
    with pytest.raises(ValueError, match="different config"):
        train(td, _cfg("dqn", epochs=1, lr=0.5), n_actions=2, ckpt_dir=tmp_path)
    with pytest.raises(ValueError, match="seed"):
        train(td, _cfg("dqn", epochs=1), n_actions=2, ckpt_dir=tmp_path, seed=9)
    other = td.clone()
    other["next", "reward"] = other["next", "reward"] + 1.0
    with pytest.raises(ValueError, match="different data"):
        train(other, _cfg("dqn", epochs=1), n_actions=2, ckpt_dir=tmp_path)


def test_checkpoint_is_atomic_and_corruption_is_reported(data, tmp_path):
    td, _ = data
    train(td, _cfg("dqn", epochs=1), n_actions=2, ckpt_dir=tmp_path)
    assert [p.name for p in tmp_path.iterdir() if p.is_file()] == ["checkpoint.pt"]
    checkpoint_path(tmp_path).write_bytes(b"not a checkpoint")
    with pytest.raises(RuntimeError, match="checkpoint.pt"):
        train(td, _cfg("dqn", epochs=1), n_actions=2, ckpt_dir=tmp_path)


def test_csv_logger_writes_the_history(data, tmp_path):
    td, test = data
    train(td, _cfg("batch_dqn", epochs=2, logger="csv"), n_actions=2, eval_td=test, ckpt_dir=tmp_path)
    files = {p.name: p for p in (tmp_path / "logs").rglob("*.csv")}
    assert "test_bellman_residual.csv" in files and "agreement.csv" in files
    assert len(files["test_bellman_residual.csv"].read_text().strip().splitlines()) == 2


@pytest.mark.parametrize("mutate, match", [
    (lambda td: td.del_("action"), "missing key 'action'"),
    (lambda td: td.set_("action", torch.full_like(td["action"], 5)), "action.*\\[0, 2\\)"),
    (lambda td: td.set(("next", "reward"), torch.ones(len(td))), "reward.*\\[N, 1\\]"),
    (lambda td: td.set("observation", td["observation"].double()), "float32"),
])
def test_bad_input_is_reported_by_key(data, mutate, match):
    td = data[0].clone()
    mutate(td)
    with pytest.raises((KeyError, ValueError), match=match):
        train(td, _cfg("dqn", epochs=1), n_actions=2)


@pytest.mark.parametrize("kw, match", [
    (dict(objective="bc", target="network"), "bc"),
    (dict(target="iteration", sampling="policy_filtered"), "iteration"),
    (dict(double_dqn=True, target="iteration", sampling="epoch"), "double_dqn"),
    (dict(optimizer="rprop"), "rprop"),
    (dict(sampling="slices"), "recurrent"),
    (dict(gamma=1.0), "gamma"),
    (dict(loss_function="huber"), "loss_function"),
])
def test_inconsistent_configs_are_rejected(kw, match):
    with pytest.raises(ValueError, match=match):
        AlgorithmConfig(**kw)


def test_accepts_a_mapping_config(data):
    td, _ = data
    res = train(td, {"name": "bc", "objective": "bc", "target": "none", "sampling": "uniform",
                     "epochs": 1, "progress": False, "hidden": [8]}, {"kind": "symmetric"}, n_actions=2)
    assert res.config.name == "bc"
    with pytest.raises(ValueError, match="unknown fields"):
        train(td, {"epoch": 3}, n_actions=2)


@pytest.mark.slow
@pytest.mark.parametrize("kill_at, resumed_from", [(5, 5), (7, 5), (14, 10), (40, 40)])
def test_batch_dqn_resumes_from_any_kill_point(data, tmp_path, kill_at, resumed_from):
    """Kill right at a checkpoint, at an epoch boundary, after an evaluation, near the end."""
    td, test = data
    cfg = _cfg("batch_dqn")
    reference = train(td, cfg, n_actions=2, eval_td=test, seed=2)
    with pytest.raises(_Killed):
        train(td, cfg, n_actions=2, eval_td=test, seed=2, ckpt_dir=tmp_path, on_step=_kill_at(kill_at))
    resumed = train(td, cfg, n_actions=2, eval_td=test, seed=2, ckpt_dir=tmp_path)
    assert resumed.resumed_from_step == resumed_from
    assert _numbers(resumed)[0] == _numbers(reference)[0]


_KILL_SCRIPT = """
import os, signal, sys
sys.path[:0] = [{root!r}, {here!r}]
import numpy as np, torch
from alg_tabular import chain_mdp, sample_tuples  # a standalone script: not a package import
from algorithms import algorithm_preset, train
P, R = chain_mdp(5)
td = sample_tuples(P, R, np.tile([0.6, 0.4], (5, 1)), {n}, seed=3, episode_len=40)
cfg = algorithm_preset("batch_dqn", **{base!r})
def on_step(step):
    if step == int(sys.argv[2]):
        os.kill(os.getpid(), signal.SIGKILL)
res = train(td, cfg, n_actions=2, ckpt_dir=sys.argv[1], seed=4, on_step=on_step)
torch.save([p.detach() for p in res.qnet.parameters()], os.path.join(sys.argv[1], "final.pt"))
"""


@pytest.mark.slow
def test_sigkilled_process_resumes_to_the_same_weights(tmp_path):
    import subprocess
    import sys
    from pathlib import Path
    here = Path(__file__).resolve().parent
    script = tmp_path / "run.py"
    script.write_text(_KILL_SCRIPT.format(root=str(here.parents[1]), here=str(here), n=N, base=BASE))
    ref_dir, run_dir = tmp_path / "ref", tmp_path / "run"
    subprocess.run([sys.executable, str(script), str(ref_dir), "-1"], check=True)
    killed = subprocess.run([sys.executable, str(script), str(run_dir), "17"])
    assert killed.returncode == -9 and not (run_dir / "final.pt").exists()
    subprocess.run([sys.executable, str(script), str(run_dir), "-1"], check=True)
    for a, b in zip(torch.load(ref_dir / "final.pt"), torch.load(run_dir / "final.pt")):
        assert torch.equal(a, b)


def test_save_and_load_qfunction(data, tmp_path):
    from algorithms import load_qfunction, save_qfunction
    td, test = data
    res = train(td, _cfg("dqn", epochs=1), PolicyConfig(kind="asymmetric", group_key="role"), n_actions=2)
    path = save_qfunction(tmp_path / "q.pt", res)
    qf = load_qfunction(path)
    assert torch.equal(qf.q_values(test), res.qnet.q_values(test))
    assert qf.group_key == "role"


def test_asymmetric_eval_on_unseen_groups_fails_before_training(data):
    td, test = data
    test = test.clone()
    test["speaker"] = torch.full_like(test["speaker"], 7)
    with pytest.raises(ValueError, match="eval_td: 'speaker' ids \\[7\\]"):
        train(td, _cfg("dqn", epochs=1), PolicyConfig(kind="asymmetric", group_key="speaker"),
              n_actions=2, eval_td=test)


def test_tensorboard_logger_is_optional(data, tmp_path):
    import importlib.util
    td, _ = data
    cfg = _cfg("dqn", epochs=1, logger="tensorboard")
    if importlib.util.find_spec("tensorboard") is None:
        with pytest.raises(ImportError, match="tensorboard"):
            train(td, cfg, n_actions=2, ckpt_dir=tmp_path)
    else:
        train(td, cfg, n_actions=2, ckpt_dir=tmp_path)
        assert list((tmp_path / "logs").rglob("events.out.tfevents*"))


def test_a_given_logger_receives_every_history_field(data):
    td, test = data

    class Recorder:
        def __init__(self):
            self.rows = []

        def log_hparams(self, cfg):
            self.hparams = cfg

        def log_scalar(self, name, value, step=None):
            self.rows.append((name, step))

    rec = Recorder()
    res = train(td, _cfg("nfq", epochs=2), n_actions=2, eval_td=test, logger=rec)
    assert rec.hparams["name"] == "nfq"
    logged = {name for name, _ in rec.rows}
    assert set(res.history[-1]) - {"step"} == logged
    assert {step for _, step in rec.rows} == {7, 14}


@pytest.mark.slow
def test_ablation_runs_the_three_on_one_budget(data, tmp_path):
    from algorithms import ABLATION, bellman_curves, run_ablation
    td, test = data
    results = run_ablation(td, n_actions=2, eval_td=test, seed=3, ckpt_dir=tmp_path,
                           overrides={k: v for k, v in BASE.items() if k != "iteration_epochs"})
    assert tuple(results) == ABLATION
    curves = bellman_curves(results)
    assert all(c["epoch"] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0] for c in curves.values())
    assert all(np.isfinite(c["test"]).all() for c in curves.values())
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(ABLATION)
    cfgs = {name: r.config.to_dict() for name, r in results.items()}
    assert {k for k in cfgs["nfq"] if cfgs["nfq"][k] != cfgs["dqn"][k]} == {"name", "target", "sampling"}


def test_nfq_default_fits_several_epochs_per_iteration_and_a_short_last_one(data):
    """Riedmiller fits each iteration (near) to convergence: the default is several epochs per
    iteration, and a budget E does not divide ends with a shorter iteration."""
    from algorithms import AlgorithmConfig
    assert algorithm_preset("nfq").iteration_epochs >= 3
    assert AlgorithmConfig().iteration_epochs == algorithm_preset("nfq").iteration_epochs
    td, _ = data
    res = train(td, _cfg("nfq", epochs=5, iteration_epochs=2), n_actions=2)
    assert res.column("epoch") == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert res.column("iteration") == [0.0, 0.0, 1.0, 1.0, 2.0]


def test_default_logging_is_csv_in_the_run_dir_or_a_warned_in_memory_history(data, tmp_path, monkeypatch):
    td, test = data
    assert AlgorithmConfig().logger == "csv"
    cfg = _cfg("dqn", epochs=2, logger="csv")
    train(td, cfg, n_actions=2, eval_td=test, run_dir=tmp_path / "run")
    files = {p.name for p in (tmp_path / "run" / "logs").rglob("*.csv")}
    assert {"loss.csv", "test_bellman_residual.csv"} <= files
    monkeypatch.chdir(tmp_path / "run")
    with pytest.warns(UserWarning, match="no log_dir, run_dir or ckpt_dir"):
        res = train(td, cfg, n_actions=2)
    assert len(res.history) == 2 and {p.name for p in (tmp_path / "run").iterdir()} == {"logs"}


@pytest.mark.parametrize("name", ["dqn", "nfq"])
def test_eval_every_steps_records_rows_at_those_steps_and_at_the_end(data, name):
    td, test = data
    res = train(td, _cfg(name, eval_every_steps=5), n_actions=2, eval_td=test)
    total = 6 * math.ceil(N / 64)                                  # 6 epochs of 7 steps = 42
    assert [row["step"] for row in res.history] == [*range(5, total + 1, 5), total]
    assert res.history[0]["epoch"] == pytest.approx(5 / res.steps_per_epoch)
    assert all(np.isfinite(row["test_bellman_residual"]) for row in res.history)


def test_default_network_is_the_papers_209_100_25_n_relu_mlp():
    from torchrl.modules import MLP
    cfg = AlgorithmConfig(progress=False, logger="none", epochs=1, batch_size=32)
    assert cfg.hidden == [100, 25] and cfg.activation == "relu"
    g = torch.Generator().manual_seed(0)
    n, n_actions = 64, 3
    obs = torch.randn(n, 209, generator=g)
    td = sample_tuples(*chain_mdp(5), np.full((5, 2), 0.5), n, seed=0)
    td = td.exclude("observation", ("next", "observation"))
    td["observation"] = obs
    td["next", "observation"] = torch.roll(obs, -1, 0)
    td["action"] = torch.randint(0, n_actions, (n,), generator=g)
    res = train(td, cfg, n_actions=n_actions)
    mlp = res.qnet.net.nets[0]
    assert isinstance(mlp, MLP)
    linears = [m for m in mlp.modules() if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(209, 100), (100, 25), (25, n_actions)]
    assert sum(isinstance(m, torch.nn.ReLU) for m in mlp.modules()) == 2
    assert res.qnet.q_values(td[:4]).shape == (4, n_actions)
