"""Where a ground-range leg can hold a contact: the first-return zone and the faded far range.

Two parts of every sidescan swath give detections that are not objects, and the
classifier (which reads an object's shape from its shadow) could not judge them anyway:

- **Near nadir** (the first-return zone). Close under the vehicle the grazing angle is
  steep: the first bottom return smears across the altitude error into a bright band,
  and an object casts almost no shadow. An object of height ``h`` seen from altitude
  ``A`` at ground range ``g`` casts ``L = h g / (A - h)``: at a grazing angle of 60
  degrees (``g = 0.58 A``) a 0.5 m mine seen from 8 m casts 0.3 m, three pixels. The
  zone is ``g < A / tan(max_grazing_deg)`` per ping (at least ``min_range_m``: the
  first-return line itself). By default only that line is excluded (``max_grazing_deg``
  90): fusion already discounts near-nadir views to "mine or not" (``[fuse]
  nadir_cot``), and excluding them cost mines on the calibration surveys.
- **Far range where the echo has faded.** The normalised image has a mean of ~1 at every
  range by construction, so noise amplified there looks like seabed. The recorded
  seabed level across track (:func:`mlo.preprocess.seabed_level`, carried by the
  ground-range leg as ``seabed_level_db`` and ``noise_level_db``) says where the echo
  is more than ``max_fade_db`` below the swath's median level, or within
  ``min_snr_db`` of the receiver's noise (the water column's level, where recorded).

:func:`coverage_mask` gives the usable pixels and the area excluded for each reason;
:func:`mlo.detect.detect` masks the rest before segmenting.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr

__all__ = ["COVERAGE_DEFAULTS", "coverage_mask", "validate_coverage_params"]

#: Defaults of :func:`coverage_mask` (and the ``[detect] coverage`` table).
COVERAGE_DEFAULTS: dict[str, Any] = {
    "max_grazing_deg": 90.0,
    "min_range_m": 1.0,
    "max_fade_db": 15.0,
    "min_snr_db": 3.0,
}


def validate_coverage_params(
    *,
    max_grazing_deg: float = 90.0,
    min_range_m: float = 1.0,
    max_fade_db: float | None = 15.0,
    min_snr_db: float | None = 3.0,
) -> None:
    """Check :func:`coverage_mask`'s parameters before any data is read.

    Raises
    ------
    ValueError
        On a value out of range, naming it and the valid range.
    """
    checks = [
        ("max_grazing_deg", max_grazing_deg, 0.0, 90.0, False),
        ("min_range_m", min_range_m, 0.0, 1000.0, False),
        ("max_fade_db", max_fade_db, 0.0, 200.0, True),
        ("min_snr_db", min_snr_db, -50.0, 100.0, True),
    ]
    for name, value, lo, hi, nullable in checks:
        if value is None and nullable:
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            what = "a number or None" if nullable else "a number"
            msg = f"coverage: {name} must be {what}, got {value!r}"
            raise ValueError(msg)
        if not (lo <= float(value) <= hi):
            msg = f"coverage: {name} must be in [{lo}, {hi}], got {value!r}"
            raise ValueError(msg)


def coverage_mask(
    gr_leg: xr.Dataset,
    *,
    max_grazing_deg: float = 90.0,
    min_range_m: float = 1.0,
    max_fade_db: float | None = 15.0,
    min_snr_db: float | None = 3.0,
) -> tuple[np.ndarray, dict[str, Any]]:
    """The pixels of a ground-range leg that can hold a contact, and what was excluded.

    Parameters
    ----------
    gr_leg : xarray.Dataset
        A ground-range leg (dims side, ping, ground_range; per-ping ``altitude``;
        attrs ``pixel_along_m``, ``pixel_across_m``). ``seabed_level_db`` (side,
        ground_range) and ``noise_level_db`` (side), as :func:`mlo.preprocess.preprocess`
        adds them, enable the far-range tests; without them only the near-nadir zone
        is excluded.
    max_grazing_deg : float, default 90
        Pixels seen at a steeper grazing angle (``atan(A / g)``) are excluded (90, the
        default, excludes none beyond ``min_range_m``). 60 is the geometric case for a
        shadow classifier (see the module docstring), but on the calibration surveys
        it cost mines and added fused false calls: fusion uses those views (mine or
        not, not which mine; a flagged view is clutter evidence), and a mine under one
        leg's track and at the edge of the next is seen well by neither.
    min_range_m : float, default 1.0
        Pixels nearer than this ground range are excluded whatever the altitude.
    max_fade_db : float or None, default 15
        Ranges whose seabed echo is more than this below the side's median level are
        excluded (None: no such test).
    min_snr_db : float or None, default 3
        Ranges whose seabed echo is within this of the noise level are excluded
        (None, or no water column recorded: no such test).

    Returns
    -------
    usable : ndarray of bool, shape (2, n_ping, n_ground_range)
        True where a contact may be detected (the leg's no-data pixels are left True:
        they are no data, not excluded).
    stats : dict
        ``excluded_km2``: area of data pixels excluded, per reason (``"near nadir"``,
        ``"echo faded"``, ``"at the noise floor"``; a pixel counts once, under the
        first reason that holds) and ``"total"``; ``data_km2``: area of data pixels;
        ``params``: the parameters.

    Raises
    ------
    ValueError
        On a parameter out of range.
    """
    params = {
        "max_grazing_deg": max_grazing_deg,
        "min_range_m": min_range_m,
        "max_fade_db": max_fade_db,
        "min_snr_db": min_snr_db,
    }
    validate_coverage_params(**params)
    ground = np.asarray(gr_leg["ground_range"].values, dtype=np.float64)
    altitude = np.asarray(gr_leg["altitude"].values, dtype=np.float64)
    n_side, n_ping = gr_leg.sizes["side"], gr_leg.sizes["ping"]
    # near nadir: per ping, a ground-range limit
    tan = np.tan(np.radians(max_grazing_deg))
    limit = np.maximum(np.clip(altitude, 0.0, None) / max(tan, 1e-12), min_range_m)
    shape = (n_side, n_ping, ground.size)
    near = np.broadcast_to(ground[None, None, :] < limit[None, :, None], shape)
    faded = np.zeros((n_side, ground.size), dtype=bool)
    floor = np.zeros((n_side, ground.size), dtype=bool)
    if "seabed_level_db" in gr_leg:
        level = np.asarray(gr_leg["seabed_level_db"].values, dtype=np.float64)
        known = np.isfinite(level)
        if max_fade_db is not None:
            faded = known & (level < -float(max_fade_db))
        if min_snr_db is not None and "noise_level_db" in gr_leg:
            noise = np.asarray(gr_leg["noise_level_db"].values, dtype=np.float64)
            has_noise = np.isfinite(noise)[:, None]
            floor = known & has_noise & (level - noise[:, None] < float(min_snr_db)) & ~faded
    data = np.isfinite(np.asarray(gr_leg["intensity"].values))
    pixel_km2 = float(gr_leg.attrs["pixel_along_m"]) * float(gr_leg.attrs["pixel_across_m"]) / 1e6
    by_reason = {
        "near nadir": near & data,
        "echo faded": faded[:, None, :] & data & ~near,
        "at the noise floor": floor[:, None, :] & data & ~near,
    }
    excluded = {name: float(np.count_nonzero(m)) * pixel_km2 for name, m in by_reason.items()}
    excluded["total"] = sum(excluded.values())
    usable = ~(near | faded[:, None, :] | floor[:, None, :])
    stats = {
        "excluded_km2": excluded,
        "data_km2": float(np.count_nonzero(data)) * pixel_km2,
        "params": params,
    }
    return usable, stats
