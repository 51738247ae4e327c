"""One object, one view: a ground-range snippet through the full image-formation model.

:func:`simulate_view` is what detection and classification tests and
benchmarks use as ground truth: it puts one object on a patch of seabed, flies
a straight track past it, renders the pings with :func:`mlo.sim.render.render_pings`
(sub-beams, speckle, rough seabed, object undersides, imperfect TVG, noise),
converts slant range to ground range on a flat-seabed assumption (as a
processing chain would), and returns the snippet in the frame of
:mod:`mlo.contact` with the true shadow and highlight masks taken from the
renderer's own occlusion and object returns (not from the classifier's model).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import numpy as np

from mlo.contact import ContactGeometry, orientation_to_bearing
from mlo.provenance import provenance_record
from mlo.sim.render import SonarSpec, mean_seabed_level, object_masks, render_pings, tvg_amplitude
from mlo.sim.scene import (
    SEABED_PRESETS,
    Scene,
    SeabedSpec,
    build_seabed,
    make_solid,
    seabed_preset,
    top_height,
)

__all__ = ["SimView", "simulate_view", "slant_to_ground"]

_SIDES = ("port", "starboard")


@dataclass
class SimView:
    """A simulated single view of one object (snippet frame of :mod:`mlo.contact`).

    Attributes
    ----------
    snippet : ndarray, shape (n_rows, n_cols), float32
        Ground-range intensity (envelope), background mean ~1.
    geometry : ContactGeometry
    true_shadow_mask : ndarray of bool, shape (n_rows, n_cols)
        Pixels where the object blocks at least half the seabed return.
    true_highlight_mask : ndarray of bool, shape (n_rows, n_cols)
        Pixels where the object's return is at least the mean seabed return.
    object : dict
        Truth dict of the object (class, subtype, params with the scene-frame
        ``orientation_deg``, ``aspect_deg``, ``top_height_m``, ``ground_range_m``,
        ``center_rc`` = (row, col) of the object's centre in the snippet).
    ground_range : ndarray, shape (n_cols,)
        Ground range of each column, metres.
    info : dict
        Altitude, thin-beam geometric shadow length, seabed and sonar used.
    """

    snippet: np.ndarray
    geometry: ContactGeometry
    true_shadow_mask: np.ndarray
    true_highlight_mask: np.ndarray
    object: dict[str, Any]
    ground_range: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)


def slant_to_ground(
    values: np.ndarray, slant_range: np.ndarray, ground_range: np.ndarray, altitude_m: np.ndarray
) -> np.ndarray:
    """Resample slant-range rows to ground range on a flat seabed (linear interpolation).

    Parameters
    ----------
    values : ndarray, shape (n_rows, n_samples)
    slant_range : ndarray, shape (n_samples,)
        Regularly spaced sample centres, metres.
    ground_range : ndarray, shape (n_cols,)
    altitude_m : ndarray, shape (n_rows,)

    Returns
    -------
    ndarray, shape (n_rows, n_cols)
        NaN where the slant range falls outside the samples.
    """
    d = slant_range[1] - slant_range[0]
    r = np.sqrt(ground_range[None, :] ** 2 + np.asarray(altitude_m)[:, None] ** 2)
    f = (r - slant_range[0]) / d
    i0 = np.floor(f).astype(np.intp)
    w = f - i0
    n = slant_range.size
    ok = (i0 >= 0) & (i0 < n - 1)
    i0c = np.clip(i0, 0, n - 2)
    v0 = np.take_along_axis(values, i0c, axis=1)
    v1 = np.take_along_axis(values, i0c + 1, axis=1)
    out = v0 * (1 - w) + v1 * w
    return np.where(ok, out, np.nan)


def _place(obj: Mapping[str, Any], bearing_deg: float, x: float, y: float) -> dict[str, Any]:
    """Copy of the truth dict at (x, y) with its axis (or its rock parts) along ``bearing_deg``."""
    out = copy.deepcopy(dict(obj))
    out["x"], out["y"] = float(x), float(y)
    params = out["params"]
    if "parts" in params:
        # rotate the whole rock about its centre by the bearing
        b = np.deg2rad(bearing_deg)
        cb, sb = np.cos(b), np.sin(b)
        parts = []
        for dx, dy, dz, a, bb, c, pb, tilt in params["parts"]:
            parts.append(
                [
                    dx * cb + dy * sb,
                    -dx * sb + dy * cb,
                    dz,
                    a,
                    bb,
                    c,
                    (pb + bearing_deg) % 180,
                    tilt,
                ]
            )
        params["parts"] = parts
    else:
        params["orientation_deg"] = float(bearing_deg % 180.0)
    return out


def simulate_view(
    obj: Mapping[str, Any],
    *,
    altitude_m: float,
    ground_range_m: float,
    aspect_deg: float,
    seabed: str | SeabedSpec = "sand",
    pixel_m: float = 0.1,
    rng: np.random.Generator,
    side: str = "starboard",
    heading_deg: float = 0.0,
    extent_m: tuple[float, float] | None = None,
    sonar: SonarSpec | None = None,
) -> SimView:
    """Image one object on a patch of seabed through the full rendering model.

    Parameters
    ----------
    obj : mapping
        Truth dict: ``{"class": "cylinder"|"sphere"|"cone"|"clutter", "subtype": ...,
        "params": {...}}`` as in truth.json (see :func:`mlo.sim.scene.make_solid`;
        :func:`mlo.sim.scene.random_object` draws one). Position is ignored.
    altitude_m : float
        Sonar height above the seabed, metres.
    ground_range_m : float
        Ground range of the object's centre, metres.
    aspect_deg : float
        Orientation of the object's long axis in the snippet frame: degrees from
        along-track towards away-from-sonar (as ``ClassFit.params["orientation_deg"]``).
        Rocks are rotated by it as a whole.
    seabed : str or SeabedSpec
        A preset name (one of :data:`mlo.sim.scene.SEABED_PRESETS`) or a spec whose
        extent covers the patch (the sonar track is the line x = 0 through the origin
        for heading 0).
    pixel_m : float
        Pixel size of the snippet in both axes (ping spacing and ground-range step).
    rng : numpy.random.Generator
    side : {"port", "starboard"}
    heading_deg : float
        Vehicle heading (scene grid bearing).
    extent_m : (float, float), optional
        Snippet size (along track, across track) in metres; default fits the object,
        its thin-beam shadow and a margin of seabed.
    sonar : SonarSpec, optional
        Default ``SonarSpec()``; its slant range is extended to cover the snippet.

    Returns
    -------
    SimView

    Raises
    ------
    ValueError
        If ``side`` or the seabed preset is unknown, ``altitude_m``, ``ground_range_m``
        or ``pixel_m`` is not positive, or the object's top is not below the sonar.

    Examples
    --------
    >>> import numpy as np
    >>> from mlo.sim import simulate_view
    >>> obj = {"class": "cylinder", "subtype": "mine",
    ...        "params": {"radius_m": 0.3, "length_m": 2.0, "burial_m": 0.0}}
    >>> view = simulate_view(obj, altitude_m=8.0, ground_range_m=25.0, aspect_deg=0.0,
    ...                      seabed="sand", pixel_m=0.1, rng=np.random.default_rng(0))
    >>> view.snippet.shape == view.true_shadow_mask.shape
    True
    >>> bool(view.true_shadow_mask.any() and view.true_highlight_mask.any())
    True
    """
    if side not in _SIDES:
        msg = f"side must be one of {list(_SIDES)}, got {side!r}"
        raise ValueError(msg)
    if isinstance(seabed, str) and seabed not in SEABED_PRESETS:
        msg = f"unknown seabed preset {seabed!r}; valid: {sorted(SEABED_PRESETS)}"
        raise ValueError(msg)
    if not (altitude_m > 0 and ground_range_m > 0 and pixel_m > 0):
        msg = (
            f"altitude_m, ground_range_m and pixel_m must be positive, got {altitude_m}, "
            f"{ground_range_m}, {pixel_m}"
        )
        raise ValueError(msg)
    sonar = SonarSpec() if sonar is None else sonar
    fr = _view_frame(
        obj,
        altitude_m=altitude_m,
        ground_range_m=ground_range_m,
        aspect_deg=aspect_deg,
        pixel_m=pixel_m,
        side=side,
        heading_deg=heading_deg,
        extent_m=extent_m,
    )
    if isinstance(seabed, str):
        spec = seabed_preset(seabed, _preset_extent(fr))
        seabed_name = seabed
    else:
        spec = seabed
        seabed_name = "custom"
    res, view_sonar = _render_view(
        fr, spec, altitude_m=altitude_m, heading_deg=heading_deg, side=side, sonar=sonar, rng=rng
    )
    snippet, highlight, shadow = _ground_snippet(
        res, fr, altitude_m=altitude_m, pixel_m=pixel_m, side=side, sonar=view_sonar
    )
    geometry = ContactGeometry(
        altitude_m=float(altitude_m),
        range0_m=float(fr.ground_range[0]),
        pixel_along_m=float(pixel_m),
        pixel_across_m=float(pixel_m),
        heading_deg=float(heading_deg % 360.0),
        side=side,
    )
    truth = dict(fr.placed)
    truth.update(
        {
            "aspect_deg": float(aspect_deg),
            "top_height_m": float(fr.h_top),
            "ground_range_m": float(ground_range_m),
            "center_rc": [float((fr.n_rows - 1) / 2), float((ground_range_m - fr.g0) / pixel_m)],
        }
    )
    h_top = fr.h_top
    info = {
        "altitude_m": float(altitude_m),
        "thin_beam_shadow_length_m": float(h_top * ground_range_m / (altitude_m - h_top)),
        "seabed": seabed_name,
        "sonar": dataclasses.asdict(view_sonar),
    }
    info["provenance"] = provenance_record(
        "mlo.sim.simulate_view",
        {
            "object": dict(obj),
            "altitude_m": altitude_m,
            "ground_range_m": ground_range_m,
            "aspect_deg": aspect_deg,
            "pixel_m": pixel_m,
            "side": side,
            "heading_deg": heading_deg,
            "seabed": seabed_name if isinstance(seabed, str) else dataclasses.asdict(seabed),
            "sonar": info["sonar"],
        },
    )
    return SimView(
        snippet=snippet.astype(np.float32),
        geometry=geometry,
        true_shadow_mask=shadow,
        true_highlight_mask=highlight,
        object=truth,
        ground_range=fr.ground_range,
        info=info,
    )


class _ViewFrame(NamedTuple):
    """The placed object and the snippet's grid of :func:`simulate_view`."""

    #: Scene-frame unit vectors along track and across track (towards the side imaged).
    along: np.ndarray
    across: np.ndarray
    #: Truth dict of the object at its scene position and bearing.
    placed: dict[str, Any]
    #: Height of the object's top above the seabed and its bounding radius, metres.
    h_top: float
    reach: float
    #: Snippet rows (pings), along-track position of each (metres) and the along-track
    #: extent (metres).
    n_rows: int
    s: np.ndarray
    along_m: float
    #: Ground range of the first column and of every column, metres.
    g0: float
    ground_range: np.ndarray


def _view_frame(
    obj: Mapping[str, Any],
    *,
    altitude_m: float,
    ground_range_m: float,
    aspect_deg: float,
    pixel_m: float,
    side: str,
    heading_deg: float,
    extent_m: tuple[float, float] | None,
) -> _ViewFrame:
    """Place the object and size the snippet around it and its thin-beam shadow.

    Raises
    ------
    ValueError
        If the object's top is not below the sonar.
    """
    sgn = 1.0 if side == "starboard" else -1.0
    hd = np.deg2rad(heading_deg)
    along = np.array([np.sin(hd), np.cos(hd)])
    across = sgn * np.array([np.cos(hd), -np.sin(hd)])
    bearing = orientation_to_bearing(aspect_deg, heading_deg, side)
    cx, cy = ground_range_m * across
    placed = _place(obj, bearing, cx, cy)
    probe = make_solid(placed, None)
    h_top = top_height(probe, 0.0)
    if h_top >= altitude_m:
        msg = f"object top {h_top:.2f} m is not below the sonar altitude {altitude_m} m"
        raise ValueError(msg)
    reach = probe.bound_radius
    shadow_len = h_top * (ground_range_m + reach) / (altitude_m - h_top)
    if extent_m is None:
        along_m = max(6.0, 2 * reach + 4.0)
        near_m = reach + 2.0
        far_m = reach + shadow_len + 3.0
    else:
        along_m = extent_m[0]
        near_m = min(reach + 1.0, extent_m[1] / 3)
        far_m = extent_m[1] - near_m
    g0 = max(ground_range_m - near_m, pixel_m)
    n_cols = int(np.ceil((ground_range_m + far_m - g0) / pixel_m))
    ground_range = g0 + pixel_m * np.arange(n_cols)
    n_rows = int(np.ceil(along_m / pixel_m))
    s = (np.arange(n_rows) - (n_rows - 1) / 2) * pixel_m
    return _ViewFrame(along, across, placed, h_top, reach, n_rows, s, along_m, g0, ground_range)


def _preset_extent(fr: _ViewFrame) -> tuple[float, float, float, float]:
    """Scene extent (x0, x1, y0, y1) of a seabed preset that covers the view's patch."""
    along, across, ground_range, g0 = fr.along, fr.across, fr.ground_range, fr.g0
    half = max(fr.along_m, 2.0) / 2 + fr.reach + 2.0
    pts = np.array(
        [
            -half * along + 0.0 * across,
            half * along,
            -half * along + (ground_range[-1] + 2) * across,
            half * along + (ground_range[-1] + 2) * across,
            (g0 - 4) * across - half * along,
            (g0 - 4) * across + half * along,
        ]
    )
    extent = (pts[:, 0].min(), pts[:, 0].max(), pts[:, 1].min(), pts[:, 1].max())
    return tuple(float(v) for v in extent)


def _render_view(
    fr: _ViewFrame,
    spec: SeabedSpec,
    *,
    altitude_m: float,
    heading_deg: float,
    side: str,
    sonar: SonarSpec,
    rng: np.random.Generator,
) -> tuple[Any, SonarSpec]:
    """Build the seabed and render the pings of the straight track past the object.

    Returns the renderer's result (with components) and the sonar whose slant range
    was extended to cover the snippet.
    """
    bed = build_seabed(spec, rng)
    scene = Scene.from_objects(bed, [fr.placed])
    track = fr.s[:, None] * fr.along[None, :]
    z_bed = bed.height(track[:, 0], track[:, 1])
    position = np.column_stack([track, z_bed + altitude_m])
    d_r = sonar.slant_range_max_m / sonar.n_samples
    r_need = float(np.hypot(fr.ground_range[-1] + 1.0, altitude_m + 1.0))
    n_s = int(np.ceil(r_need / d_r))
    view_sonar = replace(sonar, slant_range_max_m=n_s * d_r, n_samples=n_s)
    res = render_pings(
        scene,
        position,
        np.full(fr.n_rows, float(heading_deg)),
        altitude_m=np.full(fr.n_rows, float(altitude_m)),
        spec=view_sonar,
        rng=rng,
        ground_window_m=(max(fr.g0 - 3.0, 0.0), fr.ground_range[-1] + 1.0),
        sides=(side,),
        components=True,
    )
    return res, view_sonar


def _ground_snippet(
    res: Any, fr: _ViewFrame, *, altitude_m: float, pixel_m: float, side: str, sonar: SonarSpec
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground-range snippet of background mean 1 and the true highlight and shadow masks."""
    ground_range = fr.ground_range
    k = _SIDES.index(side)
    alt = np.full(fr.n_rows, float(altitude_m))
    amp = slant_to_ground(res.amplitude[k], res.slant_range, ground_range, alt)
    comp = {
        name: slant_to_ground(v[k], res.slant_range, ground_range, alt)
        for name, v in res.components.items()
    }
    # mean seabed level per column, smoothed over ~1 m of range
    e_mean = mean_seabed_level(comp["seabed_unoccluded"], smooth_px=1.0 / pixel_m)
    highlight, shadow = object_masks(comp, seabed_mean=e_mean)
    # background mean 1: divide by the mean seabed level of each column (the range
    # trend of beam pattern and TVG), scaled on pixels that neither mask touches
    r_col = np.sqrt(ground_range**2 + altitude_m**2)
    trend = np.sqrt(e_mean) * tvg_amplitude(sonar, r_col)[None, :]
    ratio = amp / np.where(trend > 0, trend, np.nan)
    background = ~(highlight | shadow) & np.isfinite(ratio)
    snippet = ratio / np.nanmean(ratio[background])
    return snippet, highlight, shadow
