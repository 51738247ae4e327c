"""Unsupervised three-label Markov random field for sidescan images (numpy kernels).

Labels: 0 shadow, 1 background (seabed reverberation), 2 highlight.

Model
-----
Each class has a Gamma law for the (normalised) intensity, the usual speckle law of
incoherently summed sidescan intensities (Chesnaud et al. 1999 use it for the snakes;
Mignotte et al. 2000 use Weibull/Gaussian, which we do not need: the Gamma family
covers exponential single-look speckle and multi-look averages with one shape
parameter). The parameters (mean, shape) of each class are fitted to the image itself,
without training, by iterated conditional estimation: labels -> method-of-moments Gamma
fit per class -> labels by ICM -> ... (a hard-assignment variant of Pieczynski's ICE).

The energy minimised at pixel ``s`` for label ``k`` is::

    U_k(s) = - sum_{t in W(s)} log p_k(x_t)     # data term over a small window (multi-look)
             - log pi_k                          # class prior
             - beta * #{4-neighbours t of s with label k}      # Potts
             - gamma_shadow    * [k == shadow]    * [highlight just before s on its ping line]
             + gamma_highlight * [k == highlight] * [no shadow just after s on its ping line]

The last two terms are the sidescan prior (Reed et al. 2003): along a ping line (a row,
range increasing with the column index) an object's highlight is followed, further in
range, by its shadow. ICM visits the pixels in a two-colour checkerboard (the coding of
the 4-neighbourhood), all pixels of one colour at once: no per-pixel Python loop.

NaN pixels are "no data": they take no part in the fit, the data term or the
neighbourhood counts, and are returned with label 1 (background).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import ndimage
from scipy.special import gammaln
from scipy.stats import gamma as gamma_law

__all__ = [
    "BACKGROUND",
    "DATA_WINDOW",
    "HIGHLIGHT",
    "SHADOW",
    "ClassLaw",
    "SegmentResult",
    "segment",
    "segment_full",
    "segment_passes",
    "speckle_thresholds",
    "validate_segment_params",
]

SHADOW: int = 0
BACKGROUND: int = 1
HIGHLIGHT: int = 2

#: Default side of the MRF's data window (:func:`segment_full`).
DATA_WINDOW: int = 3

#: Labels that mark a pixel excluded from everything (internal only).
_NODATA = 255

_SHAPE_LIMITS = (0.3, 100.0)


@dataclass(frozen=True)
class ClassLaw:
    """Gamma law of one class: mean (in units of the image median) and shape."""

    mean: float
    shape: float

    def loglik(self, x: np.ndarray, logx: np.ndarray) -> np.ndarray:
        """Per-pixel log density of ``x`` (``logx = log(x)`` precomputed)."""
        big_l = self.shape
        const = big_l * np.log(big_l / self.mean) - gammaln(big_l)
        return (const + (big_l - 1.0) * logx - (big_l / self.mean) * x).astype(np.float32)


#: Laws of (shadow, background, highlight) before any fit, and of a degenerate image.
_DEFAULT_LAWS = (ClassLaw(0.15, 1.0), ClassLaw(1.0, 1.0), ClassLaw(5.0, 1.0))


@dataclass
class SegmentResult:
    """Labels and the fitted model of one image.

    Attributes
    ----------
    labels : ndarray of uint8, shape (n_rows, n_cols)
        0 shadow, 1 background, 2 highlight (NaN pixels -> 1).
    laws : tuple of ClassLaw
        (shadow, background, highlight), means relative to ``scale``.
    scale : float
        The image median used for normalisation (image units).
    info : dict
        Iterations run, label fractions, whether the image was degenerate.
    """

    labels: np.ndarray
    laws: tuple[ClassLaw, ClassLaw, ClassLaw]
    scale: float
    info: dict[str, Any] = field(default_factory=dict)


def window_shape(
    size: int | tuple[int, int], *, name: str = "data_window", pair_only: bool = False
) -> tuple[int, int]:
    """(rows, cols) of a window given as one odd side or as a pair of odd sides.

    Raises ValueError naming ``name`` for anything else (a scalar too, with
    ``pair_only``).
    """
    win = np.asarray(size)
    shapes = ((2,),) if pair_only else ((), (2,))
    if (
        win.shape not in shapes
        or not np.issubdtype(win.dtype, np.integer)
        or np.any(win < 1)
        or np.any(win % 2 == 0)
    ):
        what = "two positive odd integers" if pair_only else "an odd positive integer or two"
        msg = f"{name} must be {what}, got {size!r}"
        raise ValueError(msg)
    rows, cols = (win, win) if win.shape == () else win
    return int(rows), int(cols)


def _box_sum(a: np.ndarray, size: int | tuple[int, int]) -> np.ndarray:
    rows, cols = (size, size) if np.ndim(size) == 0 else size
    if rows * cols <= 1:
        return a
    box = ndimage.uniform_filter(a, size=(rows, cols), mode="constant", cval=0.0)
    return box * float(rows * cols)


def background_level(
    x: np.ndarray, valid: np.ndarray, block: int, clip: tuple[float, float]
) -> np.ndarray:
    """Slowly varying seabed level: bilinear interpolation of ``block``-pixel block medians.

    Block medians are robust to objects smaller than a block; they are clipped to
    ``clip`` times the median over the image so that a region larger than a block (a
    wreck's shadow) is damped, not erased. Returns an array of ``x.shape`` (NaN pixels are
    ignored; blocks without data take the image median).
    """
    n_rows, n_cols = x.shape
    nb0 = -(-n_rows // block)
    nb1 = -(-n_cols // block)
    pad = np.full((nb0 * block, nb1 * block), np.nan, dtype=np.float32)
    pad[:n_rows, :n_cols] = np.where(valid, x, np.nan)
    blocks = pad.reshape(nb0, block, nb1, block).transpose(0, 2, 1, 3).reshape(nb0, nb1, -1)
    empty = ~np.isfinite(blocks).any(axis=-1)
    overall = float(np.median(x[valid]))
    blocks[empty] = overall
    med = np.clip(np.nanmedian(blocks, axis=-1), clip[0] * overall, clip[1] * overall)
    rr = (np.arange(n_rows) + 0.5) / block - 0.5
    cc = (np.arange(n_cols) + 0.5) / block - 0.5
    coords = np.meshgrid(rr, cc, indexing="ij")
    return ndimage.map_coordinates(med, coords, order=1, mode="nearest").astype(np.float32)


def speckle_thresholds(
    box_means: np.ndarray,
    *,
    p: float,
    shadow: float,
    highlight: float,
    shadow_floor: float = 0.3,
    highlight_cap: float = 3.5,
) -> tuple[float, float]:
    """Dark and bright thresholds for box means of plain seabed (median-normalised).

    The box means of plain speckle follow roughly a Gamma law of mean 1 and shape
    ``n_eff`` (pixels per box times looks, less for correlated speckle), estimated from
    their interquartile range: ``n_eff = 1 / var``. The thresholds are its ``p`` and
    ``1 - p`` quantiles, so plain seabed crosses them with probability ``p`` per box,
    whatever the speckle (single-look intensity, amplitude, multi-look). They are then
    held between fixed bounds: the dark one at most ``shadow`` (a shadow must be that
    dark) and at least ``shadow_floor`` (on strongly textured seabed the quantile would
    run to zero), the bright one at least ``highlight`` and at most ``highlight_cap``.

    Parameters
    ----------
    box_means : ndarray
        Box means of the image relative to their median (any shape).
    p : float
        Per-box probability that plain seabed crosses a threshold.
    shadow, highlight : float
        Largest dark and least bright threshold.
    shadow_floor, highlight_cap : float
        Least dark and largest bright threshold. Defaults 0.3 and 3.5.

    Returns
    -------
    (dark, bright) : tuple of float
        ``(shadow, highlight)`` when there are no box means (an image smaller than a box).
    """
    if np.size(box_means) == 0:
        return shadow, highlight
    q25, q75 = np.percentile(box_means, [25.0, 75.0])
    var = ((q75 - q25) / 1.349) ** 2
    if not var > 0:
        return shadow, highlight
    n_eff = 1.0 / var
    lo = float(gamma_law.ppf(p, n_eff, scale=1.0 / n_eff))
    hi = float(gamma_law.isf(p, n_eff, scale=1.0 / n_eff))
    return min(shadow, max(lo, shadow_floor)), max(highlight, min(hi, highlight_cap))


def _fit_law(x: np.ndarray, mask: np.ndarray) -> tuple[float, float, int]:
    """Method-of-moments Gamma fit over ``x[mask]``: (mean, shape, n)."""
    n = int(np.count_nonzero(mask))
    if n < 2:
        return float("nan"), float("nan"), n
    v = x[mask].astype(np.float64)
    mean = float(v.mean())
    var = float(v.var())
    shape = mean * mean / var if var > 0 else _SHAPE_LIMITS[1]
    return mean, float(np.clip(shape, *_SHAPE_LIMITS)), n


def _icm(
    labels: np.ndarray,
    data: np.ndarray,
    valid: np.ndarray,
    *,
    n_sweeps: int,
    beta: float,
    gamma_shadow: float,
    gamma_highlight: float,
    shadow_gap_px: int,
    lookahead_px: int,
) -> int:
    """Checkerboard ICM in place on ``labels``; returns the label changes of the last sweep.

    Hand-written (rather than full-image convolutions per pass) to visit only the pixels
    that can change:

    - a pixel whose data-term margin (second best minus best class) is at least the
      largest swing the other terms can give (4 beta + gamma_shadow + gamma_highlight)
      always takes its data-term label: it is set once and never visited;
    - after the first sweep, a pixel is revisited only if a label changed among its 4
      neighbours or in the row windows of the sidescan prior.

    Each pass updates one colour of the checkerboard at once, gathering the 4 neighbours
    from a padded flat copy of the labels and the prior from per-row cumulative counts on
    the rows concerned.
    """
    n_rows, n_cols = labels.shape
    lo = data.min(axis=0)
    mid = data.sum(axis=0) - lo - data.max(axis=0)
    best = np.argmin(data, axis=0).astype(np.uint8)
    swing = 4.0 * beta + gamma_shadow + gamma_highlight
    active = valid & ((mid - lo) < swing)
    fixed = valid & ~active
    labels[fixed] = best[fixed]
    ar, ac = np.nonzero(active)
    if ar.size == 0:
        return 0
    width = n_cols + 2
    padded = np.full((n_rows + 2, width), _NODATA, dtype=np.uint8)
    padded[1:-1, 1:-1] = labels
    flat = padded.reshape(-1)
    idx = (ar + 1) * width + (ac + 1)
    pos = np.full(padded.size, -1, dtype=np.int64)
    pos[idx] = np.arange(idx.size)
    d_act = data[:, ar, ac]
    colour = ((ar + ac) % 2).astype(bool)
    g = shadow_gap_px
    la = lookahead_px
    # Offsets (in padded flat indices) of the pixels whose energy a change at i affects.
    offsets = np.concatenate([np.arange(-la, g + 1), [-width, width]])
    todo = np.ones(idx.size, dtype=bool)
    changed = 0
    for _ in range(n_sweeps):
        changed = 0
        marks = np.zeros(idx.size, dtype=bool)
        for c in (False, True):
            sel = np.flatnonzero(todo & (colour == c))
            if sel.size == 0:
                continue
            i = idx[sel]
            neigh = np.stack([flat[i - 1], flat[i + 1], flat[i - width], flat[i + width]])
            energy = d_act[:, sel].copy()
            for k in range(3):
                energy[k] -= beta * np.count_nonzero(neigh == k, axis=0)
            rows_u, rp = np.unique(ar[sel], return_inverse=True)
            block = padded[rows_u + 1, 1:-1]
            cs = np.zeros((rows_u.size, n_cols + 1), dtype=np.int32)
            cc = ac[sel]
            if gamma_shadow:
                np.cumsum(block == HIGHLIGHT, axis=1, out=cs[:, 1:])
                before = cs[rp, cc] - cs[rp, np.maximum(cc - g, 0)]
                energy[SHADOW] -= gamma_shadow * (before > 0)
            if gamma_highlight:
                np.cumsum(block == SHADOW, axis=1, out=cs[:, 1:])
                after = cs[rp, np.minimum(cc + la + 1, n_cols)] - cs[rp, np.minimum(cc + 1, n_cols)]
                energy[HIGHLIGHT] += gamma_highlight * (after == 0)
            new = np.argmin(energy, axis=0).astype(np.uint8)
            diff = new != flat[i]
            n_diff = int(np.count_nonzero(diff))
            changed += n_diff
            if n_diff:
                flat[i[diff]] = new[diff]
                hit = (i[diff][:, None] + offsets[None, :]).reshape(-1)
                hit = pos[np.clip(hit, 0, pos.size - 1)]
                hit = hit[hit >= 0]
                marks[hit] = True
                todo[hit] = True
        if changed == 0:
            break
        todo = marks
    labels[ar, ac] = flat[idx]
    return changed


def segment_full(
    image: np.ndarray, *, data_window: int | tuple[int, int] = DATA_WINDOW, **params: Any
) -> SegmentResult:
    """Segment one ground-range image into shadow, background and highlight.

    Parameters
    ----------
    image : ndarray, shape (n_rows, n_cols)
        Rows are pings, columns ground range increasing away from the sonar.
        Any positive intensity scale (it is divided by its median). NaN = no data.
    data_window : int or (int, int)
        Side (pixels, odd), or (rows, columns) of the window whose log-likelihoods are
        summed for the data term (a multi-look data term; 1 = single pixel). Default 3.
        A window one column wide, ``(3, 1)``, averages along track only: it keeps a
        highlight one pixel deep in range, or a shadow three pings wide, that a square
        window averages into the seabed (see ``thin_pass`` of :func:`mlo.detect.detect`).
    **params
        The other tuning parameters, keyword-only, with their defaults and meaning in
        :func:`segment_passes` (``n_iter``, ``beta``, ``class_prior``, ...).

    Returns
    -------
    SegmentResult
    """
    return segment_passes(image, (data_window,), **params)[0]


def segment_passes(
    image: np.ndarray,
    data_windows: Sequence[int | tuple[int, int]],
    *,
    n_iter: int = 3,
    n_sweeps: int = 4,
    beta: float = 1.5,
    class_prior: tuple[float, float, float] = (0.05, 0.90, 0.05),
    init_window: int = 5,
    init_p: float = 1e-4,
    init_shadow: float = 0.6,
    init_highlight: float = 2.0,
    shadow_max_ratio: float = 0.7,
    highlight_min_ratio: float = 2.5,
    gamma_shadow: float = 2.0,
    gamma_highlight: float = 2.0,
    shadow_gap_px: int = 4,
    lookahead_px: int = 15,
    min_class_px: int = 20,
    background_block: int = 0,
    background_clip: tuple[float, float] = (0.5, 2.0),
) -> list[SegmentResult]:
    """Segment one image once per data window, sharing the rest of the work.

    The normalisation, the initial labels and the checks are done once; each window
    then fits the class laws and runs ICM from the same initial labels, so each result
    is what :func:`segment_full` gives with that ``data_window``.

    Parameters
    ----------
    image : ndarray, shape (n_rows, n_cols)
        Rows are pings, columns ground range increasing away from the sonar.
        Any positive intensity scale (it is divided by its median). NaN = no data.
    data_windows : sequence of int or (int, int)
        At least one ``data_window`` of :func:`segment_full`.
    n_iter : int
        Rounds of (fit the class laws, run ICM). Default 3.
    n_sweeps : int
        Full ICM sweeps (both checkerboard colours) per round. Default 4.
    beta : float
        Potts weight per agreeing 4-neighbour. Default 1.5.
    class_prior : tuple of 3 floats
        Prior probabilities of (shadow, background, highlight). Default (0.05, 0.9, 0.05).
    init_window, init_p, init_shadow, init_highlight : int, float, float, float
        Initial labels: box means over ``init_window`` pixels (relative to their median)
        beyond the :func:`speckle_thresholds` of probability ``init_p``, the dark one at
        most ``init_shadow``, the bright one at least ``init_highlight``. Defaults 5, 1e-4,
        0.6, 2.0.
    shadow_max_ratio : float
        The shadow mean is held at most this fraction of the background mean. Default 0.7.
    highlight_min_ratio : float
        The highlight mean is held at least this multiple of the background mean. Default 2.5.
        Its shape parameter is also held at least the background's: a broader highlight
        law would explain dark pixels better than the seabed law does, and the windowed
        data term would then ring every shadow with "highlight".
    gamma_shadow : float
        Energy bonus for shadow on a pixel with highlight within ``shadow_gap_px`` nearer
        in range on the same row. Default 2.0.
    gamma_highlight : float
        Energy penalty for highlight on a pixel with no shadow within ``lookahead_px``
        further in range on the same row. Default 2.0.
    shadow_gap_px, lookahead_px : int
        Lengths (pixels) of those windows. Defaults 4 and 15.
    min_class_px : int
        A class with fewer pixels than this keeps its default law (shadow 0.15, highlight
        5 times the background mean). Default 20.
    background_block : int
        If > 0, first divide the image by :func:`background_level` with blocks of this
        many pixels (local normalisation against slow seabed and gain changes). Default 0
        (off; the image is only divided by its median).
    background_clip : (float, float)
        Clip of the block medians relative to the image median. Default (0.5, 2.0).

    Returns
    -------
    list of SegmentResult
        One per data window, in order.

    Raises
    ------
    ValueError
        If ``image`` is not 2-D or a keyword is invalid (:func:`validate_segment_params`).
    """
    img = np.asarray(image)
    if img.ndim != 2:
        msg = f"segment: image must be 2-D (pings, ground range), got shape {img.shape}"
        raise ValueError(msg)
    windows = validate_segment_params(
        data_windows,
        n_iter=n_iter,
        n_sweeps=n_sweeps,
        beta=beta,
        class_prior=class_prior,
        init_window=init_window,
        init_p=init_p,
        init_shadow=init_shadow,
        init_highlight=init_highlight,
        shadow_max_ratio=shadow_max_ratio,
        highlight_min_ratio=highlight_min_ratio,
        gamma_shadow=gamma_shadow,
        gamma_highlight=gamma_highlight,
        shadow_gap_px=shadow_gap_px,
        lookahead_px=lookahead_px,
        min_class_px=min_class_px,
        background_block=background_block,
        background_clip=background_clip,
    )
    prior = np.asarray(class_prior, dtype=np.float64)
    prior = prior / prior.sum()
    x = img.astype(np.float32, copy=True)
    valid = np.isfinite(x)
    labels = np.full(x.shape, BACKGROUND, dtype=np.uint8)
    vals = x[valid]
    pos = vals[vals > 0]

    def degenerate(why: str, scale: float) -> list[SegmentResult]:
        # all background with the default laws, one result per window
        return [
            SegmentResult(labels.copy(), _DEFAULT_LAWS, scale, {"degenerate": why}) for _ in windows
        ]

    if pos.size < min_class_px:
        return degenerate("too few positive pixels", 1.0)
    scale = float(np.median(pos)) if np.median(vals) > 0 else float(pos.mean())
    x /= scale
    if background_block > 0:
        x /= background_level(x, valid, background_block, background_clip)
    # Floor at 1e-3 of the median: log(0) is not defined, and an exact zero is a
    # quantised "below the noise floor" value, which the floor represents.
    np.maximum(x, 1e-3, out=x, where=valid)
    x[~valid] = 1.0
    if float(np.ptp(x[valid])) == 0.0:
        return degenerate("constant image", scale)
    logx = np.log(x)
    validf = valid.astype(np.float32)
    count = _box_sum(validf, init_window)
    smooth = _box_sum(x * validf, init_window) / np.maximum(count, 1.0)
    full = valid & (count > 0.5 * init_window * init_window)
    level = float(np.median(smooth[full])) if full.any() else 1.0
    dark, bright = speckle_thresholds(
        smooth[full] / level, p=init_p, shadow=init_shadow, highlight=init_highlight
    )
    labels[valid & (smooth < dark * level)] = SHADOW
    labels[valid & (smooth > bright * level)] = HIGHLIGHT
    labels[~valid] = _NODATA
    return [
        _optimise(
            labels.copy(),
            x,
            logx,
            valid,
            validf,
            scale,
            window,
            prior=prior,
            n_iter=n_iter,
            n_sweeps=n_sweeps,
            beta=beta,
            shadow_max_ratio=shadow_max_ratio,
            highlight_min_ratio=highlight_min_ratio,
            gamma_shadow=gamma_shadow,
            gamma_highlight=gamma_highlight,
            shadow_gap_px=shadow_gap_px,
            lookahead_px=lookahead_px,
            min_class_px=min_class_px,
        )
        for window in windows
    ]


#: Upper bounds of the counts and pixel lengths of :func:`validate_segment_params`:
#: far beyond any useful value, they keep the loops and windows they size bounded.
_MAX_ROUNDS = 100
_MAX_WINDOW_PX = 255
_MAX_LENGTH_PX = 10_000
_MAX_CLASS_PX = 1_000_000


def validate_segment_params(
    data_windows: Sequence[int | tuple[int, int]] = (DATA_WINDOW,),
    *,
    n_iter: int = 3,
    n_sweeps: int = 4,
    beta: float = 1.5,
    class_prior: tuple[float, float, float] = (0.05, 0.90, 0.05),
    init_window: int = 5,
    init_p: float = 1e-4,
    init_shadow: float = 0.6,
    init_highlight: float = 2.0,
    shadow_max_ratio: float = 0.7,
    highlight_min_ratio: float = 2.5,
    gamma_shadow: float = 2.0,
    gamma_highlight: float = 2.0,
    shadow_gap_px: int = 4,
    lookahead_px: int = 15,
    min_class_px: int = 20,
    background_block: int = 0,
    background_clip: tuple[float, float] = (0.5, 2.0),
) -> list[tuple[int, int]]:
    """Check the keywords of :func:`segment_passes` (which calls this first).

    Same keywords and defaults as :func:`segment_passes`. Besides the ranges
    documented there: ``n_iter`` and ``n_sweeps`` are integers in [1, 100], the
    window sides (``data_windows``, ``init_window``) at most 255 pixels, the pixel
    lengths (``shadow_gap_px``, ``lookahead_px``, ``background_block``) integers in
    [0, 10,000] (50 m at 5 mm pixels) and ``min_class_px`` one in [0, 10**6].

    Parameters
    ----------
    data_windows : sequence of int or (int, int)
        The data windows (default: the one of :func:`segment_full`).
    n_iter, n_sweeps, beta, class_prior, init_window, init_p, init_shadow, init_highlight
        As in :func:`segment_passes`.
    shadow_max_ratio, highlight_min_ratio, gamma_shadow, gamma_highlight, shadow_gap_px
        As in :func:`segment_passes`.
    lookahead_px, min_class_px, background_block, background_clip
        As in :func:`segment_passes`.

    Returns
    -------
    list of (int, int)
        The data windows as (rows, cols).

    Raises
    ------
    ValueError
        Naming the first bad keyword.
    """
    windows = [window_shape(w, name="segment: data_window") for w in data_windows]
    if not windows:
        msg = "segment: at least one data window is needed"
        raise ValueError(msg)
    if max(max(w) for w in windows) > _MAX_WINDOW_PX:
        msg = f"segment: data_window sides must be <= {_MAX_WINDOW_PX}, got {list(data_windows)}"
        raise ValueError(msg)
    ints = {
        "n_iter": (n_iter, 1, _MAX_ROUNDS),
        "n_sweeps": (n_sweeps, 1, _MAX_ROUNDS),
        "init_window": (init_window, 1, _MAX_WINDOW_PX),
        "shadow_gap_px": (shadow_gap_px, 0, _MAX_LENGTH_PX),
        "lookahead_px": (lookahead_px, 0, _MAX_LENGTH_PX),
        "min_class_px": (min_class_px, 0, _MAX_CLASS_PX),
        "background_block": (background_block, 0, _MAX_LENGTH_PX),
    }
    for name, (value, low, high) in ints.items():
        integer = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
        if not (integer and low <= value <= high):
            msg = f"segment: {name} must be an integer in [{low}, {high}], got {value!r}"
            raise ValueError(msg)
    floats = {
        "beta": beta,
        "init_p": init_p,
        "init_shadow": init_shadow,
        "init_highlight": init_highlight,
        "shadow_max_ratio": shadow_max_ratio,
        "highlight_min_ratio": highlight_min_ratio,
        "gamma_shadow": gamma_shadow,
        "gamma_highlight": gamma_highlight,
    }
    for name, value in floats.items():
        number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
            value, (bool, np.bool_)
        )
        if not (number and np.isfinite(value)):
            msg = f"segment: {name} must be a finite number, got {value!r}"
            raise ValueError(msg)
    for name, value, size in (
        ("class_prior", class_prior, 3),
        ("background_clip", background_clip, 2),
    ):
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            arr = np.full(1, np.nan)
        if arr.shape != (size,) or not np.all(np.isfinite(arr) & (arr > 0)):
            msg = f"segment: {name} must be {size} positive numbers, got {value!r}"
            raise ValueError(msg)
    if not 0 < shadow_max_ratio < 1 < highlight_min_ratio:
        msg = (
            "segment: need 0 < shadow_max_ratio < 1 < highlight_min_ratio, got "
            f"{shadow_max_ratio}, {highlight_min_ratio}"
        )
        raise ValueError(msg)
    if not 0 < init_p < 1:
        msg = f"segment: init_p must be in (0, 1), got {init_p!r}"
        raise ValueError(msg)
    return windows


def _optimise(
    labels: np.ndarray,
    x: np.ndarray,
    logx: np.ndarray,
    valid: np.ndarray,
    validf: np.ndarray,
    scale: float,
    data_window: tuple[int, int],
    *,
    prior: np.ndarray,
    n_iter: int,
    n_sweeps: int,
    beta: float,
    shadow_max_ratio: float,
    highlight_min_ratio: float,
    gamma_shadow: float,
    gamma_highlight: float,
    shadow_gap_px: int,
    lookahead_px: int,
    min_class_px: int,
) -> SegmentResult:
    """Rounds of (fit the class laws, ICM) from initial ``labels`` (changed in place)."""
    laws = _DEFAULT_LAWS
    changed = 0
    for _ in range(n_iter):
        mb, lb, nb = _fit_law(x, labels == BACKGROUND)
        if nb < min_class_px:
            mb, lb = _fit_law(x, valid)[:2]
        bg = ClassLaw(mb, lb)
        ms, ls, ns = _fit_law(x, labels == SHADOW)
        sh = (
            ClassLaw(min(ms, shadow_max_ratio * mb), ls)
            if ns >= min_class_px
            else ClassLaw(0.15 * mb, lb)
        )
        mh, lh, nh = _fit_law(x, labels == HIGHLIGHT)
        hi = (
            ClassLaw(max(mh, highlight_min_ratio * mb), max(lh, lb))
            if nh >= min_class_px
            else ClassLaw(5.0 * mb, lb)
        )
        laws = (sh, bg, hi)
        data = np.empty((3, *x.shape), dtype=np.float32)
        for k, law in enumerate(laws):
            ll = law.loglik(x, logx) * validf
            data[k] = -_box_sum(ll, data_window) - np.float32(np.log(prior[k]))
        changed = _icm(
            labels,
            data,
            valid,
            n_sweeps=n_sweeps,
            beta=beta,
            gamma_shadow=gamma_shadow,
            gamma_highlight=gamma_highlight,
            shadow_gap_px=shadow_gap_px,
            lookahead_px=lookahead_px,
        )
    labels[~valid] = BACKGROUND
    n_valid = max(int(valid.sum()), 1)
    info = {
        "last_sweep_changes": changed,
        "fraction": [float(np.count_nonzero(labels[valid] == k)) / n_valid for k in range(3)],
    }
    return SegmentResult(labels, laws, scale, info)


def segment(image: np.ndarray, **kw: Any) -> np.ndarray:
    """Label each pixel of a ground-range image as shadow (0), background (1) or highlight (2).

    Parameters
    ----------
    image : ndarray, shape (n_rows, n_cols)
        Rows are pings, columns ground range away from the sonar; NaN = no data.
    **kw
        Tuning parameters of :func:`segment_full` (keyword-only there, with defaults).

    Returns
    -------
    ndarray of uint8, shape (n_rows, n_cols)
        NaN pixels get 1 (background).
    """
    return segment_full(image, **kw).labels
