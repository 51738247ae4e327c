"""Line-of-sight shadow of a height map (paper section 3.2).

Model: a point source/receiver at ``altitude_m`` above a flat seabed at ground
range 0, isovelocity water (straight rays) and an infinitely thin horizontal
beam, so each ping line (row) is independent. A cell at ground range ``r`` and
height ``h`` is seen along the ray of elevation angle
``atan2(h - altitude_m, r)``; it is in shadow when a nearer cell on the same row
has a larger elevation angle (it sticks out above the ray). That is a running
maximum along range (:func:`numpy.maximum.accumulate`), vectorised over rows and
over any leading batch dimensions: no per-pixel loop.

``atan2`` rather than the tangent ``(h - H) / r`` keeps everything finite at
``r = 0`` (nadir), at ``altitude_m = 0`` and for objects taller than the sonar; it
is monotonic in the tangent for ``r > 0``, so the shadow is the same.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "elevation_angle",
    "line_of_sight_shadow",
    "object_shadow",
    "object_shadow_range_first",
    "shadow_length_flat",
]


def _validate(height_map: np.ndarray, ground_range_m: np.ndarray, altitude_m: float) -> None:
    if height_map.ndim < 2:
        msg = f"height_map must be at least 2-D (..., n_rows, n_cols), got shape {height_map.shape}"
        raise ValueError(msg)
    if not np.all(np.isfinite(height_map)):
        msg = "height_map holds NaN or inf"
        raise ValueError(msg)
    if ground_range_m.shape != (height_map.shape[-1],):
        msg = (
            f"ground_range_m must have shape (n_cols,) = ({height_map.shape[-1]},), "
            f"got {ground_range_m.shape}"
        )
        raise ValueError(msg)
    if not (np.all(np.isfinite(ground_range_m)) and np.all(ground_range_m >= 0)):
        msg = "ground_range_m must be finite and >= 0 (metres from nadir)"
        raise ValueError(msg)
    if ground_range_m.size > 1 and not np.all(np.diff(ground_range_m) > 0):
        msg = "ground_range_m must increase strictly (columns run away from the sonar)"
        raise ValueError(msg)
    if not (np.isfinite(altitude_m) and altitude_m >= 0):
        msg = f"altitude_m must be finite and >= 0, got {altitude_m}"
        raise ValueError(msg)


def elevation_angle(
    height_map: np.ndarray, ground_range_m: np.ndarray, altitude_m: float
) -> np.ndarray:
    """Elevation angle (radians, in [-pi/2, pi/2]) of each cell seen from the sonar.

    Parameters
    ----------
    height_map : ndarray, shape (..., n_rows, n_cols)
        Heights above the seabed, metres.
    ground_range_m : ndarray, shape (n_cols,)
        Ground range of each column, metres.
    altitude_m : float
        Sonar height above the seabed, metres.
    """
    return np.arctan2(np.asarray(height_map, dtype=np.float64) - altitude_m, ground_range_m)


def line_of_sight_shadow(
    height_map: np.ndarray, ground_range_m: np.ndarray, altitude_m: float
) -> np.ndarray:
    """Cells hidden from the sonar by a nearer cell of the same ping line.

    Parameters
    ----------
    height_map : ndarray, shape (..., n_rows, n_cols)
        Heights above the flat seabed (m); leading dimensions are a batch.
    ground_range_m : array_like, shape (n_cols,)
        Ground range (m) of each column, increasing strictly, >= 0.
    altitude_m : float
        Sonar altitude above the seabed (m), >= 0.

    Returns
    -------
    ndarray of bool, shape of ``height_map``
        True where the cell is occluded (in shadow). Cells on the object's own far
        side that the ray cannot reach are in shadow too.

    Notes
    -----
    Cost is O(cells): one ``arctan2`` and one running maximum per cell. A cell ties
    with the running maximum only on grazing rays; it is lit then (strict ``<``),
    so a flat seabed casts no shadow.
    """
    heights = np.asarray(height_map, dtype=np.float64)
    ground = np.asarray(ground_range_m, dtype=np.float64)
    _validate(heights, ground, float(altitude_m))
    angle = elevation_angle(heights, ground, float(altitude_m))
    running = np.maximum.accumulate(angle, axis=-1)
    shadow = np.zeros(angle.shape, dtype=bool)
    # Cell j is shadowed by the maximum over cells 0..j-1 (exclusive of itself).
    shadow[..., 1:] = angle[..., 1:] < running[..., :-1]
    return shadow


def object_shadow(
    window_heights: np.ndarray,
    col0: int,
    ground_range_m: np.ndarray,
    altitude_m: float,
    *,
    check_input: bool = True,
) -> np.ndarray:
    """Shadow of an object that occupies only a window of columns of a flat seabed.

    Equal to :func:`line_of_sight_shadow` of the full height map (zeros outside
    the window) but costs O(window) for the elevation angles and the running
    maximum: beyond the window the seabed is flat, so a cell there is in shadow
    exactly when its flat-seabed elevation angle is below the running maximum at
    the window's last column; before the window nothing casts a shadow.

    Parameters
    ----------
    window_heights : ndarray, shape (..., n_rows, w)
        Heights (m) of columns ``col0 .. col0 + w - 1``; 0 elsewhere.
    col0 : int
        First column of the window, ``0 <= col0`` and ``col0 + w <= n_cols``.
    ground_range_m : ndarray, shape (n_cols,)
        Ground range of every column of the full grid, increasing strictly, >= 0.
    altitude_m : float
        Sonar altitude (m), >= 0.
    check_input : bool, default True
        Validate the arrays (finite heights, increasing ranges); the classifier's
        inner loop, which builds them itself, turns it off.

    Returns
    -------
    ndarray of bool, shape (..., n_rows, n_cols)
    """
    win = np.asarray(window_heights)
    if win.ndim < 2:
        msg = f"window_heights must be at least 2-D (..., n_rows, w), got shape {win.shape}"
        raise ValueError(msg)
    out = object_shadow_range_first(
        np.moveaxis(win, -1, 0), col0, ground_range_m, altitude_m, check_input=check_input
    )
    return np.moveaxis(out, 0, -1)


def object_shadow_range_first(
    window_heights: np.ndarray,
    col0: int,
    ground_range_m: np.ndarray,
    altitude_m: float,
    *,
    check_input: bool = True,
) -> np.ndarray:
    """:func:`object_shadow` with range as the *first* axis (the classifier's layout).

    Parameters
    ----------
    window_heights : ndarray, shape (w, ...)
        Heights (m) of columns ``col0 .. col0 + w - 1`` (first axis), any trailing
        batch/row axes.
    col0, ground_range_m, altitude_m, check_input
        As :func:`object_shadow`.

    Returns
    -------
    ndarray of bool, shape (n_cols, ...)

    Notes
    -----
    The running maximum is a loop over the ``w`` range columns, each step one
    vectorised ``maximum`` over every ping line of every candidate. Measured on
    (64 candidates x 40 rows x 60 columns) float32 batches it is 5x faster than
    ``np.maximum.accumulate`` along the last axis (the ufunc accumulate is not
    vectorised across the other axes). Elevation is the tangent ``(h - H) / r``
    when every ground range is > 0 (a division is cheaper than ``arctan2`` and
    monotonic in the same way); ``arctan2`` otherwise (nadir in the grid).
    """
    win = np.asarray(window_heights)
    ground = np.asarray(ground_range_m)
    width = win.shape[0]
    if not (col0 >= 0 and col0 + width <= ground.size):
        msg = f"window [{col0}, {col0 + width}) does not fit in {ground.size} columns"
        raise ValueError(msg)
    dtype = np.result_type(win.dtype, np.float32)
    ground = ground.astype(dtype)
    if check_input:
        _validate(np.moveaxis(win, 0, -1), ground[col0 : col0 + width], float(altitude_m))
    alt = dtype.type(altitude_m)
    extra = (1,) * (win.ndim - 1)
    if ground[col0] > 0:
        angle = (win.astype(dtype) - alt) / ground[col0 : col0 + width].reshape(-1, *extra)
        beyond = -alt / ground[col0 + width :]
    else:
        angle = np.arctan2(win.astype(dtype) - alt, ground[col0 : col0 + width].reshape(-1, *extra))
        beyond = np.arctan2(-alt, ground[col0 + width :])
    out = np.zeros((ground.size, *win.shape[1:]), dtype=bool)
    running = angle[0].copy()
    for j in range(1, width):
        np.less(angle[j], running, out=out[col0 + j])
        np.maximum(running, angle[j], out=running)
    out[col0 + width :] = beyond.reshape(-1, *extra) < running
    return out


def shadow_length_flat(height_m: float, ground_range_m: float, altitude_m: float) -> float:
    """Analytic shadow length (m) behind a thin wall of height ``height_m`` at ``ground_range_m``.

    Similar triangles: ``L = h * r / (H - h)``; infinite when the wall reaches the
    sonar's altitude (``h >= H``).
    """
    if height_m >= altitude_m:
        return float("inf")
    return float(height_m * ground_range_m / (altitude_m - height_m))
