"""The artifact cache: stable hashes, build-once under parallel jobs, no half-written artifact."""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from dyad.experiments.cache import COMPLETE_MARKER, ArtifactCache, config_hash, write_json_atomic


@dataclass
class _Cfg:
    a: int = 1
    b: tuple = (1, 2)


def test_config_hash_depends_on_values_only():
    assert config_hash(_Cfg()) == config_hash({"b": [1, 2], "a": 1}) == config_hash(OmegaConf.create({"a": 1, "b": [1, 2]}))
    assert config_hash(_Cfg(a=2)) != config_hash(_Cfg())
    assert config_hash("x", 1) != config_hash(1, "x")


def _build_slowly(root: str, counter: str) -> str:
    cache = ArtifactCache(root)

    def build(tmp: Path) -> None:
        with open(counter, "a") as fh:  # one line per actual build
            fh.write(f"{os.getpid()}\n")
        time.sleep(0.5)
        (tmp / "data.txt").write_text("payload")

    return str(cache.get_or_build("corpus", "k1", build))


def test_parallel_jobs_build_once(tmp_path):
    counter = tmp_path / "builds.txt"
    ctx = mp.get_context("spawn")
    with ctx.Pool(3) as pool:
        paths = pool.starmap(_build_slowly, [(str(tmp_path / "c"), str(counter))] * 3)
    assert len(set(paths)) == 1
    assert counter.read_text().count("\n") == 1
    assert (Path(paths[0]) / "data.txt").read_text() == "payload"
    assert (Path(paths[0]) / COMPLETE_MARKER).is_file()


def test_failed_build_leaves_nothing_and_is_retried(tmp_path):
    cache = ArtifactCache(tmp_path)

    def broken(tmp: Path) -> None:
        (tmp / "half.txt").write_text("half")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        cache.get_or_build("features", "k", broken)
    assert not cache.path("features", "k").exists()
    assert not [p for p in cache.dir("features").iterdir() if p.name.startswith(".tmp-")]
    # a leftover from a hard kill (no cleanup ran) is removed by the next builder
    (cache.dir("features") / ".tmp-k-dead").mkdir()
    out = cache.get_or_build("features", "k", lambda tmp: (tmp / "ok").write_text("1"))
    assert (out / "ok").is_file() and not (cache.dir("features") / ".tmp-k-dead").exists()


def test_get_or_compute_file_cached(tmp_path):
    cache = ArtifactCache(tmp_path)
    calls = []

    def compute():
        calls.append(1)
        return {"x": 1.5}

    kw = dict(save=lambda v, p: write_json_atomic(p, v), load=lambda p: __import__("json").loads(p.read_text()), suffix=".json")
    assert cache.get_or_compute("behaviour", "h", compute, **kw) == {"x": 1.5}
    assert cache.get_or_compute("behaviour", "h", compute, **kw) == {"x": 1.5}
    assert len(calls) == 1
