"""Provenance: every stage stamps its name, parameters and the software version.

Provenance is kept as a JSON list in ``attrs["provenance"]`` so that it
survives NetCDF round trips (attributes must be strings or numbers there).
"""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime
from pathlib import PurePath
from typing import Any

import numpy as np

from mlo import __version__

__all__ = ["jsonable", "provenance_record", "read_provenance", "stamp"]


def jsonable(value: Any) -> Any:
    """``value`` as plain JSON types (strict JSON: NaN and inf become None).

    Dicts, lists and tuples recurse; numpy arrays and scalars become lists and
    Python numbers; paths become strings; anything else its ``repr``.
    """
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, PurePath):
        return str(value)
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return repr(value)


def provenance_record(stage: str, params: dict[str, Any]) -> dict[str, Any]:
    """One provenance entry: stage name, parameters, software and version, UTC time."""
    return {
        "stage": stage,
        "software": "mlo",
        "version": __version__,
        "time": datetime.now(UTC).isoformat(timespec="seconds"),
        "params": jsonable(params),
    }


def read_provenance(attrs: dict[str, Any]) -> list[dict[str, Any]]:
    """The provenance list stored in an attrs mapping (empty when there is none)."""
    raw = attrs.get("provenance")
    if raw is None:
        return []
    return list(json.loads(raw))


def stamp(obj: Any, stage: str, params: dict[str, Any]) -> Any:
    """Append a provenance record to ``obj.attrs`` (an xarray object) and return ``obj``.

    The object is modified in place, as for any ``attrs`` assignment; callers that
    must not mutate their input stamp a copy (``ds.copy()`` is cheap: it shares data).
    Also sets ``attrs["software_version"]``.
    """
    records = read_provenance(obj.attrs)
    records.append(provenance_record(stage, params))
    obj.attrs["provenance"] = json.dumps(records)
    obj.attrs["software_version"] = f"mlo {__version__}"
    return obj
