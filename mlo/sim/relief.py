"""Seabed relief kernels: random fields, soft regions, rock outcrops, boulders, sand waves.

Everything here writes heights (metres) onto the regular grid of
:func:`mlo.sim.scene.build_seabed` (nodes ``xs`` east by ``ys`` north, spacing
``grid_m``); the renderer samples that grid bilinearly, so relief baked here costs
nothing per ray. Regions are soft-edged discs whose radius can wander with
bearing (``irregularity``), so patch and outcrop outlines are not circles.

- :class:`Outcrop`: rock ledges (sharp steps along meandering lines, so they cast
  shadows) and mounds (rounded bumps) inside a region of rock;
- :class:`BoulderField`: many partly buried ellipsoidal boulders (seabed relief,
  not truth objects) inside a region of gravel;
- :func:`sand_wave_relief`: gridded sand waves (the ripples of
  :class:`mlo.sim.scene.RippleField` at wavelengths the grid resolves).

Cost: each region works on the sub-grid that bounds it; mounds and boulders add
one small window each (O(n_bumps * size^2 / grid_m^2)).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy import fft as sfft

__all__ = [
    "BoulderField",
    "Outcrop",
    "add_boulders",
    "add_ledges",
    "add_mounds",
    "gaussian_field",
    "region_box",
    "region_window",
    "sand_wave_relief",
    "smooth_disc",
]

#: Largest ``irregularity`` of a region (the radius stays positive: it varies by at most 2x this).
MAX_IRREGULARITY = 0.45


def smooth_disc(x: np.ndarray, y: np.ndarray, center, radius: float, edge: float) -> np.ndarray:
    """Soft disc: 1 inside ``radius - edge``, 0 outside ``radius``, smoothstep between.

    Parameters
    ----------
    x, y : ndarray
        Points, metres.
    center : (float, float)
        Disc centre, metres.
    radius, edge : float
        Disc radius and width of its soft edge, metres.

    Returns
    -------
    ndarray
        Weights in [0, 1], shape of ``x``.
    """
    dist = np.hypot(x - center[0], y - center[1])
    s = np.clip((radius - dist) / max(edge, 1e-6), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def gaussian_field(rng: np.random.Generator, shape, sigma_cells: float) -> np.ndarray:
    """Zero-mean, unit-variance Gaussian random field with a Gaussian correlation.

    White noise low-passed in the Fourier domain (periodic, like a wrapped Gaussian
    filter, but its cost does not grow with the correlation length).

    Parameters
    ----------
    rng : numpy.random.Generator
    shape : (int, int)
        Grid shape (ny, nx).
    sigma_cells : float
        Correlation length (Gaussian kernel sigma), grid cells; at most 0.3 gives white noise.

    Returns
    -------
    ndarray of float64, shape ``shape``
    """
    white = rng.standard_normal(shape)
    if sigma_cells <= 0.3:
        return white
    ky = np.fft.fftfreq(shape[0])[:, None]
    kx = np.fft.rfftfreq(shape[1])[None, :]
    spectrum = sfft.rfft2(white) * np.exp(-2.0 * (np.pi * sigma_cells) ** 2 * (kx**2 + ky**2))
    f = sfft.irfft2(spectrum, s=shape)
    return f / (f.std() + 1e-12)


class _Region(Protocol):
    center_m: tuple[float, float]
    radius_m: float
    edge_m: float
    irregularity: float


def region_box(
    region: _Region, xs: np.ndarray, ys: np.ndarray
) -> tuple[slice, slice, np.ndarray, np.ndarray]:
    """The sub-grid that holds a region (its radius at most doubled by irregularity).

    Parameters
    ----------
    region : Outcrop, BoulderField or SedimentPatch
    xs, ys : ndarray, 1-D
        Grid node coordinates east and north, metres (increasing, regular).

    Returns
    -------
    rows, cols : slice
        The sub-grid, as slices of the (ny, nx) grid.
    xx, yy : ndarray, shape (n_rows, n_cols)
        Its node coordinates, metres.
    """
    half = region.radius_m * (1.0 + 2.0 * region.irregularity) + 1.0
    cx, cy = region.center_m
    c0, c1 = np.searchsorted(xs, [cx - half, cx + half])
    r0, r1 = np.searchsorted(ys, [cy - half, cy + half])
    rows, cols = slice(int(r0), int(max(r1, r0))), slice(int(c0), int(max(c1, c0)))
    xx, yy = np.meshgrid(xs[cols], ys[rows])
    return rows, cols, xx, yy


def region_window(
    region: _Region, xx: np.ndarray, yy: np.ndarray, rng: np.random.Generator, grid_m: float
) -> np.ndarray:
    """Soft window of a region whose radius wanders with position.

    ``w = smoothstep((R (1 + irregularity * f) - distance) / edge_m)`` with ``f`` a
    unit Gaussian random field (correlation length a third of the radius, at least
    2 m) clipped to +-2, so the outline is a lobed, soft-edged blob. With
    ``irregularity == 0`` it is :func:`smooth_disc` and draws nothing from ``rng``.

    Parameters
    ----------
    region : Outcrop, BoulderField or SedimentPatch
    xx, yy : ndarray, shape (ny, nx)
        Regular grid nodes, metres.
    rng : numpy.random.Generator
    grid_m : float
        Node spacing, metres.

    Returns
    -------
    ndarray of float64, shape of ``xx``
        Weights in [0, 1].
    """
    radius = region.radius_m
    if region.irregularity > 0 and xx.size:
        corr = max(region.radius_m / 3.0, 2.0) / grid_m
        f = np.clip(gaussian_field(rng, xx.shape, corr), -2.0, 2.0)
        radius = region.radius_m * (1.0 + region.irregularity * f)
    return smooth_disc(xx, yy, region.center_m, radius, region.edge_m)


def _check_range(name: str, lo_hi: tuple[float, float], *, low: float = 0.0) -> None:
    lo, hi = lo_hi
    if not (low <= lo <= hi):
        msg = f"{name} must be a range ({low} <= lo <= hi), got {lo_hi}"
        raise ValueError(msg)


def _check_region(name: str, region: _Region) -> None:
    if region.radius_m <= 0 or region.edge_m < 0:
        msg = (
            f"{name}: radius_m must be > 0 and edge_m >= 0, got {region.radius_m}, {region.edge_m}"
        )
        raise ValueError(msg)
    if not 0.0 <= region.irregularity <= MAX_IRREGULARITY:
        msg = f"{name}: irregularity must be in [0, {MAX_IRREGULARITY}], got {region.irregularity}"
        raise ValueError(msg)


@dataclass(frozen=True)
class Outcrop:
    """A rock outcrop: ledges and mounds inside a soft-edged, irregular region.

    The region takes the sediment ``kind`` (reflectivity, K texture and fine relief of
    :data:`mlo.sim.scene.SEDIMENTS`, rock by default) and carries

    - ``n_ledges`` ledges: straight lines (random point in the region, random bearing)
      bent by a meander field of rms ``ledge_meander_m``; across each the seabed steps
      up by a height drawn from ``ledge_height_m`` over a riser ``ledge_width_m`` wide
      (steep: it casts a shadow), so several ledges make terraces;
    - mounds, ``mound_density_per_m2`` per square metre of the region (Poisson):
      elliptical Gaussian bumps whose full width (4 sigma, geometric mean of the
      axes) is drawn from ``mound_size_m``, elongation up to 1.8 : 1, height from
      ``mound_height_m``.

    Attributes
    ----------
    center_m : (float, float)
        Region centre (x, y), metres.
    radius_m, edge_m : float
        Region radius and soft-edge width, metres.
    irregularity : float
        Relative rms wander of the radius with bearing (0 = disc; at most 0.45).
    kind : str
        Sediment kind of the region (key of :data:`mlo.sim.scene.SEDIMENTS`).
    n_ledges : int
    ledge_height_m : (float, float)
        Range of the ledge step heights, metres.
    ledge_width_m : float
        Horizontal width of a ledge's riser, metres.
    ledge_meander_m : float
        Rms sideways wander of the ledge lines, metres (correlation 4 m).
    mound_density_per_m2 : float
    mound_size_m, mound_height_m : (float, float)
        Ranges of mound full width and height, metres.
    """

    center_m: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 30.0
    edge_m: float = 4.0
    irregularity: float = 0.25
    kind: str = "rock"
    n_ledges: int = 3
    ledge_height_m: tuple[float, float] = (0.2, 1.0)
    ledge_width_m: float = 0.15
    ledge_meander_m: float = 1.0
    mound_density_per_m2: float = 0.01
    mound_size_m: tuple[float, float] = (2.0, 6.0)
    mound_height_m: tuple[float, float] = (0.3, 1.5)

    def __post_init__(self) -> None:
        _check_region("Outcrop", self)
        _check_range("Outcrop.ledge_height_m", self.ledge_height_m)
        _check_range("Outcrop.mound_size_m", self.mound_size_m, low=1e-3)
        _check_range("Outcrop.mound_height_m", self.mound_height_m)
        if self.n_ledges < 0 or self.mound_density_per_m2 < 0 or self.ledge_width_m <= 0:
            msg = "Outcrop: n_ledges >= 0, mound_density_per_m2 >= 0 and ledge_width_m > 0 required"
            raise ValueError(msg)


@dataclass(frozen=True)
class BoulderField:
    """Boulders strewn inside a soft-edged, irregular region (seabed relief, not objects).

    Boulders are drawn at ``density_per_m2`` per square metre where the region's
    window is 1 (thinning with it towards the edge). Each is the top of an
    ellipsoid: long diameter uniform in ``diameter_m``, short axis 0.6-1 of
    it, height 0.5-0.9 of the long semi-axis, centre 0-40 % of its height below
    the seabed (partly buried: steep sides, so each casts a shadow). The region takes
    the sediment ``kind`` (gravel by default).

    Attributes
    ----------
    center_m : (float, float)
        Region centre (x, y), metres.
    radius_m, edge_m : float
        Region radius and soft-edge width, metres.
    irregularity : float
        Relative rms wander of the radius with bearing (0 = disc; at most 0.45).
    kind : str
        Sediment kind between the boulders (key of :data:`mlo.sim.scene.SEDIMENTS`).
    density_per_m2 : float
        Boulders per square metre.
    diameter_m : (float, float)
        Range of the boulders' long diameter, metres.
    """

    center_m: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 30.0
    edge_m: float = 5.0
    irregularity: float = 0.25
    kind: str = "gravel"
    density_per_m2: float = 0.02
    diameter_m: tuple[float, float] = (0.3, 2.0)

    def __post_init__(self) -> None:
        _check_region("BoulderField", self)
        _check_range("BoulderField.diameter_m", self.diameter_m, low=1e-3)
        if self.density_per_m2 < 0:
            msg = f"BoulderField.density_per_m2 must be >= 0, got {self.density_per_m2}"
            raise ValueError(msg)


def add_ledges(
    relief: np.ndarray,
    window: np.ndarray,
    xx: np.ndarray,
    yy: np.ndarray,
    outcrop: Outcrop,
    rng: np.random.Generator,
    grid_m: float,
) -> None:
    """Add an outcrop's ledges to ``relief`` (its sub-grid, in place), weighted by ``window``.

    Parameters
    ----------
    relief, window, xx, yy : ndarray, shape (ny, nx)
        Heights (m, modified), region window, node coordinates (m) of the sub-grid.
    outcrop : Outcrop
    rng : numpy.random.Generator
    grid_m : float
        Node spacing, metres.
    """
    if outcrop.n_ledges == 0 or relief.size == 0:
        return
    meander = outcrop.ledge_meander_m * gaussian_field(rng, relief.shape, 4.0 / grid_m)
    cx, cy = outcrop.center_m
    for _ in range(outcrop.n_ledges):
        r = 0.7 * outcrop.radius_m * np.sqrt(rng.uniform())
        theta = rng.uniform(0.0, 2.0 * np.pi)
        px, py = cx + r * np.cos(theta), cy + r * np.sin(theta)
        normal = rng.uniform(0.0, 2.0 * np.pi)
        height = rng.uniform(*outcrop.ledge_height_m)
        across = (xx - px) * np.sin(normal) + (yy - py) * np.cos(normal) + meander
        step = np.clip(across / outcrop.ledge_width_m + 0.5, 0.0, 1.0)
        relief += height * window * step


def add_mounds(
    relief: np.ndarray,
    window: np.ndarray,
    xx: np.ndarray,
    yy: np.ndarray,
    outcrop: Outcrop,
    rng: np.random.Generator,
) -> int:
    """Add an outcrop's mounds to ``relief`` (its sub-grid, in place), weighted by ``window``.

    Parameters
    ----------
    relief, window, xx, yy : ndarray, shape (ny, nx)
        Heights (m, modified), region window, node coordinates (m) of the sub-grid.
    outcrop : Outcrop
    rng : numpy.random.Generator

    Returns
    -------
    int
        Number of mounds added.
    """
    if relief.size == 0:
        return 0
    n = int(rng.poisson(outcrop.mound_density_per_m2 * np.pi * outcrop.radius_m**2))
    x0, y0 = xx[0, 0], yy[0, 0]
    g = xx[0, 1] - x0 if xx.shape[1] > 1 else 1.0
    cx, cy = outcrop.center_m
    for _ in range(n):
        r = outcrop.radius_m * np.sqrt(rng.uniform())
        theta = rng.uniform(0.0, 2.0 * np.pi)
        mx, my = cx + r * np.cos(theta), cy + r * np.sin(theta)
        sigma = rng.uniform(*outcrop.mound_size_m) / 4.0
        elong = np.sqrt(rng.uniform(1.0, 1.8))
        sa, sb = sigma * elong, sigma / elong
        bearing = rng.uniform(0.0, np.pi)
        height = rng.uniform(*outcrop.mound_height_m)
        reach = 3.0 * sa
        rows, cols = _window_slices(mx, my, reach, x0, y0, g, relief.shape)
        u = (xx[rows, cols] - mx) * np.sin(bearing) + (yy[rows, cols] - my) * np.cos(bearing)
        v = (xx[rows, cols] - mx) * np.cos(bearing) - (yy[rows, cols] - my) * np.sin(bearing)
        bump = height * np.exp(-0.5 * ((u / sa) ** 2 + (v / sb) ** 2))
        relief[rows, cols] += window[rows, cols] * bump
    return n


def add_boulders(
    relief: np.ndarray,
    window: np.ndarray,
    xx: np.ndarray,
    yy: np.ndarray,
    field: BoulderField,
    rng: np.random.Generator,
) -> int:
    """Add a boulder field's boulders to ``relief`` (its sub-grid, in place).

    Parameters
    ----------
    relief, window, xx, yy : ndarray, shape (ny, nx)
        Heights (m, modified), region window, node coordinates (m) of the sub-grid.
    field : BoulderField
    rng : numpy.random.Generator

    Returns
    -------
    int
        Number of boulders added.
    """
    if relief.size == 0:
        return 0
    ny, nx = relief.shape
    x0, y0 = xx[0, 0], yy[0, 0]
    g = xx[0, 1] - x0 if nx > 1 else 1.0
    n_try = int(rng.poisson(field.density_per_m2 * relief.size * g * g))
    iy = rng.integers(0, ny, n_try)
    ix = rng.integers(0, nx, n_try)
    keep = rng.uniform(size=n_try) < window[iy, ix]
    lo, hi = field.diameter_m
    for j, i in zip(iy[keep], ix[keep], strict=True):
        bx, by = xx[j, i] + g * rng.uniform(-0.5, 0.5), yy[j, i] + g * rng.uniform(-0.5, 0.5)
        a = 0.5 * rng.uniform(lo, hi)
        b = a * rng.uniform(0.6, 1.0)
        c = a * rng.uniform(0.5, 0.9)
        zc = -c * rng.uniform(0.0, 0.4)
        bearing = rng.uniform(0.0, np.pi)
        rows, cols = _window_slices(bx, by, a, x0, y0, g, relief.shape)
        u = (xx[rows, cols] - bx) * np.sin(bearing) + (yy[rows, cols] - by) * np.cos(bearing)
        v = (xx[rows, cols] - bx) * np.cos(bearing) - (yy[rows, cols] - by) * np.sin(bearing)
        inside = np.clip(1.0 - (u / a) ** 2 - (v / b) ** 2, 0.0, None)
        relief[rows, cols] += np.clip(zc + c * np.sqrt(inside), 0.0, None)
    return int(keep.sum())


def _window_slices(
    x: float, y: float, reach: float, x0: float, y0: float, g: float, shape: tuple[int, int]
) -> tuple[slice, slice]:
    """Rows and columns of a grid (origin x0, y0, spacing g) within ``reach`` of (x, y)."""
    c0 = max(int(np.floor((x - reach - x0) / g)), 0)
    c1 = min(int(np.ceil((x + reach - x0) / g)) + 1, shape[1])
    r0 = max(int(np.floor((y - reach - y0) / g)), 0)
    r1 = min(int(np.ceil((y + reach - y0) / g)) + 1, shape[0])
    return slice(r0, max(r1, r0)), slice(c0, max(c1, c0))


def sand_wave_relief(
    waves: Sequence, xx: np.ndarray, yy: np.ndarray, rng: np.random.Generator, grid_m: float
) -> np.ndarray:
    """Heights of gridded sand waves (``RippleField`` parameters, evaluated on the grid).

    Each wave is ``A w (sin p + asymmetry sin p cos p)`` with ``w`` its soft disc,
    ``p = k . x + 2 pi sinuosity f`` and ``f`` a unit Gaussian field of correlation
    length 10 m shared by all waves (drawn once).

    Parameters
    ----------
    waves : sequence of RippleField
        Wavelengths at least 4 grid cells.
    xx, yy : ndarray, shape (ny, nx)
        Grid nodes, metres.
    rng : numpy.random.Generator
    grid_m : float
        Node spacing, metres.

    Returns
    -------
    ndarray of float64, shape of ``xx``
        Heights, metres.
    """
    out = np.zeros(xx.shape)
    if not waves:
        return out
    wander = gaussian_field(rng, xx.shape, 10.0 / grid_m)
    for wave in waves:
        w = smooth_disc(xx, yy, wave.center_m, wave.radius_m, wave.edge_m)
        bearing = np.deg2rad(wave.crest_bearing_deg + 90.0)
        k = 2.0 * np.pi / wave.wavelength_m
        phase = (
            k * (xx * np.sin(bearing) + yy * np.cos(bearing)) + 2 * np.pi * wave.sinuosity * wander
        )
        s = np.sin(phase)
        out += wave.amplitude_m * w * (s + wave.asymmetry * s * np.cos(phase))
    return out
