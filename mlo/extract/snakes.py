"""Cooperating statistical snakes on one snippet (numpy kernel).

Representation
--------------
Both contours live on the same ping lines (rows ``r0 <= r < r1``, the shared along-track
extent). On each row the highlight is the interval of columns ``[h0, h1)`` and the shadow
the interval ``[s0, s1)`` behind it, with ``h0 <= h1 <= s0 <= h1 + gap`` and ``s0 < s1``:
the shadow lies directly behind the highlight in range and spans the same rows. This is
the highlight-shadow constraint of the cooperating snakes built into the parametrisation
(a line-of-sight shadow is one interval per ping line, so nothing is lost for the
objects we look for). The closed contour of each region is the polygon through its row
boundaries; masks and perimeters follow from the intervals.

Energy
------
The background is modelled, with the two objects' regions, as three homogeneous regions
with Gamma speckle; the statistical snake criterion of Chesnaud, Réfrégier and Boulet
(IEEE PAMI 1999) for that law, summed over the three regions, is::

    J = N_h log(m_h) + N_s log(m_s) + N_b log(m_b)
        + smooth * sum_rows (|dh0| + |dh1| + |ds0| + |ds1|)

with N the pixel count and m the mean intensity of each region (background = every
valid pixel of the snippet outside both), and a small first-difference penalty on the
boundaries. Region sums come from per-row cumulative sums, so any move is scored in O(1).

Optimisation
------------
Greedy descent. Each step scores, for every active row at once (vectorised), moves of
each boundary by +-1 and +-2 columns and of the highlight/shadow interface (``h1`` and
``s0`` together), keeps each row's best improving move, and applies them to the even
rows then the odd rows (the smoothness term couples neighbours, as in a coding scheme).
Moves of the shared row extent (grow or shrink ``r0``/``r1`` by one row, a new row copying
its neighbour's intervals) are scored exactly and applied when they lower J. A step whose
combined moves do not lower the exact J is replaced by its single best move.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from types import ModuleType
from typing import NamedTuple

import numpy as np
from skimage import measure

__all__ = [
    "SnakeState",
    "cooperating_snakes",
    "init_from_masks",
    "mask_contour",
    "shadow_rows",
    "state_masks",
]


@dataclass
class SnakeState:
    """Row intervals of the two contours (columns half-open), rows ``r0 <= r < r1`` active.

    ``sr0``, ``sr1``: the shadow's own rows ``sr0 <= r < sr1`` when it has its own
    along-track extent (:func:`shadow_rows`); None = the shared extent.
    """

    r0: int
    r1: int
    h0: np.ndarray
    h1: np.ndarray
    s0: np.ndarray
    s1: np.ndarray
    sr0: int | None = None
    sr1: int | None = None

    def copy(self) -> SnakeState:
        return SnakeState(
            self.r0,
            self.r1,
            self.h0.copy(),
            self.h1.copy(),
            self.s0.copy(),
            self.s1.copy(),
            self.sr0,
            self.sr1,
        )

    def shadow_extent(self) -> tuple[int, int]:
        """Rows ``(first, last + 1)`` of the shadow."""
        if self.sr0 is None or self.sr1 is None:
            return self.r0, self.r1
        return self.sr0, self.sr1


def state_masks(state: SnakeState, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Highlight and shadow masks (bool, ``shape``) of a state.

    Parameters
    ----------
    state : SnakeState
    shape : (int, int)
        Snippet shape (rows, columns).

    Returns
    -------
    highlight, shadow : ndarray of bool, shape ``shape``
    """
    cols = np.arange(shape[1])[None, :]
    active = np.zeros(shape[0], dtype=bool)
    active[state.r0 : state.r1] = True
    s_active = np.zeros(shape[0], dtype=bool)
    a, b = state.shadow_extent()
    s_active[a:b] = True
    hm = (cols >= state.h0[:, None]) & (cols < state.h1[:, None]) & active[:, None]
    sm = (cols >= state.s0[:, None]) & (cols < state.s1[:, None]) & s_active[:, None]
    return hm, sm


def mask_contour(mask: np.ndarray) -> np.ndarray:
    """Closed perimeter (n, 2) of (row, col) of the largest region of ``mask``.

    The iso-contour at level 0.5 of the zero-padded mask (skimage.measure.find_contours),
    so it runs along pixel edges' midpoints and is closed (first point = last point).
    Empty mask -> shape (0, 2).

    Parameters
    ----------
    mask : ndarray of bool, shape (n_rows, n_cols)

    Returns
    -------
    ndarray, shape (n, 2)
        (row, col) points, pixels of ``mask``'s frame.
    """
    if not mask.any():
        return np.empty((0, 2))
    # The mask's bounding box, padded: the same contours, shifted (marching squares
    # scans it in the same order), without the empty rest of the snippet.
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    box = mask[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    padded = np.pad(box.astype(np.float32), 1)
    contours = measure.find_contours(padded, 0.5)
    best = max(contours, key=len)
    return best + np.array([rows[0] - 1.0, cols[0] - 1.0])


def init_from_masks(highlight: np.ndarray, shadow: np.ndarray, *, gap_px: int) -> SnakeState | None:
    """Initial intervals from (MRF) masks; None if they share no row.

    Rows of the shared extent lacking either region get intervals interpolated from
    their neighbours. For a shadow whose echo is lost, ``highlight`` may be the strip
    of seabed just before it (a ``"shadow_only"`` candidate of
    :func:`mlo.detect.find_pairs`): the descent then shrinks the highlight to what is
    brighter than the seabed there, possibly to nothing (``h0 == h1`` on every row is
    a valid state), while the shadow snake converges on its own statistics.

    Parameters
    ----------
    highlight, shadow : ndarray of bool, shape (n_rows, n_cols)
        MRF masks in the snippet frame.
    gap_px : int
        Largest range gap between the highlight's far edge and the shadow's near edge.

    Returns
    -------
    SnakeState or None
    """
    n_rows, n_cols = highlight.shape
    hrows = highlight.any(axis=1)
    srows = shadow.any(axis=1)
    both = np.flatnonzero(hrows & srows)
    if both.size == 0:
        return None
    r0 = int(both[0])
    r1 = int(both[-1]) + 1
    # Only the columns holding either mask matter; their own numbers are kept.
    used = np.flatnonzero(highlight.any(axis=0) | shadow.any(axis=0))
    lo, hi = int(used[0]), int(used[-1]) + 1
    highlight, shadow = highlight[:, lo:hi], shadow[:, lo:hi]
    cols = np.arange(lo, hi)
    big = n_cols + 1
    h0 = np.where(highlight, cols, big).min(axis=1)
    h1 = np.where(highlight, cols + 1, -1).max(axis=1)
    # The shadow on a row starts at the first shadow pixel behind the highlight's near edge.
    behind = shadow & (cols[None, :] >= h0[:, None])
    s0 = np.where(behind, cols, big).min(axis=1)
    s1 = np.where(behind, cols + 1, -1).max(axis=1)
    rows = np.arange(n_rows)
    ok = hrows & behind.any(axis=1)
    if not ok.any():
        return None
    out = []
    for arr in (h0, h1, s0, s1):
        out.append(np.rint(np.interp(rows, rows[ok], arr[ok])).astype(np.int64))
    h0, h1, s0, s1 = out
    h1 = np.maximum(h1, h0)
    s0 = np.clip(s0, h1, h1 + gap_px)
    s1 = np.clip(np.maximum(s1, s0 + 1), 0, n_cols)
    s0 = np.minimum(s0, s1 - 1)
    h1 = np.minimum(h1, s0)
    h0 = np.minimum(h0, h1)
    return SnakeState(r0, r1, h0, h1, s0, s1)


def _xlogm(n, s):
    """N log(mean) with 0 for empty regions (and means floored at 1e-12)."""
    if np.ndim(n) == 0 and np.ndim(s) == 0:
        # Scalar fast path (the row-extent trials): math.log, no array round trip.
        n = float(n)
        return n * math.log(max(float(s) / n, 1e-12)) if n > 0 else 0.0
    n = np.asarray(n, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)
    mean = np.maximum(s / np.maximum(n, 1.0), 1e-12)
    return np.where(n > 0, n * np.log(mean), 0.0)


class _Energy:
    """Region sums from per-row cumulative sums of the snippet (NaN excluded)."""

    def __init__(self, image: np.ndarray, smooth: float, pressure: float = 0.0) -> None:
        valid = np.isfinite(image)
        x = np.where(valid, image, 0.0).astype(np.float64)
        n_rows, n_cols = x.shape
        self.P = np.zeros((n_rows, n_cols + 1))
        self.Q = np.zeros((n_rows, n_cols + 1))
        np.cumsum(x, axis=1, out=self.P[:, 1:])
        np.cumsum(valid, axis=1, out=self.Q[:, 1:])
        self.total_s = float(self.P[:, -1].sum())
        self.total_n = float(self.Q[:, -1].sum())
        self.smooth = smooth
        self.pressure = pressure
        self.rows = np.arange(n_rows)

    def row_sums(self, r, a, b):
        # Moves are scored before their validity mask is applied: clip so that an
        # out-of-range candidate reads a harmless (and then discarded) value.
        n = self.P.shape[1] - 1
        a = np.minimum(np.maximum(a, 0), n)
        b = np.minimum(np.maximum(b, 0), n)
        return self.P[r, b] - self.P[r, a], self.Q[r, b] - self.Q[r, a]

    def totals(self, st: SnakeState) -> tuple[float, float, float, float]:
        r = self.rows[st.r0 : st.r1]
        sh, nh = self.row_sums(r, st.h0[r], st.h1[r])
        ss, ns = self.row_sums(r, st.s0[r], st.s1[r])
        return float(sh.sum()), float(nh.sum()), float(ss.sum()), float(ns.sum())

    def j_of(self, sh, nh, ss, ns):
        sb = self.total_s - sh - ss
        nb = self.total_n - nh - ns
        j = _xlogm(nh, sh) + _xlogm(ns, ss) + _xlogm(nb, sb)
        if not self.pressure:
            return j
        # The balloon pushes only a dark shadow (full at a shadow/background mean ratio
        # of 0.2, none from 0.7): a faint "shadow" must not be inflated along the seabed.
        if np.ndim(ss) == 0 and np.ndim(ns) == 0 and np.ndim(sb) == 0:
            # Scalar fast path (the row-extent trials, energies): the same operations
            # on Python floats, without numpy's per-call overhead on 0-d values.
            ns_f = float(ns)
            ratio_f = (float(ss) / max(ns_f, 1.0)) / max(float(sb) / max(float(nb), 1.0), 1e-12)
            weight_f = min(max((0.7 - ratio_f) / 0.5, 0.0), 1.0)
            return j - self.pressure * weight_f * ns_f
        ratio = (np.asarray(ss) / np.maximum(ns, 1.0)) / np.maximum(
            np.asarray(sb) / np.maximum(nb, 1.0), 1e-12
        )
        weight = np.clip((0.7 - ratio) / 0.5, 0.0, 1.0)
        return j - self.pressure * weight * ns

    def smooth_of(self, st: SnakeState) -> float:
        if st.r1 - st.r0 < 2:
            return 0.0
        sl = slice(st.r0, st.r1)
        return self.smooth * float(
            sum(np.abs(np.diff(a[sl])).sum() for a in (st.h0, st.h1, st.s0, st.s1))
        )

    def energy(self, st: SnakeState) -> float:
        return float(self.j_of(*self.totals(st))) + self.smooth_of(st)


# Moves: (which boundaries, step). 0 h0, 1 h1, 2 s0, 3 s1; (1, 2) = interface.
_MOVES = [((k,), d) for k in range(4) for d in (-2, -1, 1, 2)] + [((1, 2), d) for d in (-1, 1)]


# The same as a (move, boundary) table of steps: every move is scored on every active
# row in one set of array operations (a Python loop over the 18 moves, each on arrays
# of a few tens of rows, spent most of the snakes' time in numpy call overhead).
def _move_steps() -> np.ndarray:
    steps = np.zeros((len(_MOVES), 4, 1), dtype=np.int64)
    for m, (keys, d) in enumerate(_MOVES):
        steps[m, list(keys), 0] = d
    return steps


_MOVE_STEPS = _move_steps()
#: The same table, (move, boundary), for the compiled kernel.
_STEPS_2D = np.ascontiguousarray(_MOVE_STEPS[:, :, 0])

#: Kernels of :func:`cooperating_snakes` and :func:`shadow_rows` (``kernel``): the same
#: descent, compiled (:mod:`mlo.extract._snake_kernel`, numba) or in numpy.
KERNELS = ("compiled", "numpy")


def _check_kernel(kernel: str) -> None:
    if kernel not in KERNELS:
        msg = f"kernel must be one of {list(KERNELS)}, got {kernel!r}"
        raise ValueError(msg)


@functools.cache
def _compiled() -> ModuleType:
    """:mod:`mlo.extract._snake_kernel`, imported on first use (numba takes ~1 s)."""
    from mlo.extract import _snake_kernel

    return _snake_kernel


def _int64(a: np.ndarray) -> np.ndarray:
    """A writable, contiguous int64 copy of a state's boundary array."""
    return np.array(a, dtype=np.int64, order="C", copy=True)


class _Descent(NamedTuple):
    """Fixed settings of one :func:`cooperating_snakes` descent."""

    gap_px: int
    cap_rows: int
    cap_sh: int
    grow_shift: int
    highlight_support: bool


class _Totals(NamedTuple):
    """Region sums of a state and its criterion ``j`` (no smoothness term)."""

    sh: float
    nh: float
    ss: float
    ns: float
    j: float


def _totals(en: _Energy, st: SnakeState) -> _Totals:
    sh, nh, ss, ns = en.totals(st)
    return _Totals(sh, nh, ss, ns, float(en.j_of(sh, nh, ss, ns)))


def cooperating_snakes(
    image: np.ndarray,
    state: SnakeState,
    *,
    gap_px: int,
    smooth: float = 0.5,
    max_iter: int = 300,
    max_rows: int | None = None,
    max_shadow_px: int | None = None,
    grow_shift: int = 2,
    shadow_pressure: float = 0.0,
    highlight_support: bool = False,
    kernel: str = "compiled",
) -> tuple[SnakeState, dict]:
    """Move the two contours jointly to a local minimum of the three-region energy.

    Parameters
    ----------
    image : ndarray, shape (n_rows, n_cols)
        Snippet intensity (any positive scale), NaN = no data.
    state : SnakeState
        Initial contours (see :func:`init_from_masks`).
    gap_px : int
        Largest range gap between the highlight's far edge and the shadow's near edge.
    smooth : float
        Weight of the boundary first-difference penalty (units of J). Default 0.5.
    max_iter : int
        Most descent steps. Default 300.
    max_rows : int, optional
        Stop growing the row extent past this many rows (growth past a mine's size is
        then already decided; default: the snippet height).
    max_shadow_px : int, optional
        Likewise, stop the shadow growing in range past this many columns.
    grow_shift : int
        A row added to the extent copies its neighbour's intervals shifted by up to this
        many columns (the best shift is kept). Default 2.
    shadow_pressure : float
        A balloon force: ``- shadow_pressure * w * N_s`` is added to J, favouring a larger
        shadow (units of J per pixel), with ``w`` from 1 for a dark shadow (mean 0.2 of
        the background's or less) to 0 for a faint one (0.7 or more). The criterion
        alone puts the shadow's edge where inside and outside laws are equally likely,
        inside the soft edge of a real shadow (penumbra, partly filled far end).
        Default 0 (the pure criterion).
    highlight_support : bool
        The shared row extent grows only by rows whose highlight pixels are likelier
        under the highlight's Gamma law than under the background's (their mean above
        ``log(m_h / m_b) / (1 / m_b - 1 / m_h)``, for the current region means): an
        object's shadow spans its highlight's rows, so the shadow snake may not run on
        along track past the highlight (following a rock's shadow). Not applied while
        the highlight is empty or no brighter than the background (an echo lost: the
        shadow's own statistics then decide the rows, within ``max_rows``). Default
        False.
    kernel : {"compiled", "numpy"}
        The descent compiled by numba (default; a few hundred microseconds where the
        numpy one takes 10-30 ms, with the same result bit for bit), or in numpy.

    Returns
    -------
    state : SnakeState
    info : dict
        ``energy0``, ``energy``, ``iterations``, ``converged``, and the final region
        means ``mean_highlight``, ``mean_shadow``, ``mean_background``.

    Raises
    ------
    ValueError
        If ``kernel`` is not one of :data:`KERNELS`.
    """
    _check_kernel(kernel)
    img = np.asarray(image, dtype=np.float64)
    n_rows, n_cols = img.shape
    opts = _Descent(
        gap_px=gap_px,
        cap_rows=n_rows if max_rows is None else max_rows,
        cap_sh=n_cols if max_shadow_px is None else max_shadow_px,
        grow_shift=grow_shift,
        highlight_support=highlight_support,
    )
    if kernel == "compiled":
        return _descend_compiled(img, state, opts, smooth, shadow_pressure, max_iter)
    en = _Energy(img, smooth, shadow_pressure)
    st = state.copy()
    e_start = en.energy(st)
    converged = False
    iterations = 0
    for _ in range(max_iter):
        iterations += 1
        st, e_now, moved = _interval_step(en, st, opts)
        st, e_now, grown = _extent_step(en, st, e_now, opts)
        if not (moved or grown):
            converged = True
            break
    sh, nh, ss, ns = en.totals(st)
    nb = en.total_n - nh - ns
    info = _descent_info(e_start, en.energy(st), iterations, converged, sh, nh, ss, ns)
    info["mean_background"] = (en.total_s - sh - ss) / nb if nb else float("nan")
    return st, info


def _descent_info(
    e_start: float,
    e_end: float,
    iterations: int,
    converged: bool,
    sh: float,
    nh: float,
    ss: float,
    ns: float,
) -> dict:
    """:func:`cooperating_snakes`'s info but ``mean_background``."""
    return {
        "energy0": e_start,
        "energy": e_end,
        "iterations": iterations,
        "converged": converged,
        "mean_highlight": sh / nh if nh else float("nan"),
        "mean_shadow": ss / ns if ns else float("nan"),
    }


def _descend_compiled(
    img: np.ndarray,
    state: SnakeState,
    opts: _Descent,
    smooth: float,
    pressure: float,
    max_iter: int,
) -> tuple[SnakeState, dict]:
    """:func:`cooperating_snakes` by the compiled kernel (the same numbers)."""
    bounds = [_int64(a) for a in (state.h0, state.h1, state.s0, state.s1)]
    r0, r1, iterations, converged, e_start, e_end, sh, nh, ss, ns, sb, nb = _compiled().descend(
        np.ascontiguousarray(img),
        float(smooth),
        float(pressure),
        int(opts.gap_px),
        int(opts.cap_rows),
        int(opts.cap_sh),
        int(opts.grow_shift),
        bool(opts.highlight_support),
        int(max_iter),
        int(state.r0),
        int(state.r1),
        *bounds,
        _STEPS_2D,
    )
    old = (state.h0, state.h1, state.s0, state.s1)
    h0, h1, s0, s1 = (b.astype(a.dtype, copy=False) for a, b in zip(old, bounds, strict=True))
    st = SnakeState(int(r0), int(r1), h0, h1, s0, s1, state.sr0, state.sr1)
    info = _descent_info(e_start, e_end, int(iterations), bool(converged), sh, nh, ss, ns)
    info["mean_background"] = sb / nb if nb else float("nan")
    return st, info


def _best_row_moves(
    en: _Energy, st: SnakeState, tot: _Totals, opts: _Descent
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each active row's best improving interval move: ``(rows, delta, move)``, -1 = none."""
    n_rows, n_cols = en.P.shape[0], en.P.shape[1] - 1
    smooth = en.smooth
    r = en.rows[st.r0 : st.r1]
    arrs = [st.h0, st.h1, st.s0, st.s1]
    cur_h = en.row_sums(r, st.h0[r], st.h1[r])
    cur_s = en.row_sums(r, st.s0[r], st.s1[r])
    # Neighbour values of each boundary on the active rows (NaN-free: a missing
    # neighbour is flagged), for the smoothness change of a move on one row.
    has_up = r - 1 >= st.r0
    has_dn = r + 1 < st.r1
    up_idx = np.maximum(r - 1, 0)
    dn_idx = np.minimum(r + 1, n_rows - 1)
    cur = np.stack([a[r] for a in arrs])  # (4, rows)
    nb_up = np.stack([a[up_idx] for a in arrs])
    nb_dn = np.stack([a[dn_idx] for a in arrs])

    # Every move on every row: (moves, 4, rows) boundaries after the move. A move
    # that leaves a contour alone re-reads that contour's current sums, the same
    # numbers as cur_h / cur_s.
    new = cur[None] + _MOVE_STEPS
    h0, h1, s0, s1 = new[:, 0], new[:, 1], new[:, 2], new[:, 3]
    ok = (
        (h0 >= 0)
        & (h0 <= h1)
        & (h1 <= s0)
        & (s0 <= h1 + opts.gap_px)
        & (s0 < s1)
        & (s1 <= n_cols)
        & (s1 - s0 <= opts.cap_sh)
    )
    nh_s, nh_n = en.row_sums(r, h0, h1)
    ns_s, ns_n = en.row_sums(r, s0, s1)
    j_new = en.j_of(
        tot.sh - cur_h[0] + nh_s,
        tot.nh - cur_h[1] + nh_n,
        tot.ss - cur_s[0] + ns_s,
        tot.ns - cur_s[1] + ns_n,
    )
    # Smoothness change per boundary (0 for a boundary the move leaves), summed
    # over the four in order as the moves' own boundaries were.
    d_boundary = smooth * (
        np.where(has_up, np.abs(new - nb_up) - np.abs(cur - nb_up), 0)
        + np.where(has_dn, np.abs(new - nb_dn) - np.abs(cur - nb_dn), 0)
    )
    dsm = 0.0 + d_boundary[:, 0] + d_boundary[:, 1] + d_boundary[:, 2] + d_boundary[:, 3]
    delta = np.where(ok, j_new - tot.j + dsm, np.inf)
    # The first move better than the best so far by more than 1e-9, in move order.
    best_d = np.zeros(r.size)
    best_m = np.full(r.size, -1)
    for m in range(len(_MOVES)):
        better = delta[m] < best_d - 1e-9
        best_d = np.where(better, delta[m], best_d)
        best_m = np.where(better, m, best_m)
    return r, best_d, best_m


def _interval_step(en: _Energy, st: SnakeState, opts: _Descent) -> tuple[SnakeState, float, bool]:
    """One step of interval moves: the rows' best moves, even rows then odd rows.

    Returns the state, its energy and whether it moved. When neither parity's
    combined moves lower the exact energy, the single best move is tried alone.
    """
    tot = _totals(en, st)
    e_now = tot.j + en.smooth_of(st)
    r, best_d, best_m = _best_row_moves(en, st, tot, opts)
    moved = False
    for parity in (0, 1):
        sel = (best_m >= 0) & (r % 2 == parity)
        if not sel.any():
            continue
        trial = st.copy()
        for m in np.unique(best_m[sel]):
            keys, d = _MOVES[m]
            rows_m = r[sel & (best_m == m)]
            for k in keys:
                [trial.h0, trial.h1, trial.s0, trial.s1][k][rows_m] += d
        e_t = en.energy(trial)
        if e_t < e_now - 1e-9:
            st = trial
            e_now = e_t
            moved = True
    if not moved and (best_m >= 0).any():
        i = int(np.argmin(best_d))
        keys, d = _MOVES[best_m[i]]
        trial = st.copy()
        for k in keys:
            [trial.h0, trial.h1, trial.s0, trial.s1][k][r[i]] += d
        e_t = en.energy(trial)
        if e_t < e_now - 1e-9:
            st = trial
            e_now = e_t
            moved = True
    return st, e_now, moved


#: A row-extent trial: (energy, end "top"/"bottom", rows added or -1 = one removed,
#: column offsets of the added rows or None).
_ExtentTrial = tuple[float, str, int, np.ndarray | None]


def _grow_trials(
    en: _Energy, st: SnakeState, e_now: float, tot: _Totals, opts: _Descent
) -> _ExtentTrial | None:
    """Best growth of the shared row extent by 1, 3 or 5 rows at either end.

    The new rows' intervals are extrapolated from the boundary slope of the last rows
    and shifted by up to ``grow_shift`` columns, so that the contours can follow an
    oblique structure (a ripple) as a real object's shadow never would. Each trial is
    scored from the row sums of the rows it adds (no state copy).
    """
    n_rows, n_cols = en.P.shape[0], en.P.shape[1] - 1
    sh, nh, ss, ns, j_now = tot
    best_trial: _ExtentTrial | None = None
    n_act = st.r1 - st.r0
    n_back = en.total_n - nh - ns
    m_back = (en.total_s - sh - ss) / n_back if n_back > 0 else 0.0
    m_high = sh / nh if nh > 0 else 0.0
    # Mean above which pixels are likelier under the highlight's Gamma law than
    # under the seabed's (same shape): log(m_h / m_b) / (1 / m_b - 1 / m_h). A
    # highlight that is empty or no brighter than the seabed (an echo lost: a
    # glass-fibre casing, far range, burial) supports nothing and bounds nothing:
    # the shadow's own statistics decide its rows (within cap_rows).
    support = opts.highlight_support and m_high > m_back > 0
    support_level = (
        math.log(m_high / m_back) / (1.0 / m_back - 1.0 / m_high) if support else math.inf
    )
    shifts = np.arange(-opts.grow_shift, opts.grow_shift + 1)
    for k in (1, 3, 5):
        if n_act + k > opts.cap_rows:
            break
        for end in ("top", "bottom"):
            if (end == "top" and st.r0 - k < 0) or (end == "bottom" and st.r1 + k > n_rows):
                continue
            ref = st.r0 if end == "top" else st.r1 - 1
            step = -1 if end == "top" else 1
            span = min(4, n_act - 1)
            inner = ref - step * span
            slope = (st.h1[ref] - st.h1[inner]) / span if span > 0 else 0.0
            rows_new = ref + step * np.arange(1, k + 1)
            base = np.rint(slope * np.arange(1, k + 1)).astype(np.int64)
            # Every shift at once: (shifts, k) new intervals and their row sums
            # (an out-of-range trial reads clipped, discarded values).
            offs_all = base[None, :] + shifts[:, None]
            h0n, h1n = st.h0[ref] + offs_all, st.h1[ref] + offs_all
            s0n, s1n = st.s0[ref] + offs_all, st.s1[ref] + offs_all
            inside = (h0n.min(axis=1) >= 0) & (s1n.max(axis=1) <= n_cols)
            ah, an = (v.sum(axis=1) for v in en.row_sums(rows_new, h0n, h1n))
            bs, bn = (v.sum(axis=1) for v in en.row_sums(rows_new, s0n, s1n))
            # Each of the 4 boundaries steps by the offset differences.
            moved_px = np.abs(np.diff(offs_all, prepend=0, axis=1)).sum(axis=1)
            for i in np.flatnonzero(inside):
                if support and not (an[i] > 0 and ah[i] > support_level * an[i]):
                    # The new rows' highlight is better explained by the seabed:
                    # a shadow with nothing to cast it (a rock's shadow running on).
                    continue
                j_t = float(en.j_of(sh + ah[i], nh + an[i], ss + bs[i], ns + bn[i]))
                e_t = e_now + (j_t - j_now) + en.smooth * 4.0 * float(moved_px[i])
                if best_trial is None or e_t < best_trial[0]:
                    best_trial = (e_t, end, k, offs_all[i])
    return best_trial


def _shrink_trials(
    en: _Energy, st: SnakeState, e_now: float, tot: _Totals, best_trial: _ExtentTrial | None
) -> _ExtentTrial | None:
    """``best_trial`` or the removal of the first or last row if that scores lower."""
    if st.r1 - st.r0 <= 1:
        return best_trial
    sh, nh, ss, ns, j_now = tot
    for end in ("top", "bottom"):
        r_out = st.r0 if end == "top" else st.r1 - 1
        r_in = r_out + (1 if end == "top" else -1)
        ah, an = en.row_sums(np.array([r_out]), st.h0[[r_out]], st.h1[[r_out]])
        bs, bn = en.row_sums(np.array([r_out]), st.s0[[r_out]], st.s1[[r_out]])
        j_t = float(en.j_of(sh - ah.sum(), nh - an.sum(), ss - bs.sum(), ns - bn.sum()))
        d_smooth = -en.smooth * float(
            sum(abs(a[r_out] - a[r_in]) for a in (st.h0, st.h1, st.s0, st.s1))
        )
        e_t = e_now + (j_t - j_now) + d_smooth
        if best_trial is None or e_t < best_trial[0]:
            best_trial = (e_t, end, -1, None)
    return best_trial


def _extent_step(
    en: _Energy, st: SnakeState, e_now: float, opts: _Descent
) -> tuple[SnakeState, float, bool]:
    """The best row-extent move (growth or loss of end rows), applied if it lowers J.

    Growth adds 1, 3 or 5 new rows at once (a single speckled row can stop a greedy
    one-row growth). Returns the state, its energy and whether it moved.
    """
    tot = _totals(en, st)
    best_trial = _grow_trials(en, st, e_now, tot, opts)
    best_trial = _shrink_trials(en, st, e_now, tot, best_trial)
    if best_trial is None or not best_trial[0] < e_now - 1e-9:
        return st, e_now, False
    _, end, k, offs = best_trial
    st = st.copy()
    if k < 0:
        if end == "top":
            st.r0 += 1
        else:
            st.r1 -= 1
    else:
        ref = st.r0 if end == "top" else st.r1 - 1
        step = -1 if end == "top" else 1
        rows_new = ref + step * np.arange(1, k + 1)
        for arr in (st.h0, st.h1, st.s0, st.s1):
            arr[rows_new] = arr[ref] + offs
        if end == "top":
            st.r0 -= k
        else:
            st.r1 += k
    return st, en.energy(st), True


class _ShadowRun(NamedTuple):
    """Fixed settings of :func:`shadow_rows`: the held highlight's sums and the limits."""

    sh: float
    nh: float
    max_rows: int
    grow_shift: int
    taper: int


#: A shadow-extent trial: (energy change, end "top"/"bottom", rows added or -1 = one
#: removed, the added rows' ``s0`` and ``s1`` or None).
_ShadowTrial = tuple[float, str, int, np.ndarray | None, np.ndarray | None]


def shadow_rows(
    image: np.ndarray,
    state: SnakeState,
    *,
    max_rows: int,
    smooth: float = 0.5,
    shadow_pressure: float = 0.0,
    grow_shift: int = 0,
    taper: int = 0,
    shrink: bool = True,
    max_iter: int | None = None,
    kernel: str = "compiled",
) -> tuple[SnakeState, dict]:
    """Give the shadow its own along-track extent, decided by its own statistics.

    Starting from ``state`` (the highlight held fixed), the shadow's first and last rows
    move by themselves: it grows by 1, 3 or 5 rows at either end (a new row copies its
    neighbour's interval, shifted by up to ``grow_shift`` columns and shortened at its
    far end by up to ``taper`` columns per row, as a rounded object's shadow tapers) or loses
    its end row, and the intervals of the rows outside the highlight's extent move by
    +-1 or +-2 columns; every move is scored exactly with the energy of
    :func:`cooperating_snakes` (three Gamma regions, smoothness over each contour's own
    rows, the balloon ``shadow_pressure``) and the best improving one is applied, until
    none improves. The shadow keeps at least one row shared with the highlight.

    Parameters
    ----------
    image : ndarray, shape (n_rows, n_cols)
        Snippet intensity, NaN = no data.
    state : SnakeState
        Contours from :func:`cooperating_snakes`.
    max_rows : int
        Most rows of the shadow.
    smooth, shadow_pressure : float
        As in :func:`cooperating_snakes` (defaults 0.5 and 0).
    grow_shift : int
        Column shift range of a grown row (default 0).
    taper : int
        Largest shortening per row of a grown row's far end (columns, default 0).
    shrink : bool
        Whether the shadow may also lose end rows (default True).
    max_iter : int, optional
        Most steps (default: ``4 * n_rows``, never reached in practice: each step lowers
        the energy).
    kernel : {"compiled", "numpy"}
        As in :func:`cooperating_snakes` (default compiled, the same result).

    Returns
    -------
    state : SnakeState
        With ``sr0``, ``sr1`` set.
    info : dict
        ``iterations`` and ``rows_moved`` (shadow rows gained, negative if lost).

    Raises
    ------
    ValueError
        If ``kernel`` is not one of :data:`KERNELS`.
    """
    _check_kernel(kernel)
    img = np.asarray(image, dtype=np.float64)
    n_rows = img.shape[0]
    st = state.copy()
    a0, b0 = st.shadow_extent()
    st.sr0, st.sr1 = a0, b0
    steps = 4 * n_rows if max_iter is None else max_iter
    if kernel == "compiled":
        s0, s1 = _int64(st.s0), _int64(st.s1)
        st.sr0, st.sr1, iterations = _compiled().shadow_descend(
            np.ascontiguousarray(img),
            float(smooth),
            float(shadow_pressure),
            int(max_rows),
            int(grow_shift),
            int(taper),
            bool(shrink),
            int(steps),
            int(st.r0),
            int(st.r1),
            int(a0),
            int(b0),
            _int64(st.h0),
            _int64(st.h1),
            s0,
            s1,
        )
        st.s0, st.s1 = s0.astype(st.s0.dtype, copy=False), s1.astype(st.s1.dtype, copy=False)
        info = {"iterations": int(iterations), "rows_moved": (st.sr1 - st.sr0) - (b0 - a0)}
        return st, info
    en = _Energy(img, smooth, shadow_pressure)
    sh, nh, _, _ = en.totals(state)
    run = _ShadowRun(sh, nh, max_rows, grow_shift, taper)
    iterations = 0
    for _ in range(steps):
        iterations += 1
        ss, ns = _shadow_sums(en, st)
        j_now = float(en.j_of(sh, nh, ss, ns))
        best = _shadow_grow_trials(en, st, ss, ns, j_now, run)
        if shrink:
            best = _shadow_shrink_trials(en, st, ss, ns, j_now, run, best)
        moved = False
        if best is not None and best[0] < -1e-9:
            _apply_shadow_extent(st, best)
            moved = True
        st, shifted = _shadow_interval_step(en, st, run)
        if not (moved or shifted):
            break
    info = {"iterations": iterations, "rows_moved": (st.sr1 - st.sr0) - (b0 - a0)}
    return st, info


def _shadow_sums(en: _Energy, s: SnakeState) -> tuple[float, float]:
    """Intensity sum and pixel count of the shadow over its own rows."""
    rr = en.rows[s.sr0 : s.sr1]
    a, b = en.row_sums(rr, s.s0[rr], s.s1[rr])
    return float(a.sum()), float(b.sum())


def _shadow_grow_trials(
    en: _Energy, st: SnakeState, ss: float, ns: float, j_now: float, run: _ShadowRun
) -> _ShadowTrial | None:
    """Best growth of the shadow by 1, 3 or 5 rows at either end (energy change)."""
    n_rows, n_cols = en.P.shape[0], en.P.shape[1] - 1
    sh, nh = run.sh, run.nh
    n_act = st.sr1 - st.sr0
    best: _ShadowTrial | None = None
    for k in (1, 3, 5):
        if n_act + k > run.max_rows:
            break
        for end in ("top", "bottom"):
            if (end == "top" and st.sr0 - k < 0) or (end == "bottom" and st.sr1 + k > n_rows):
                continue
            ref = st.sr0 if end == "top" else st.sr1 - 1
            step = -1 if end == "top" else 1
            rows_new = ref + step * np.arange(1, k + 1)
            j_idx = np.arange(1, k + 1)
            for shift in range(-run.grow_shift, run.grow_shift + 1):
                for t in range(run.taper + 1):
                    s0n = np.full(k, st.s0[ref] + shift)
                    s1n = st.s1[ref] + shift - t * j_idx
                    if s0n.min() < 0 or s1n.max() > n_cols or (s1n <= s0n).any():
                        continue
                    inside = (rows_new >= st.r0) & (rows_new < st.r1)
                    if (s0n[inside] < st.h1[rows_new[inside]]).any():
                        # Back into the highlight's rows: behind the highlight only.
                        continue
                    bs, bn = en.row_sums(rows_new, s0n, s1n)
                    j_t = float(en.j_of(sh, nh, ss + bs.sum(), ns + bn.sum()))
                    d_sm = en.smooth * float(
                        np.abs(np.diff(s0n, prepend=st.s0[ref])).sum()
                        + np.abs(np.diff(s1n, prepend=st.s1[ref])).sum()
                    )
                    e_t = j_t - j_now + d_sm
                    if best is None or e_t < best[0]:
                        best = (e_t, end, k, s0n, s1n)
    return best


def _shadow_shrink_trials(
    en: _Energy,
    st: SnakeState,
    ss: float,
    ns: float,
    j_now: float,
    run: _ShadowRun,
    best: _ShadowTrial | None,
) -> _ShadowTrial | None:
    """``best`` or the loss of the shadow's first or last row if that scores lower."""
    if st.sr1 - st.sr0 <= 1:
        return best
    for end in ("top", "bottom"):
        r_out = st.sr0 if end == "top" else st.sr1 - 1
        # The shadow keeps a row shared with the highlight.
        rest = (st.sr0 + 1, st.sr1) if end == "top" else (st.sr0, st.sr1 - 1)
        if rest[0] >= st.r1 or rest[1] <= st.r0:
            continue
        r_in = r_out + (1 if end == "top" else -1)
        bs, bn = en.row_sums(np.array([r_out]), st.s0[[r_out]], st.s1[[r_out]])
        j_t = float(en.j_of(run.sh, run.nh, ss - bs.sum(), ns - bn.sum()))
        d_sm = -en.smooth * float(abs(st.s0[r_out] - st.s0[r_in]) + abs(st.s1[r_out] - st.s1[r_in]))
        e_t = j_t - j_now + d_sm
        if best is None or e_t < best[0]:
            best = (e_t, end, -1, None, None)
    return best


def _apply_shadow_extent(st: SnakeState, best: _ShadowTrial) -> None:
    """Apply a shadow-extent trial to ``st`` in place."""
    _, end, k, s0n, s1n = best
    if k < 0:
        if end == "top":
            st.sr0 += 1
        else:
            st.sr1 -= 1
        return
    ref = st.sr0 if end == "top" else st.sr1 - 1
    step = -1 if end == "top" else 1
    rows_new = ref + step * np.arange(1, k + 1)
    st.s0[rows_new] = s0n
    st.s1[rows_new] = s1n
    if end == "top":
        st.sr0 -= k
    else:
        st.sr1 += k


#: Interval moves of :func:`_shadow_interval_step`: (0 = ``s0``, 1 = ``s1``; step).
_SHADOW_MOVES = [(k, d) for k in (0, 1) for d in (-2, -1, 1, 2)]


def _shadow_interval_step(en: _Energy, st: SnakeState, run: _ShadowRun) -> tuple[SnakeState, bool]:
    """Interval moves on the shadow's rows outside the highlight's extent.

    Inside it, the cooperating descent placed them. Each row's best improving move is
    kept and they are applied together when they lower the exact energy. Returns the
    state and whether it moved.
    """
    own = en.rows[st.sr0 : st.sr1]
    own = own[(own < st.r0) | (own >= st.r1)]
    if not own.size:
        return st, False
    n_cols = en.P.shape[1] - 1
    sh, nh = run.sh, run.nh
    ss, ns = _shadow_sums(en, st)
    j_cur = float(en.j_of(sh, nh, ss, ns))
    e_now = j_cur + _shadow_smooth(st, en.smooth)
    cur_s, cur_n = en.row_sums(own, st.s0[own], st.s1[own])
    best_d = np.zeros(own.size)
    best_m = np.full(own.size, -1)
    for m, (k, d) in enumerate(_SHADOW_MOVES):
        s0n = st.s0[own] + (d if k == 0 else 0)
        s1n = st.s1[own] + (d if k == 1 else 0)
        ok = (s0n >= 0) & (s0n < s1n) & (s1n <= n_cols)
        ns_s, ns_n = en.row_sums(own, s0n, s1n)
        j_new = en.j_of(sh, nh, ss - cur_s + ns_s, ns - cur_n + ns_n)
        delta = np.where(ok, j_new - j_cur, np.inf)
        better = delta < best_d - 1e-9
        best_d = np.where(better, delta, best_d)
        best_m = np.where(better, m, best_m)
    if not (best_m >= 0).any():
        return st, False
    trial = st.copy()
    for m in np.unique(best_m[best_m >= 0]):
        k, d = _SHADOW_MOVES[m]
        rows_m = own[best_m == m]
        (trial.s0 if k == 0 else trial.s1)[rows_m] += d
    ts, tn = _shadow_sums(en, trial)
    e_t = float(en.j_of(sh, nh, ts, tn)) + _shadow_smooth(trial, en.smooth)
    if e_t < e_now - 1e-9:
        return trial, True
    return st, False


def _shadow_smooth(st: SnakeState, smooth: float) -> float:
    """Smoothness term of the shadow's two boundaries over its own rows."""
    a, b = st.shadow_extent()
    if b - a < 2:
        return 0.0
    return smooth * float(np.abs(np.diff(st.s0[a:b])).sum() + np.abs(np.diff(st.s1[a:b])).sum())
