"""The runnable examples in dyad.mdp's docstrings."""

from __future__ import annotations

import doctest
import importlib

import pytest


@pytest.mark.parametrize("module", ["dyad.mdp.tuples", "dyad.mdp.folds", "dyad.mdp.synthetic", "dyad.mdp.dataset",
                                    "dyad.mdp.schema", "dyad.mdp.wiring", "dyad.mdp.fold_data", "dyad.mdp.config"])
def test_docstring_examples(module):
    mod = importlib.import_module(module)
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
