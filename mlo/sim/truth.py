"""Ground truth: where each object lies in each leg, from the *true* track.

The navigation written into the legs has errors (:class:`mlo.sim.survey.NavErrorSpec`);
the views here do not: they say at which (fractional) ping the object crosses
the beam plane of the true vehicle, on which side, at what ground and slant
range, seen at what aspect, and the thin-beam shadow length there.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mlo.sim.survey import Track

__all__ = ["object_views"]


def object_views(
    objects_xy: np.ndarray,
    ground_z: np.ndarray,
    top_height_m: np.ndarray,
    axis_bearing_deg: np.ndarray,
    track: Track,
    sonar_z: np.ndarray,
    *,
    leg_id: str,
    slant_range_max_m: float,
    n_samples: int,
    heading_true_offset_deg: np.ndarray,
    min_ground_range_m: float = 3.0,
) -> list[dict[str, Any]]:
    """One view dict per object for one leg.

    Parameters
    ----------
    objects_xy : ndarray, shape (n_obj, 2)
        True object centres, scene metres.
    ground_z : ndarray, shape (n_obj,)
        Seabed height under each object centre.
    top_height_m : ndarray, shape (n_obj,)
        Object top above that seabed.
    axis_bearing_deg : ndarray, shape (n_obj,)
        Grid bearing of the long axis (NaN for objects without one).
    track : Track
    sonar_z : ndarray, shape (n_pings,)
        True sonar height in the scene frame.
    leg_id : str
    slant_range_max_m : float
    n_samples : int
    heading_true_offset_deg : ndarray, shape (n_pings,)
        True bearing of grid north at each ping (grid -> true heading).
    min_ground_range_m : float
        Objects nearer than this to nadir are not in the swath (default 3 m: under
        the vehicle the first bottom return and near-vertical incidence leave no
        usable shadow).

    Returns
    -------
    list of dict
        ``leg_id, in_swath, side, ping, ground_range_m, slant_range_m, sample,
        altitude_m, heading_deg (true), aspect_deg (snippet frame, None when the
        object has no axis), shadow_length_m`` per object.
    """
    n_p = track.xy.shape[0]
    hd = np.deg2rad(track.heading_deg)
    along = np.column_stack([np.sin(hd), np.cos(hd)])  # (P, 2)
    right = np.column_stack([np.cos(hd), -np.sin(hd)])
    shift = track.altitude_m * np.tan(np.deg2rad(track.pitch_deg))  # footprint shift
    rel = objects_xy[None, :, :] - track.xy[:, None, :]  # (P, N, 2)
    a = np.einsum("pnk,pk->pn", rel, along) - shift[:, None]
    passed = a <= 0.0
    first = np.where(passed.any(axis=0), passed.argmax(axis=0), n_p - 1)
    p0 = np.clip(first - 1, 0, n_p - 2)
    cols = np.arange(objects_xy.shape[0])
    a0, a1 = a[p0, cols], a[p0 + 1, cols]
    ping = p0 + a0 / np.where(a0 != a1, a0 - a1, 1e-12)
    w = np.clip(ping - p0, 0.0, 1.0)

    def interp(v: np.ndarray) -> np.ndarray:
        return v[p0] * (1 - w) + v[p0 + 1] * w

    c = np.einsum("pnk,pk->pn", rel, right)
    across = c[p0, cols] * (1 - w) + c[p0 + 1, cols] * w
    gr = np.abs(across)
    sides = np.where(across >= 0, "starboard", "port")
    alt = interp(track.altitude_m)
    h_rel = interp(sonar_z) - ground_z
    slant = np.sqrt(gr**2 + h_rel**2)
    heading_grid = np.rad2deg(np.arctan2(interp(np.sin(hd)), interp(np.cos(hd))))
    heading_true = np.mod(heading_grid + interp(heading_true_offset_deg), 360.0)
    g_max = np.sqrt(max(slant_range_max_m**2 - float(np.min(h_rel)) ** 2, 0.0))
    in_swath = (
        (ping >= 0) & (ping <= n_p - 1) & (gr >= min_ground_range_m) & (slant < slant_range_max_m)
    )
    in_swath &= gr <= g_max
    d_r = slant_range_max_m / n_samples
    aspect = np.where(
        sides == "starboard", axis_bearing_deg - heading_grid, heading_grid - axis_bearing_deg
    )
    aspect = np.mod(aspect, 180.0)
    shadow = top_height_m * gr / np.maximum(h_rel - top_height_m, 1e-3)
    views = []
    for i in range(objects_xy.shape[0]):
        views.append(
            {
                "leg_id": leg_id,
                "in_swath": bool(in_swath[i]),
                "side": str(sides[i]),
                "ping": float(ping[i]),
                "ground_range_m": float(gr[i]),
                "slant_range_m": float(slant[i]),
                "sample": float(slant[i] / d_r - 0.5),
                "altitude_m": float(alt[i]),
                "heading_deg": float(heading_true[i]),
                "aspect_deg": None if np.isnan(aspect[i]) else float(aspect[i]),
                "shadow_length_m": float(shadow[i]),
            }
        )
    return views
