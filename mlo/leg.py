"""The Leg data model: one sidescan leg as an :class:`xarray.Dataset`.

A Leg has dims ``side`` (``"port"``, ``"starboard"``), ``ping`` and ``sample``;
sample 0 is at the sonar (zero slant range) on both sides. A ground-range image
has the same layout with ``ground_range`` (m) in place of ``sample``.

Variables and coordinates (SI units, WGS84 degrees):

- ``intensity(side, ping, sample)`` float32, linear (not dB);
- per-ping coords ``time`` (datetime64[ns]), ``lat``, ``lon``, ``heading`` (deg true),
  ``altitude`` (m above seabed), ``depth`` (m), ``speed`` (m/s), ``pitch``, ``roll`` (deg);
- ``slant_range(sample)`` (m, bin centres) or ``ground_range(ground_range)`` (m);
- attrs ``frequency_hz``, ``sound_speed_m_s``, ``slant_range_max_m``, ``sonar``,
  ``source``, ``leg_id`` and ``provenance`` (see :mod:`mlo.provenance`).

:func:`make_leg` builds a conforming dataset from arrays; :func:`validate_leg`
says exactly what is wrong with one that does not conform.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import xarray as xr

from mlo.errors import LegValidationError

__all__ = [
    "LEG_ATTRS",
    "PING_COORDS",
    "SIDES",
    "make_leg",
    "validate_leg",
]

SIDES: tuple[str, str] = ("port", "starboard")

#: Per-ping coordinates and their units.
PING_COORDS: dict[str, str] = {
    "time": "UTC",
    "lat": "degrees_north",
    "lon": "degrees_east",
    "heading": "degrees true",
    "altitude": "m",
    "depth": "m",
    "speed": "m/s",
    "pitch": "degrees",
    "roll": "degrees",
}

#: Attributes every Leg carries, with their expected Python types.
LEG_ATTRS: dict[str, tuple[type, ...]] = {
    "frequency_hz": (int, float, np.number),
    "sound_speed_m_s": (int, float, np.number),
    "slant_range_max_m": (int, float, np.number),
    "sonar": (str,),
    "source": (str,),
    "leg_id": (str,),
}

_RANGES: dict[str, tuple[float, float]] = {
    "lat": (-90.0, 90.0),
    "lon": (-180.0, 180.0),
    "heading": (0.0, 360.0),
    "altitude": (0.0, 11_000.0),
    "speed": (0.0, 50.0),
}


def make_leg(
    intensity: Any,
    *,
    slant_range: np.ndarray,
    nav: Mapping[str, np.ndarray],
    attrs: Mapping[str, Any],
) -> xr.Dataset:
    """Build a Leg dataset from arrays.

    Parameters
    ----------
    intensity : array_like, shape (2, n_pings, n_samples)
        Linear intensity, port first then starboard, sample 0 at the sonar.
        A dask array is kept lazy.
    slant_range : ndarray, shape (n_samples,)
        Slant range of each sample's centre, in metres.
    nav : mapping of str to ndarray, each shape (n_pings,)
        Every key of :data:`PING_COORDS`.
    attrs : mapping
        Every key of :data:`LEG_ATTRS`, plus anything else to keep.

    Returns
    -------
    xarray.Dataset
        A dataset that passes :func:`validate_leg`.
    """
    if hasattr(intensity, "dask") or type(intensity).__module__.startswith("dask"):
        data = intensity.astype(np.float32)
    else:
        data = np.asarray(intensity, dtype=np.float32)
    coords: dict[str, Any] = {
        "side": ("side", list(SIDES)),
        "slant_range": ("sample", np.asarray(slant_range, dtype=np.float64), {"units": "m"}),
    }
    for name, units in PING_COORDS.items():
        values = np.asarray(nav[name])
        if name == "time":
            values = values.astype("datetime64[ns]")
        else:
            values = values.astype(np.float64)
        coords[name] = ("ping", values, {"units": units})
    ds = xr.Dataset(
        {
            "intensity": (
                ("side", "ping", "sample"),
                data,
                {"units": "1", "long_name": "linear intensity"},
            )
        },
        coords=coords,
        attrs=dict(attrs),
    )
    return ds


def _problems(ds: xr.Dataset) -> list[str]:
    problems: list[str] = []
    if not isinstance(ds, xr.Dataset):
        return [f"expected an xarray.Dataset, got {type(ds).__name__}"]
    range_dim = "ground_range" if "ground_range" in ds.dims else "sample"
    if "intensity" not in ds:
        problems.append("variable 'intensity' is missing")
    else:
        dims = ds["intensity"].dims
        if dims != ("side", "ping", range_dim):
            problems.append(f"intensity has dims {dims}, expected ('side', 'ping', '{range_dim}')")
        if ds["intensity"].dtype != np.float32:
            problems.append(f"intensity has dtype {ds['intensity'].dtype}, expected float32")
    if "side" not in ds.coords:
        problems.append("coordinate 'side' is missing")
    elif tuple(ds["side"].values.tolist()) != SIDES:
        problems.append(f"side is {tuple(ds['side'].values.tolist())}, expected {SIDES}")
    if range_dim == "sample":
        if "slant_range" not in ds.coords:
            problems.append("coordinate 'slant_range' (m, per sample) is missing")
        else:
            sr = np.asarray(ds["slant_range"].values)
            if ds["slant_range"].dims != ("sample",):
                problems.append("slant_range must be along dim 'sample'")
            elif sr.size > 1 and not np.all(np.diff(sr) > 0):
                problems.append("slant_range is not strictly increasing from the sonar outwards")
            elif sr.size and sr[0] < 0:
                problems.append("slant_range is negative")
    else:
        gr = np.asarray(ds["ground_range"].values)
        if gr.size > 1 and not np.all(np.diff(gr) > 0):
            problems.append("ground_range is not strictly increasing from the sonar outwards")
    for name in PING_COORDS:
        if name not in ds.coords:
            problems.append(f"per-ping coordinate '{name}' is missing")
            continue
        if ds[name].dims != ("ping",):
            problems.append(f"'{name}' has dims {ds[name].dims}, expected ('ping',)")
            continue
        values = ds[name].values
        if name == "time":
            if not np.issubdtype(values.dtype, np.datetime64):
                problems.append(f"'time' has dtype {values.dtype}, expected datetime64")
            continue
        if not np.all(np.isfinite(values)):
            problems.append(f"'{name}' has {int((~np.isfinite(values)).sum())} non-finite values")
            continue
        if name in _RANGES and values.size:
            lo, hi = _RANGES[name]
            if values.min() < lo or values.max() > hi:
                problems.append(
                    f"'{name}' spans {values.min():.6g}..{values.max():.6g}, outside [{lo}, {hi}]"
                )
    for key, types in LEG_ATTRS.items():
        if key not in ds.attrs:
            problems.append(f"attribute '{key}' is missing")
        elif not isinstance(ds.attrs[key], types):
            problems.append(f"attribute '{key}' is {type(ds.attrs[key]).__name__}")
    for key in ("frequency_hz", "sound_speed_m_s", "slant_range_max_m"):
        value = ds.attrs.get(key)
        if isinstance(value, LEG_ATTRS[key]) and not (np.isfinite(value) and value > 0):
            problems.append(f"attribute '{key}' must be positive, got {value}")
    return problems


def validate_leg(ds: xr.Dataset, *, path: str | None = None) -> xr.Dataset:
    """Check that ``ds`` conforms to the Leg model; return it unchanged if so.

    Parameters
    ----------
    ds : xarray.Dataset
        A leg in slant range (dim ``sample``) or ground range (dim ``ground_range``).
    path : str, optional
        File the leg came from, named in the error.

    Raises
    ------
    LegValidationError
        Listing every problem found.
    """
    problems = _problems(ds)
    if problems:
        raise LegValidationError(problems, path=path)
    return ds
