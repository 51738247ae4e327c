"""The Examples sections of the public entry points run and give what they show."""

from __future__ import annotations

import doctest
import importlib

import pytest

ENTRY_POINTS = [
    ("mlo.io", "open_leg"),
    ("mlo.extract", "find_contacts"),
    ("mlo.classify", "classify_contact"),
    ("mlo.evidence", "combine_many"),
    ("pipeline.graph", "run_survey"),
    ("mlo.atomic", "atomic_write"),
    ("mlo.atomic", "atomic_path"),
]


@pytest.mark.parametrize(("module", "name"), ENTRY_POINTS)
def test_examples_run(module, name):
    mod = importlib.import_module(module)
    obj = getattr(mod, name)
    tests = doctest.DocTestFinder(recurse=False).find(obj, name, globs=dict(vars(mod)))
    examples = [t for t in tests if t.examples]
    assert examples, f"{module}.{name} has no Examples section"
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    for test in examples:
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{module}.{name}: {result.failed} example(s) failed"
