"""Realism statistics: compare simulated legs with a real one by the same measurements.

Every function takes a 2-D slant-range image (rows pings, columns samples) and
boxes in it, so the same code measures a real XTF leg and a simulated one:

- :func:`local_normalise`: divide by a smooth local mean (removes TVG, beam
  pattern and slow reflectivity changes, leaves speckle and texture);
- :func:`fit_families`: Weibull, Gamma and Rayleigh fits (``scipy.stats``) to the
  normalised intensity of a flat-seabed box, with Kolmogorov-Smirnov distances;
- :func:`k_shape_moments`: the K-distribution shape from the normalised second
  and fourth moments of the amplitude (a method-of-moments estimate);
- :func:`correlation_length`: lags at which the speckle autocorrelation falls
  to 1/e along samples and along pings;
- :func:`region_ratio`: mean of a box (shadow, or the brightest pixels of a
  highlight box) over the mean of the seabed beside it, along track;
- :func:`seabed_statistics`: all of the above for one flat-seabed box;
- :func:`plain_seabed_mask`, :func:`find_box`: where a simulated leg sees plain
  base sediment (no ripples, patches or objects), to pick its flat-seabed box.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import ndimage, stats

from mlo.sim.scene import Scene
from mlo.sim.survey import Track

__all__ = [
    "correlation_length",
    "find_box",
    "fit_families",
    "k_shape_moments",
    "local_normalise",
    "plain_seabed_mask",
    "region_ratio",
    "seabed_statistics",
]

Box = tuple[slice, slice]


def local_normalise(image: np.ndarray, *, size: tuple[int, int] = (31, 61)) -> np.ndarray:
    """Image divided by its local mean over a (pings, samples) window.

    Parameters
    ----------
    image : ndarray, shape (n_pings, n_samples)
    size : (int, int)
        Window of the local mean, pings by samples.

    Returns
    -------
    ndarray, same shape, float64 (NaN where the local mean is 0).
    """
    a = np.asarray(image, dtype=np.float64)
    m = ndimage.uniform_filter(a, size=size, mode="reflect")
    return np.where(m > 0, a / np.where(m > 0, m, 1.0), np.nan)


def fit_families(values: np.ndarray) -> dict[str, dict[str, float]]:
    """Fit Weibull, Gamma and Rayleigh laws (location 0) to positive values.

    Parameters
    ----------
    values : ndarray
        Normalised intensities (any shape; non-finite and non-positive are dropped).

    Returns
    -------
    dict
        Per family ``{"shape": ..., "scale": ..., "ks": ...}`` (Rayleigh has no shape),
        plus ``"moments": {"mean", "cv", "skew"}``.

    Raises
    ------
    ValueError
        With fewer than 50 positive finite values.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v) & (v > 0)]
    if v.size < 50:
        msg = f"need at least 50 positive values to fit, got {v.size}"
        raise ValueError(msg)
    out: dict[str, dict[str, float]] = {}
    k, _, lam = stats.weibull_min.fit(v, floc=0)
    out["weibull"] = {
        "shape": float(k),
        "scale": float(lam),
        "ks": float(stats.kstest(v, "weibull_min", args=(k, 0, lam)).statistic),
    }
    a, _, th = stats.gamma.fit(v, floc=0)
    out["gamma"] = {
        "shape": float(a),
        "scale": float(th),
        "ks": float(stats.kstest(v, "gamma", args=(a, 0, th)).statistic),
    }
    _, sig = stats.rayleigh.fit(v, floc=0)
    out["rayleigh"] = {
        "scale": float(sig),
        "ks": float(stats.kstest(v, "rayleigh", args=(0, sig)).statistic),
    }
    out["moments"] = {
        "mean": float(v.mean()),
        "cv": float(v.std() / v.mean()),
        "skew": float(stats.skew(v)),
    }
    return out


def k_shape_moments(amplitude: np.ndarray) -> float:
    """K-distribution shape nu of amplitude data from its moments.

    For K-distributed intensity ``I = A**2`` the normalised second moment is
    ``<I^2>/<I>^2 = 2 (1 + 1/nu)``; ``inf`` (Rayleigh) when the ratio is <= 2.
    Speckle averaging of the recorder lowers the ratio, so compare like with like.

    Parameters
    ----------
    amplitude : ndarray
        Amplitude values (any shape; non-finite and non-positive dropped).

    Returns
    -------
    float
    """
    a = np.asarray(amplitude, dtype=np.float64).ravel()
    a = a[np.isfinite(a) & (a > 0)]
    i = a * a
    ratio = float(np.mean(i * i) / np.mean(i) ** 2)
    return float("inf") if ratio <= 2.0 else 1.0 / (ratio / 2.0 - 1.0)


def correlation_length(normalised: np.ndarray, *, max_lag: int = 20) -> dict[str, Any]:
    """Speckle autocorrelation along samples (range) and along pings.

    Parameters
    ----------
    normalised : ndarray, shape (n_pings, n_samples)
        A locally normalised flat-seabed box (:func:`local_normalise`).
    max_lag : int

    Returns
    -------
    dict
        ``acf_range``, ``acf_along`` (lists, lag 0..max_lag) and ``len_range``,
        ``len_along``: the lag (in samples / pings, linearly interpolated) where
        the autocorrelation first falls below 1/e.
    """
    x = np.asarray(normalised, dtype=np.float64)
    x = x - np.nanmean(x)
    x = np.where(np.isfinite(x), x, 0.0)
    var = np.mean(x * x)
    out: dict[str, Any] = {}
    for name, axis in (("range", 1), ("along", 0)):
        n = x.shape[axis]
        lags = range(min(max_lag, n - 1) + 1)
        acf = []
        for lag in lags:
            a = np.take(x, np.arange(0, n - lag), axis=axis)
            b = np.take(x, np.arange(lag, n), axis=axis)
            acf.append(float(np.mean(a * b) / var))
        acf_arr = np.array(acf)
        below = np.nonzero(acf_arr < np.exp(-1))[0]
        if below.size == 0:
            length = float("inf")
        else:
            j = int(below[0])
            a0, a1 = acf_arr[j - 1], acf_arr[j]
            length = float(j - 1 + (a0 - np.exp(-1)) / (a0 - a1))
        out[f"acf_{name}"] = acf
        out[f"len_{name}"] = length
    return out


def region_ratio(
    image: np.ndarray,
    box: Box,
    *,
    background_offset: int = 12,
    background_rows: int = 20,
    top_fraction: float | None = None,
) -> float:
    """Mean of a box over the mean of the seabed beside it (same samples, along track).

    Parameters
    ----------
    image : ndarray, shape (n_pings, n_samples)
        Intensity (not normalised: the background is taken at the same ranges).
    box : (slice, slice)
        Rows (pings) and columns (samples) of the region.
    background_offset, background_rows : int
        The background is ``background_rows`` rows on each side of the box,
        starting ``background_offset`` rows away from it.
    top_fraction : float, optional
        Use only the brightest fraction of the box (for highlights).

    Returns
    -------
    float

    Raises
    ------
    ValueError
        If no background rows lie beside the box.
    """
    rows, cols = box
    region = np.asarray(image[rows, cols], dtype=np.float64).ravel()
    if top_fraction is not None:
        k = max(int(np.ceil(top_fraction * region.size)), 1)
        region = np.sort(region)[-k:]
    r0, r1 = rows.start, rows.stop
    n = image.shape[0]
    before = image[
        max(r0 - background_offset - background_rows, 0) : max(r0 - background_offset, 0), cols
    ]
    after = image[
        min(r1 + background_offset, n) : min(r1 + background_offset + background_rows, n), cols
    ]
    bg = np.concatenate([np.ravel(before), np.ravel(after)]).astype(np.float64)
    if bg.size == 0:
        msg = "no background rows beside the box"
        raise ValueError(msg)
    return float(region.mean() / bg.mean())


def plain_seabed_mask(
    scene: Scene,
    track: Track,
    slant_range: np.ndarray,
    side: str,
    *,
    object_margin_m: float = 6.0,
    min_ground_range_m: float = 5.0,
) -> np.ndarray:
    """Where a simulated leg sees plain base sediment: no ripples, patches or objects.

    Parameters
    ----------
    scene : Scene
    track : Track
        True track of the leg.
    slant_range : ndarray, shape (n_samples,)
    side : {"port", "starboard"}
    object_margin_m : float
        Distance kept from every object centre (beyond its bounding radius).
    min_ground_range_m : float
        Near-nadir samples are excluded.

    Returns
    -------
    ndarray of bool, shape (n_pings, n_samples)

    Raises
    ------
    ValueError
        If ``side`` is not "port" or "starboard".
    """
    if side not in ("port", "starboard"):
        msg = f"side must be 'port' or 'starboard', got {side!r}"
        raise ValueError(msg)
    sgn = 1.0 if side == "starboard" else -1.0
    alt = track.altitude_m[:, None]
    gr = np.sqrt(np.clip(np.asarray(slant_range)[None, :] ** 2 - alt**2, 0.0, None))
    hd = np.deg2rad(track.heading_deg)[:, None]
    x = track.xy[:, 0, None] + sgn * gr * np.cos(hd)
    y = track.xy[:, 1, None] - sgn * gr * np.sin(hd)
    spec = scene.seabed.spec
    mask = gr >= min_ground_range_m
    for rf in spec.ripples:
        mask &= np.hypot(x - rf.center_m[0], y - rf.center_m[1]) > rf.radius_m
    for patch in spec.patches:
        mask &= np.hypot(x - patch.center_m[0], y - patch.center_m[1]) > patch.radius_m
    for solid in scene.solids:
        c = solid.center
        mask &= np.hypot(x - c[0], y - c[1]) > solid.bound_radius + object_margin_m
    return mask


def find_box(mask: np.ndarray, shape: tuple[int, int]) -> Box | None:
    """The first (row-major) box of ``shape`` lying wholly inside ``mask``, or None.

    Parameters
    ----------
    mask : ndarray of bool, shape (n_rows, n_cols)
    shape : (int, int)
        Box size (rows, columns).

    Returns
    -------
    (slice, slice) or None
    """
    rows, cols = shape
    if mask.shape[0] < rows or mask.shape[1] < cols:
        return None
    inside = ndimage.minimum_filter(mask.astype(np.uint8), size=shape, mode="constant", cval=0)
    centres = np.argwhere(inside > 0)
    if centres.size == 0:
        return None
    r, c = centres[0]
    r0, c0 = r - rows // 2, c - cols // 2
    return slice(int(r0), int(r0 + rows)), slice(int(c0), int(c0 + cols))


def seabed_statistics(
    image: np.ndarray, box: Box, *, d_sample_m: float, d_ping_m: float
) -> dict[str, float]:
    """Every flat-seabed statistic of one box, as one flat dict (a table row).

    Parameters
    ----------
    image : ndarray, shape (n_pings, n_samples)
        Intensity (locally normalised here, over the whole image).
    box : (slice, slice)
        Flat-seabed rows and columns.
    d_sample_m, d_ping_m : float
        Sample spacing along range and ping spacing along track, metres
        (turn correlation lengths into metres).

    Returns
    -------
    dict
        Weibull shape and KS distance, Gamma shape and KS distance, Rayleigh KS
        distance, coefficient of variation, K shape by moments, lag-1
        autocorrelation along range and along track, and the 1/e correlation
        lengths in metres.
    """
    n = local_normalise(image)[box]
    fits = fit_families(n)
    corr = correlation_length(n)
    return {
        "weibull k": fits["weibull"]["shape"],
        "weibull KS": fits["weibull"]["ks"],
        "gamma shape": fits["gamma"]["shape"],
        "gamma KS": fits["gamma"]["ks"],
        "rayleigh KS": fits["rayleigh"]["ks"],
        "cv": fits["moments"]["cv"],
        "K nu (moments)": k_shape_moments(n),
        "acf range lag1": corr["acf_range"][1],
        "acf along lag1": corr["acf_along"][1],
        "corr len range (m)": corr["len_range"] * d_sample_m,
        "corr len along (m)": corr["len_along"] * d_ping_m,
    }
