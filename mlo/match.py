"""Hausdorff matching of shadow perimeters (paper section 3.3).

Variant
-------
The paper's eq. (1): the *symmetric* Hausdorff distance
``H(Y, V) = max(h(Y, V), h(V, Y))`` with the directed distance
``h(A, B) = max_{a in A} min_{b in B} ||a - b||``, between the sets of
*perimeter pixels* (pixel centres) of the real shadow ``Y`` and of a synthetic
shadow ``V``. Distances are Euclidean in metres on the anisotropic pixel grid
(rows ``pixel_along_m``, columns ``pixel_across_m``). No partial / ranked variant
is used: the maximum, as in the paper.

A perimeter pixel is a mask pixel with at least one 4-neighbour outside the
mask; the image border counts as outside, so a shadow cut by the snippet edge
has a perimeter along the edge (for the real and the synthetic shadow alike).
This is ``skimage.segmentation.find_boundaries(mask, mode="inner")`` for masks
that do not touch the border; it is computed here with array shifts so that a
whole batch of masks is handled in one vectorised call.

Speed
-----
:class:`ShadowMatcher` holds the real shadow: its perimeter points, a k-d tree of
them and the Euclidean distance transform of its perimeter
(:func:`scipy.ndimage.distance_transform_edt` with ``sampling=(pixel_along_m,
pixel_across_m)``). For a batch of candidates, ``h(V, Y)`` is then a lookup of the
distance map at every synthetic perimeter pixel: O(points), vectorised over the
batch. ``h(V, Y)`` is a lower bound of ``H``, so candidates are visited in
increasing order of it and the visit stops as soon as it exceeds the best ``H``
so far (*early abandonment*: every remaining candidate is worse). For the
survivors a second bound, the distance from the real perimeter's 8 extreme points
(in the directions of the axes and diagonals) to the synthetic perimeter, abandons
most of the rest for 8 x ``|V|`` distances; ``h(Y, V)`` then comes from a k-d
tree of the synthetic perimeter queried with ``distance_upper_bound`` = best so
far (a real point with no synthetic point that near also abandons the candidate).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree

__all__ = [
    "MatchResult",
    "ShadowMatcher",
    "directed_hausdorff_map",
    "hausdorff",
    "perimeter",
    "perimeter_points",
]


def perimeter(mask: np.ndarray) -> np.ndarray:
    """Perimeter pixels of a mask or of a batch of masks.

    Parameters
    ----------
    mask : ndarray of bool, shape (..., n_rows, n_cols)

    Returns
    -------
    ndarray of bool, same shape
        Mask pixels with a 4-neighbour outside the mask (the border is outside).
    """
    m = np.asarray(mask, dtype=bool)
    if m.ndim < 2:
        msg = f"mask must be at least 2-D (..., n_rows, n_cols), got shape {m.shape}"
        raise ValueError(msg)
    interior = m.copy()
    interior[..., 0, :] = False
    interior[..., -1, :] = False
    interior[..., :, 0] = False
    interior[..., :, -1] = False
    interior[..., 1:, :] &= m[..., :-1, :]
    interior[..., :-1, :] &= m[..., 1:, :]
    interior[..., :, 1:] &= m[..., :, :-1]
    interior[..., :, :-1] &= m[..., :, 1:]
    return m & ~interior


def perimeter_points(mask: np.ndarray, *, sampling: tuple[float, float] = (1.0, 1.0)) -> np.ndarray:
    """Coordinates of the perimeter pixels of a 2-D mask.

    Parameters
    ----------
    mask : ndarray of bool, shape (n_rows, n_cols)
    sampling : (float, float), default (1, 1)
        Pixel size along rows and columns; use ``(pixel_along_m, pixel_across_m)``
        for metres.

    Returns
    -------
    ndarray, shape (n_points, 2), float64
        ``(row, col)`` coordinates times ``sampling``.
    """
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 2:
        msg = f"mask must be 2-D, got shape {m.shape}"
        raise ValueError(msg)
    return np.argwhere(perimeter(m)) * np.asarray(sampling, dtype=np.float64)


def hausdorff(a_points: np.ndarray, b_points: np.ndarray) -> float:
    """Symmetric Hausdorff distance (paper eq. 1) between two point sets.

    Parameters
    ----------
    a_points, b_points : ndarray, shape (n, 2) and (m, 2)
        Point coordinates in consistent units (e.g. metres from
        :func:`perimeter_points`).

    Returns
    -------
    float
        ``max(h(A, B), h(B, A))``; 0 when both sets are empty, inf when exactly one is
        (the convention of :func:`skimage.metrics.hausdorff_distance`).
    """
    a = np.asarray(a_points, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b_points, dtype=np.float64).reshape(-1, 2)
    if len(a) == 0 and len(b) == 0:
        return 0.0
    if len(a) == 0 or len(b) == 0:
        return float("inf")
    d_ab = cKDTree(b).query(a)[0].max()
    d_ba = cKDTree(a).query(b)[0].max()
    return float(max(d_ab, d_ba))


def directed_hausdorff_map(distance_map: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """Directed Hausdorff distance from each mask's pixels to the set a distance map measures.

    Parameters
    ----------
    distance_map : ndarray, shape (n_rows, n_cols)
        Distance of every pixel to the target set (e.g. a perimeter's distance transform).
    masks : ndarray of bool, shape (..., n_rows, n_cols)
        Source point sets (e.g. synthetic perimeters).

    Returns
    -------
    ndarray, shape (...)
        ``max`` of the distance map over each mask; ``-inf`` for an empty mask.
    """
    return np.where(masks, distance_map, -np.inf).max(axis=(-2, -1))


@dataclass
class MatchResult:
    """Distances of a batch of candidates to the real shadow.

    Attributes
    ----------
    distance_m : ndarray, shape (n,)
        Symmetric Hausdorff distance (m); inf for abandoned candidates and for empty
        synthetic shadows.
    lower_bound_m : ndarray, shape (n,)
        ``h(V, Y)``, the cheap lower bound computed for every candidate.
    abandoned : ndarray of bool, shape (n,)
        Candidates whose distance was not completed because they could no longer
        beat the best so far.
    best_m : float
        Best distance after this batch (input ``best`` if nothing beat it).
    """

    distance_m: np.ndarray
    lower_bound_m: np.ndarray
    abandoned: np.ndarray
    best_m: float
    n_completed: int = field(default=0)


class ShadowMatcher:
    """The real shadow, prepared for many Hausdorff comparisons.

    Parameters
    ----------
    real_mask : ndarray of bool, shape (n_rows, n_cols)
        The contact's extracted shadow.
    pixel_along_m, pixel_across_m : float
        Pixel size along rows and columns, metres.

    Attributes
    ----------
    points_m : ndarray, shape (p, 2)
        Real perimeter points in metres.
    distance_map_m : ndarray, shape (n_rows, n_cols)
        Distance (m) of every pixel to the nearest real perimeter pixel.
    """

    def __init__(self, real_mask: np.ndarray, pixel_along_m: float, pixel_across_m: float):
        mask = np.asarray(real_mask, dtype=bool)
        if mask.ndim != 2:
            msg = f"real_mask must be 2-D, got shape {mask.shape}"
            raise ValueError(msg)
        for name, value in (("pixel_along_m", pixel_along_m), ("pixel_across_m", pixel_across_m)):
            if not (np.isfinite(value) and value > 0):
                msg = f"{name} must be a finite positive number of metres, got {value}"
                raise ValueError(msg)
        self.shape = mask.shape
        self.sampling = (float(pixel_along_m), float(pixel_across_m))
        self.perimeter = perimeter(mask)
        self.points_m = np.argwhere(self.perimeter) * np.asarray(self.sampling)
        self.empty = len(self.points_m) == 0
        if self.empty:
            self.distance_map_m = np.full(mask.shape, np.inf)
        else:
            self.distance_map_m = distance_transform_edt(~self.perimeter, sampling=self.sampling)
        # Extreme real points in 8 directions: their distances to a synthetic perimeter
        # bound h(Y, V) from below at the cost of 8 x |V| distances.
        if self.empty:
            self.key_points_m = self.points_m
        else:
            y, x = self.points_m[:, 0], self.points_m[:, 1]
            dirs = (y, -y, x, -x, y + x, y - x, x - y, -x - y)
            keys = np.unique([int(np.argmax(d)) for d in dirs])
            self.key_points_m = self.points_m[keys]

    def distance(self, synthetic_mask: np.ndarray) -> float:
        """Symmetric Hausdorff distance (m) of one synthetic shadow, without abandonment."""
        return float(
            self.match(np.asarray(synthetic_mask)[None], early_abandon=False).distance_m[0]
        )

    def mean_distance(self, synthetic_mask: np.ndarray) -> float:
        """Modified Hausdorff distance (Dubuisson and Jain, 1994), metres.

        ``max(mean_v d(v, Y), mean_y d(y, V))``: the mean instead of the maximum of
        the nearest-neighbour distances, so one stray pixel does not dominate it. Not
        the search criterion (that is eq. 1, :meth:`match`); used to compare the
        classes' best fits. inf if either perimeter is empty.
        """
        per = perimeter(np.asarray(synthetic_mask, dtype=bool))
        if self.empty or not per.any():
            return float("inf")
        synth_pts = np.argwhere(per) * np.asarray(self.sampling)
        d_vy = float(self.distance_map_m[per].mean())
        d_yv = float(cKDTree(synth_pts).query(self.points_m)[0].mean())
        return max(d_vy, d_yv)

    def match(
        self,
        synthetic_masks: np.ndarray,
        *,
        best_m: float = np.inf,
        early_abandon: bool = True,
        tolerance_m: float = 1e-9,
    ) -> MatchResult:
        """Hausdorff distances of a batch of synthetic shadows, with early abandonment.

        Parameters
        ----------
        synthetic_masks : ndarray of bool, shape (n, n_rows, n_cols)
        best_m : float, default inf
            Best distance found before this batch.
        early_abandon : bool, default True
            Stop a candidate as soon as it cannot come within ``tolerance_m`` of the best
            so far (ties are kept, for the tie-break on dimensions). False computes
            every distance exactly.
        tolerance_m : float, default 1e-9
            Distances within this of the best count as ties.

        Returns
        -------
        MatchResult
        """
        masks = np.asarray(synthetic_masks, dtype=bool)
        if masks.ndim != 3 or masks.shape[1:] != self.shape:
            msg = (
                f"synthetic_masks must have shape (n, {self.shape[0]}, {self.shape[1]}), "
                f"got {masks.shape}"
            )
            raise ValueError(msg)
        n = masks.shape[0]
        dist = np.full(n, np.inf)
        abandoned = np.zeros(n, dtype=bool)
        if self.empty or n == 0:
            return MatchResult(dist, np.full(n, np.inf), abandoned, float(best_m))
        kk, rr, cc = np.nonzero(perimeter(masks))  # every candidate's perimeter, grouped by k
        pts = np.column_stack([rr * self.sampling[0], cc * self.sampling[1]])
        starts = np.searchsorted(kk, np.arange(n + 1))
        # h(V, Y) per candidate: the distance map's maximum over its perimeter pixels.
        lower = np.full(n, np.inf)  # an empty synthetic shadow matches nothing
        filled = starts[1:] > starts[:-1]
        if kk.size:
            per_pixel = self.distance_map_m[rr, cc]
            lower[filled] = np.maximum.reduceat(per_pixel, starts[:-1][filled])
        best = float(best_m)
        completed = 0
        order = np.argsort(lower, kind="stable")
        for pos, k in enumerate(order):
            if not np.isfinite(lower[k]):
                break
            if early_abandon and lower[k] > best + tolerance_m:
                # Sorted by the lower bound: every remaining candidate is worse too.
                rest = order[pos:]
                abandoned[rest] = np.isfinite(lower[rest])
                break
            synth_pts = pts[starts[k] : starts[k + 1]]
            bound = best + tolerance_m if early_abandon and np.isfinite(best) else np.inf
            if np.isfinite(bound):
                diff = self.key_points_m[:, None, :] - synth_pts[None, :, :]
                key_d = np.sqrt((diff * diff).sum(axis=2).min(axis=1).max())
                if key_d > bound:
                    abandoned[k] = True
                    continue
            d, _ = cKDTree(synth_pts).query(self.points_m, distance_upper_bound=bound)
            completed += 1
            if not np.all(np.isfinite(d)):
                abandoned[k] = True
                continue
            dist[k] = max(lower[k], float(d.max()))
            best = min(best, dist[k])
        return MatchResult(dist, lower, abandoned, best, completed)
