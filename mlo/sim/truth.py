"""Ground truth: where each object lies in each leg, from the *true* track.

The navigation written into the legs has errors (:class:`mlo.sim.survey.NavErrorSpec`);
the views here do not: they say at which (fractional) ping the object crosses
the beam plane of the true vehicle, on which side, at what ground and slant
range, seen at what aspect, and the thin-beam shadow length there;
:func:`echo_ratios` measures how bright each object came out in the rendered leg.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mlo.sim.survey import Track

__all__ = ["echo_ratios", "object_views"]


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


def _pixel_ground_xy(
    track: Track, sonar_z: np.ndarray, ground_z: float, rows: np.ndarray, slant: np.ndarray, sign
) -> tuple[np.ndarray, np.ndarray]:
    """Scene (x, y) of pixels (rows by slant ranges) of one side, on flat seabed at ``ground_z``."""
    hd = np.deg2rad(track.heading_deg[rows])[:, None]
    h_rel = (sonar_z[rows] - ground_z)[:, None]
    gr = np.sqrt(np.clip(slant[None, :] ** 2 - h_rel**2, 0.0, None))
    shift = (track.altitude_m[rows] * np.tan(np.deg2rad(track.pitch_deg[rows])))[:, None]
    x = track.xy[rows, 0, None] + sign * gr * np.cos(hd) + shift * np.sin(hd)
    y = track.xy[rows, 1, None] - sign * gr * np.sin(hd) + shift * np.cos(hd)
    return np.where(slant[None, :] > h_rel, x, np.nan), np.where(slant[None, :] > h_rel, y, np.nan)


def echo_ratios(
    intensity: np.ndarray,
    mask: np.ndarray,
    views: list[dict[str, Any]],
    *,
    objects_xy: np.ndarray,
    ground_z: np.ndarray,
    reach_m: np.ndarray,
    track: Track,
    sonar_z: np.ndarray,
    slant_range: np.ndarray,
    ring_m: tuple[float, float] = (1.5, 4.0),
    margin_m: float = 1.0,
) -> list[tuple[float | None, int]]:
    """The echo each object gave in one leg: its highlight over the seabed around it.

    Every pixel near the object (slant range ``r``, ping ``p`` on the object's side) is
    put on the ground with the *true* track: ground range ``sqrt(r^2 - (z_sonar(p) -
    z_obj)^2)`` (a flat seabed at the object's height) across the true heading, plus the
    pitch shift of the footprint, and its distance ``d`` to the object's centre taken.

    - The object's pixels are those of ``mask == 1`` (the render's true highlight:
      the object returns at least the mean seabed level of the column, see
      :func:`mlo.sim.render.object_masks`) with ``d <= reach_m + margin_m`` (the
      margin takes layover and the footprint's width). If there are none, every
      pixel where the object returns anything (``mask == 3``, see below) is used.
    - The seabed around it: pixels with ``mask == 0`` (neither any object's
      highlight nor its shadow) and ``reach_m + ring_m[0] <= d <= reach_m + ring_m[1]``
      (a ring 1.5-4 m outside the object's bounding circle by default), beyond the
      first bottom return.

    ``echo_ratio = mean(intensity on the object's pixels) / median(intensity in the ring)``,
    on the recorded counts (speckle, TVG and all).

    Parameters
    ----------
    intensity : ndarray, shape (2, n_pings, n_samples)
        The leg's recorded intensity (sides port, starboard).
    mask : ndarray of int, shape (2, n_pings, n_samples)
        1 highlight, 2 shadow, 3 the object returns but under the seabed level, 0 seabed.
    views : list of dict
        This leg's view of each object (:func:`object_views`).
    objects_xy : ndarray, shape (n_obj, 2)
        Object centres, scene metres.
    ground_z, reach_m : ndarray, shape (n_obj,)
        Seabed height under each object and its bounding radius, metres.
    track : Track
        The leg's true track.
    sonar_z : ndarray, shape (n_pings,)
        True sonar height, scene metres.
    slant_range : ndarray, shape (n_samples,)
        Sample centres, metres.
    ring_m : (float, float)
        Inner and outer distance of the seabed ring beyond the bounding circle, metres.
    margin_m : float
        Distance beyond the bounding circle still counted as the object's, metres.

    Returns
    -------
    list of (float or None, int)
        Per object: ``echo_ratio`` (None when the object is out of the swath, returns
        nothing or has no seabed ring) and the number of highlight pixels.
    """
    n_p = intensity.shape[1]
    ds = float(slant_range[1] - slant_range[0])
    step = np.hypot(*np.diff(track.xy, axis=0).T)
    ping_m = float(np.median(step)) if step.size else 1.0
    out: list[tuple[float | None, int]] = []
    for i, v in enumerate(views):
        if not v["in_swath"]:
            out.append((None, 0))
            continue
        k = 0 if v["side"] == "port" else 1
        outer = float(reach_m[i]) + ring_m[1] + 0.5
        p0 = round(v["ping"])
        rows = np.arange(
            max(p0 - int(np.ceil(outer / ping_m)) - 1, 0),
            min(p0 + int(np.ceil(outer / ping_m)) + 2, n_p),
        )
        s0 = v["slant_range_m"]
        cols = np.nonzero(np.abs(slant_range - s0) <= outer + ds)[0]
        if rows.size == 0 or cols.size == 0:
            out.append((None, 0))
            continue
        px, py = _pixel_ground_xy(
            track, sonar_z, float(ground_z[i]), rows, slant_range[cols], 1.0 if k else -1.0
        )
        d = np.hypot(px - objects_xy[i, 0], py - objects_xy[i, 1])
        sub = mask[k][np.ix_(rows, cols)]
        counts = intensity[k][np.ix_(rows, cols)]
        near = d <= reach_m[i] + margin_m
        own = near & (sub == 1)
        n_hl = int(own.sum())
        if n_hl == 0:
            own = near & (sub == 3)
        ring = (sub == 0) & (d >= reach_m[i] + ring_m[0]) & (d <= reach_m[i] + ring_m[1])
        if not own.any() or not ring.any():
            out.append((None, n_hl))
            continue
        level = float(np.median(counts[ring]))
        ratio = float(counts[own].mean()) / level if level > 0 else None
        out.append((ratio, n_hl))
    return out
