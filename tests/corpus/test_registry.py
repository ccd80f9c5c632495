"""The reader registry imports only the requested reader; a broken sibling breaks nothing else."""

import importlib.abc
import sys

import pytest

from dyad.corpus import CorpusError, read_corpus
from dyad.corpus import registry
from dyad.corpus.testing import make_generic_corpus, make_mini_iemocap


class _Broken(importlib.abc.MetaPathFinder):
    """Makes importing the named modules fail like a sibling stage caught mid-edit."""

    def __init__(self, *names):
        self.names = set(names)
        self.asked = []

    def find_spec(self, fullname, path=None, target=None):
        if fullname in self.names:
            self.asked.append(fullname)
            # not a ModuleNotFoundError of the module itself: an error inside it
            raise ImportError(f"cannot import name 'Gone' from 'dyad.simulate.config' (while importing {fullname})")
        return None


@pytest.fixture
def broken(monkeypatch):
    def make(*names):
        finder = _Broken(*names)
        for name in names:
            monkeypatch.delitem(sys.modules, name, raising=False)
            reader = next((r for r, m in registry.BUILTIN_READERS.items() if m == name), None)
            if reader is not None:
                monkeypatch.delitem(registry._READERS, reader, raising=False)
        monkeypatch.setattr(sys, "meta_path", [finder, *sys.meta_path])
        monkeypatch.setattr(registry, "_FAILED", {})
        return finder
    return make


def test_broken_simulate_reader_does_not_break_generic_or_iemocap(broken, tmp_path):
    finder = broken("dyad.simulate.reader")
    spec = make_generic_corpus(tmp_path / "g", n_dialogs=1, head=False)
    assert len(read_corpus("generic", root=spec.root)) == 1
    mini = make_mini_iemocap(tmp_path / "IEMOCAP_full_release")
    assert len(read_corpus("iemocap", root=mini.root, sessions=["Session2"])) == 1
    assert finder.asked == []  # the other readers never touched the broken module
    assert "simulated" not in registry.available_readers()
    assert {"generic", "iemocap"} <= set(registry.available_readers())
    with pytest.raises(CorpusError, match=r"'simulated' is unavailable: importing dyad.simulate.reader failed \(ImportError: cannot import name 'Gone'"):
        read_corpus("simulated", root=spec.root)


def test_broken_sibling_does_not_break_inspect(broken, tmp_path, capsys):
    from dyad.corpus.inspect import main

    broken("dyad.simulate.reader", "dyad.corpus.iemocap")
    spec = make_generic_corpus(tmp_path / "g", n_dialogs=1, head=False)
    (spec.root / "sim").mkdir()  # looks simulated, but that reader is broken: read as generic
    assert main([str(spec.root), "--json"]) == 0
    assert '"reader": "generic"' in capsys.readouterr().out


def test_detect_reader_imports_no_reader(broken, tmp_path):
    from dyad.corpus.layout import detect_reader

    finder = broken("dyad.simulate.reader", "dyad.corpus.iemocap", "dyad.corpus.generic")
    spec = make_generic_corpus(tmp_path / "g", n_dialogs=1, head=False)
    mini = make_mini_iemocap(tmp_path / "IEMOCAP_full_release")
    assert detect_reader(spec.root) == "generic"
    assert detect_reader(mini.root) == "iemocap"
    assert finder.asked == []


def test_unknown_reader_lists_known():
    with pytest.raises(CorpusError, match=r"unknown corpus reader 'nope'; known: .*generic.*iemocap"):
        read_corpus("nope", root=".")
