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
