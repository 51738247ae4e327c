"""Scenes: a seabed height and reflectivity field, and the objects lying on it.

The seabed is ``z = h(x, y)`` in the scene frame (x east, y north, z up,
metres), the sum of

- a plane (regional slope),
- sand-ripple fields (analytic, exact at any resolution): wavelength, amplitude,
  crest orientation, asymmetry, crest sinuosity, each inside a soft-edged disc,
- random roughness (a Gaussian random field on a grid, bilinear in between),
- rocky patches: extra, rougher relief inside soft-edged discs,

with a reflectivity field per sediment kind (Lambert coefficient, K-distribution
texture shape ``nu``: the gamma texture multiplies the Rayleigh speckle of
:mod:`mlo.sim.render`, so returns are K-distributed, nearly Rayleigh on mud,
heavy-tailed on rock).

Objects are described by *truth dicts* (the ``objects`` entries of truth.json:
``class``, ``subtype``, ``params``, position) and turned into analytic solids
by :func:`make_solid`; :func:`random_object` draws mines and clutter.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mlo.sim.relief import (
    MAX_IRREGULARITY,
    BoulderField,
    Outcrop,
    add_boulders,
    add_ledges,
    add_mounds,
    gaussian_field,
    region_box,
    region_window,
    sand_wave_relief,
    smooth_disc,
)
from mlo.sim.solids import (
    Box,
    Compound,
    Ellipsoid,
    HorizontalCylinder,
    Material,
    Solid,
    VerticalFrustum,
)

__all__ = [
    "CLUTTER_SUBTYPES",
    "MATERIALS",
    "SEABED_PRESETS",
    "SEDIMENTS",
    "BoulderField",
    "Outcrop",
    "RippleField",
    "Scene",
    "Seabed",
    "SeabedSpec",
    "SedimentPatch",
    "build_seabed",
    "make_solid",
    "random_object",
    "seabed_preset",
    "top_height",
]

#: Sediment kinds: Lambert coefficient (dB), K texture shape nu, extra relief (rms m, corr m).
SEDIMENTS: dict[str, dict[str, float]] = {
    "mud": {"lambert_db": -32.0, "nu": 40.0, "relief_rms_m": 0.0, "relief_corr_m": 1.0},
    "sand": {"lambert_db": -26.0, "nu": 15.0, "relief_rms_m": 0.0, "relief_corr_m": 1.0},
    "gravel": {"lambert_db": -21.0, "nu": 4.0, "relief_rms_m": 0.03, "relief_corr_m": 0.4},
    "rock": {"lambert_db": -17.0, "nu": 1.5, "relief_rms_m": 0.10, "relief_corr_m": 0.5},
}

#: Object surface materials.
MATERIALS: dict[str, Material] = {
    "metal": Material(lambert=0.03, specular=0.6, specular_width_deg=5.0),
    "stone": Material(lambert=0.015, specular=0.03, specular_width_deg=15.0),
    "rubber": Material(lambert=0.006, specular=0.05, specular_width_deg=8.0),
    "wood": Material(lambert=0.006, specular=0.04, specular_width_deg=10.0),
    # glass-fibre reinforced plastic mine cases: a faint echo, near the seabed's own
    "glass_fibre": Material(lambert=0.0008, specular=0.005, specular_width_deg=6.0),
}

#: Clutter subtypes drawn by :func:`random_object`.
CLUTTER_SUBTYPES: tuple[str, ...] = ("rock", "boulder", "box", "tyre", "pipe", "log")

_MINE_CLASSES = ("cylinder", "sphere", "cone")


@dataclass(frozen=True)
class RippleField:
    """A field of sand ripples inside a soft-edged disc.

    Attributes
    ----------
    center_m : (float, float)
        Disc centre (x, y), metres.
    radius_m : float
        Disc radius; the amplitude ramps to zero over ``edge_m`` inside it.
    wavelength_m, amplitude_m : float
        Crest spacing and half the crest-to-trough height.
    crest_bearing_deg : float
        Bearing of the crest lines (degrees clockwise from north).
    asymmetry : float
        Second-harmonic weight (0 = sinusoid; ~0.3 = steep lee faces).
    sinuosity : float
        Rms phase wander of the crests, in wavelengths.
    edge_m : float
    """

    center_m: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 1e9
    wavelength_m: float = 0.8
    amplitude_m: float = 0.05
    crest_bearing_deg: float = 0.0
    asymmetry: float = 0.3
    sinuosity: float = 0.2
    edge_m: float = 5.0


@dataclass(frozen=True)
class SedimentPatch:
    """A soft-edged disc of another sediment kind (see :data:`SEDIMENTS`).

    Attributes
    ----------
    center_m : (float, float)
        Centre (x, y), metres.
    radius_m : float
        Radius, metres; the patch fades out over ``edge_m`` inside it.
    kind : str
    edge_m : float
    irregularity : float
        Relative rms wander of the radius with position (0 = a disc, the default; at
        most 0.45; see :func:`mlo.sim.relief.region_window`).
    """

    center_m: tuple[float, float]
    radius_m: float
    kind: str = "gravel"
    edge_m: float = 3.0
    irregularity: float = 0.0


@dataclass(frozen=True)
class SeabedSpec:
    """Everything that defines a seabed; :func:`build_seabed` draws one.

    Attributes
    ----------
    extent_m : (xmin, xmax, ymin, ymax)
        Area covered by the gridded fields; outside it the edge values repeat.
    grid_m : float
        Spacing of the roughness/reflectivity grids (ripples are analytic).
    base : str
        Sediment kind outside every patch (key of :data:`SEDIMENTS`).
    slope : (float, float)
        dz/dx and dz/dy of the regional plane.
    roughness_rms_m, roughness_corr_m : float
        Rms height and correlation length (Gaussian kernel sigma) of the roughness.
    ripples : tuple of RippleField
        Small ripples, evaluated analytically at every ray (exact at any scale).
    patches : tuple of SedimentPatch
    texture_corr_m : float
        Correlation length of the K-distribution texture.
    reflectivity_variation_db, reflectivity_corr_m : float
        Rms and correlation length of slow reflectivity variation.
    outcrops : tuple of mlo.sim.relief.Outcrop
        Rock outcrops (ledges and mounds in soft-edged regions of rock).
    boulder_fields : tuple of mlo.sim.relief.BoulderField
        Regions strewn with boulders (relief only: not truth objects).
    sand_waves : tuple of RippleField
        Larger bedforms baked into the height grid (wavelength at least 4 ``grid_m``);
        superposed on ``ripples``.
    family : str or None
        Name of the :data:`mlo.sim.families.SEABED_FAMILIES` entry that drew this
        seabed (None: written by hand, e.g. the default survey's).

    The last four fields default to nothing, and a seabed without them is drawn
    exactly as before they existed (same random draws).
    """

    extent_m: tuple[float, float, float, float] = (-20.0, 20.0, -20.0, 20.0)
    grid_m: float = 0.2
    base: str = "sand"
    slope: tuple[float, float] = (0.0, 0.0)
    roughness_rms_m: float = 0.02
    roughness_corr_m: float = 1.0
    ripples: tuple[RippleField, ...] = ()
    patches: tuple[SedimentPatch, ...] = ()
    texture_corr_m: float = 0.12
    reflectivity_variation_db: float = 1.0
    reflectivity_corr_m: float = 6.0
    outcrops: tuple[Outcrop, ...] = ()
    boulder_fields: tuple[BoulderField, ...] = ()
    sand_waves: tuple[RippleField, ...] = ()
    family: str | None = None

    def __post_init__(self) -> None:
        regions = (*self.patches, *self.outcrops, *self.boulder_fields)
        kinds = [self.base, *(p.kind for p in regions)]
        bad = [k for k in kinds if k not in SEDIMENTS]
        if bad:
            msg = f"unknown sediment kind(s) {bad}; valid: {sorted(SEDIMENTS)}"
            raise ValueError(msg)
        bad_irr = [
            p.irregularity for p in self.patches if not 0 <= p.irregularity <= MAX_IRREGULARITY
        ]
        if bad_irr:
            msg = f"patch irregularity {bad_irr} outside [0, {MAX_IRREGULARITY}]"
            raise ValueError(msg)
        short = [w.wavelength_m for w in self.sand_waves if w.wavelength_m < 4 * self.grid_m]
        if short:
            msg = (
                f"sand wave wavelength(s) {short} m under 4 grid cells ({4 * self.grid_m} m); "
                "put them in ripples (analytic) instead"
            )
            raise ValueError(msg)
        xmin, xmax, ymin, ymax = self.extent_m
        if not (xmax > xmin and ymax > ymin and self.grid_m > 0):
            msg = f"extent_m {self.extent_m} must be (xmin < xmax, ymin < ymax), grid_m > 0"
            raise ValueError(msg)


#: Named seabeds for :func:`mlo.sim.simulate_view` (extent is replaced by the caller).
SEABED_PRESETS: dict[str, dict[str, Any]] = {
    "flat": {"roughness_rms_m": 0.0, "reflectivity_variation_db": 0.0},
    "sand": {"roughness_rms_m": 0.02},
    "mud": {"base": "mud", "roughness_rms_m": 0.01},
    "ripples": {
        "roughness_rms_m": 0.015,
        "ripples": (RippleField(wavelength_m=0.9, amplitude_m=0.025, crest_bearing_deg=20.0),),
    },
    "rocky": {
        "base": "gravel",
        "roughness_rms_m": 0.03,
        "patches": (SedimentPatch(center_m=(0.0, 0.0), radius_m=1e9, kind="rock"),),
    },
}


def seabed_preset(name: str, extent_m: tuple[float, float, float, float]) -> SeabedSpec:
    """A :class:`SeabedSpec` from :data:`SEABED_PRESETS` covering ``extent_m``.

    Parameters
    ----------
    name : str
        A key of :data:`SEABED_PRESETS`.
    extent_m : (float, float, float, float)
        Scene extent (x0, x1, y0, y1), metres.

    Returns
    -------
    SeabedSpec

    Raises
    ------
    ValueError
        If ``name`` is not a preset.
    """
    if name not in SEABED_PRESETS:
        msg = f"unknown seabed preset {name!r}; valid: {sorted(SEABED_PRESETS)}"
        raise ValueError(msg)
    return SeabedSpec(extent_m=extent_m, **SEABED_PRESETS[name])


@dataclass
class Seabed:
    """A drawn seabed: call :meth:`sample` for heights, slopes and reflectivity.

    Built by :func:`build_seabed`. ``fine`` (spacing ``spec.grid_m``) holds relief
    height (m) and gamma texture (mean 1); ``coarse`` (spacing ``coarse_m``) holds the
    slowly varying fields: Lambert coefficient (linear), the crest-wander field of the
    ripples (wavelengths per unit sinuosity) and the soft window of each ripple field.
    Both are float32, shape (n_channels, ny, nx).
    """

    spec: SeabedSpec
    fine: np.ndarray
    coarse: np.ndarray
    coarse_m: float = 1.0
    specular: float = 0.02
    specular_width_deg: float = 10.0
    #: Ledges, mounds and boulders drawn (empty when the spec has none).
    relief_counts: dict[str, int] = field(default_factory=dict)

    def _bilinear(
        self, x: np.ndarray, y: np.ndarray, grid: np.ndarray, spacing: float, gradient: bool
    ) -> tuple[list[np.ndarray], np.ndarray | None, np.ndarray | None]:
        """Bilinear values of every channel (flat) and optionally the gradient of channel 0."""
        # hand-written bilinear gather (np.take on each contiguous channel, int32 indices):
        # all channels share one index computation and the relief gradient comes from the
        # same four corners; ~2x faster than scipy.ndimage.map_coordinates per channel
        xmin, _, ymin, _ = self.spec.extent_m
        _, ny, nx = grid.shape
        fx = (x.ravel() - xmin) * (1.0 / spacing)
        np.clip(fx, 0.0, nx - 1, out=fx)
        fy = (y.ravel() - ymin) * (1.0 / spacing)
        np.clip(fy, 0.0, ny - 1, out=fy)
        # The cell's lower corner is at most the last but one node (a point on the
        # grid's far edge is the far corner of the last cell, weight 1); clipping the
        # coordinate just below nx - 1 instead fails in float32, where nx - 1.000001
        # rounds to nx - 1 on grids wider than a few hundred nodes.
        ix = np.minimum(fx.astype(np.int32), np.int32(max(nx - 2, 0)))
        iy = np.minimum(fy.astype(np.int32), np.int32(max(ny - 2, 0)))
        wx = (fx - ix).astype(np.float32)
        wy = (fy - iy).astype(np.float32)
        i00 = iy * np.int32(nx) + ix
        i10 = i00 + np.int32(nx)
        vals = []
        dhx = dhy = None
        for c in range(grid.shape[0]):
            ch = grid[c].ravel()
            g00, g01 = ch.take(i00), ch.take(i00 + 1)
            g10, g11 = ch.take(i10), ch.take(i10 + 1)
            top = g00 + (g01 - g00) * wx
            bottom = g10 + (g11 - g10) * wx
            vals.append(top + (bottom - top) * wy)
            if gradient and c == 0:
                dhx = ((g01 - g00) * (1 - wy) + (g11 - g10) * wy) / np.float32(spacing)
                dhy = (bottom - top) / np.float32(spacing)
        return vals, dhx, dhy

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Seabed height (m) at scene points, any shape."""
        return self.sample(x, y)[0]

    def sample(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, ...]:
        """Height, gradient, Lambert coefficient and texture at scene points.

        Parameters
        ----------
        x, y : ndarray, same shape
            Scene coordinates, metres.

        Returns
        -------
        h, hx, hy, lambert, texture : ndarray, same shape as ``x``
            Height (m), dh/dx, dh/dy, Lambert coefficient (linear), K texture (mean 1).
        """
        shape = np.shape(x)
        # float32 coordinates stay float32 (the renderer's rays); anything else is float64
        dtype = np.float32 if np.asarray(x).dtype == np.float32 else np.float64
        x = np.atleast_1d(np.asarray(x, dtype=dtype)).ravel()
        y = np.atleast_1d(np.asarray(y, dtype=dtype)).ravel()
        fine, dhx, dhy = self._bilinear(x, y, self.fine, self.spec.grid_m, True)
        coarse, _, _ = self._bilinear(x, y, self.coarse, self.coarse_m, False)
        sx, sy = dtype(self.spec.slope[0]), dtype(self.spec.slope[1])
        h = (fine[0] + (sx * x + sy * y)).astype(dtype)
        hx = (dhx + sx).astype(dtype)
        hy = (dhy + sy).astype(dtype)
        for i, rf in enumerate(self.spec.ripples):
            # evaluated only where the field's window is non-zero
            where = np.nonzero(coarse[2 + i] > 0)[0]
            if where.size == 0:
                continue
            amp = dtype(rf.amplitude_m) * coarse[2 + i][where]
            bearing = np.deg2rad(rf.crest_bearing_deg + 90.0)
            kx = dtype(2 * np.pi / rf.wavelength_m * np.sin(bearing))
            ky = dtype(2 * np.pi / rf.wavelength_m * np.cos(bearing))
            wander = dtype(2 * np.pi * rf.sinuosity) * coarse[1][where]
            phase = kx * x[where] + ky * y[where] + wander
            sin_p, cos_p = np.sin(phase), np.cos(phase)
            # sin 2p = 2 sin p cos p, cos 2p = 1 - 2 sin^2 p: two transcendentals, not four
            h[where] += amp * (sin_p + rf.asymmetry * sin_p * cos_p)
            slope = amp * (cos_p + rf.asymmetry * (1.0 - 2.0 * sin_p * sin_p))
            hx[where] += slope * kx
            hy[where] += slope * ky
        out = (h, hx, hy, coarse[0], fine[1])
        return tuple(v.reshape(shape) for v in out)


def build_seabed(spec: SeabedSpec, rng: np.random.Generator) -> Seabed:
    """Draw the random fields of a seabed.

    Parameters
    ----------
    spec : SeabedSpec
    rng : numpy.random.Generator

    Returns
    -------
    Seabed
    """
    xmin, xmax, ymin, ymax = spec.extent_m
    g = spec.grid_m
    nx = int(np.ceil((xmax - xmin) / g)) + 2
    ny = int(np.ceil((ymax - ymin) / g)) + 2
    xs = xmin + g * np.arange(nx)
    ys = ymin + g * np.arange(ny)
    xx, yy = np.meshgrid(xs, ys)
    relief = spec.roughness_rms_m * gaussian_field(rng, (ny, nx), spec.roughness_corr_m / g)
    lambert_db = np.full((ny, nx), SEDIMENTS[spec.base]["lambert_db"])
    nu = np.full((ny, nx), SEDIMENTS[spec.base]["nu"])
    base_relief = SEDIMENTS[spec.base]
    if base_relief["relief_rms_m"] > 0:
        relief += base_relief["relief_rms_m"] * gaussian_field(
            rng, (ny, nx), base_relief["relief_corr_m"] / g
        )
    for patch in spec.patches:
        w = region_window(patch, xx, yy, rng, g)
        sed = SEDIMENTS[patch.kind]
        lambert_db = lambert_db * (1 - w) + sed["lambert_db"] * w
        nu = nu * (1 - w) + sed["nu"] * w
        if sed["relief_rms_m"] > 0:
            relief += (
                w * sed["relief_rms_m"] * gaussian_field(rng, (ny, nx), sed["relief_corr_m"] / g)
            )
    counts = _add_regions(spec, xs, ys, relief, lambert_db, nu, rng)
    if spec.sand_waves:
        relief += sand_wave_relief(spec.sand_waves, xx, yy, rng, g)
    if spec.reflectivity_variation_db > 0:
        lambert_db = lambert_db + spec.reflectivity_variation_db * gaussian_field(
            rng, (ny, nx), spec.reflectivity_corr_m / g
        )
    # gamma texture with shape nu and mean 1 from a correlated Gaussian field by the
    # Wilson-Hilferty transform (the exact quantile transform, gammaincinv, is ~50x
    # slower on a survey-sized grid and differs little for nu >= 1), so the product
    # with Rayleigh speckle is K-distributed
    gauss = gaussian_field(rng, (ny, nx), spec.texture_corr_m / g)
    texture = np.clip(1.0 - 1.0 / (9.0 * nu) + gauss / (3.0 * np.sqrt(nu)), 0.0, None) ** 3
    fine = np.stack([relief, texture]).astype(np.float32)
    # slowly varying fields on a coarse grid (small enough to stay in cache)
    coarse_m = 1.0
    step = max(round(coarse_m / g), 1)
    cx, cy = xx[::step, ::step], yy[::step, ::step]
    wander = gaussian_field(rng, cx.shape, 4.0 / (g * step))
    windows = [smooth_disc(cx, cy, rf.center_m, rf.radius_m, rf.edge_m) for rf in spec.ripples]
    lambert = 10.0 ** (lambert_db[::step, ::step] / 10.0)
    coarse = np.stack([lambert, wander, *windows]).astype(np.float32)
    return Seabed(spec=spec, fine=fine, coarse=coarse, coarse_m=g * step, relief_counts=counts)


def _add_regions(
    spec: SeabedSpec,
    xs: np.ndarray,
    ys: np.ndarray,
    relief: np.ndarray,
    lambert_db: np.ndarray,
    nu: np.ndarray,
    rng: np.random.Generator,
) -> dict[str, int]:
    """Blend each outcrop's and boulder field's sediment and add its relief (arrays in place).

    Returns the number of ledges, mounds and boulders added (keys ``"ledges"``,
    ``"mounds"``, ``"boulders"``; empty without regions).
    """
    g = spec.grid_m
    counts: dict[str, int] = {}
    for region in (*spec.outcrops, *spec.boulder_fields):
        rows, cols, sx, sy = region_box(region, xs, ys)
        w = region_window(region, sx, sy, rng, g)
        sed = SEDIMENTS[region.kind]
        lambert_db[rows, cols] = lambert_db[rows, cols] * (1 - w) + sed["lambert_db"] * w
        nu[rows, cols] = nu[rows, cols] * (1 - w) + sed["nu"] * w
        local = relief[rows, cols]  # a view: the kernels below add into relief
        if sed["relief_rms_m"] > 0 and w.size:
            local += (
                w * sed["relief_rms_m"] * gaussian_field(rng, w.shape, sed["relief_corr_m"] / g)
            )
        if isinstance(region, Outcrop):
            add_ledges(local, w, sx, sy, region, rng, g)
            counts["ledges"] = counts.get("ledges", 0) + (region.n_ledges if w.size else 0)
            counts["mounds"] = counts.get("mounds", 0) + add_mounds(local, w, sx, sy, region, rng)
        else:
            n = add_boulders(local, w, sx, sy, region, rng)
            counts["boulders"] = counts.get("boulders", 0) + n
    return counts


# ----------------------------------------------------------------------------- objects


def _ellipsoid_top(e: Ellipsoid) -> float:
    """Highest z of a rotated ellipsoid."""
    return float(e.center[2] + np.sqrt(np.sum((e._rot[2] * e._scale) ** 2)))


def make_solid(obj: Mapping[str, Any], seabed: Seabed | None = None) -> Solid:
    """The analytic solid of a truth-dict object, placed on the seabed.

    Parameters
    ----------
    obj : mapping
        ``{"class": ..., "subtype": ..., "x": east m, "y": north m, "params": {...}}``
        (``x``/``y`` default 0). ``params`` as in truth.json; rocks and boulders
        also carry ``parts`` (rows of dx, dy, dz, a, b, c, bearing, tilt) and every
        object a ``material`` (key of :data:`MATERIALS`). ``orientation_deg`` is
        the bearing of the object's long axis in the scene frame. A cone given only
        ``radius_m`` gets the paper's top radius 0.5 r and height 0.8 r.
    seabed : Seabed, optional
        The object rests on ``seabed.height`` at its centre (0 when None).

    Returns
    -------
    Solid

    Raises
    ------
    ValueError
        If the class, subtype or material is unknown.
    """
    cls = obj["class"]
    subtype = obj.get("subtype", "mine")
    p = obj["params"]
    x0 = float(obj.get("x", 0.0))
    y0 = float(obj.get("y", 0.0))
    z0 = 0.0 if seabed is None else float(seabed.height(np.array(x0), np.array(y0)))
    mat_name = p.get("material", "metal")
    if mat_name not in MATERIALS:
        msg = f"unknown material {mat_name!r}; valid: {sorted(MATERIALS)}"
        raise ValueError(msg)
    mat = MATERIALS[mat_name]
    burial = float(p.get("burial_m", 0.0))
    if cls == "sphere":
        r = float(p["radius_m"])
        c = np.array([x0, y0, z0 + r - burial])
        return Ellipsoid(center=c, bound_radius=r, material=mat, semi_axes=(r, r, r))
    if cls == "cylinder" or subtype in ("pipe", "log"):
        r = float(p["radius_m"])
        length = float(p["length_m"])
        c = np.array([x0, y0, z0 + r - burial])
        return HorizontalCylinder(
            center=c,
            bound_radius=float(np.hypot(r, length / 2)),
            material=mat,
            radius=r,
            length=length,
            bearing_deg=float(p["orientation_deg"]),
        )
    if cls == "cone" or subtype == "tyre":
        r0 = float(p["radius_m"])
        # a cone without its other dimensions has the paper's: top 0.5 r, height 0.8 r
        h = float(p.get("height_m", 0.8 * r0)) if cls == "cone" else float(p["height_m"])
        r1 = float(p.get("top_radius_m", 0.5 * r0 if cls == "cone" else r0))
        base = np.array([x0, y0, z0 - burial])
        return VerticalFrustum(
            center=base + np.array([0.0, 0.0, h / 2]),
            bound_radius=float(np.hypot(max(r0, r1), h / 2)),
            material=mat,
            base=base,
            base_radius=r0,
            top_radius=r1,
            height=h,
            inner_radius=float(p.get("inner_radius_m", 0.0)),
        )
    if subtype == "box":
        size = (float(p["length_m"]), float(p["width_m"]), float(p["height_m"]))
        c = np.array([x0, y0, z0 + size[2] / 2 - burial])
        return Box(
            center=c,
            bound_radius=float(np.linalg.norm(size) / 2),
            material=mat,
            size=size,
            bearing_deg=float(p["orientation_deg"]),
        )
    if subtype in ("rock", "boulder"):
        parts = []
        for dx, dy, dz, a, b, cc, bearing, tilt in p["parts"]:
            parts.append(
                Ellipsoid(
                    center=np.array([x0 + dx, y0 + dy, z0 + dz]),
                    bound_radius=max(a, b, cc),
                    material=mat,
                    semi_axes=(a, b, cc),
                    bearing_deg=bearing,
                    tilt_deg=tilt,
                )
            )
        reach = max(np.hypot(q.center[0] - x0, q.center[1] - y0) + q.bound_radius for q in parts)
        return Compound(
            center=np.array([x0, y0, z0]),
            bound_radius=float(reach),
            material=mat,
            parts=tuple(parts),
        )
    msg = (
        f"cannot build object of class {cls!r} subtype {subtype!r}; valid: classes "
        f"{list(_MINE_CLASSES)} or class 'clutter' with subtype in {list(CLUTTER_SUBTYPES)}"
    )
    raise ValueError(msg)


def top_height(solid: Solid, ground_z: float = 0.0) -> float:
    """Height (m) of the solid's highest point above ``ground_z``.

    Parameters
    ----------
    solid : Solid
    ground_z : float
        Seabed height, metres. Default 0.

    Returns
    -------
    float

    Raises
    ------
    TypeError
        If ``solid`` is of no known solid type.
    """
    if isinstance(solid, Ellipsoid):
        return _ellipsoid_top(solid) - ground_z
    if isinstance(solid, HorizontalCylinder):
        return float(solid.center[2] + solid.radius) - ground_z
    if isinstance(solid, VerticalFrustum):
        return float(solid.base[2] + solid.height) - ground_z
    if isinstance(solid, Box):
        return float(solid.center[2] + solid.size[2] / 2) - ground_z
    if isinstance(solid, Compound):
        return max(top_height(q, ground_z) for q in solid.parts)
    msg = f"unknown solid type {type(solid).__name__}"
    raise TypeError(msg)


def _rock_parts(rng: np.random.Generator, size_m: float) -> list[list[float]]:
    """An irregular rock: a union of 2-5 rotated, partly buried ellipsoids."""
    n = int(rng.integers(2, 6))
    parts = []
    for i in range(n):
        a = size_m * rng.uniform(0.25, 0.5)
        b = a * rng.uniform(0.5, 1.0)
        c = a * rng.uniform(0.35, 0.8)
        spread = 0.0 if i == 0 else size_m * 0.3
        dx, dy = rng.uniform(-spread, spread, 2)
        dz = c * rng.uniform(0.0, 0.6)  # centre height: partly buried
        parts.append(
            [
                float(dx),
                float(dy),
                float(dz),
                float(a),
                float(b),
                float(c),
                float(rng.uniform(0, 180)),
                float(rng.uniform(-20, 20)),
            ]
        )
    return parts


def random_object(cls: str, subtype: str, rng: np.random.Generator) -> dict[str, Any]:
    """Draw one object's class, subtype and parameters (position left to the caller).

    Parameters
    ----------
    cls : {"cylinder", "sphere", "cone", "clutter"}
    subtype : str
        ``"mine"`` for the three mine classes, else one of :data:`CLUTTER_SUBTYPES`.
    rng : numpy.random.Generator

    Returns
    -------
    dict
        ``{"class", "subtype", "params"}``.

    Raises
    ------
    ValueError
        If the class or subtype is unknown, or a mine class is given another subtype.
    """
    u = rng.uniform
    if cls in _MINE_CLASSES and subtype != "mine":
        msg = f"class {cls!r} takes subtype 'mine', got {subtype!r}"
        raise ValueError(msg)
    if cls == "cylinder":
        r = u(0.25, 0.5)
        params = {
            "radius_m": r,
            "length_m": u(1.2, 3.0),
            "orientation_deg": u(0, 180),
            "burial_m": r * u(0.0, 0.4),
        }
    elif cls == "sphere":
        r = u(0.3, 0.7)
        params = {"radius_m": r, "burial_m": r * u(0.0, 0.4)}
    elif cls == "cone":
        r = u(0.4, 0.9)
        params = {
            "radius_m": r,
            "top_radius_m": r * u(0.2, 0.8),
            "height_m": r * u(0.5, 1.2),
            "burial_m": 0.0,
        }
    elif cls == "clutter":
        if subtype in ("rock", "boulder"):
            size = u(0.4, 1.8) if subtype == "rock" else u(2.5, 4.5)
            params = {"size_m": size, "parts": _rock_parts(rng, size), "material": "stone"}
        elif subtype == "box":
            params = {
                "length_m": u(0.8, 2.2),
                "width_m": u(0.5, 1.2),
                "height_m": u(0.3, 0.9),
                "orientation_deg": u(0, 180),
                "burial_m": 0.0,
            }
        elif subtype == "tyre":
            r = u(0.3, 0.6)
            params = {
                "radius_m": r,
                "top_radius_m": r,
                "inner_radius_m": r * u(0.5, 0.65),
                "height_m": u(0.15, 0.35),
                "burial_m": 0.0,
                "material": "rubber",
            }
        elif subtype in ("pipe", "log"):
            r = u(0.12, 0.35)
            params = {
                "radius_m": r,
                "length_m": u(3.5, 9.0),
                "orientation_deg": u(0, 180),
                "burial_m": r * u(0.0, 0.5),
                "material": "metal" if subtype == "pipe" else "wood",
            }
        else:
            msg = f"unknown clutter subtype {subtype!r}; valid: {list(CLUTTER_SUBTYPES)}"
            raise ValueError(msg)
    else:
        msg = f"unknown class {cls!r}; valid: {[*_MINE_CLASSES, 'clutter']}"
        raise ValueError(msg)
    params = {k: (float(v) if isinstance(v, float | np.floating) else v) for k, v in params.items()}
    return {"class": cls, "subtype": subtype, "params": params}


@dataclass
class Scene:
    """A seabed and the objects on it.

    Attributes
    ----------
    seabed : Seabed
    objects : list of dict
        Truth dicts (``class``, ``subtype``, ``x``, ``y``, ``params``, ``id``).
    solids : list of Solid
        ``make_solid`` of each object, in the same order.
    """

    seabed: Seabed
    objects: list[dict[str, Any]] = field(default_factory=list)
    solids: list[Solid] = field(default_factory=list)

    @classmethod
    def from_objects(cls, seabed: Seabed, objects: Sequence[Mapping[str, Any]]) -> Scene:
        """Place every object on the seabed."""
        objs = [dict(o) for o in objects]
        return cls(seabed=seabed, objects=objs, solids=[make_solid(o, seabed) for o in objs])
