"""The examples in the docstrings of dyad.rewards and dyad.actions run and are true."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "dyad.rewards.config",
    "dyad.rewards.connection_events",
    "dyad.rewards.gaze",
    "dyad.rewards.head_gestures",
    "dyad.rewards.pace",
    "dyad.rewards.synthetic",
    "dyad.actions.config",
    "dyad.actions.spaces",
]


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    module = importlib.import_module(name)
    failed, attempted = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert failed == 0, f"{failed} of {attempted} examples failed in {name}"
