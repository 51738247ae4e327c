"""Parametric height maps of the mine-like shapes on a flat seabed (paper section 3.1).

Every map is sampled at the centres of the contact's own pixels (the snippet
frame of :mod:`mlo.contact`): row ``i`` lies ``i * pixel_along_m`` along track and
column ``j`` lies ``j * pixel_across_m`` further from the sonar than column 0.
Heights are metres above the flat seabed (0 outside the object); the part of an
object below the seabed (``burial_m``) is cut off. A height map holds one value
per cell, so undersides (the space under a lying cylinder or sphere) are not
represented, as in the paper.

The public functions take scalar parameters and return one ``(n_rows, n_cols)``
map. The ``*_heights`` kernels take parameter arrays and broadcast them against
the grid, so the classifier builds a batch ``(n_candidates, n_rows, n_cols)`` of
maps in one vectorised call.

Shape models
------------
:data:`SHAPES` is the one table of the shapes the classifier fits (DESIGN 4.8): one
:class:`ShapeModel` per shape, with its parameters, height kernel, starting values
from the initial estimates, search grids and kind, plausible dimensions,
elongation membership, the element of the mass function's frame its membership
supports, and (:class:`JointModel`) how the multi-view joint fit
(:mod:`mlo.joint`) parametrises it. :mod:`mlo.classify` and :mod:`mlo.joint` are
generic over the models: adding a shape is one entry (pass
``shapes={**SHAPES, name: model}`` to :func:`mlo.classify.classify_contact`).

A model's ``evidence`` names the mine class of the frame {cylinder, sphere, cone,
clutter} (:mod:`mlo.evidence`) whose membership its ``omega_final`` is: several
models of one class give the class their largest. A model with ``evidence=None``
(a clutter shape, a toy) is fitted and reported (its fit among the contact's
``fits``, its columns in ``contacts.csv``) and takes part in the contact's
reference distance of ``omega_haus`` (so a clutter model that explains a shadow
better than every mine shape lowers the mines' memberships, which raises the
clutter mass), but its own membership feeds no mass.
"""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mlo.contact import axis_difference_deg, bearing_to_orientation, orientation_to_bearing

__all__ = [
    "CLUTTER_SHAPES",
    "CONE_HEIGHT_RATIO",
    "CONE_TOP_RATIO",
    "SEARCH_KINDS",
    "SHAPES",
    "JointModel",
    "ShapeModel",
    "cone_height",
    "cone_heights",
    "cuboid_height",
    "cuboid_heights",
    "cylinder_height",
    "cylinder_heights",
    "ellipsoid_height",
    "ellipsoid_heights",
    "grid_m",
    "sphere_height",
    "sphere_heights",
    "torus_height",
    "torus_heights",
]

#: Paper's generic truncated cone: top radius = 0.5 x base radius ...
CONE_TOP_RATIO: float = 0.5
#: ... and height = 0.8 x base radius.
CONE_HEIGHT_RATIO: float = 0.8


def _check_grid(shape: tuple[int, int], pixel_along_m: float, pixel_across_m: float) -> None:
    if len(shape) != 2 or min(shape) < 1:
        msg = f"shape must be (n_rows, n_cols) with both >= 1, got {shape}"
        raise ValueError(msg)
    for name, value in (("pixel_along_m", pixel_along_m), ("pixel_across_m", pixel_across_m)):
        if not (np.isfinite(value) and value > 0):
            msg = f"{name} must be a finite positive number of metres, got {value}"
            raise ValueError(msg)


def _check_params(**params: float | None) -> None:
    for name, value in params.items():
        if value is None:
            continue
        if not np.isfinite(value):
            msg = f"{name} must be finite, got {value}"
            raise ValueError(msg)
        if name == "burial_m":
            if value < 0:
                msg = f"burial_m must be >= 0 (0 = proud on the seabed), got {value}"
                raise ValueError(msg)
        elif name not in ("orientation_deg",) and value <= 0:
            msg = f"{name} must be > 0 metres, got {value}"
            raise ValueError(msg)


def grid_m(
    shape: tuple[int, int],
    pixel_along_m: float,
    pixel_across_m: float,
    center_rc: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray]:
    """Along- and across-track offsets (m) of every pixel centre from ``center_rc``.

    Parameters
    ----------
    shape : (n_rows, n_cols)
    pixel_along_m, pixel_across_m : float
        Pixel size along track (rows) and across track (columns), metres.
    center_rc : (float, float)
        Object centre in (row, col) pixels (fractional allowed).

    Returns
    -------
    dy, dx : ndarray, shapes (n_rows, 1) and (1, n_cols)
        Offsets in metres, broadcastable to ``shape``.
    """
    _check_grid(shape, pixel_along_m, pixel_across_m)
    dy = (np.arange(shape[0], dtype=np.float64) - center_rc[0]) * pixel_along_m
    dx = (np.arange(shape[1], dtype=np.float64) - center_rc[1]) * pixel_across_m
    return dy[:, None], dx[None, :]


def cylinder_heights(
    dy: np.ndarray,
    dx: np.ndarray,
    radius_m: np.ndarray | float,
    length_m: np.ndarray | float,
    orientation_deg: np.ndarray | float,
    burial_m: np.ndarray | float,
) -> np.ndarray:
    """Vectorised cylinder kernel: heights for broadcast parameters.

    A right circular cylinder lying with its axis horizontal at height
    ``radius_m - burial_m``; at horizontal distance ``d <= radius_m`` from the
    axis and within ``length_m / 2`` of its centre along the axis the top surface is
    at ``radius_m - burial_m + sqrt(radius_m**2 - d**2)``, clipped at 0.

    Parameters
    ----------
    dy, dx : ndarray
        Along/across offsets (m) from the centre, broadcastable (see :func:`grid_m`).
    radius_m, length_m, orientation_deg, burial_m : float or ndarray
        Parameters, broadcastable against ``dy`` and ``dx`` (e.g. shape
        ``(n, 1, 1)`` for a batch). ``orientation_deg`` is the axis angle from the
        along-track axis towards the away-from-sonar axis (:mod:`mlo.contact`).

    Returns
    -------
    ndarray
        Heights (m), the broadcast shape.
    """
    theta = np.deg2rad(orientation_deg)
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    along_axis = dy * cos_t + dx * sin_t
    off_axis = dx * cos_t - dy * sin_t
    r = np.asarray(radius_m, dtype=np.float64)
    under = r * r - off_axis * off_axis
    inside = (under >= 0) & (np.abs(along_axis) <= 0.5 * np.asarray(length_m))
    top = (r - burial_m) + np.sqrt(np.maximum(under, 0.0))
    return np.where(inside, np.maximum(top, 0.0), 0.0)


def sphere_heights(
    dy: np.ndarray,
    dx: np.ndarray,
    radius_m: np.ndarray | float,
    burial_m: np.ndarray | float,
) -> np.ndarray:
    """Vectorised sphere kernel: centre at ``radius_m - burial_m``, top surface clipped at 0.

    Parameters and return as :func:`cylinder_heights`.
    """
    r = np.asarray(radius_m, dtype=np.float64)
    under = r * r - (dy * dy + dx * dx)
    top = (r - burial_m) + np.sqrt(np.maximum(under, 0.0))
    return np.where(under >= 0, np.maximum(top, 0.0), 0.0)


def cone_heights(
    dy: np.ndarray,
    dx: np.ndarray,
    radius_m: np.ndarray | float,
    top_radius_m: np.ndarray | float,
    height_m: np.ndarray | float,
    burial_m: np.ndarray | float,
) -> np.ndarray:
    """Vectorised truncated-cone kernel (standing on its base).

    Height ``height_m`` on the flat top (horizontal distance ``rho <= top_radius_m``),
    falling linearly to 0 at the base radius ``radius_m``; ``burial_m`` is
    subtracted and the result clipped at 0. Parameters and return as
    :func:`cylinder_heights`; ``top_radius_m`` must be below ``radius_m``.
    """
    rb = np.asarray(radius_m, dtype=np.float64)
    rt = np.asarray(top_radius_m, dtype=np.float64)
    rho = np.sqrt(dy * dy + dx * dx)
    # Fraction of the full height at distance rho: 1 on the top, 0 at the base edge.
    frac = np.clip((rb - rho) / (rb - rt), 0.0, 1.0)
    # frac is 0 outside the base, so top <= -burial <= 0 there: no mask needed.
    return np.maximum(np.asarray(height_m) * frac - burial_m, 0.0)


def cuboid_heights(
    dy: np.ndarray,
    dx: np.ndarray,
    half_width_m: np.ndarray | float,
    length_m: np.ndarray | float,
    orientation_deg: np.ndarray | float,
    burial_m: np.ndarray | float,
    height_m: np.ndarray | float,
) -> np.ndarray:
    """Vectorised cuboid kernel: a box lying flat (boxes, crates, blocks).

    ``height_m - burial_m`` (clipped at 0) within ``length_m / 2`` of the centre along
    its long axis and ``half_width_m`` across it; the axis angle ``orientation_deg`` as
    the cylinder's. Parameters and return as :func:`cylinder_heights`.
    """
    theta = np.deg2rad(orientation_deg)
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    along_axis = dy * cos_t + dx * sin_t
    off_axis = dx * cos_t - dy * sin_t
    inside = (np.abs(along_axis) <= 0.5 * np.asarray(length_m)) & (
        np.abs(off_axis) <= np.asarray(half_width_m)
    )
    return np.where(inside, np.maximum(np.asarray(height_m) - burial_m, 0.0), 0.0)


def torus_heights(
    dy: np.ndarray,
    dx: np.ndarray,
    radius_m: np.ndarray | float,
    tube_radius_m: np.ndarray | float,
    burial_m: np.ndarray | float,
) -> np.ndarray:
    """Vectorised kernel of a torus lying flat (a tyre): outer radius ``radius_m``.

    The tube of radius ``a = tube_radius_m`` runs round a circle of radius
    ``radius_m - a``; at horizontal distance ``d <= a`` from that circle the top
    surface is ``a - burial_m + sqrt(a**2 - d**2)`` (clipped at 0); the hole inside
    ``radius_m - 2 a`` is seabed. Parameters and return as :func:`cylinder_heights`;
    ``tube_radius_m`` at most half of ``radius_m``.
    """
    a = np.asarray(tube_radius_m, dtype=np.float64)
    rho = np.sqrt(dy * dy + dx * dx)
    d = rho - (np.asarray(radius_m, dtype=np.float64) - a)
    under = a * a - d * d
    top = (a - burial_m) + np.sqrt(np.maximum(under, 0.0))
    return np.where(under >= 0, np.maximum(top, 0.0), 0.0)


def ellipsoid_heights(
    dy: np.ndarray,
    dx: np.ndarray,
    radius_m: np.ndarray | float,
    aspect: np.ndarray | float,
    flatness: np.ndarray | float,
    orientation_deg: np.ndarray | float,
    burial_m: np.ndarray | float,
) -> np.ndarray:
    """Vectorised kernel of a lying ellipsoid (a rounded rock).

    Semi-axes ``a = radius_m`` along the axis at ``orientation_deg``, ``aspect x a``
    across it and ``flatness x a`` vertically; its lowest point ``burial_m`` below the
    seabed. Parameters and return as :func:`cylinder_heights`.
    """
    theta = np.deg2rad(orientation_deg)
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    a = np.asarray(radius_m, dtype=np.float64)
    u = (dy * cos_t + dx * sin_t) / a
    v = (dx * cos_t - dy * sin_t) / (a * np.asarray(aspect))
    under = 1.0 - u * u - v * v
    c = np.asarray(flatness) * a
    top = (c - burial_m) + c * np.sqrt(np.maximum(under, 0.0))
    return np.where(under >= 0, np.maximum(top, 0.0), 0.0)


def cylinder_height(
    shape: tuple[int, int],
    pixel_along_m: float,
    pixel_across_m: float,
    *,
    radius_m: float,
    length_m: float,
    orientation_deg: float,
    burial_m: float = 0.0,
    center_rc: tuple[float, float] | None = None,
) -> np.ndarray:
    """Height map of a lying cylinder.

    Parameters
    ----------
    shape : (n_rows, n_cols)
        Grid shape (rows along track, columns away from the sonar).
    pixel_along_m, pixel_across_m : float
        Pixel size along track and across track, metres.
    radius_m, length_m : float
        Cylinder radius and length, metres (> 0).
    orientation_deg : float
        Axis angle from the along-track axis towards the away-from-sonar axis,
        degrees (0 = axis along track, 90 = axis pointing at the sonar).
    burial_m : float, default 0
        Depth of the cylinder's lowest line below the seabed, metres (0 = proud).
    center_rc : (float, float), optional
        Centre in (row, col) pixels; default the grid centre.

    Returns
    -------
    ndarray, shape ``shape``, float64
        Heights above the seabed, metres.
    """
    _check_params(
        radius_m=radius_m, length_m=length_m, orientation_deg=orientation_deg, burial_m=burial_m
    )
    center = _default_center(shape) if center_rc is None else center_rc
    dy, dx = grid_m(shape, pixel_along_m, pixel_across_m, center)
    return cylinder_heights(dy, dx, radius_m, length_m, orientation_deg, burial_m)


def sphere_height(
    shape: tuple[int, int],
    pixel_along_m: float,
    pixel_across_m: float,
    *,
    radius_m: float,
    burial_m: float = 0.0,
    center_rc: tuple[float, float] | None = None,
) -> np.ndarray:
    """Height map of a sphere of radius ``radius_m`` sunk ``burial_m`` into the seabed.

    Parameters as :func:`cylinder_height`. Returns heights (m), shape ``shape``.
    """
    _check_params(radius_m=radius_m, burial_m=burial_m)
    center = _default_center(shape) if center_rc is None else center_rc
    dy, dx = grid_m(shape, pixel_along_m, pixel_across_m, center)
    return sphere_heights(dy, dx, radius_m, burial_m)


def cone_height(
    shape: tuple[int, int],
    pixel_along_m: float,
    pixel_across_m: float,
    *,
    radius_m: float,
    burial_m: float = 0.0,
    top_radius_m: float | None = None,
    height_m: float | None = None,
    center_rc: tuple[float, float] | None = None,
) -> np.ndarray:
    """Height map of a truncated cone standing on its base.

    Parameters
    ----------
    shape, pixel_along_m, pixel_across_m, burial_m, center_rc
        As :func:`cylinder_height`.
    radius_m : float
        Base radius, metres.
    top_radius_m, height_m : float, optional
        The three-parameter variant. Default the paper's generic cone:
        ``top_radius_m = CONE_TOP_RATIO * radius_m`` (0.5) and
        ``height_m = CONE_HEIGHT_RATIO * radius_m`` (0.8).

    Returns
    -------
    ndarray, shape ``shape``
        Heights above the seabed, metres.
    """
    top = CONE_TOP_RATIO * radius_m if top_radius_m is None else top_radius_m
    height = CONE_HEIGHT_RATIO * radius_m if height_m is None else height_m
    _check_params(radius_m=radius_m, top_radius_m=top, height_m=height, burial_m=burial_m)
    if top >= radius_m:
        msg = f"top_radius_m ({top}) must be smaller than the base radius_m ({radius_m})"
        raise ValueError(msg)
    center = _default_center(shape) if center_rc is None else center_rc
    dy, dx = grid_m(shape, pixel_along_m, pixel_across_m, center)
    return cone_heights(dy, dx, radius_m, top, height, burial_m)


def cuboid_height(
    shape: tuple[int, int],
    pixel_along_m: float,
    pixel_across_m: float,
    *,
    width_m: float,
    length_m: float,
    height_m: float,
    orientation_deg: float,
    burial_m: float = 0.0,
    center_rc: tuple[float, float] | None = None,
) -> np.ndarray:
    """Height map of a box lying flat (:func:`cuboid_heights`).

    Parameters as :func:`cylinder_height`; ``width_m``, ``length_m`` and ``height_m``
    are the box's full dimensions, metres (> 0).
    """
    _check_params(
        width_m=width_m,
        length_m=length_m,
        height_m=height_m,
        orientation_deg=orientation_deg,
        burial_m=burial_m,
    )
    center = _default_center(shape) if center_rc is None else center_rc
    dy, dx = grid_m(shape, pixel_along_m, pixel_across_m, center)
    return cuboid_heights(dy, dx, 0.5 * width_m, length_m, orientation_deg, burial_m, height_m)


def torus_height(
    shape: tuple[int, int],
    pixel_along_m: float,
    pixel_across_m: float,
    *,
    radius_m: float,
    tube_radius_m: float,
    burial_m: float = 0.0,
    center_rc: tuple[float, float] | None = None,
) -> np.ndarray:
    """Height map of a torus lying flat (:func:`torus_heights`), e.g. a tyre.

    Parameters as :func:`cylinder_height`; ``radius_m`` is the outer radius and
    ``tube_radius_m`` (at most ``radius_m / 2``) the tube's, metres.
    """
    _check_params(radius_m=radius_m, tube_radius_m=tube_radius_m, burial_m=burial_m)
    if tube_radius_m > 0.5 * radius_m:
        msg = f"tube_radius_m ({tube_radius_m}) must be at most half of radius_m ({radius_m})"
        raise ValueError(msg)
    center = _default_center(shape) if center_rc is None else center_rc
    dy, dx = grid_m(shape, pixel_along_m, pixel_across_m, center)
    return torus_heights(dy, dx, radius_m, tube_radius_m, burial_m)


def ellipsoid_height(
    shape: tuple[int, int],
    pixel_along_m: float,
    pixel_across_m: float,
    *,
    radius_m: float,
    aspect: float,
    flatness: float,
    orientation_deg: float,
    burial_m: float = 0.0,
    center_rc: tuple[float, float] | None = None,
) -> np.ndarray:
    """Height map of a lying ellipsoid (:func:`ellipsoid_heights`), e.g. a rounded rock.

    Parameters as :func:`cylinder_height`; ``radius_m`` is the longest horizontal
    semi-axis, ``aspect`` and ``flatness`` the other two over it (> 0).
    """
    _check_params(radius_m=radius_m, aspect=aspect, flatness=flatness, burial_m=burial_m)
    center = _default_center(shape) if center_rc is None else center_rc
    dy, dx = grid_m(shape, pixel_along_m, pixel_across_m, center)
    return ellipsoid_heights(dy, dx, radius_m, aspect, flatness, orientation_deg, burial_m)


def _default_center(shape: tuple[int, int]) -> tuple[float, float]:
    return ((shape[0] - 1) / 2.0, (shape[1] - 1) / 2.0)


# ---------------------------------------------------------------------------
# Shape models: one entry per shape (DESIGN 4.8)

#: How a model's parameters are searched: every combination of a radius and a
#: burial axis (and the model's fixed variants), or coordinate descent over the
#: model's axes from its starts (:func:`mlo.classify.fit_class`).
SEARCH_KINDS: tuple[str, str] = ("exhaustive", "descent")

Triple = tuple[float, float, float]


@dataclass(frozen=True)
class JointModel:
    """How :mod:`mlo.joint` fits one set of a shape's parameters to every view.

    Attributes
    ----------
    shared : tuple of str
        Shared-parameter columns (a burial is a fraction of the full height).
    steps : tuple of float
        Compass-search step of each shared column (before halvings).
    bounds : callable
        ``bounds(dims) -> [(low, high), ...]`` per shared column from the shape's row
        of :data:`mlo.classify.MINE_DIMENSIONS` (``-inf``: periodic, not clipped).
    coarse : callable
        ``coarse(bounds, seeds) -> rows``: the coarse grid (``seeds``: the views' own
        fits as shared rows).
    view_rows : callable
        ``view_rows(shared, heading_deg, side) -> rows``: per-view candidate rows of
        :class:`ShapeModel` columns.
    to_params : callable
        ``to_params(row) -> dict``: reported parameters of a shared row.
    seed : callable
        ``seed(params, radius_m, heading_deg, side) -> list``: a view's own fit
        (:class:`mlo.contact.ClassFit` params) as a shared row.
    constrain : callable
        ``constrain(rows) -> rows`` after clipping to the bounds (in place).
    """

    shared: tuple[str, ...]
    steps: tuple[float, ...]
    bounds: Callable[[Mapping[str, Triple]], list[tuple[float, float]]]
    coarse: Callable[[list[tuple[float, float]], np.ndarray], np.ndarray]
    view_rows: Callable[[np.ndarray, float, str], np.ndarray]
    to_params: Callable[[np.ndarray], dict[str, float]]
    seed: Callable[[Mapping[str, float], float, float, str], list[float]]
    constrain: Callable[[np.ndarray], np.ndarray] = lambda rows: rows


@dataclass(frozen=True)
class ShapeModel:
    """One shape the classifier fits: everything the search needs to know of it.

    Candidate rows ``p`` (n, k) hold the :attr:`columns`; the per-class search,
    memberships and joint fit are generic over these attributes.

    Attributes
    ----------
    name : str
    columns : tuple of str
        Searched columns of a candidate row; must include ``radius_m`` first and
        ``burial_m`` (an exhaustive search: ``radius_m, burial_m`` then the variant's).
    fitted : tuple of str
        Reported parameters (:attr:`mlo.contact.ClassFit.params`).
    required : tuple of str
        Rows a dimension table must give the shape.
    dimensions : mapping
        The shape's default plausible dimensions ``{param: (low, high, ramp)}``.
    elongation : (float, float, float)
        The shape's default ``omega_high`` row ``(alpha_at_0, alpha_at_1, floor)``.
    evidence : str or None
        Mine class of the mass function the membership supports, or None (see the
        module docstring).
    search : {"exhaustive", "descent"}
    kernel : callable
        ``kernel(dy, dx, cols) -> heights``, ``cols`` the float32 columns.
    full_height : callable
        ``full_height(p) -> (n,)``: the burial at which nothing shows.
    params_full_height : callable
        ``params_full_height(params) -> ndarray``: the same from fitted parameters
        (for ``visible_height_ratio``).
    extent : callable
        ``extent(p) -> (along, across)`` half-extents of the footprints, metres.
    size : callable
        ``size(p) -> (n,)``: batch-ordering key (similar sizes share a window).
    to_params : callable
        ``to_params(row) -> dict``: reported parameters of a candidate row.
    start : callable
        ``start(est, step, cap) -> dict`` from :class:`mlo.classify.InitialEstimates`;
        ``cap(name)`` is the largest size searched.
    grids : callable
        ``grids(start, step, cap, *, radius_margin, length_margin, max_steps,
        variants) -> {column: axis}`` (coarse).
    variants : callable
        ``variants(cone_model) -> [tuple, ...]``: fixed trailing columns searched
        with every (radius, burial) of an exhaustive search.
    starts : callable or None
        Descent: ``starts(start) -> [dict, ...]``, the starting points.
    fine : callable or None
        Descent: ``fine(axes, best, step) -> axes`` of the pixel-step refinement.
    joint : JointModel or None
        None: no joint multi-view fit.
    """

    name: str
    columns: tuple[str, ...]
    fitted: tuple[str, ...]
    required: tuple[str, ...]
    dimensions: Mapping[str, Triple]
    elongation: Triple
    evidence: str | None
    search: str
    kernel: Callable[[np.ndarray, np.ndarray, list[np.ndarray]], np.ndarray]
    full_height: Callable[[np.ndarray], np.ndarray]
    params_full_height: Callable[[Mapping[str, Any]], np.ndarray]
    extent: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    size: Callable[[np.ndarray], np.ndarray]
    to_params: Callable[[np.ndarray], dict[str, float]]
    start: Callable[[Any, float, Callable[[str], float]], dict[str, float]]
    grids: Callable[..., dict[str, np.ndarray]]
    variants: Callable[[str], list[tuple[float, ...]]] = lambda _cone_model: [()]
    starts: Callable[[dict[str, float]], list[dict[str, float]]] | None = None
    fine: Callable[[list[np.ndarray], np.ndarray, float], list[np.ndarray]] | None = None
    joint: JointModel | None = None

    def __post_init__(self) -> None:
        problems = []
        if self.search not in SEARCH_KINDS:
            problems.append(f"search must be one of {list(SEARCH_KINDS)}, got {self.search!r}")
        if self.columns[:1] != ("radius_m",) or "burial_m" not in self.columns:
            problems.append(
                f"columns must start with 'radius_m' and hold 'burial_m', got {self.columns}"
            )
        if self.search == "exhaustive" and self.columns[1:2] != ("burial_m",):
            problems.append("an exhaustive search needs columns ('radius_m', 'burial_m', ...)")
        if self.search == "descent" and (self.starts is None or self.fine is None):
            problems.append("a descent search needs starts and fine")
        if problems:
            msg = f"shape model {self.name!r}: " + "; ".join(problems)
            raise ValueError(msg)

    @property
    def burial_column(self) -> int:
        """Index of ``burial_m`` in :attr:`columns`."""
        return self.columns.index("burial_m")


# Grid helpers (pixel-step search axes) ------------------------------------


def size_cap(row: Mapping[str, Triple], name: str) -> float:
    """Largest size searched, metres: 1.25 x the outer edge of the plausible range.

    An object clearly too big for a mine can still win the match (and get
    ``omega_par = 0``) while the grid stays bounded.
    """
    _lo, hi, ramp = row[name]
    return 1.25 * (hi + ramp)


def axis(lo: float, hi: float, step: float, max_steps: int) -> np.ndarray:
    """Values from lo to hi with step >= ``step`` and at most ``max_steps`` values."""
    step = max(step, (hi - lo) / max(max_steps - 1, 1))
    n = int(np.floor((hi - lo) / step + 1e-9)) + 1
    return lo + step * np.arange(n)


def dtheta(step: float, length_m: float) -> float:
    """Orientation step (deg) that moves the cylinder's ends by about one pixel, 4-15 deg."""
    return float(np.clip(np.rad2deg(step / (0.5 * max(length_m, step))), 4.0, 15.0))


def local(values: np.ndarray, value: float, step: float, *, lo: float) -> np.ndarray:
    """Pixel-step values within half a coarse step of ``value`` (never below ``lo``)."""
    coarse = float(np.diff(values).max()) if values.size > 1 else step
    k = int(np.ceil(0.5 * coarse / step - 1e-9))
    vals = value + step * np.arange(-k, k + 1)
    return vals[vals >= lo - 1e-12]


def _size(est: Any) -> float:
    return est.major_m if np.isfinite(est.major_m) else est.shadow_width_m


def _radius_axis(
    start: Mapping[str, float],
    step: float,
    cap: Callable[[str], float],
    radius_margin: float,
    max_steps: int,
) -> np.ndarray:
    r0 = start["radius_m"]
    r_hi = min(r0 * radius_margin, cap("radius_m"))
    return axis(max(step, r0 / radius_margin), max(r_hi, step), step, max_steps)


# Cylinder (4-D, coordinate descent) ----------------------------------------


def _cylinder_start(est: Any, step: float, cap: Callable[[str], float]) -> dict[str, float]:
    minor = est.minor_m if np.isfinite(est.minor_m) else est.height_m
    radius = max(0.5 * max(est.height_m, minor), step)
    theta = est.orientation_deg if np.isfinite(est.orientation_deg) else 0.0
    return {
        "radius_m": min(radius, cap("radius_m")),
        "length_m": min(max(_size(est), 2 * step), cap("length_m")),
        "orientation_deg": theta,
        "burial_m": max(2 * radius - est.height_m, 0.0),
    }


def _cylinder_grids(
    start: Mapping[str, float],
    step: float,
    cap: Callable[[str], float],
    *,
    radius_margin: float,
    length_margin: float,
    max_steps: int,
    variants: list[tuple[float, ...]],
) -> dict[str, np.ndarray]:
    radius = _radius_axis(start, step, cap, radius_margin, max_steps)
    l0 = start["length_m"]
    l_hi = min(l0 * length_margin, cap("length_m"))
    length = axis(max(2 * step, l0 / length_margin), max(l_hi, 2 * step), step, max_steps)
    orientation = np.arange(0.0, 180.0 - 1e-9, 180.0 / np.ceil(180.0 / dtheta(step, l0)))
    burial = axis(0.0, max(2 * radius[-1] - 2 * step, 0.0), step, max_steps)
    return {
        "radius_m": radius,
        "length_m": length,
        "orientation_deg": orientation,
        "burial_m": burial,
    }


def _cylinder_starts(start: dict[str, float]) -> list[dict[str, float]]:
    """The moment-based start and the axis turned by 90 degrees (end-on ambiguity)."""
    return [
        dict(start, orientation_deg=(start["orientation_deg"] + turn) % 180.0)
        for turn in (0.0, 90.0)
    ]


def _cylinder_fine(axes: list[np.ndarray], best: np.ndarray, step: float) -> list[np.ndarray]:
    r, length, theta, b = best
    dth = dtheta(step, length)
    return [
        local(axes[0], r, step, lo=step),
        local(axes[1], length, step, lo=2 * step),
        theta + dth * np.arange(-2, 3),
        local(axes[3], b, step, lo=0.0),
    ]


def _cylinder_extent(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    theta = np.deg2rad(p[:, 2])
    half_l, rad = 0.5 * p[:, 1], p[:, 0]
    ext_r = half_l * np.abs(np.cos(theta)) + rad * np.abs(np.sin(theta))
    ext_c = half_l * np.abs(np.sin(theta)) + rad * np.abs(np.cos(theta))
    return ext_r, ext_c


def _cylinder_params(p: np.ndarray) -> dict[str, float]:
    return {
        "radius_m": float(p[0]),
        "length_m": float(p[1]),
        "orientation_deg": float(p[2] % 180.0),
        "burial_m": float(p[3]),
    }


# Round shapes (2-D radius x burial, exhaustive) -----------------------------


def _round_start(
    est: Any, step: float, cap: Callable[[str], float], *, full_ratio: float
) -> dict[str, float]:
    radius = max(0.5 * max(_size(est), est.shadow_width_m), step)
    radius = min(radius, cap("radius_m"))
    full = full_ratio * radius
    return {"radius_m": radius, "burial_m": float(np.clip(full - est.height_m, 0.0, full - step))}


def _round_grids(
    start: Mapping[str, float],
    step: float,
    cap: Callable[[str], float],
    *,
    radius_margin: float,
    length_margin: float,
    max_steps: int,
    variants: list[tuple[float, ...]],
    height_ratio: Callable[[list[tuple[float, ...]]], float],
) -> dict[str, np.ndarray]:
    radius = _radius_axis(start, step, cap, radius_margin, max_steps)
    h_ratio = height_ratio(variants)
    burial = axis(0.0, max(h_ratio * radius[-1] - 2 * step, 0.0), step, max_steps)
    return {"radius_m": radius, "burial_m": burial}


def _round_extent(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return p[:, 0], p[:, 0]


def _radius_size(p: np.ndarray) -> np.ndarray:
    return p[:, 0]


def _two_radii(p: np.ndarray) -> np.ndarray:
    return 2.0 * p[:, 0]


def _two_radii_of(params: Mapping[str, Any]) -> np.ndarray:
    return 2.0 * np.asarray(params["radius_m"], dtype=np.float64)


def _sphere_params(p: np.ndarray) -> dict[str, float]:
    return {"radius_m": float(p[0]), "burial_m": float(p[1])}


#: Ratios searched by the three-parameter cone (``cone_model="three_parameter"``):
#: top / base and height / base.
CONE_TOP_RATIOS = (0.3, 0.5, 0.7)
CONE_HEIGHT_RATIOS = (0.5, 0.8, 1.1)


def _cone_variants(cone_model: str) -> list[tuple[float, ...]]:
    """The cone's (top / base, height / base): the paper's, or a grid of them."""
    if cone_model == "three_parameter":
        return [(t, h) for t in CONE_TOP_RATIOS for h in CONE_HEIGHT_RATIOS]
    return [(CONE_TOP_RATIO, CONE_HEIGHT_RATIO)]


def _cone_params(p: np.ndarray) -> dict[str, float]:
    return {
        "radius_m": float(p[0]),
        "burial_m": float(p[1]),
        "top_radius_m": float(p[0] * p[2]),
        "height_m": float(p[0] * p[3]),
    }


def _cone_full_of(params: Mapping[str, Any]) -> np.ndarray:
    r = np.asarray(params["radius_m"], dtype=np.float64)
    return np.asarray(params.get("height_m", CONE_HEIGHT_RATIO * r), dtype=np.float64)


# Joint (multi-view) parametrisations ----------------------------------------

#: Burial fractions (of the full height) of the joint coarse grid.
_BURIAL_FRACTIONS = (0.0, 0.2, 0.4)
#: Joint coarse grid steps: radius, length (m) and bearing (degrees).
_STEP_RADIUS_M = 0.1
_STEP_LENGTH_M = 0.4
_STEP_BEARING_DEG = 20.0
#: Largest joint burial fraction (the per-view search's burial axis ends below the top).
_MAX_BURIAL_FRACTION = 0.6
#: The joint cone's top / base and height / base ratios: searched (the per-view search
#: keeps the paper's 0.5 and 0.8, its "one parameter when ideally three are required"),
#: within these ranges; its coarse grid is at the paper's top ratio and these heights.
_CONE_TOP_RANGE = (0.2, 0.8)
_CONE_HEIGHT_RANGE = (0.4, 1.3)
_CONE_HEIGHTS = (0.7, 1.1)


def _joint_radius_bounds(dims: Mapping[str, Triple]) -> tuple[float, float]:
    """The plausible radii with their ramps (not below 0.1 m)."""
    lo, hi, ramp = dims["radius_m"]
    return (max(lo - ramp, 0.1), hi + ramp)


def _joint_cylinder_bounds(dims: Mapping[str, Triple]) -> list[tuple[float, float]]:
    """Radius, length out to the per-view size cap (a pipe is fitted at its length), bearing."""
    l_lo, _, l_ramp = dims["length_m"]
    return [
        _joint_radius_bounds(dims),
        (l_lo - l_ramp, size_cap(dims, "length_m")),
        (-np.inf, np.inf),  # bearing: periodic
        (0.0, _MAX_BURIAL_FRACTION),
    ]


def _joint_sphere_bounds(dims: Mapping[str, Triple]) -> list[tuple[float, float]]:
    return [_joint_radius_bounds(dims), (0.0, _MAX_BURIAL_FRACTION)]


def _joint_cone_bounds(dims: Mapping[str, Triple]) -> list[tuple[float, float]]:
    return [*_joint_sphere_bounds(dims), _CONE_TOP_RANGE, _CONE_HEIGHT_RANGE]


def _bearings(seeds: np.ndarray) -> np.ndarray:
    """Axis bearings to search: the views' own fits' and every 60 degrees, deduplicated."""
    cand = np.concatenate([seeds[:, 2] if len(seeds) else np.zeros(0), np.arange(0.0, 180.0, 60.0)])
    out: list[float] = []
    for b in np.mod(cand, 180.0):
        if all(abs(axis_difference_deg(b, o)) >= 0.5 * _STEP_BEARING_DEG for o in out):
            out.append(float(b))
    return np.asarray(out)


def _joint_cylinder_coarse(b: list[tuple[float, float]], seeds: np.ndarray) -> np.ndarray:
    """Coarse grid at the views' own fitted axis bearings and every 60 degrees."""
    bearings = _bearings(seeds)
    radius = np.linspace(b[0][0] + 0.5 * _STEP_RADIUS_M, b[0][1] - 0.5 * _STEP_RADIUS_M, 4)
    length = np.geomspace(b[1][0] + _STEP_LENGTH_M, b[1][1], 6)
    mesh = np.meshgrid(radius, length, bearings, [0.15], indexing="ij")
    rows = np.column_stack([m.ravel() for m in mesh])
    return rows[rows[:, 1] >= 2.0 * rows[:, 0]]


def _joint_round_coarse(
    b: list[tuple[float, float]], seeds: np.ndarray, *, extra: tuple[list[float], ...] = ()
) -> np.ndarray:
    radius = np.arange(b[0][0], b[0][1] + 1e-9, _STEP_RADIUS_M)
    mesh = np.meshgrid(radius, np.asarray(_BURIAL_FRACTIONS), *extra, indexing="ij")
    return np.column_stack([m.ravel() for m in mesh])


def _joint_cone_coarse(b: list[tuple[float, float]], seeds: np.ndarray) -> np.ndarray:
    return _joint_round_coarse(b, seeds, extra=([CONE_TOP_RATIO], list(_CONE_HEIGHTS)))


def _joint_cylinder_rows(shared: np.ndarray, heading_deg: float, side: str) -> np.ndarray:
    r = shared[:, 0]
    theta = bearing_to_orientation(shared[:, 2], heading_deg, side)
    return np.column_stack([r, shared[:, 1], theta, shared[:, 3] * 2.0 * r])


def _joint_sphere_rows(shared: np.ndarray, heading_deg: float, side: str) -> np.ndarray:
    r = shared[:, 0]
    return np.column_stack([r, shared[:, 1] * 2.0 * r])


def _joint_cone_rows(shared: np.ndarray, heading_deg: float, side: str) -> np.ndarray:
    # (radius, burial fraction, top / base, height / base)
    r = shared[:, 0]
    return np.column_stack([r, shared[:, 1] * shared[:, 3] * r, shared[:, 2], shared[:, 3]])


def _joint_cylinder_params(row: np.ndarray) -> dict[str, float]:
    r = float(row[0])
    return {
        "radius_m": r,
        "length_m": float(row[1]),
        "bearing_deg": float(row[2] % 180.0),
        "burial_m": float(row[3] * 2.0 * r),
    }


def _joint_sphere_params(row: np.ndarray) -> dict[str, float]:
    r = float(row[0])
    return {"radius_m": r, "burial_m": float(row[1] * 2.0 * r)}


def _joint_cone_params(row: np.ndarray) -> dict[str, float]:
    r = float(row[0])
    return {
        "radius_m": r,
        "burial_m": float(row[1] * row[3] * r),
        "top_radius_m": float(row[2] * r),
        "height_m": float(row[3] * r),
    }


def _joint_cylinder_seed(p: Mapping[str, float], r: float, heading: float, side: str) -> list:
    full = 2.0 * r
    bearing = orientation_to_bearing(float(p["orientation_deg"]), heading, side)
    return [r, float(p["length_m"]), bearing, float(p["burial_m"]) / full]


def _joint_sphere_seed(p: Mapping[str, float], r: float, heading: float, side: str) -> list:
    return [r, float(p.get("burial_m", 0.0)) / (2.0 * r)]


def _joint_cone_seed(p: Mapping[str, float], r: float, heading: float, side: str) -> list:
    height = float(p.get("height_m", CONE_HEIGHT_RATIO * r))
    top = float(p.get("top_radius_m", CONE_TOP_RATIO * r))
    return [r, float(p.get("burial_m", 0.0)) / height, top / r, height / r]


def _joint_cylinder_constrain(rows: np.ndarray) -> np.ndarray:
    rows[:, 1] = np.maximum(rows[:, 1], 2.0 * rows[:, 0])  # elongated: no discs
    rows[:, 2] = np.mod(rows[:, 2], 180.0)
    return rows


def _partial(fn: Callable[..., Any], **kw: Any) -> Callable[..., Any]:
    """``fn`` with keywords bound (a plain function, so models compare by identity)."""

    def bound(*args: Any, **more: Any) -> Any:
        return fn(*args, **kw, **more)

    bound.__name__ = bound.__qualname__ = f"{fn.__name__}[{kw}]"
    return bound


def _cone_height_ratio(variants: list[tuple[float, ...]]) -> float:
    return max(h for _, h in variants)


def _ratio(value: float) -> Callable[[list[tuple[float, ...]]], float]:
    return lambda _variants: value


#: The shapes the classifier fits (DESIGN 4.3, 4.8), by name: read-only. Plausible
#: dimensions are the paper's "general mine-like dimensions", chosen (not fitted):
#: cylindrical ground mines of radius 0.2-0.6 m and length 1-3.5 m, spherical mines
#: of radius 0.3-1.0 m, truncated cones of base radius 0.4-1.2 m. Elongation rows:
#: see :data:`mlo.classify.ELONGATION`.
SHAPES: Mapping[str, ShapeModel] = types.MappingProxyType(
    {
        "cylinder": ShapeModel(
            name="cylinder",
            columns=("radius_m", "length_m", "orientation_deg", "burial_m"),
            fitted=("radius_m", "length_m", "orientation_deg", "burial_m"),
            required=("radius_m", "length_m"),
            dimensions=types.MappingProxyType(
                {"radius_m": (0.2, 0.6, 0.1), "length_m": (1.0, 3.5, 0.5)}
            ),
            elongation=(1.5, 4.0, 0.6),
            evidence="cylinder",
            search="descent",
            kernel=lambda dy, dx, c: cylinder_heights(dy, dx, c[0], c[1], c[2], c[3]),
            full_height=_two_radii,
            params_full_height=_two_radii_of,
            extent=_cylinder_extent,
            size=lambda p: p[:, 0] + 0.5 * p[:, 1],
            to_params=_cylinder_params,
            start=_cylinder_start,
            grids=_cylinder_grids,
            starts=_cylinder_starts,
            fine=_cylinder_fine,
            joint=JointModel(
                shared=("radius_m", "length_m", "bearing_deg", "burial_fraction"),
                steps=(0.5 * _STEP_RADIUS_M, 0.5 * _STEP_LENGTH_M, 0.5 * _STEP_BEARING_DEG, 0.1),
                bounds=_joint_cylinder_bounds,
                coarse=_joint_cylinder_coarse,
                view_rows=_joint_cylinder_rows,
                to_params=_joint_cylinder_params,
                seed=_joint_cylinder_seed,
                constrain=_joint_cylinder_constrain,
            ),
        ),
        "sphere": ShapeModel(
            name="sphere",
            columns=("radius_m", "burial_m"),
            fitted=("radius_m", "burial_m"),
            required=("radius_m",),
            dimensions=types.MappingProxyType({"radius_m": (0.3, 1.0, 0.15)}),
            elongation=(10.0, 5.0, 0.0),
            evidence="sphere",
            search="exhaustive",
            kernel=lambda dy, dx, c: sphere_heights(dy, dx, c[0], c[1]),
            full_height=_two_radii,
            params_full_height=_two_radii_of,
            extent=_round_extent,
            size=_radius_size,
            to_params=_sphere_params,
            start=_partial(_round_start, full_ratio=2),
            grids=_partial(_round_grids, height_ratio=_ratio(2.0)),
            joint=JointModel(
                shared=("radius_m", "burial_fraction"),
                steps=(0.5 * _STEP_RADIUS_M, 0.1),
                bounds=_joint_sphere_bounds,
                coarse=_joint_round_coarse,
                view_rows=_joint_sphere_rows,
                to_params=_joint_sphere_params,
                seed=_joint_sphere_seed,
            ),
        ),
        "cone": ShapeModel(
            name="cone",
            columns=("radius_m", "burial_m", "top_ratio", "height_ratio"),
            fitted=("radius_m", "burial_m", "top_radius_m", "height_m"),
            required=("radius_m",),
            dimensions=types.MappingProxyType({"radius_m": (0.4, 1.2, 0.2)}),
            elongation=(10.0, 5.0, 0.0),
            evidence="cone",
            search="exhaustive",
            # radius, burial, top ratio, height ratio
            kernel=lambda dy, dx, c: cone_heights(dy, dx, c[0], c[0] * c[2], c[0] * c[3], c[1]),
            full_height=lambda p: p[:, 0] * p[:, 3],
            params_full_height=_cone_full_of,
            extent=_round_extent,
            size=_radius_size,
            to_params=_cone_params,
            start=_partial(_round_start, full_ratio=CONE_HEIGHT_RATIO),
            grids=_partial(_round_grids, height_ratio=_cone_height_ratio),
            variants=_cone_variants,
            joint=JointModel(
                shared=("radius_m", "burial_fraction", "top_ratio", "height_ratio"),
                steps=(0.5 * _STEP_RADIUS_M, 0.1, 0.1, 0.1),
                bounds=_joint_cone_bounds,
                coarse=_joint_cone_coarse,
                view_rows=_joint_cone_rows,
                to_params=_joint_cone_params,
                seed=_joint_cone_seed,
            ),
        ),
    }
)


# ---------------------------------------------------------------------------
# Clutter shape models (not fitted by default)

# Cuboid (5-D, coordinate descent: half-width, length, axis, burial, height) --


def _cuboid_start(est: Any, step: float, cap: Callable[[str], float]) -> dict[str, float]:
    minor = est.minor_m if np.isfinite(est.minor_m) else est.shadow_width_m
    return {
        "radius_m": min(max(0.5 * minor, step), cap("radius_m")),
        "length_m": min(max(_size(est), 2 * step), cap("length_m")),
        "orientation_deg": est.orientation_deg if np.isfinite(est.orientation_deg) else 0.0,
        "burial_m": 0.0,
        "height_m": min(max(est.height_m, step), cap("height_m")),
    }


def _cuboid_grids(
    start: Mapping[str, float],
    step: float,
    cap: Callable[[str], float],
    *,
    radius_margin: float,
    length_margin: float,
    max_steps: int,
    variants: list[tuple[float, ...]],
) -> dict[str, np.ndarray]:
    grids = _cylinder_grids(
        start,
        step,
        cap,
        radius_margin=radius_margin,
        length_margin=length_margin,
        max_steps=max_steps,
        variants=variants,
    )
    h0 = start["height_m"]
    # A flat top: a burial only lowers the height, so the height is searched instead.
    grids["burial_m"] = np.zeros(1)
    grids["height_m"] = axis(
        max(step, h0 / radius_margin),
        max(min(h0 * radius_margin, cap("height_m")), step),
        step,
        max_steps,
    )
    return grids


def _cuboid_fine(axes: list[np.ndarray], best: np.ndarray, step: float) -> list[np.ndarray]:
    r, length, theta, _b, h = best
    dth = dtheta(step, length)
    return [
        local(axes[0], r, step, lo=step),
        local(axes[1], length, step, lo=2 * step),
        theta + dth * np.arange(-2, 3),
        np.zeros(1),
        local(axes[4], h, step, lo=step),
    ]


def _cuboid_params(p: np.ndarray) -> dict[str, float]:
    """Reported with the length the longer side (a box turned by 90 degrees is the same)."""
    width, length, theta = 2.0 * float(p[0]), float(p[1]), float(p[2])
    if width > length:
        width, length, theta = length, width, theta + 90.0
    return {
        "radius_m": 0.5 * width,  # the half-width: the search's radius axis
        "width_m": width,
        "length_m": length,
        "orientation_deg": theta % 180.0,
        "burial_m": float(p[3]),
        "height_m": float(p[4]),
    }


# Torus lying flat (radius x burial, tube ratios as variants) ----------------

#: Tube radius over outer radius of the torus (tyres: sidewall and tread).
TORUS_TUBE_RATIOS = (0.2, 0.3, 0.4, 0.5)


def _torus_params(p: np.ndarray) -> dict[str, float]:
    return {"radius_m": float(p[0]), "burial_m": float(p[1]), "tube_radius_m": float(p[0] * p[2])}


def _torus_full_of(params: Mapping[str, Any]) -> np.ndarray:
    return 2.0 * np.asarray(params["tube_radius_m"], dtype=np.float64)


# Ellipsoid (5-D, coordinate descent) -----------------------------------------

_ASPECTS = np.array([0.5, 0.65, 0.8, 1.0])
_FLATNESS = np.array([0.3, 0.45, 0.6, 0.8])


def _ellipsoid_start(est: Any, step: float, cap: Callable[[str], float]) -> dict[str, float]:
    size = _size(est)
    radius = max(0.5 * max(size, est.shadow_width_m), step)
    minor = est.minor_m if np.isfinite(est.minor_m) else size
    return {
        "radius_m": min(radius, cap("radius_m")),
        "burial_m": 0.0,
        "orientation_deg": est.orientation_deg if np.isfinite(est.orientation_deg) else 0.0,
        "aspect": float(np.clip(minor / max(size, 1e-6), _ASPECTS[0], 1.0)),
        "flatness": 0.45,
    }


def _ellipsoid_grids(
    start: Mapping[str, float],
    step: float,
    cap: Callable[[str], float],
    *,
    radius_margin: float,
    length_margin: float,
    max_steps: int,
    variants: list[tuple[float, ...]],
) -> dict[str, np.ndarray]:
    radius = _radius_axis(start, step, cap, radius_margin, max_steps)
    top = 2.0 * _FLATNESS[-1] * radius[-1]
    return {
        "radius_m": radius,
        "burial_m": axis(0.0, max(top - 2 * step, 0.0), step, max_steps),
        "orientation_deg": np.arange(0.0, 180.0, 15.0),
        "aspect": _ASPECTS,
        "flatness": _FLATNESS,
    }


def _ellipsoid_fine(axes: list[np.ndarray], best: np.ndarray, step: float) -> list[np.ndarray]:
    r, b, theta, aspect, flat = best
    ratio = 0.05 * np.arange(-2, 3)
    return [
        local(axes[0], r, step, lo=step),
        local(axes[1], b, step, lo=0.0),
        theta + 5.0 * np.arange(-2, 3),
        np.unique(np.clip(aspect + ratio, _ASPECTS[0], 1.0)),
        np.unique(np.clip(flat + ratio, 0.2, 1.0)),
    ]


def _ellipsoid_params(p: np.ndarray) -> dict[str, float]:
    return {
        "radius_m": float(p[0]),
        "burial_m": float(p[1]),
        "orientation_deg": float(p[2] % 180.0),
        "aspect": float(p[3]),
        "flatness": float(p[4]),
    }


def _ellipsoid_full_of(params: Mapping[str, Any]) -> np.ndarray:
    r = np.asarray(params["radius_m"], dtype=np.float64)
    return 2.0 * r * np.asarray(params["flatness"], dtype=np.float64)


#: Highlight elongation does not say which clutter: 1 whatever it is.
_NO_ELONGATION: Triple = (1.0, 2.0, 1.0)

#: Clutter shape models (DESIGN 4.8), by name: read-only, not fitted by default.
#: Each is fitted like a mine shape (same line-of-sight shadows, registration and
#: Hausdorff search) and has ``evidence=None``: it supports no mine class, and when it
#: explains a view's shadow better than the mine shapes it lowers their
#: ``omega_haus`` (the reference distance of :func:`mlo.classify.omega_haus`), which
#: leaves the mass on clutter (see :func:`mlo.classify.classify_contact`,
#: ``clutter_shapes`` and ``clutter_margin_m``). Dimensions are the plausible sizes
#: of each kind of clutter, chosen from common objects (not fitted): they cap the
#: search and give the model's ``omega_par`` (reported, no mass).
#:
#: ``cuboid``
#:     box, crate, block: width, length, height, axis (``cuboid_heights``);
#: ``torus``
#:     tyre lying flat: outer radius, tube ratio (:data:`TORUS_TUBE_RATIOS`);
#: ``long_cylinder``
#:     pipe, log, drum on its side beyond mine lengths (4-15 m): the cylinder kernel;
#: ``rock``
#:     a rounded rock: a lying ellipsoid with its horizontal aspect and flatness searched.
#:     Not a rough one: a noise-perturbed outline has too many parameters for the
#:     search and the noise would fit any shadow.
CLUTTER_SHAPES: Mapping[str, ShapeModel] = types.MappingProxyType(
    {
        "cuboid": ShapeModel(
            name="cuboid",
            columns=("radius_m", "length_m", "orientation_deg", "burial_m", "height_m"),
            fitted=("radius_m", "width_m", "length_m", "orientation_deg", "burial_m", "height_m"),
            required=("radius_m", "length_m", "height_m"),
            dimensions=types.MappingProxyType(
                {
                    "radius_m": (0.2, 0.75, 0.15),
                    "length_m": (0.5, 3.0, 0.5),
                    "height_m": (0.2, 1.2, 0.2),
                }
            ),
            elongation=_NO_ELONGATION,
            evidence=None,
            search="descent",
            kernel=lambda dy, dx, c: cuboid_heights(dy, dx, c[0], c[1], c[2], c[3], c[4]),
            full_height=lambda p: p[:, 4],
            params_full_height=lambda q: np.asarray(q["height_m"], dtype=np.float64),
            extent=_cylinder_extent,
            size=lambda p: p[:, 0] + 0.5 * p[:, 1],
            to_params=_cuboid_params,
            start=_cuboid_start,
            grids=_cuboid_grids,
            starts=_cylinder_starts,
            fine=_cuboid_fine,
        ),
        "torus": ShapeModel(
            name="torus",
            columns=("radius_m", "burial_m", "tube_ratio"),
            fitted=("radius_m", "burial_m", "tube_radius_m"),
            required=("radius_m",),
            dimensions=types.MappingProxyType({"radius_m": (0.25, 0.6, 0.15)}),
            elongation=_NO_ELONGATION,
            evidence=None,
            search="exhaustive",
            kernel=lambda dy, dx, c: torus_heights(dy, dx, c[0], c[0] * c[2], c[1]),
            full_height=lambda p: 2.0 * p[:, 0] * p[:, 2],
            params_full_height=_torus_full_of,
            extent=_round_extent,
            size=_radius_size,
            to_params=_torus_params,
            start=_partial(_round_start, full_ratio=2.0 * TORUS_TUBE_RATIOS[1]),
            grids=_partial(_round_grids, height_ratio=_ratio(2.0 * TORUS_TUBE_RATIOS[-1])),
            variants=lambda _cone_model: [(t,) for t in TORUS_TUBE_RATIOS],
        ),
        "long_cylinder": dataclasses.replace(
            SHAPES["cylinder"],
            name="long_cylinder",
            dimensions=types.MappingProxyType(
                {"radius_m": (0.05, 0.6, 0.1), "length_m": (4.0, 15.0, 1.0)}
            ),
            elongation=_NO_ELONGATION,
            evidence=None,
            joint=None,
        ),
        "rock": ShapeModel(
            name="rock",
            columns=("radius_m", "burial_m", "orientation_deg", "aspect", "flatness"),
            fitted=("radius_m", "burial_m", "orientation_deg", "aspect", "flatness"),
            required=("radius_m",),
            dimensions=types.MappingProxyType({"radius_m": (0.2, 1.5, 0.5)}),
            elongation=_NO_ELONGATION,
            evidence=None,
            search="descent",
            kernel=lambda dy, dx, c: ellipsoid_heights(dy, dx, c[0], c[3], c[4], c[2], c[1]),
            full_height=lambda p: 2.0 * p[:, 0] * p[:, 4],
            params_full_height=_ellipsoid_full_of,
            extent=_round_extent,
            size=_radius_size,
            to_params=_ellipsoid_params,
            start=_ellipsoid_start,
            grids=_ellipsoid_grids,
            starts=_cylinder_starts,  # the axis as found, and turned by 90 degrees
            fine=_ellipsoid_fine,
        ),
    }
)
