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
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "CONE_HEIGHT_RATIO",
    "CONE_TOP_RATIO",
    "cone_height",
    "cone_heights",
    "cylinder_height",
    "cylinder_heights",
    "grid_m",
    "sphere_height",
    "sphere_heights",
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


def _default_center(shape: tuple[int, int]) -> tuple[float, float]:
    return ((shape[0] - 1) / 2.0, (shape[1] - 1) / 2.0)
