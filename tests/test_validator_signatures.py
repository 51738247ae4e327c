"""A stage's validator takes exactly the stage's keywords, with the same defaults.

The configuration checks a stage's keywords before any work by calling the stage's
own validator (there is no data yet to call the stage with), and the stage calls
the same validator first. The two signatures are written twice, so this test keeps
them from drifting apart: a default changed in one place only would make the
configuration accept what the stage then does with another value.
"""

from __future__ import annotations

import importlib
import inspect

import pytest

PAIRS = [
    ("mlo.classify", "validate_classify_parameters", "classify_contact"),
    ("mlo.detect.mrf", "validate_segment_params", "segment_passes"),
    ("mlo.detect.tiles", "validate_prescreen_params", "prescreen"),
    ("mlo.detect.coverage", "validate_coverage_params", "coverage_mask"),
    ("mlo.evidence", "validate_mass_parameters", "mass_from_memberships"),
    ("mlo.preprocess", "validate_preprocess_params", "preprocess"),
]


def _keywords(fn):
    return {
        name: p.default
        for name, p in inspect.signature(fn).parameters.items()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    }


@pytest.mark.parametrize(("module", "validator", "stage"), PAIRS)
def test_validator_and_stage_take_the_same_keywords(module, validator, stage):
    mod = importlib.import_module(module)
    check, run = _keywords(getattr(mod, validator)), _keywords(getattr(mod, stage))
    assert list(check) == list(run)
    for name, default in run.items():
        assert check[name] is default or check[name] == default, name
