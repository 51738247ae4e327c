"""Writing a simulated survey: legs as XTF (through :func:`mlo.io.write_xtf`) and truth.json."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import xarray as xr

from mlo.atomic import atomic_write
from mlo.io import write_xtf

__all__ = ["read_truth", "write_leg", "write_truth"]


def write_leg(leg: xr.Dataset, path: str | os.PathLike) -> Path:
    """Write one simulated leg as an XTF file.

    The leg's intensity is integer-valued in [0, 65535] (see
    :func:`mlo.sim.render.quantise`), so the uint16 XTF samples hold it exactly.
    """
    return write_xtf(leg, path)


def write_truth(truth: dict[str, Any], path: str | os.PathLike) -> Path:
    """Write truth.json atomically (temporary file in the same folder, then rename)."""
    path = Path(path)
    with atomic_write(path, "w") as f:
        json.dump(truth, f, indent=1, allow_nan=False)
        f.write("\n")
    return path


def read_truth(path: str | os.PathLike) -> dict[str, Any]:
    """Read a truth.json written by :func:`write_truth`."""
    with open(path, encoding="utf-8") as f:
        return json.load(f)
