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

__all__ = ["elevation_angle", "line_of_sight_shadow", "shadow_length_flat"]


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


def shadow_length_flat(height_m: float, ground_range_m: float, altitude_m: float) -> float:
    """Analytic shadow length (m) behind a thin wall of height ``height_m`` at ``ground_range_m``.

    Similar triangles: ``L = h * r / (H - h)``; infinite when the wall reaches the
    sonar's altitude (``h >= H``).
    """
    if height_m >= altitude_m:
        return float("inf")
    return float(height_m * ground_range_m / (altitude_m - height_m))
