"""Detection over a whole ground-range leg: tiles with halos over dask, prescreen, pairs.

Each side's image is cut into tiles of ``tile_pings x tile_cols`` pixels and segmented
tile by tile with ``dask.array.map_overlap`` (a halo of ``halo_px`` pixels on every side,
trimmed afterwards), so each tile's class laws are fitted to that tile's seabed. A cheap
prescreen (a box mean after normalising the tile by its median; a tile none of whose
pixels is darker than ``prescreen_shadow`` or brighter than ``prescreen_highlight``
holds nothing but seabed) skips the MRF on plain tiles; they are labelled background
and counted in ``Detections.stats``. The whole-leg labels are then searched for
highlight-shadow pairs (:func:`mlo.detect.candidates.find_pairs`).

No scheduler is chosen here: ``dask.compute`` uses whatever the caller has set up (the
threaded default, or a ``distributed`` client).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import dask
import dask.array as da
import numpy as np
import xarray as xr
from scipy import ndimage

from mlo.detect.candidates import Candidate, SizeLimits, find_pairs
from mlo.detect.coverage import COVERAGE_DEFAULTS, coverage_mask, validate_coverage_params
from mlo.detect.mrf import (
    BACKGROUND,
    DATA_WINDOW,
    segment,
    segment_passes,
    speckle_thresholds,
    window_shape,
)
from mlo.errors import SonarDataError
from mlo.leg import SIDES
from mlo.seabed import class_area_km2, seabed_map, validate_seabed_params

__all__ = ["Detections", "detect", "prescreen", "validate_prescreen_params"]


@dataclass
class Detections:
    """What :func:`detect` found in one ground-range leg.

    Attributes
    ----------
    labels : xarray.DataArray of uint8, dims (side, ping, ground_range)
        MRF labels (0 shadow, 1 background, 2 highlight), coords of the leg.
    candidates : list of Candidate
        Highlight-shadow pairs, both sides, those too large for a mine included
        (``Candidate.flag`` set).
    stats : dict
        ``tiles``, ``tiles_skipped``, ``pixels``, ``pixels_segmented``, ``seconds``
        (the MRF's wall time), ``megapixels_per_s``, ``candidates``, ``flagged``, per
        side and in total; ``coverage_seconds``, ``candidates_seconds`` and
        ``seabed_seconds``: the wall time of the coverage mask, of the candidates
        (:func:`mlo.detect.find_pairs`, both passes) and of the seabed map.
    params : dict
        The parameters used (for provenance).
    seabed : xarray.Dataset or None
        The seabed map of the leg's usable seabed (:func:`mlo.seabed.seabed_map`, with
        the MRF labels), or None when not asked for.
    """

    labels: xr.DataArray
    candidates: list[Candidate]
    stats: dict[str, Any] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)
    seabed: xr.Dataset | None = None


def prescreen(
    tile: np.ndarray,
    *,
    window: int = 5,
    p: float = 1e-8,
    shadow: float = 0.6,
    highlight: float = 2.0,
    min_boxes: int = 3,
) -> bool:
    """Whether a tile may hold an object (True) or nothing but seabed (False).

    The tile's box means (``window`` x ``window`` pixels, relative to their median) are
    compared with :func:`mlo.detect.mrf.speckle_thresholds` of probability ``p``: a
    tile with fewer than ``min_boxes`` box means beyond them holds only seabed.

    Parameters
    ----------
    tile : ndarray, shape (n_rows, n_cols)
        Intensity, NaN = no data.
    window : int
        Side (pixels) of the box mean. Default 5.
    p : float
        Per-box probability that plain seabed crosses a threshold. Default 1e-8 (a
        512 x 512 tile of plain seabed is kept with probability ~ 0.3 %).
    shadow, highlight : float
        The dark threshold is at most ``shadow`` and the bright one at least
        ``highlight`` times the median. Defaults 0.6 and 2.0.
    min_boxes : int
        Box means beyond the thresholds needed to keep the tile. Default 3.

    Returns
    -------
    bool
    """
    x = np.asarray(tile, dtype=np.float32)
    valid = np.isfinite(x)
    if np.count_nonzero(valid) < window * window:
        return False
    vf = valid.astype(np.float32)
    num = ndimage.uniform_filter(
        np.where(valid, x, 0.0).astype(np.float32), window, mode="constant"
    )
    den = ndimage.uniform_filter(vf, window, mode="constant")
    full = den > 0.99
    if not full.any():
        return False
    mean = num[full] / den[full]
    # The median of the box means is a robust estimate of the seabed level (for
    # speckle the pixel median is not: it is 0.69 of the mean for exponential speckle).
    level = float(np.median(mean))
    if not level > 0:
        return bool(np.count_nonzero(mean > 0) >= min_boxes)
    mean /= level
    dark, bright = speckle_thresholds(mean, p=p, shadow=shadow, highlight=highlight)
    return bool(np.count_nonzero((mean < dark) | (mean > bright)) >= min_boxes)


def validate_prescreen_params(
    *,
    window: int = 5,
    p: float = 1e-8,
    shadow: float = 0.6,
    highlight: float = 2.0,
    min_boxes: int = 3,
) -> None:
    """Check the keywords of :func:`prescreen` (:func:`detect` calls this before any tile).

    ``window`` must be an integer in [1, 255] pixels (the box mean's side),
    ``min_boxes`` one in [1, 10**6], ``p`` in (0, 1), ``shadow`` and ``highlight``
    positive numbers.

    Parameters
    ----------
    window, p, shadow, highlight, min_boxes
        As in :func:`prescreen`.

    Raises
    ------
    ValueError
        Naming the first bad keyword.
    """
    for name, value, high in (("window", window, 255), ("min_boxes", min_boxes, 1_000_000)):
        integer = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
        if not (integer and 1 <= value <= high):
            msg = f"prescreen: {name} must be an integer in [1, {high}], got {value!r}"
            raise ValueError(msg)
    for name, value in (("p", p), ("shadow", shadow), ("highlight", highlight)):
        number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
            value, (bool, np.bool_)
        )
        if not (number and np.isfinite(value) and value > 0 and (name != "p" or value < 1)):
            where = "(0, 1)" if name == "p" else "> 0"
            msg = f"prescreen: {name} must be a number {where}, got {value!r}"
            raise ValueError(msg)


def _segment_block(
    block: np.ndarray,
    *,
    use_prescreen: bool,
    prescreen_params: Mapping[str, Any],
    segment_params: Mapping[str, Any],
    thin_window: tuple[int, int] | None,
) -> np.ndarray:
    """MRF labels of a tile; with ``thin_window``, both passes as ``labels + 3 * thin``."""
    if use_prescreen and not prescreen(block, **prescreen_params):
        code = BACKGROUND if thin_window is None else BACKGROUND + 3 * BACKGROUND
        return np.full(block.shape, code, dtype=np.uint8)
    if thin_window is None:
        return segment(block, **segment_params)
    # one normalisation and initialisation for both passes (segment_passes)
    kw = dict(segment_params)
    first = kw.pop("data_window", DATA_WINDOW)
    labels, thin = (r.labels for r in segment_passes(block, (first, thin_window), **kw))
    return labels + np.uint8(3) * thin


def _flag_block(
    block: np.ndarray, *, use_prescreen: bool, prescreen_params: Mapping[str, Any]
) -> np.ndarray:
    ok = prescreen(block, **prescreen_params) if use_prescreen else True
    return np.array([[ok]], dtype=bool)


#: Share of a flagged first-pass highlight that mine-sized thin-pass echoes must cover
#: for them to replace it (:func:`_merge_passes`).
SUPERSEDE_FRACTION = 0.5


def _merge_passes(
    primary: list[Candidate], thin: list[Candidate], shape: tuple[int, int]
) -> tuple[list[Candidate], int]:
    """The primary candidates and the thin pass's that are not the same echo again.

    A thin-pass candidate whose highlight shares a pixel with the highlight of an
    unflagged primary candidate is that candidate again, and is dropped. One that shares
    a pixel with a flagged (too large) primary candidate is kept only if the thin pass
    finds it mine-sized and unflagged, and made of whole highlight components: its
    narrower highlight has come apart from the rock it touched. Flagged in the thin pass
    too, it is the same large object again; cut out of a group of highlights that
    share a shadow (``sizes["split_from_group"]``), it is a fragment of one echo that
    the narrower window broke up.
    When such freed echoes cover at least ``SUPERSEDE_FRACTION`` of a flagged primary
    candidate's highlight, they replace it (one object, one contact per pass). The
    thin pass's own candidates inside a too-large one of its own were already
    flagged as its parts by :func:`find_pairs`. The kept ones carry
    ``sizes["thin_pass"] = 1``. Returns the merged list (sorted like
    :func:`find_pairs`) and the number kept.
    """
    ok = np.zeros(shape, dtype=bool)
    large = np.zeros(shape, dtype=bool)
    for c in primary:
        r0, r1, c0, c1 = c.bbox
        (large if c.flag else ok)[r0:r1, c0:c1] |= c.highlight_mask
    kept = []
    freed = np.zeros(shape, dtype=bool)
    for c in thin:
        r0, r1, c0, c1 = c.bbox
        if np.any(ok[r0:r1, c0:c1] & c.highlight_mask):
            continue
        if np.any(large[r0:r1, c0:c1] & c.highlight_mask):
            if c.flag or "split_from_group" in c.sizes:
                continue
            freed[r0:r1, c0:c1] |= c.highlight_mask
        c.sizes["thin_pass"] = 1.0
        kept.append(c)
    # A flagged primary candidate that the thin pass's freed echoes cover for the most
    # part was mine-sized echoes bridged by the square window: kept beside them, it
    # would be a second contact on the same object in this leg.
    superseded = set()
    for k, c in enumerate(primary):
        r0, r1, c0, c1 = c.bbox
        if c.flag and np.count_nonzero(freed[r0:r1, c0:c1] & c.highlight_mask) >= (
            SUPERSEDE_FRACTION * np.count_nonzero(c.highlight_mask)
        ):
            superseded.add(k)
    merged = [c for k, c in enumerate(primary) if k not in superseded] + kept
    merged.sort(key=lambda c: c.centroid_rc)
    return merged, len(kept)


def detect(
    gr_leg: xr.Dataset,
    *,
    tile_pings: int = 512,
    tile_cols: int = 512,
    halo_px: int = 32,
    use_prescreen: bool = True,
    prescreen_params: Mapping[str, Any] | None = None,
    segment_params: Mapping[str, Any] | None = None,
    limits: SizeLimits | None = None,
    background_m: float = 8.0,
    lookahead_m: float = 1.5,
    weak_shadow_ratio: float = 0.85,
    strong_highlight_ratio: float = 3.0,
    split_necks: bool = True,
    thin_pass: bool = True,
    thin_window: tuple[int, int] = (3, 1),
    use_coverage: bool = True,
    coverage_params: Mapping[str, Any] | None = None,
    use_seabed: bool = True,
    seabed_params: Mapping[str, Any] | None = None,
) -> Detections:
    """MRF labels and highlight-shadow candidates for both sides of a ground-range leg.

    Parameters
    ----------
    gr_leg : xarray.Dataset
        A ground-range leg (dims side, ping, ground_range; attrs ``pixel_along_m``,
        ``pixel_across_m``; per-ping ``altitude``). Intensity may be dask-backed.
    tile_pings, tile_cols : int
        Tile size, pixels. Defaults 512 x 512.
    halo_px : int
        Halo on each side of a tile, pixels. Default 32.
    use_prescreen : bool
        Skip the MRF on tiles that :func:`prescreen` finds plain. Default True.
    prescreen_params : mapping, optional
        Keyword arguments of :func:`prescreen`.
    segment_params : mapping, optional
        Keyword arguments of :func:`mlo.detect.segment_full`.
    limits : SizeLimits, optional
        Mine-like size limits (metres). Default ``SizeLimits()``.
    background_m : float
        Block size (metres) of the MRF's local normalisation (``background_block`` of
        :func:`mlo.detect.segment_full`, unless ``segment_params`` sets it). Default 8.
    lookahead_m : float
        Range (metres) behind a highlight pixel in which the MRF's sidescan prior looks
        for shadow (``lookahead_px``); the highlight-to-shadow window ``shadow_gap_px`` is
        ``limits.gap_m``. Default 1.5.
    weak_shadow_ratio : float
        A mine-sized highlight without an MRF shadow is kept when the metre of seabed
        behind it is darker than this ratio of the seabed around (see
        :func:`mlo.detect.find_pairs`). Default 0.85.
    strong_highlight_ratio : float
        ... or when its mean is this many times the seabed's (and the seabed behind it
        is not brighter). Default 3.0.
    split_necks : bool
        Cut a highlight too large only because a mine touches a rock at its necks
        (see :func:`mlo.detect.find_pairs`). Default True.
    thin_pass : bool
        Segment every tile a second time with the data window ``thin_window`` and add
        the pairs found there that are new echoes, not first-pass pairs seen again
        (:func:`_merge_passes`). The square window of the first pass averages a
        highlight one pixel deep in range, or the shadow of a cylinder pointing at the
        sonar (three or four pings wide), into the seabed when the seabed law is broad
        (rock), and its smoothing bridges a mine's highlight to a stone's beside it; a
        window one column wide keeps them apart. Default True: it finds more mines on
        rocky seabed for a few per cent more false alarms. It runs the MRF twice.
    thin_window : (int, int)
        The second pass's ``data_window`` (rows, columns). Default (3, 1).
    use_coverage : bool
        Mask, before segmenting, the seabed that cannot hold a contact: the
        first-return line (by default; the steep near-nadir zone with
        ``max_grazing_deg`` below 90) and far ranges whose echo has faded to the noise (see
        :func:`mlo.detect.coverage.coverage_mask`; the area excluded per reason goes
        into ``stats["coverage"]``). Default True.
    coverage_params : mapping, optional
        Keyword arguments of :func:`mlo.detect.coverage.coverage_mask`.
    use_seabed : bool
        Characterise the usable seabed per tile (:func:`mlo.seabed.seabed_map`, with
        the MRF labels): ``Detections.seabed``, and the area of each class in
        ``stats["seabed_km2"]``. Default True.
    seabed_params : mapping, optional
        Keyword arguments of :func:`mlo.seabed.seabed_map`.

    Returns
    -------
    Detections

    Raises
    ------
    SonarDataError
        If the leg is not a ground-range leg or lacks its pixel sizes.
    ValueError
        If a tile is smaller than 16 pixels, ``halo_px`` is negative, or
        ``prescreen_params`` or ``thin_window`` is invalid.
    """
    _check_leg(gr_leg)
    for name, value in (("tile_pings", tile_pings), ("tile_cols", tile_cols)):
        if value < 16:
            msg = f"detect: {name} must be >= 16, got {value}"
            raise ValueError(msg)
    if halo_px < 0:
        msg = f"detect: halo_px must be >= 0, got {halo_px}"
        raise ValueError(msg)
    pre = dict(prescreen_params or {})
    validate_prescreen_params(**pre)
    seg = dict(segment_params or {})
    cov = dict(coverage_params or {})
    validate_coverage_params(**cov)
    sea = dict(seabed_params or {})
    validate_seabed_params(**sea)
    coverage_stats: dict[str, Any] | None = None
    start = time.perf_counter()
    if use_coverage:
        # The leg itself is not changed; a masked copy shares its coordinates.
        usable, coverage_stats = coverage_mask(gr_leg, **cov)
        if not usable.all():
            keep = xr.DataArray(usable, dims=("side", "ping", "ground_range"))
            gr_leg = gr_leg.assign(intensity=gr_leg["intensity"].where(keep))
    coverage_seconds = time.perf_counter() - start
    thin_window = window_shape(thin_window, name="detect: thin_window", pair_only=True)
    lim = SizeLimits() if limits is None else limits
    pix_al = float(gr_leg.attrs["pixel_along_m"])
    pix_ac = float(gr_leg.attrs["pixel_across_m"])
    gr = np.asarray(gr_leg["ground_range"].values, dtype=np.float64)
    alt = np.asarray(gr_leg["altitude"].values, dtype=np.float64)
    seg.setdefault("background_block", max(0, round(background_m / pix_ac)))
    seg.setdefault("lookahead_px", max(1, round(lookahead_m / pix_ac)))
    seg.setdefault("shadow_gap_px", max(1, round(lim.gap_m / pix_ac)))
    start = time.perf_counter()
    tiles = _segment_sides(
        gr_leg,
        tile=(tile_pings, tile_cols),
        halo_px=halo_px,
        use_prescreen=use_prescreen,
        prescreen_params=pre,
        segment_params=seg,
        thin_window=thin_window if thin_pass else None,
    )
    seconds = time.perf_counter() - start
    start = time.perf_counter()
    candidates: list[Candidate] = []
    stats: dict[str, Any] = {"per_side": {}, "coverage_seconds": coverage_seconds}
    for k, side in enumerate(SIDES):
        pair_kw = {
            "side": side,
            "pixel_along_m": pix_al,
            "pixel_across_m": pix_ac,
            "ground_range_m": gr,
            "altitude_m": alt,
            "valid": np.isfinite(tiles.images[k]),
            "limits": lim,
            "image": tiles.images[k],
            "weak_shadow_ratio": weak_shadow_ratio,
            "strong_highlight_ratio": strong_highlight_ratio,
            "split_necks": split_necks,
        }
        cands = find_pairs(tiles.labels[k], **pair_kw)
        n_thin = 0
        if tiles.thin is not None:
            cands, n_thin = _merge_passes(
                cands, find_pairs(tiles.thin[k], **pair_kw), tiles.labels[k].shape
            )
        candidates.extend(cands)
        stats["per_side"][side] = {
            "tiles": int(tiles.flags[k].size),
            "tiles_skipped": int(np.count_nonzero(~tiles.flags[k])),
            "candidates": len(cands),
            "thin_pass_candidates": n_thin,
            "flagged": sum(c.flag is not None for c in cands),
        }
    stats["candidates_seconds"] = time.perf_counter() - start
    _leg_totals(stats, candidates, n_pix=int(tiles.labels.size), seconds=seconds)
    labels = _labels_array(gr_leg, tiles.labels)
    smap = None
    if use_seabed:
        start = time.perf_counter()
        smap = seabed_map(gr_leg, labels=labels, **sea).load()
        area = class_area_km2(smap).sel(side="total")
        names = [str(k) for k in area["seabed"].values]
        stats["seabed_km2"] = dict(zip(names, map(float, area.values), strict=True))
        stats["seabed_seconds"] = time.perf_counter() - start
    if coverage_stats is not None:
        stats["coverage"] = {k: v for k, v in coverage_stats.items() if k != "params"}
    params = {
        "tile_pings": tile_pings,
        "tile_cols": tile_cols,
        "halo_px": halo_px,
        "use_prescreen": use_prescreen,
        "background_m": background_m,
        "lookahead_m": lookahead_m,
        "weak_shadow_ratio": weak_shadow_ratio,
        "strong_highlight_ratio": strong_highlight_ratio,
        "split_necks": split_necks,
        "thin_pass": thin_pass,
        "thin_window": list(thin_window),
        "use_coverage": use_coverage,
        "coverage_params": {**COVERAGE_DEFAULTS, **cov},
        "use_seabed": use_seabed,
        "seabed_params": sea,
        "prescreen_params": pre,
        "segment_params": seg,
        "limits": lim.__dict__,
    }
    return Detections(labels=labels, candidates=candidates, stats=stats, params=params, seabed=smap)


def _check_leg(gr_leg: xr.Dataset) -> None:
    """Refuse a leg that is not a ground-range leg with its pixel sizes and altitude.

    Raises
    ------
    SonarDataError
        Listing every problem found.
    """
    leg_id = str(gr_leg.attrs.get("leg_id", "?"))
    problems = []
    if "ground_range" not in gr_leg.dims:
        problems.append("no 'ground_range' dim (run mlo.preprocess.preprocess first)")
    for key in ("pixel_along_m", "pixel_across_m"):
        value = gr_leg.attrs.get(key)
        if not isinstance(value, (int, float, np.number)) or not value > 0:
            problems.append(f"attribute {key!r} must be a positive number, got {value!r}")
    if "altitude" not in gr_leg.coords:
        problems.append("per-ping coordinate 'altitude' is missing")
    if problems:
        msg = f"leg {leg_id}: not a ground-range leg: " + "; ".join(problems)
        raise SonarDataError(msg)


class _Segmented(NamedTuple):
    """What :func:`_segment_sides` computed, one entry per side of :data:`SIDES`."""

    #: First-pass MRF labels, shape (side, ping, ground_range).
    labels: np.ndarray
    #: Thin-pass labels (same shape), or None without the thin pass.
    thin: np.ndarray | None
    #: Per side, the prescreen's keep flag of each tile.
    flags: tuple[np.ndarray, ...]
    #: Per side, the intensity image.
    images: tuple[np.ndarray, ...]


def _segment_sides(
    gr_leg: xr.Dataset,
    *,
    tile: tuple[int, int],
    halo_px: int,
    use_prescreen: bool,
    prescreen_params: Mapping[str, Any],
    segment_params: Mapping[str, Any],
    thin_window: tuple[int, int] | None,
) -> _Segmented:
    """Both sides segmented tile by tile with halos, in one ``dask.compute``."""
    label_arrays, flag_arrays, image_arrays = [], [], []
    for side in SIDES:
        arr = gr_leg["intensity"].sel(side=side).data
        if not isinstance(arr, da.Array):
            arr = da.from_array(np.asarray(arr), chunks=tile)
        else:
            arr = arr.rechunk(tile)
        # dask refuses a halo deeper than the array (a leg of a few pings).
        depth = (
            min(halo_px, tile[0] // 2, max(arr.shape[0] - 1, 0)),
            min(halo_px, tile[1] // 2, max(arr.shape[1] - 1, 0)),
        )
        labs = da.map_overlap(
            _segment_block,
            arr,
            depth={0: depth[0], 1: depth[1]},
            boundary="none",
            trim=True,
            dtype=np.uint8,
            use_prescreen=use_prescreen,
            prescreen_params=prescreen_params,
            segment_params=segment_params,
            thin_window=thin_window,
        )
        flags = da.map_overlap(
            _flag_block,
            arr,
            depth={0: depth[0], 1: depth[1]},
            boundary="none",
            trim=False,
            chunks=((1,) * arr.numblocks[0], (1,) * arr.numblocks[1]),
            dtype=bool,
            use_prescreen=use_prescreen,
            prescreen_params=prescreen_params,
        )
        label_arrays.append(labs)
        flag_arrays.append(flags)
        image_arrays.append(arr)
    computed = dask.compute(*label_arrays, *flag_arrays, *image_arrays)
    n = len(SIDES)
    codes = np.stack(computed[:n])
    thin = thin_window is not None
    return _Segmented(
        labels=codes % 3 if thin else codes,
        thin=codes // 3 if thin else None,
        flags=computed[n : 2 * n],
        images=computed[2 * n :],
    )


def _leg_totals(
    stats: dict[str, Any], candidates: list[Candidate], *, n_pix: int, seconds: float
) -> None:
    """Add the whole leg's figures to ``stats`` (whose ``per_side`` is filled)."""
    tiles = sum(s["tiles"] for s in stats["per_side"].values())
    skipped = sum(s["tiles_skipped"] for s in stats["per_side"].values())
    stats.update(
        tiles=tiles,
        tiles_skipped=skipped,
        pixels=n_pix,
        seconds=seconds,
        megapixels_per_s=n_pix / 1e6 / seconds if seconds > 0 else float("inf"),
        candidates=len(candidates),
        thin_pass_candidates=sum(s["thin_pass_candidates"] for s in stats["per_side"].values()),
        flagged=sum(c.flag is not None for c in candidates),
    )


def _labels_array(gr_leg: xr.Dataset, labels: np.ndarray) -> xr.DataArray:
    """The labels (side, ping, ground_range) with the leg's coordinates and flag attrs."""
    return xr.DataArray(
        labels,
        dims=("side", "ping", "ground_range"),
        coords={
            "side": list(SIDES),
            "ping": gr_leg["ping"],
            "ground_range": gr_leg["ground_range"],
        },
        name="labels",
        attrs={"flag_values": [0, 1, 2], "flag_meanings": "shadow background highlight"},
    )
