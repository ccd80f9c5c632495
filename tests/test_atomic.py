"""dyad.atomic: a failed write leaves the old file and no temporary behind."""
from __future__ import annotations

import pytest

from dyad.atomic import atomic_path, atomic_write, write_json_atomic, write_text_atomic


def test_publish_and_overwrite(tmp_path):
    p = tmp_path / "sub" / "a.txt"
    write_text_atomic(p, "one")
    write_text_atomic(p, "two")
    assert p.read_text() == "two"
    assert sorted(x.name for x in p.parent.iterdir()) == ["a.txt"]


def test_failed_write_keeps_old_file_and_no_temp(tmp_path):
    p = tmp_path / "a.bin"
    p.write_bytes(b"old")

    def boom(fh):
        fh.write(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        atomic_write(p, boom)
    assert p.read_bytes() == b"old"
    assert [x.name for x in tmp_path.iterdir()] == ["a.bin"]

    with pytest.raises(KeyError):
        with atomic_path(p, suffix=".wav") as tmp:
            tmp.write_bytes(b"partial")
            raise KeyError("x")
    assert p.read_bytes() == b"old"
    assert [x.name for x in tmp_path.iterdir()] == ["a.bin"]


def test_json_roundtrip(tmp_path):
    import json

    p = write_json_atomic(tmp_path / "x.json", {"a": [1, 2]}, indent=1)
    assert json.loads(p.read_text()) == {"a": [1, 2]}


def test_atomic_dir_replaces_tree_or_leaves_it(tmp_path):
    from dyad.atomic import atomic_dir

    out = tmp_path / "tree"
    with atomic_dir(out) as tmp:
        (tmp / "a").write_text("1")
    with pytest.raises(ValueError):
        with atomic_dir(out) as tmp:
            (tmp / "b").write_text("2")
            raise ValueError("half-written")
    assert sorted(x.name for x in out.iterdir()) == ["a"]
    with atomic_dir(out) as tmp:
        (tmp / "c").write_text("3")
    assert sorted(x.name for x in out.iterdir()) == ["c"]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["tree"]


def test_atomic_dir_durable_publishes_the_same(tmp_path, monkeypatch):
    from pathlib import Path

    import dyad.atomic as atomic

    synced = []
    monkeypatch.setattr(atomic, "_fsync_dir", lambda folder: synced.append(Path(folder)))
    out = tmp_path / "tree"
    for text in ("1", "2"):  # a first publication, then a replacement
        with atomic.atomic_dir(out, durable=True) as tmp:
            (tmp / "a").write_text(text)
    assert (out / "a").read_text() == "2" and synced == [tmp_path, tmp_path]
    with atomic.atomic_dir(tmp_path / "other") as tmp:  # not durable: no fsync
        pass
    assert synced == [tmp_path, tmp_path]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["other", "tree"]
