"""Shared fixtures: the real data in ../shared/data (skipped with a reason when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"


def _require(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real data not available: {path} is absent (see ../shared/data/README.md)")
    return path


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The read-only real-data folder ``../shared/data``."""
    return _require(SHARED_DATA)


@pytest.fixture(scope="session")
def scotsman_xtf() -> Path:
    """The real Iver2 leg over the Scotsman wreck."""
    return _require(SHARED_DATA / "scotsman" / "scotsman-iver2.xtf")


@pytest.fixture(scope="session")
def sdvd_dir() -> Path:
    """Real sidescan tiles with hand-drawn highlight masks."""
    return _require(SHARED_DATA / "sdvd")


def small_survey_spec(*, seed: int = 5, legs: int = 2, objects: int = 3, line_length_m=36.0):
    """A few-second simulated survey: short lines 20 m apart, objects in a 12 x 10 m patch."""
    import dataclasses

    from mlo.sim.simulate import survey_spec

    return dataclasses.replace(
        survey_spec(seed=seed, legs=legs, objects=objects),
        line_length_m=line_length_m,
        line_spacing_m=20.0,
        object_area_m=(12.0, 10.0),
        min_separation_m=6.0,
    )
