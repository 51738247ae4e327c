"""Preprocessing: across-track normalisation and slant-range to ground-range resampling.

The two steps of :func:`preprocess`:

1. :func:`normalise` masks the water column (slant range shorter than the
   altitude: before the first bottom return) with NaN and divides every range bin
   by the gain / beam-pattern trend of its side, estimated robustly by
   :func:`across_track_trend` (a median over pings per range bin, smoothed along
   range, scaled so that the seabed background has mean ~1).
2. :func:`to_ground_range` resamples every ping of both sides onto a uniform
   ground-range grid, ``ground_range = sqrt(slant_range**2 - altitude**2)`` (flat
   seabed, straight rays), by linear interpolation along each ping.

Both work on numpy- and dask-backed legs; a dask-backed leg stays lazy.

How the per-range-bin median meets dask
---------------------------------------
The trend of a range bin is a median over pings, and pings arrive in dask blocks.
The median is taken in consecutive windows of ``window_pings`` pings
(:func:`trend_windows`: fixed by ping index, never by chunking), each over at
most ``max_trend_pings`` evenly spaced pings of its window, and interpolated
linearly along track between window centres. Every window's median is exact on
its subsample, so chunked and unchunked legs give identical results (tested).
On a dask-backed leg each output block is one task over the span of the windows
bracketing its pings, which computes those trends itself (neighbouring blocks
recompute the windows they share): no task depends on anything beyond its
span, so a long leg streams through memory (measured: a 1.3 GB lazily generated
leg of 400 000 pings normalised and resampled with a peak RSS of 357 MB) and
stays lazy. ``window_pings=None`` takes one median over the whole leg: still
lazy, but when computed in one graph every block is held until the trend is
known; for a several-GB leg, compute :func:`across_track_trend` first (a small
array) and pass it to :func:`normalise` as ``trend`` (two passes over the file).

Water column: by default the leg's recorded ``altitude``; :func:`track_bottom`
(``preprocess(..., altitude="bottom_track")``) finds the first bottom return in
the data instead, for altimeters that disagree with the sonar (the real Iver2
leg: 12-18 % short).

Speckle: the resampling interpolates (it does not average), so the per-pixel
intensity statistics of the slant-range image are kept at every range.
"""

from __future__ import annotations

from typing import Any

import dask.array as da
import numpy as np
import xarray as xr
from scipy import ndimage

from mlo.errors import LegValidationError, SonarDataError
from mlo.leg import SIDES
from mlo.provenance import stamp

__all__ = [
    "ALTITUDE_SOURCES",
    "PIXEL_SIZE_LIMITS_M",
    "across_track_trend",
    "default_pixel_size_m",
    "normalise",
    "ping_spacing_m",
    "preprocess",
    "seabed_level",
    "slant_to_ground_range",
    "to_ground_range",
    "track_bottom",
    "trend_windows",
    "validate_preprocess_params",
    "with_bottom_track",
]

#: Range to which the default ground-range pixel size is clipped (metres).
PIXEL_SIZE_LIMITS_M: tuple[float, float] = (0.02, 0.5)


def _is_dask(obj: xr.DataArray) -> bool:
    return isinstance(obj.data, da.Array)


def _source(leg: xr.Dataset) -> str | None:
    source = leg.attrs.get("source")
    return source if isinstance(source, str) else None


def _require_slant_leg(leg: xr.Dataset, what: str) -> None:
    if not isinstance(leg, xr.Dataset) or "intensity" not in leg:
        msg = f"{what} needs a Leg (xarray.Dataset with 'intensity'), got {type(leg).__name__}"
        raise LegValidationError([msg])
    if "sample" not in leg["intensity"].dims or "slant_range" not in leg.coords:
        msg = (
            f"{what} needs a slant-range Leg (dim 'sample', coord 'slant_range'); "
            f"got intensity dims {leg['intensity'].dims}"
        )
        raise LegValidationError([msg], path=_source(leg))
    for name in ("altitude", "speed", "time"):
        if name not in leg.coords:
            msg = f"{what} needs the per-ping coordinate '{name}'"
            raise LegValidationError([msg], path=_source(leg))


def slant_to_ground_range(slant_range_m: Any, altitude_m: Any) -> np.ndarray:
    """Ground range of a slant range over a flat seabed.

    Parameters
    ----------
    slant_range_m : array_like
        Slant range(s) in metres.
    altitude_m : array_like
        Altitude(s) of the sonar above the seabed in metres; broadcast against
        ``slant_range_m``.

    Returns
    -------
    ndarray of float64
        ``sqrt(slant_range**2 - altitude**2)`` in metres; NaN in the water column
        (slant range shorter than the altitude).
    """
    s = np.asarray(slant_range_m, dtype=np.float64)
    a = np.asarray(altitude_m, dtype=np.float64)
    diff = s * s - a * a
    return np.sqrt(np.where(diff >= 0, diff, np.nan))


def ping_spacing_m(leg: xr.Dataset) -> float:
    """Along-track distance between consecutive pings (metres).

    The median speed times the median ping interval. Both are medians so that
    nav dropouts and ping-time jitter do not matter; positions are not used
    because many files repeat each nav fix over several pings (the real Iver2
    leg does: half of its consecutive positions are identical).

    Raises
    ------
    SonarDataError
        When the leg has fewer than 2 pings or its speed or ping times do not
        give a positive spacing.
    """
    n = leg.sizes["ping"]
    if n < 2:
        msg = f"need at least 2 pings to find the ping spacing, the leg has {n}"
        raise SonarDataError(msg, path=_source(leg))
    t = leg["time"].values.astype("datetime64[ns]").astype(np.int64) * 1e-9
    dt = float(np.median(np.diff(t)))
    speed = float(np.median(leg["speed"].values))
    spacing = speed * dt
    if not (np.isfinite(spacing) and spacing > 0):
        msg = (
            f"cannot find the along-track ping spacing: median speed {speed:.6g} m/s, "
            f"median ping interval {dt:.6g} s"
        )
        raise SonarDataError(msg, path=_source(leg))
    return spacing


def default_pixel_size_m(leg: xr.Dataset) -> float:
    """The default ground-range pixel size of :func:`to_ground_range` (metres).

    The along-track ping spacing (:func:`ping_spacing_m`), so pixels are square,
    clipped to :data:`PIXEL_SIZE_LIMITS_M` and never finer than the slant-range bin.
    """
    slant = np.asarray(leg["slant_range"].values, dtype=np.float64)
    bin_m = float(np.median(np.diff(slant))) if slant.size > 1 else 0.0
    lo, hi = PIXEL_SIZE_LIMITS_M
    return float(max(np.clip(ping_spacing_m(leg), lo, hi), bin_m))


def _water_masked(leg: xr.Dataset) -> xr.DataArray:
    """Intensity (side, ping, sample) with the water column (slant range < altitude) NaN."""
    intensity = leg["intensity"].transpose("side", "ping", "sample")
    slant = np.asarray(leg["slant_range"].values, dtype=np.float64)
    altitude = np.asarray(leg["altitude"].values, dtype=np.float64)
    if _is_dask(intensity):
        # The (ping, sample) mask is built block by block: as a numpy array it would
        # take pings x samples bytes of memory before anything is computed.
        data = intensity.data
        alt = da.from_array(altitude, chunks=(data.chunks[1],))
        water = slant[None, None, :] < alt[None, :, None]
        masked = da.where(water, np.float32(np.nan), data)
    else:
        water = slant[None, None, :] < altitude[None, :, None]
        masked = np.where(water, np.float32(np.nan), intensity.values)
    return intensity.copy(data=masked.astype(np.float32))


def _nanmedian_pings(x: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Median over axis 1 ignoring NaN, given the finite count per column (side, sample).

    Hand-written because np.nanmedian takes a slow masked-array path for short
    axes (a window of a few hundred pings) and warns on all-NaN columns: np.sort
    puts NaN last, so the median is read at the middle of each column's finite part.
    Columns without finite values give NaN.
    """
    ordered = np.sort(x, axis=1)
    c = np.maximum(count, 1)
    lo = np.take_along_axis(ordered, ((c - 1) // 2)[:, None, :], axis=1)[:, 0, :]
    hi = np.take_along_axis(ordered, (c // 2)[:, None, :], axis=1)[:, 0, :]
    return np.where(count > 0, 0.5 * (lo + hi), np.nan)


def _trend_kernel(
    sub: np.ndarray, *, smooth_bins: int, min_valid_fraction: float, source: str | None
) -> np.ndarray:
    """Trend per side and range bin from a (side, ping, sample) subsample (NaN = no data)."""
    sub = np.asarray(sub, dtype=np.float64)
    n_side, n_ping, n_sample = sub.shape
    valid = np.isfinite(sub)
    count = valid.sum(axis=1)
    min_count = max(3, int(np.ceil(min_valid_fraction * n_ping)))
    enough = count >= min_count
    median = _nanmedian_pings(sub, count)
    enough &= median > 0
    trend = np.empty((n_side, n_sample), dtype=np.float64)
    bins = np.arange(n_sample)
    for k in range(n_side):  # two sides: not a hot loop
        ok = enough[k]
        if not ok.any():
            msg = (
                f"no seabed on the {SIDES[k]} side: no range bin has {min_count} or more "
                f"positive samples below the seabed in {n_ping} pings"
            )
            raise SonarDataError(msg, path=source)
        # Bins seen in too few pings (near nadir, mostly water column) take the trend
        # of the nearest well-sampled bins: interpolated inside, constant at the ends.
        trend[k] = np.interp(bins, bins[ok], median[k, ok])
    if smooth_bins > 1:
        trend = ndimage.median_filter(trend, size=(1, smooth_bins), mode="nearest")
    # The median of speckle is below its mean (ln 2 times it for exponential
    # intensity); rescale so the seabed background has mean ~1. The median over
    # bins of the per-bin means is robust to objects occupying a minority of bins.
    ratio = np.where(valid, sub, 0.0) / trend[:, None, :]
    per_bin_mean = ratio.sum(axis=1) / np.maximum(count, 1)
    for k in range(n_side):
        scale = float(np.median(per_bin_mean[k, enough[k]]))
        trend[k] *= scale
    return trend


def trend_windows(n_pings: int, window_pings: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Ping windows of the trend estimate: (starts, stops), contiguous.

    Consecutive windows of ``window_pings`` pings from ping 0; a remainder shorter
    than half a window joins the last window. One window covers the whole leg
    when ``window_pings`` is None or not shorter than the leg. The windows depend
    on the ping index only, never on how the leg is chunked.
    """
    if window_pings is None or window_pings >= n_pings:
        return np.array([0]), np.array([n_pings])
    n_windows = max(1, int(np.floor(n_pings / window_pings + 0.5)))
    starts = np.arange(n_windows) * window_pings
    stops = np.append(starts[1:], n_pings)
    return starts, stops


def _trend_block(block: np.ndarray, *, max_trend_pings: int, **kernel_kw: Any) -> np.ndarray:
    """Trend (side, 1, sample) of one window of pings, over an evenly spaced subsample."""
    n = block.shape[1]
    idx = np.unique(np.linspace(0, n - 1, min(n, max_trend_pings)).round()).astype(np.intp)
    return _trend_kernel(block[:, idx, :], **kernel_kw)[:, None, :]


def _odd_bins(length_m: float, leg: xr.Dataset) -> int:
    """An odd number of slant-range bins spanning about ``length_m``."""
    slant = np.asarray(leg["slant_range"].values, dtype=np.float64)
    bin_m = float(np.median(np.diff(slant))) if slant.size > 1 else 1.0
    half = round(0.5 * length_m / bin_m)
    return 2 * half + 1


def _trend_setup(
    leg: xr.Dataset,
    *,
    window_pings: int | None,
    max_trend_pings: int,
    smooth_m: float,
    min_valid_fraction: float,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Validate the trend parameters; the windows and the kernel keywords."""
    _require_slant_leg(leg, "across_track_trend")
    if window_pings is not None and int(window_pings) < 2:
        msg = f"window_pings must be None or >= 2, got {window_pings}"
        raise ValueError(msg)
    if int(max_trend_pings) < 1:
        msg = f"max_trend_pings must be >= 1, got {max_trend_pings}"
        raise ValueError(msg)
    if not (np.isfinite(smooth_m) and smooth_m >= 0):
        msg = f"smooth_m must be a finite length >= 0 (m), got {smooth_m}"
        raise ValueError(msg)
    if not 0.0 <= min_valid_fraction <= 1.0:
        msg = f"min_valid_fraction must be in [0, 1], got {min_valid_fraction}"
        raise ValueError(msg)
    n_ping = leg.sizes["ping"]
    if n_ping == 0:
        msg = "the leg has no pings"
        raise SonarDataError(msg, path=_source(leg))
    starts, stops = trend_windows(n_ping, None if window_pings is None else int(window_pings))
    kernel_kw = {
        "smooth_bins": _odd_bins(smooth_m, leg),
        "min_valid_fraction": float(min_valid_fraction),
        "source": _source(leg),
    }
    kernel_kw["max_trend_pings"] = int(max_trend_pings)
    return starts, stops, kernel_kw


def across_track_trend(
    leg: xr.Dataset,
    *,
    window_pings: int | None = 200,
    max_trend_pings: int = 2000,
    smooth_m: float = 1.5,
    min_valid_fraction: float = 0.05,
) -> xr.DataArray:
    """The gain / beam-pattern trend of each side as a function of range bin.

    Parameters
    ----------
    leg : xarray.Dataset
        A slant-range Leg (see :mod:`mlo.leg`), numpy- or dask-backed.
    window_pings : int or None, default 200
        The trend is estimated in consecutive windows of this many pings
        (:func:`trend_windows`) and interpolated linearly along track between the
        window centres, so that it follows changes of altitude (grazing angle) and
        gain along the leg; None takes one trend over the whole leg. Objects
        longer than about half a window along track (a large wreck) bias their
        own range bins' median in that window and are partly normalised away.
    max_trend_pings : int, default 2000
        Each window's median is taken over at most this many pings, evenly spaced
        through the window (all pings of a shorter window). The subsample's median
        estimates the window's with a relative standard error of about
        1.25 / sqrt(max_trend_pings) times the speckle contrast.
    smooth_m : float, default 1.5
        Length (m of slant range) of the running median that smooths the trend
        along range (an odd number of bins, at least 1; 0 switches smoothing
        off). The beam pattern varies over metres; a median over 1.5 m removes
        the speckle of the estimate and narrow bands where an object's highlight
        or shadow fills most of a window's pings.
    min_valid_fraction : float, default 0.05
        A range bin needs seabed (not water column) in at least this fraction of
        a window's subsampled pings (and at least 3) for its own median; bins seen
        less often take the trend of the nearest well-sampled bins.

    Returns
    -------
    xarray.DataArray, shape (2, n_windows, n_samples), dims (side, trend_ping, sample)
        float32, in the intensity's units: per window the median over pings of each
        range bin's seabed intensity, scaled so that intensity / trend has mean ~1
        on seabed background. Coordinate ``trend_ping``: the window centres (ping
        index). Dask-backed (lazy) when the leg is.

    Raises
    ------
    SonarDataError
        When a side of a window has no seabed samples at all.
    """
    starts, stops, kernel_kw = _trend_setup(
        leg,
        window_pings=window_pings,
        max_trend_pings=max_trend_pings,
        smooth_m=smooth_m,
        min_valid_fraction=min_valid_fraction,
    )
    masked = _water_masked(leg).transpose("side", "ping", "sample")
    sizes = tuple(int(n) for n in stops - starts)
    if _is_dask(masked):
        # One task per window: the leg is rechunked to the windows (aligned to the
        # ping index, so chunk-invariant) and each window's trend is one block.
        windows = masked.data.rechunk({0: -1, 1: sizes, 2: -1})
        trend = da.map_blocks(
            _trend_block,
            windows,
            chunks=((2,), (1,) * len(sizes), (leg.sizes["sample"],)),
            dtype=np.float64,
            meta=np.empty((0, 0, 0)),
            **kernel_kw,
        )
    else:
        values = masked.values
        trend = np.concatenate(
            [
                _trend_block(values[:, a:b, :], **kernel_kw)
                for a, b in zip(starts, stops, strict=True)
            ],
            axis=1,
        )
    n_used = min(max(sizes), int(max_trend_pings))
    centres = 0.5 * (starts + stops - 1).astype(np.float64)
    return xr.DataArray(
        trend.astype(np.float32),
        dims=("side", "trend_ping", "sample"),
        coords={
            "side": masked["side"],
            "trend_ping": ("trend_ping", centres, {"long_name": "window centre (ping index)"}),
            "slant_range": leg["slant_range"],
        },
        attrs={"long_name": "across-track intensity trend", "n_trend_pings": int(n_used)},
        name="across_track_trend",
    )


def _divide_numpy(
    block: np.ndarray, trend: np.ndarray, centres: np.ndarray, pings: np.ndarray
) -> np.ndarray:
    if centres.size == 1:
        local = trend[:, :1, :]
    else:
        # Linear interpolation between window centres, constant beyond the ends.
        j = np.clip(np.searchsorted(centres, pings, side="right") - 1, 0, centres.size - 2)
        w = np.clip((pings - centres[j]) / (centres[j + 1] - centres[j]), 0.0, 1.0)
        local = trend[:, j, :] * (1.0 - w)[None, :, None] + trend[:, j + 1, :] * w[None, :, None]
    return (block / local).astype(np.float32)


def _bracket(centres: np.ndarray, p0: int, p1: int) -> tuple[int, int]:
    """First and last window whose centres bracket pings p0..p1-1 (inclusive indices)."""
    j_lo = max(int(np.searchsorted(centres, p0, side="right")) - 1, 0)
    j_hi = min(int(np.searchsorted(centres, p1 - 1, side="left")), centres.size - 1)
    return j_lo, max(j_hi, min(j_lo + 1, centres.size - 1))


def _normalise_span(
    span: np.ndarray,
    *,
    win_starts: np.ndarray,
    win_stops: np.ndarray,
    row0: int,
    row1: int,
    **kernel_kw: Any,
) -> np.ndarray:
    """Trends of the windows in a span of pings, then rows row0:row1 divided by them."""
    trend = np.concatenate(
        [
            _trend_block(span[:, a:b, :], **kernel_kw)
            for a, b in zip(win_starts, win_stops, strict=True)  # a few windows per span
        ],
        axis=1,
    ).astype(np.float32)
    centres = 0.5 * (win_starts + win_stops - 1).astype(np.float64)
    pings = np.arange(row0, row1, dtype=np.float64)
    return _divide_numpy(span[:, row0:row1, :], trend, centres, pings)


def _normalise_lazy_local(
    data: da.Array, starts: np.ndarray, stops: np.ndarray, kernel_kw: dict[str, Any]
) -> da.Array:
    """Normalise a dask (side, ping, sample) array block by block with local trends.

    Each output block is one task over the span of the trend windows that bracket
    its pings: it computes those windows' trends itself (a neighbour's windows are
    computed again by the neighbour) and divides. No task depends on anything
    beyond its span, so a long leg streams through memory.
    """
    centres = 0.5 * (starts + stops - 1).astype(np.float64)
    n_sample = data.shape[2]
    pieces = []
    p0 = 0
    for size in data.chunks[1]:  # one iteration per block of pings, not per pixel
        p1 = p0 + size
        j_lo, j_hi = _bracket(centres, p0, p1)
        a, b = int(starts[j_lo]), int(stops[j_hi])
        span = data[:, a:b, :].rechunk({0: -1, 1: -1, 2: -1})
        pieces.append(
            da.map_blocks(
                _normalise_span,
                span,
                chunks=((2,), (size,), (n_sample,)),
                dtype=np.float32,
                meta=np.empty((0, 0, 0), dtype=np.float32),
                win_starts=starts[j_lo : j_hi + 1] - a,
                win_stops=stops[j_lo : j_hi + 1] - a,
                row0=p0 - a,
                row1=p1 - a,
                **kernel_kw,
            )
        )
        p0 = p1
    return da.concatenate(pieces, axis=1)


def _divide_lazy(data: da.Array, trend: da.Array, centres: np.ndarray) -> da.Array:
    """Divide a dask (side, ping, sample) array by its trend, block by block.

    Each block of pings depends only on the trend windows whose centres bracket
    its pings, so a long leg streams through memory window by window.
    """
    trend = trend.rechunk({0: -1, 1: 1, 2: -1})
    pieces = []
    p0 = 0
    for size in data.chunks[1]:  # one iteration per block of pings, not per pixel
        p1 = p0 + size
        j_lo, j_hi = _bracket(centres, p0, p1)
        pieces.append(
            da.map_blocks(
                _divide_numpy,
                data[:, p0:p1, :],
                trend[:, j_lo : j_hi + 1, :].rechunk({1: -1}),
                centres=centres[j_lo : j_hi + 1],
                pings=np.arange(p0, p1, dtype=np.float64),
                dtype=np.float32,
                meta=np.empty((0, 0, 0), dtype=np.float32),
            )
        )
        p0 = p1
    return da.concatenate(pieces, axis=1)


def normalise(
    leg: xr.Dataset,
    *,
    window_pings: int | None = 200,
    max_trend_pings: int = 2000,
    trend_smooth_m: float = 1.5,
    min_valid_fraction: float = 0.05,
    trend: xr.DataArray | None = None,
) -> xr.Dataset:
    """Remove the across-track gain / beam-pattern trend and mask the water column.

    Parameters
    ----------
    leg : xarray.Dataset
        A slant-range Leg, numpy- or dask-backed (kept lazy).
    window_pings, max_trend_pings, trend_smooth_m, min_valid_fraction
        Passed to :func:`across_track_trend` (``trend_smooth_m`` as ``smooth_m``).
    trend : xarray.DataArray, optional, dims (side, trend_ping, sample)
        A trend computed beforehand (e.g. by :func:`across_track_trend` on another
        leg of the survey, with ``window_pings=None``); when given, the other
        trend parameters are not used.

    Returns
    -------
    xarray.Dataset
        The Leg with ``intensity`` divided by the trend (float32, seabed
        background mean ~1), NaN where the slant range is below the altitude;
        provenance stage ``"normalise"``. The trend itself is
        :func:`across_track_trend` of the leg (not stored: on a dask-backed leg
        with several windows each block computes the trends it needs itself).
    """
    _require_slant_leg(leg, "normalise")
    masked = _water_masked(leg).transpose("side", "ping", "sample")
    if trend is None:
        starts, stops, kernel_kw = _trend_setup(
            leg,
            window_pings=window_pings,
            max_trend_pings=max_trend_pings,
            smooth_m=trend_smooth_m,
            min_valid_fraction=min_valid_fraction,
        )
        params: dict[str, Any] = {
            "window_pings": window_pings,
            "max_trend_pings": int(max_trend_pings),
            "trend_smooth_m": float(trend_smooth_m),
            "min_valid_fraction": float(min_valid_fraction),
            "n_trend_windows": int(starts.size),
        }
        if _is_dask(masked) and starts.size > 1:
            divided = _normalise_lazy_local(masked.data, starts, stops, kernel_kw)
        else:
            trend = across_track_trend(
                leg,
                window_pings=window_pings,
                max_trend_pings=max_trend_pings,
                smooth_m=trend_smooth_m,
                min_valid_fraction=min_valid_fraction,
            )
    else:
        n_sample = leg.sizes["sample"]
        if (
            trend.dims != ("side", "trend_ping", "sample")
            or trend.shape[0] != 2
            or trend.shape[2] != n_sample
            or "trend_ping" not in trend.coords
        ):
            msg = (
                "trend must have dims ('side', 'trend_ping', 'sample'), shape (2, n, "
                f"{n_sample}) and a 'trend_ping' coordinate; got {trend.dims} {trend.shape}"
            )
            raise ValueError(msg)
        params = {"trend": "given", "n_trend_windows": int(trend.sizes["trend_ping"])}
    if trend is not None:
        trend = trend.astype(np.float32)
        centres = np.asarray(trend["trend_ping"].values, dtype=np.float64)
        if _is_dask(masked):
            data = trend.data if isinstance(trend.data, da.Array) else da.from_array(trend.data)
            divided = _divide_lazy(masked.data, data, centres)
        else:
            pings = np.arange(leg.sizes["ping"], dtype=np.float64)
            divided = _divide_numpy(masked.values, np.asarray(trend.values), centres, pings)
    out = leg.copy()
    out["intensity"] = (
        ("side", "ping", "sample"),
        divided,
        {
            "units": "1",
            "long_name": "intensity over across-track trend (seabed background mean ~1)",
        },
    )
    return stamp(out, "normalise", params)


#: Pings (evenly spaced) over which :func:`seabed_level` takes its medians.
LEVEL_PINGS = 500


def _level_kernel(values: np.ndarray, slant: np.ndarray, altitude: np.ndarray) -> np.ndarray:
    """(2, 2 + n_sample): per side the seabed median, the water-column median, the profile.

    ``values`` (side, ping, sample) raw intensity of the subsampled pings; seabed is
    slant range at least 1.05 x the ping's altitude, water column at most 0.8 x
    (clear of the first return).
    """
    out = np.full((values.shape[0], 2 + values.shape[2]), np.nan)
    seabed = slant[None, :] >= 1.05 * altitude[:, None]
    water = (slant[None, :] <= 0.8 * altitude[:, None]) & (slant[None, :] > 0)
    for k in range(values.shape[0]):
        x = values[k].astype(np.float64)
        x[~np.isfinite(x)] = np.nan
        sea = np.where(seabed, x, np.nan)
        counts = np.count_nonzero(np.isfinite(sea), axis=0)
        prof = _nanmedian_pings(sea[None], counts[None])[0]
        prof[counts < 3] = np.nan
        good = np.isfinite(prof) & (prof > 0)
        if good.any():
            out[k, 0] = np.median(prof[good])
            out[k, 2:] = prof
        w = x[water & np.isfinite(x)]
        if w.size >= 50:
            out[k, 1] = np.median(w)
    return out


def seabed_level(leg: xr.Dataset, *, n_pings: int = LEVEL_PINGS) -> xr.Dataset:
    """How strong the seabed's echo is across track, and the noise level, in dB.

    The normalised image has a mean of ~1 at every range by construction, so the
    fading of the echo at far range (spreading, absorption, the beam pattern's edge)
    and the noise floor it fades into can only be seen in the recorded levels.
    Medians over ``n_pings`` evenly spaced pings of the raw intensity:

    - ``level_db(side, sample)``: each range bin's seabed median (slant range at
      least 1.05 x the altitude), in dB relative to the median over the side's
      bins;
    - ``noise_db(side)``: the median of the water column (slant range at most
      0.8 x the altitude, clear of the first return) on the same scale: what the
      receiver records with no seabed in the beam. NaN when the file records no
      water column (a time delay, an altitude near zero) or under 50 samples of it.

    A time-varied gain raises far-range noise above the water column's, so
    ``level_db - noise_db`` overstates the far-range signal-to-noise ratio of a
    TVG-corrected file; ``level_db`` alone (the echo's fade relative to the
    swath's typical level) holds either way.

    Parameters
    ----------
    leg : xarray.Dataset
        A slant-range Leg (raw intensity), numpy- or dask-backed (kept lazy).
    n_pings : int, default :data:`LEVEL_PINGS`
        Pings used, evenly spaced over the leg (all of a shorter leg).

    Returns
    -------
    xarray.Dataset
        ``level_db`` (side, sample) and ``noise_db`` (side), float64.
    """
    _require_slant_leg(leg, "seabed_level")
    if n_pings < 1:
        msg = f"seabed_level: n_pings must be >= 1, got {n_pings}"
        raise ValueError(msg)
    n = leg.sizes["ping"]
    idx = np.unique(np.linspace(0, n - 1, min(n, int(n_pings))).round().astype(int))
    values = leg["intensity"].transpose("side", "ping", "sample").data[:, idx, :]
    slant = np.asarray(leg["slant_range"].values, dtype=np.float64)
    altitude = np.asarray(leg["altitude"].values, dtype=np.float64)[idx]
    if isinstance(values, da.Array):
        values = values.rechunk({0: -1, 1: -1, 2: -1})
        stats = da.map_blocks(
            _level_kernel,
            values,
            slant,
            altitude,
            drop_axis=1,
            chunks=((values.shape[0],), (values.shape[2] + 2,)),
            dtype=np.float64,
            meta=np.empty((0, 0)),
        )
    else:
        stats = _level_kernel(np.asarray(values), slant, altitude)
    with np.errstate(divide="ignore", invalid="ignore"):
        ref = stats[:, :1]
        level = 10.0 * np.log10(stats[:, 2:] / ref)
        noise = 10.0 * np.log10(stats[:, 1] / stats[:, 0])
    return xr.Dataset(
        {
            "level_db": (("side", "sample"), level, {"units": "dB"}),
            "noise_db": (("side",), noise, {"units": "dB"}),
        },
        coords={"side": ("side", list(SIDES)), "slant_range": leg["slant_range"]},
        attrs={"n_level_pings": int(idx.size)},
    )


def _level_on_ground(level: xr.Dataset, altitude: np.ndarray, ground: np.ndarray) -> xr.DataArray:
    """``level_db`` on the ground-range grid at the leg's median altitude (side, ground_range)."""
    slant = np.asarray(level["slant_range"].values, dtype=np.float64)
    alt = float(np.nanmedian(altitude)) if altitude.size else 0.0
    at = np.sqrt(ground**2 + max(alt, 0.0) ** 2)

    def interp(row: np.ndarray) -> np.ndarray:
        return np.interp(at, slant, row, left=np.nan, right=np.nan)

    data = level["level_db"].data
    if isinstance(data, da.Array):
        on_ground = da.map_blocks(
            lambda b: np.stack([interp(r) for r in b]),
            data,
            chunks=((data.shape[0],), (ground.size,)),
            dtype=np.float64,
        )
    else:
        on_ground = np.stack([interp(r) for r in np.asarray(data)])
    return xr.DataArray(
        on_ground,
        dims=("side", "ground_range"),
        attrs={
            "units": "dB",
            "long_name": "seabed echo level relative to the side's median (raw data)",
        },
    )


def _ground_kernel(
    intensity: np.ndarray, altitude: np.ndarray, *, slant: np.ndarray, ground: np.ndarray
) -> np.ndarray:
    """Resample (..., n_samples) slant-range pings onto ``ground`` (m); altitude (...,)."""
    alt = np.maximum(np.asarray(altitude, dtype=np.float64), 0.0)
    s = np.sqrt(ground**2 + alt[..., None] ** 2)
    # Fractional sample index of each ground pixel's slant range (NaN outside the
    # recorded slant ranges), then linear interpolation between its two samples.
    pos = np.interp(s, slant, np.arange(slant.size, dtype=np.float64), left=np.nan, right=np.nan)
    pos = np.broadcast_to(pos, (*intensity.shape[:-1], ground.size))
    inside = np.isfinite(pos)
    i0 = np.clip(np.floor(np.where(inside, pos, 0.0)).astype(np.intp), 0, max(slant.size - 2, 0))
    i1 = np.minimum(i0 + 1, slant.size - 1)
    w = np.where(inside, pos, 0.0) - i0
    a = np.take_along_axis(intensity, i0, axis=-1)
    b = np.take_along_axis(intensity, i1, axis=-1)
    value = np.where(w > 0, a * (1.0 - w) + b * w, a)
    return np.where(inside, value, np.nan).astype(np.float32)


def _check_working_set(leg: xr.Dataset, intensity: xr.DataArray, n_ground: int, pixel: float):
    """Refuse a ground-range image larger than the leg's reading limit, before allocating it.

    The reader (:func:`mlo.io.open_xtf`) records its ``max_leg_bytes`` in the leg's
    attrs and checks the image at the default pixel size; a pixel size chosen here
    can make a larger one (half the pixel, twice the image).
    """
    # imported here: mlo.io's reader imports this module
    from mlo.io.budget import DEFAULT_MAX_LEG_BYTES, check_working_set

    limit = float(leg.attrs.get("max_leg_bytes", DEFAULT_MAX_LEG_BYTES))
    block = max(intensity.data.chunks[1]) if _is_dask(intensity) else intensity.sizes["ping"]
    check_working_set(
        n_pings=int(intensity.sizes["ping"]),
        n_samples=int(intensity.sizes["sample"]),
        n_ground=n_ground,
        block_pings=int(block),
        max_leg_bytes=limit if np.isfinite(limit) else None,
        path=_source(leg),
        detail=f" of {pixel:.3g} m to {n_ground * pixel:.6g} m",
        keyword="a larger pixel_size_m, or open_xtf(..., max_leg_bytes=...)",
    )


def to_ground_range(
    leg: xr.Dataset,
    *,
    pixel_size_m: float | None = None,
    max_ground_range_m: float | None = None,
) -> xr.Dataset:
    """Resample a slant-range Leg onto a uniform ground-range grid, per ping and side.

    Parameters
    ----------
    leg : xarray.Dataset
        A slant-range Leg (normally the output of :func:`normalise`), numpy- or
        dask-backed (kept lazy: one task per block of pings).
    pixel_size_m : float, optional
        Ground-range pixel size in metres; default :func:`default_pixel_size_m`
        (the along-track ping spacing, clipped to :data:`PIXEL_SIZE_LIMITS_M`,
        never finer than the slant-range bin).
    max_ground_range_m : float, optional
        Outer edge of the grid in metres; default the largest ground range any
        ping records, ``sqrt(max_slant**2 - min_altitude**2)``.

    Returns
    -------
    xarray.Dataset
        A GR leg: ``intensity(side, ping, ground_range)`` float32, pixel centres
        ``(j + 0.5) * pixel_size_m``; NaN in the water column and beyond the
        slant range recorded by each ping. Per-ping coordinates and attrs of the
        input, plus ``pixel_along_m`` (:func:`ping_spacing_m`), ``pixel_across_m``,
        ``ground_range_max_m``; provenance stage ``"to_ground_range"``.

    Raises
    ------
    LegValidationError
        When ``leg`` is not a slant-range Leg.
    SonarDataError
        When no ground range is imaged (altitude beyond the slant range).
    """
    _require_slant_leg(leg, "to_ground_range")
    _check_ground_grid(pixel_size_m, max_ground_range_m)
    pixel = default_pixel_size_m(leg) if pixel_size_m is None else float(pixel_size_m)
    slant = np.asarray(leg["slant_range"].values, dtype=np.float64)
    altitude = np.asarray(leg["altitude"].values, dtype=np.float64)
    if max_ground_range_m is None:
        alt_min = float(np.clip(altitude.min(), 0.0, None)) if altitude.size else 0.0
        max_ground = float(slant_to_ground_range(slant[-1], alt_min))
    else:
        max_ground = float(max_ground_range_m)
    n_ground = int(np.floor(max_ground / pixel + 1e-9)) if np.isfinite(max_ground) else 0
    if n_ground < 1:
        msg = (
            f"no ground range imaged: slant range reaches {slant[-1]:.3f} m, minimum altitude "
            f"{altitude.min():.3f} m, pixel {pixel:.3f} m"
        )
        raise SonarDataError(msg, path=_source(leg))
    intensity = leg["intensity"].transpose("side", "ping", "sample")
    if _is_dask(intensity):
        intensity = intensity.chunk({"side": -1, "sample": -1})
    _check_working_set(leg, intensity, n_ground, pixel)
    ground = (np.arange(n_ground, dtype=np.float64) + 0.5) * pixel
    altitude_da = xr.DataArray(altitude, dims=("ping",))
    if _is_dask(intensity):
        altitude_da = altitude_da.chunk({"ping": intensity.data.chunks[1]})
    resampled = xr.apply_ufunc(
        _ground_kernel,
        intensity.drop_vars(list(intensity.coords)),
        altitude_da,
        input_core_dims=[["sample"], []],
        output_core_dims=[["ground_range"]],
        dask="parallelized",
        output_dtypes=[np.float32],
        dask_gufunc_kwargs={"output_sizes": {"ground_range": n_ground}},
        kwargs={"slant": slant, "ground": ground},
    )
    ping_coords = {name: c for name, c in leg.coords.items() if c.dims == ("ping",)}
    coords: dict[str, Any] = {
        "side": ("side", list(SIDES)),
        "ground_range": ("ground_range", ground, {"units": "m", "long_name": "ground range"}),
        **ping_coords,
    }
    attrs = dict(leg.attrs)
    attrs.update(
        pixel_along_m=float(ping_spacing_m(leg)),
        pixel_across_m=pixel,
        ground_range_max_m=float(ground[-1] + 0.5 * pixel),
    )
    out = xr.Dataset(
        {
            "intensity": (
                ("side", "ping", "ground_range"),
                resampled.transpose("side", "ping", "ground_range").data,
                dict(leg["intensity"].attrs),
            )
        },
        coords=coords,
        attrs=attrs,
    )
    params = {
        "pixel_size_m": None if pixel_size_m is None else pixel,
        "pixel_across_m": pixel,
        "max_ground_range_m": None if max_ground_range_m is None else max_ground,
        "n_ground_range": n_ground,
    }
    return stamp(out, "to_ground_range", params)


def _first_return(
    block: np.ndarray, *, slant: np.ndarray, smooth_bins: int, min_bin: int, min_contrast: float
) -> np.ndarray:
    """First bottom return (slant range, m) of each (side, ping) of a block; NaN if none."""
    # Trailing mean over the last smooth_bins samples (a cumulative sum: scipy's
    # centred box filters would find the edge early, leaving water column unmasked;
    # a trailing one finds it up to smooth_bins samples late, masking a little seabed).
    values = np.asarray(block, dtype=np.float64)
    csum = np.cumsum(values, axis=-1)
    lagged = np.zeros_like(csum)
    lagged[..., smooth_bins:] = csum[..., :-smooth_bins]
    count = np.minimum(np.arange(1, values.shape[-1] + 1), smooth_bins)
    smooth = ((csum - lagged) / count)[..., min_bin:]
    # Per ping: water level = 5th percentile, seabed level = 90th percentile of the
    # smoothed ping; the first return is the first crossing of their geometric mean.
    lo, hi = np.percentile(smooth, [5.0, 90.0], axis=-1)
    lo = np.maximum(lo, 1e-12 * np.maximum(hi, 1e-30))
    threshold = np.sqrt(lo * hi)
    above = smooth > threshold[..., None]
    found = above.any(axis=-1) & (hi >= min_contrast * lo)
    first = np.argmax(above, axis=-1) + min_bin
    return np.where(found, slant[first], np.nan)


def track_bottom(
    leg: xr.Dataset,
    *,
    smooth_m: float = 0.15,
    min_range_m: float = 0.5,
    along_pings: int = 5,
    min_contrast: float = 4.0,
    max_deviation: float = 0.5,
) -> xr.DataArray:
    """Altitude from the first bottom return of each ping (a bottom track).

    Altimeter readings and the sidescan's own first return can disagree (on the
    real Iver2 leg the first return is 12-16 % beyond the recorded altitude, the
    same on both sides), which leaves unmasked water column and distorts ground
    ranges near nadir. Per ping and side the intensity is smoothed along range
    over the last ``smooth_m``; the first return is the first sample (beyond
    ``min_range_m``) above the geometric mean of the ping's water level (5th
    percentile) and seabed level (90th percentile). The nearer of the two sides
    is taken (the seabed nearest the sonar, as an altimeter measures it), then a
    running median over ``along_pings`` pings.

    Parameters
    ----------
    leg : xarray.Dataset
        A slant-range Leg; a dask-backed leg is read block by block (one pass,
        memory bounded by a block), and the result is computed.
    smooth_m : float, default 0.15
        Smoothing length along range (m): a trailing mean, so the edge is found
        up to this much late (never early).
    min_range_m : float, default 0.5
        Samples nearer than this are ignored (transmit pulse, first-sample glitches).
    along_pings : int, default 5
        Running-median length along track (pings), 1 for none.
    min_contrast : float, default 4.0
        A side's ping without a seabed level at least this many times its water
        level has no first return.
    max_deviation : float, default 0.5
        Where the recorded altitude is positive, a track outside
        ``[(1 - max_deviation), (1 + max_deviation)] x altitude`` (+- 1 m) is
        rejected for that ping.

    Returns
    -------
    xarray.DataArray, dims (ping,)
        Altitude in metres (numpy-backed): the bottom track, or the recorded
        altitude at pings where no first return was found or it was rejected;
        their number is in ``attrs["fallback_pings"]``.
    """
    _require_slant_leg(leg, "track_bottom")
    if not (np.isfinite(smooth_m) and smooth_m >= 0 and np.isfinite(min_range_m)):
        msg = f"smooth_m and min_range_m must be finite and >= 0, got {smooth_m}, {min_range_m}"
        raise ValueError(msg)
    if int(along_pings) < 1 or min_contrast <= 1.0 or max_deviation <= 0:
        msg = (
            "need along_pings >= 1, min_contrast > 1 and max_deviation > 0, got "
            f"{along_pings}, {min_contrast}, {max_deviation}"
        )
        raise ValueError(msg)
    slant = np.asarray(leg["slant_range"].values, dtype=np.float64)
    bin_m = float(np.median(np.diff(slant))) if slant.size > 1 else 1.0
    min_bin = int(np.searchsorted(slant, min_range_m))
    if min_bin >= slant.size - 1:
        msg = f"min_range_m {min_range_m} leaves no samples (slant range ends at {slant[-1]:.3f} m)"
        raise ValueError(msg)
    kernel_kw = {
        "slant": slant,
        "smooth_bins": max(1, round(smooth_m / bin_m)),
        "min_bin": min_bin,
        "min_contrast": float(min_contrast),
    }
    intensity = leg["intensity"].transpose("side", "ping", "sample")
    if _is_dask(intensity):
        data = intensity.data.rechunk({0: -1, 2: -1})
        first = da.map_blocks(
            _first_return, data, drop_axis=2, dtype=np.float64, **kernel_kw
        ).compute()
    else:
        first = _first_return(intensity.values, **kernel_kw)
    # Both sides NaN: no track at this ping (fmin of two NaNs is NaN, silently).
    tracked = np.fmin(first[0], first[1])
    nav = np.asarray(leg["altitude"].values, dtype=np.float64)
    check = nav > 0
    band = max_deviation * nav + 1.0
    rejected = check & (np.abs(tracked - nav) > band)
    missing = ~np.isfinite(tracked) | rejected
    if int(along_pings) > 1 and (~missing).any():
        filled = np.where(
            missing,
            np.interp(np.arange(tracked.size), np.flatnonzero(~missing), tracked[~missing]),
            tracked,
        )
        tracked = ndimage.median_filter(filled, size=int(along_pings), mode="nearest")
    altitude = np.where(missing, nav, tracked)
    return xr.DataArray(
        altitude,
        dims=("ping",),
        attrs={
            "units": "m",
            "long_name": "altitude from the sidescan's first bottom return",
            "fallback_pings": int(missing.sum()),
            "median_track_minus_recorded_m": float(np.median(altitude - nav)),
        },
        name="altitude",
    )


def with_bottom_track(leg: xr.Dataset, **kw: Any) -> xr.Dataset:
    """The leg with ``altitude`` replaced by :func:`track_bottom` (``**kw`` passed on).

    The recorded altitude is kept as coordinate ``altitude_recorded``; provenance
    stage ``"track_bottom"`` records the parameters and the fallback count.
    """
    track = track_bottom(leg, **kw)
    out = leg.assign_coords(
        altitude_recorded=("ping", np.asarray(leg["altitude"].values), leg["altitude"].attrs),
        altitude=("ping", track.values, {"units": "m", "long_name": track.attrs["long_name"]}),
    )
    params = dict(kw)
    params["fallback_pings"] = track.attrs["fallback_pings"]
    params["median_track_minus_recorded_m"] = track.attrs["median_track_minus_recorded_m"]
    return stamp(out, "track_bottom", params)


#: Valid values of ``preprocess(altitude=...)``.
ALTITUDE_SOURCES: tuple[str, ...] = ("recorded", "bottom_track")


def validate_preprocess_params(
    *,
    pixel_size_m: float | None = None,
    max_ground_range_m: float | None = None,
    altitude: str = "recorded",
    **kw: Any,
) -> None:
    """Check the keywords of :func:`preprocess` (which calls this before any work).

    Raises
    ------
    TypeError
        On a keyword :func:`normalise` does not take (the valid ones listed).
    ValueError
        On an unknown ``altitude`` source or a pixel size or range that is not a
        positive number of metres.
    """
    valid = {
        "window_pings",
        "max_trend_pings",
        "trend_smooth_m",
        "min_valid_fraction",
        "trend",
    }
    unknown = sorted(set(kw) - valid)
    if unknown:
        msg = f"unknown preprocess option(s) {unknown}; valid: {sorted(valid)}"
        raise TypeError(msg)
    if altitude not in ALTITUDE_SOURCES:
        msg = f"altitude must be one of {ALTITUDE_SOURCES}, got {altitude!r}"
        raise ValueError(msg)
    _check_ground_grid(pixel_size_m, max_ground_range_m)


def _check_ground_grid(pixel_size_m: float | None, max_ground_range_m: float | None) -> None:
    """``pixel_size_m`` and ``max_ground_range_m`` None or positive finite metres."""
    for name, value in (("pixel_size_m", pixel_size_m), ("max_ground_range_m", max_ground_range_m)):
        if value is None:
            continue
        number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
            value, (bool, np.bool_)
        )
        if not (number and np.isfinite(value) and value > 0):
            msg = f"{name} must be a positive number of metres, got {value}"
            raise ValueError(msg)


def preprocess(
    leg: xr.Dataset,
    *,
    pixel_size_m: float | None = None,
    max_ground_range_m: float | None = None,
    altitude: str = "recorded",
    **kw: Any,
) -> xr.Dataset:
    """:func:`normalise` then :func:`to_ground_range`: a slant-range Leg to a GR leg.

    Parameters
    ----------
    leg : xarray.Dataset
        A slant-range Leg, numpy- or dask-backed (kept lazy).
    pixel_size_m, max_ground_range_m
        Passed to :func:`to_ground_range`.
    altitude : {"recorded", "bottom_track"}, default "recorded"
        The altitude that masks the water column and maps slant to ground range:
        the leg's own ``altitude`` coordinate, or :func:`with_bottom_track` (one
        extra pass over the leg's data, computed here; default parameters).
    **kw
        Passed to :func:`normalise` (``window_pings``, ``max_trend_pings``, ``trend_smooth_m``,
        ``min_valid_fraction``, ``trend``).

    Returns
    -------
    xarray.Dataset
        The GR leg (see :func:`to_ground_range`), seabed background mean ~1, with
        :func:`seabed_level` of the raw leg: ``seabed_level_db`` (side,
        ground_range; at the leg's median altitude) and ``noise_level_db`` (side),
        which :func:`mlo.detect.coverage` reads to exclude where the echo has faded.
    """
    validate_preprocess_params(
        pixel_size_m=pixel_size_m, max_ground_range_m=max_ground_range_m, altitude=altitude, **kw
    )
    if altitude == "bottom_track":
        leg = with_bottom_track(leg)
    gr = to_ground_range(
        normalise(leg, **kw), pixel_size_m=pixel_size_m, max_ground_range_m=max_ground_range_m
    )
    level = seabed_level(leg)
    ground = np.asarray(gr["ground_range"].values, dtype=np.float64)
    gr["seabed_level_db"] = _level_on_ground(
        level, np.asarray(leg["altitude"].values, dtype=np.float64), ground
    )
    gr["noise_level_db"] = level["noise_db"].drop_vars("slant_range", errors="ignore")
    return gr
