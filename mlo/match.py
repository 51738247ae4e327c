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
:class:`ShadowMatcher` holds the real shadow: its perimeter points and the
Euclidean distance transform of its perimeter
(:func:`scipy.ndimage.distance_transform_edt` with ``sampling=(pixel_along_m,
pixel_across_m)``). For a batch of candidates, ``h(V, Y)`` is then a lookup of the
distance map at every synthetic perimeter pixel: O(points), vectorised over the
batch. ``h(V, Y)`` is a lower bound of ``H``, so candidates are visited in
increasing order of it and the visit stops as soon as it exceeds the best ``H``
so far (*early abandonment*: every remaining candidate is worse). For the
survivors a second bound, the distance from the real perimeter's 8 extreme points
(in the directions of the axes and diagonals) to the synthetic perimeter, abandons
most of the rest for 8 x ``|V|`` distances; ``h(Y, V)`` is then computed with the
best so far as an upper bound (a real point with no synthetic point that near
abandons the candidate).

The visit (order, bounds, ``h(Y, V)``) is one loop compiled by numba
(:func:`_visit_source`): per candidate it is a few hundred point pairs, where a k-d
tree of the synthetic perimeter (as before) and the numpy calls around it cost ten
times the arithmetic. ``h(Y, V)`` is the exact maximum over real points of the
minimum over synthetic points of the squared distance (the k-d tree's sums, so the
same distances), with the early break of Taha and Hanbury (2015): a real point stops
as soon as a synthetic point is nearer than the running maximum. Callers that have
the perimeters already (the classifier's compiled shadows) use
:meth:`ShadowMatcher.match_points`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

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
        d_yv = float(_nearest_kernel()(self.points_m, synth_pts).mean())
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
        if self.empty or n == 0:
            return _nothing(n, best_m)
        kk, rr, cc = np.nonzero(perimeter(masks))  # every candidate's perimeter, grouped by k
        pts = np.column_stack([rr * self.sampling[0], cc * self.sampling[1]])
        starts = np.searchsorted(kk, np.arange(n + 1))
        # h(V, Y) per candidate: the distance map's maximum over its perimeter pixels.
        lower = np.full(n, np.inf)  # an empty synthetic shadow matches nothing
        filled = starts[1:] > starts[:-1]
        if kk.size:
            per_pixel = self.distance_map_m[rr, cc]
            lower[filled] = np.maximum.reduceat(per_pixel, starts[:-1][filled])
        return self.match_points(
            lower, starts, pts, best_m=best_m, early_abandon=early_abandon, tolerance_m=tolerance_m
        )

    def match_points(
        self,
        lower_m: np.ndarray,
        starts: np.ndarray,
        points_m: np.ndarray,
        *,
        best_m: float = np.inf,
        early_abandon: bool = True,
        tolerance_m: float = 1e-9,
    ) -> MatchResult:
        """:meth:`match` of candidates whose perimeters and lower bounds are already known.

        Parameters
        ----------
        lower_m : ndarray, shape (n,)
            ``h(V, Y)`` of each candidate (the distance map's maximum over its
            perimeter), inf for an empty synthetic shadow.
        starts : ndarray of int, shape (n + 1,)
            Candidate ``k``'s perimeter points are ``points_m[starts[k]:starts[k + 1]]``.
        points_m : ndarray, shape (m, 2)
            Synthetic perimeter points, metres (pixel index times the sampling).
        best_m, early_abandon, tolerance_m
            As :meth:`match`.

        Returns
        -------
        MatchResult
        """
        n = len(lower_m)
        if self.empty or n == 0:
            return _nothing(n, best_m)
        lower = np.ascontiguousarray(lower_m, dtype=np.float64)
        dist, abandoned, best, completed = _visit_kernel()(
            lower,
            np.ascontiguousarray(starts, dtype=np.int64),
            np.ascontiguousarray(points_m, dtype=np.float64).reshape(-1, 2),
            self.points_m,
            self.key_points_m,
            float(best_m),
            bool(early_abandon),
            float(tolerance_m),
        )
        return MatchResult(dist, lower, abandoned, float(best), int(completed))


def _nothing(n: int, best_m: float) -> MatchResult:
    """The result when nothing can be compared (no real perimeter, or no candidate)."""
    return MatchResult(np.full(n, np.inf), np.full(n, np.inf), np.zeros(n, bool), float(best_m))


def _visit_source(lower, starts, pts, real, keys, best, early_abandon, tol):  # pragma: no cover
    """Visit candidates by increasing lower bound (compiled by :func:`_visit_kernel`).

    The loop of :meth:`ShadowMatcher.match`: stop when the lower bound exceeds the
    best so far plus ``tol`` (every later candidate is abandoned), abandon a
    candidate whose key-point bound exceeds it, then ``h(Y, V)`` with that bound (a
    real point with no synthetic point nearer than the bound abandons it). Returns
    ``(distances, abandoned, best, completed)``.
    """
    n = lower.size
    dist = np.full(n, np.inf)
    abandoned = np.zeros(n, np.bool_)
    order = np.argsort(lower, kind="mergesort")  # stable, as numpy's "stable"
    completed = 0
    for pos in range(n):
        k = order[pos]
        low = lower[k]
        if not math.isfinite(low):
            break
        if early_abandon and low > best + tol:
            # Sorted by the lower bound: every remaining candidate is worse too.
            for q in range(pos, n):
                abandoned[order[q]] = math.isfinite(lower[order[q]])
            break
        s0, s1 = starts[k], starts[k + 1]
        bound = best + tol if early_abandon and math.isfinite(best) else math.inf
        if math.isfinite(bound):
            key_sq = 0.0
            for a in range(keys.shape[0]):
                near = math.inf
                for v in range(s0, s1):
                    d0 = keys[a, 0] - pts[v, 0]
                    d1 = keys[a, 1] - pts[v, 1]
                    s = d0 * d0 + d1 * d1
                    near = min(near, s)
                key_sq = max(key_sq, near)
            if math.sqrt(key_sq) > bound:
                abandoned[k] = True
                continue
        completed += 1
        bound_sq = bound * bound
        worst = 0.0  # running max over real points of the squared nearest distance
        lost = False
        for a in range(real.shape[0]):
            near = math.inf
            for v in range(s0, s1):
                d0 = real[a, 0] - pts[v, 0]
                d1 = real[a, 1] - pts[v, 1]
                s = d0 * d0 + d1 * d1
                if s < near:
                    near = s
                    if near <= worst:
                        break  # this real point cannot raise the maximum
            if near > worst:
                if near >= bound_sq:  # no synthetic point within the bound
                    lost = True
                    break
                worst = near
        if lost:
            abandoned[k] = True
            continue
        dist[k] = max(low, math.sqrt(worst))
        best = min(best, dist[k])
    return dist, abandoned, best, completed


def _nearest_source(a, b):  # pragma: no cover - runs compiled (numba)
    """Distance from each point of ``a`` (n, 2) to the nearest of ``b`` (m, 2), exhaustively.

    The k-d tree's sums (``d0 * d0 + d1 * d1``, square root of the least), so the
    same distances; compiled by :func:`_nearest_kernel`.
    """
    out = np.empty(a.shape[0])
    for i in range(a.shape[0]):
        near = math.inf
        for j in range(b.shape[0]):
            d0 = a[i, 0] - b[j, 0]
            d1 = a[i, 1] - b[j, 1]
            near = min(near, d0 * d0 + d1 * d1)
        out[i] = math.sqrt(near)
    return out


@functools.cache
def _nearest_kernel() -> Any:
    """:func:`_nearest_source` compiled by numba (a few hundred points: no tree to build)."""
    import numba

    return numba.njit(cache=True, nogil=True)(_nearest_source)


@functools.cache
def _visit_kernel() -> Any:
    """:func:`_visit_source` compiled by numba, on first use (importing numba takes ~1 s).

    numba because the visit is a loop over candidates with a few hundred point pairs
    each: a k-d tree per candidate and the numpy calls around it cost ~50 us, the
    compiled loop a few. ``cache=True`` keeps the machine code beside the module.
    """
    import numba

    return numba.njit(cache=True, nogil=True)(_visit_source)
