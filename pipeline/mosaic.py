"""Georeferenced mosaics of a survey's imagery: Cloud-Optimised GeoTIFFs for GIS.

:func:`write_mosaics` writes into ``out_dir``:

``mosaic/<leg>.tif``
    One leg's normalised ground-range image (:func:`mlo.preprocess.preprocess`,
    seabed background ~1, float32, linear) on a north-up grid of the survey's
    projected CRS, ``pixel_m`` square pixels, NaN where no sample fell (the
    nodata value). File names are :func:`leg_file_name` of the leg ids.
``mosaic.tif``
    Every leg merged on one grid: where legs overlap, the pixel is the **maximum**
    return of the legs. Chosen over the nearest-to-track pixel because it is
    order-independent (the same mosaic whatever order the legs come in, and the
    same combine rule as within one leg, where the pings of a turn overlap), needs
    no second band of ranges, and never hides an object's highlight under another
    leg's seabed; its costs are that an overlap is slightly brighter than a single
    view (the maximum of two speckled samples) and that a shadow seen by one leg is
    filled in by another leg's seabed.

Both are Cloud-Optimised GeoTIFFs (GDAL's ``COG`` driver; without it, tiled
GeoTIFFs with internal overviews), DEFLATE-compressed, 512-pixel tiles, with
averaged overviews down to about 128 pixels (at least one level), so QGIS,
SonarWiz or Google Earth show them at any zoom.

Geometry: each pixel of the ground-range image is placed with
:meth:`mlo.geo.Georeferencer.pixel_to_xy` (one reused pyproj Transformer into
the survey CRS) and binned into the output pixel holding it, the maximum of
the samples in a pixel kept. When the track advances more than ``pixel_m / sqrt(2)``
per ping (at the far end of the swath, turns included) the pings are
oversampled at fractional ping indices (positions interpolated, each sample the
nearest ping's value) so the mosaic has no along-track holes; the ground-range
pixel should be at most ``pixel_m / sqrt(2)`` across track for the same reason
(the default 0.2 m is about twice the usual ground-range pixel).

Memory: a leg is rasterised block by block of pings (about :data:`BLOCK_SAMPLES`
samples at a time), each block max-combined into a window of an uncompressed,
sparse, tiled temporary GeoTIFF (read, combine, write); the merged mosaic is built
tile window by tile window from the per-leg rasters, which share its pixel
alignment (no resampling). No step holds more than a block of one leg or a tile
window; GDAL's block cache is capped at :data:`GDAL_CACHE_MB`. Every file is
moved into place atomically (:func:`mlo.atomic.atomic_path`); the temporary
rasters live in a hidden ``.mlo-tmp-<pid>-mosaic*`` folder of ``out_dir`` that is
removed afterwards (or by the next run, :mod:`pipeline.report`).
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import os
import re
import shutil
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mlo.atomic import atomic_path
from mlo.errors import MLOWarning
from pipeline.cores import cpu_cores

__all__ = [
    "BLOCK_SAMPLES",
    "GDAL_CACHE_MB",
    "MOSAIC_DIR",
    "MOSAIC_FILE",
    "Grid",
    "MosaicResult",
    "leg_file_name",
    "rasterise_leg",
    "record_mosaics",
    "write_mosaics",
    "write_survey_mosaics",
]

#: The merged mosaic, in the output folder.
MOSAIC_FILE = "mosaic.tif"
#: Folder of the per-leg mosaics, in the output folder.
MOSAIC_DIR = "mosaic"
#: Samples (pixels of the ground-range image, oversampling included) per block.
BLOCK_SAMPLES = 2_000_000
#: GDAL block cache while writing (MB).
GDAL_CACHE_MB = 128
#: Tile size of the outputs and of the merge windows (pixels).
TILE = 512
#: Overviews are made until the raster is at most this many pixels wide and high.
OVERVIEW_MIN_PX = 128
#: Largest ping oversampling factor.
MAX_OVERSAMPLE = 8

_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


def leg_file_name(leg_id: str) -> str:
    """A safe file name ``<name>.tif`` for a leg id (ids may hold ``/`` and other characters).

    Runs of characters other than letters, digits, ``.``, ``_`` and ``-`` become
    ``_`` and leading dots are dropped; when that changed the id, the first 8 hex
    digits of its SHA-1 are appended, so distinct ids never share a file
    (``a/b`` -> ``a_b-<hash>.tif``, ``a_b`` -> ``a_b.tif``).

    Examples
    --------
    >>> leg_file_name("leg_01")
    'leg_01.tif'
    >>> leg_file_name("day1/leg_01")
    'day1_leg_01-6801ee3d.tif'
    """
    safe = _SAFE.sub("_", leg_id).lstrip(".") or "leg"
    if safe != leg_id:
        safe = f"{safe}-{hashlib.sha1(leg_id.encode()).hexdigest()[:8]}"
    return f"{safe}.tif"


@dataclass(frozen=True)
class Grid:
    """A north-up raster grid: column ``c``, row ``r`` covers easting
    ``[x0 + c p, x0 + (c + 1) p)`` and northing ``(y0 - (r + 1) p, y0 - r p]``.

    ``x0`` and ``y0`` are multiples of the pixel size ``p``, so that grids of one
    pixel size are aligned (a window of one is a whole-pixel window of another).
    """

    x0: float
    y0: float
    pixel_m: float
    width: int
    height: int

    @classmethod
    def covering(cls, xmin: float, ymin: float, xmax: float, ymax: float, pixel_m: float) -> Grid:
        """The aligned grid covering a bounding box (metres)."""
        c0, c1 = math.floor(xmin / pixel_m), math.floor(xmax / pixel_m) + 1
        r0, r1 = math.floor(ymin / pixel_m), math.floor(ymax / pixel_m) + 1
        return cls(c0 * pixel_m, r1 * pixel_m, pixel_m, c1 - c0, r1 - r0)

    def union(self, other: Grid) -> Grid:
        """The aligned grid covering both."""
        return Grid.covering(
            min(self.x0, other.x0),
            min(self.y0 - self.height * self.pixel_m, other.y0 - other.height * other.pixel_m),
            max(
                self.x0 + (self.width - 0.5) * self.pixel_m,
                other.x0 + (other.width - 0.5) * other.pixel_m,
            ),
            max(self.y0 - 0.5 * self.pixel_m, other.y0 - 0.5 * other.pixel_m),
            self.pixel_m,
        )

    def offset_of(self, other: Grid) -> tuple[int, int]:
        """(row, column) of ``other``'s top-left pixel in this grid."""
        return round((self.y0 - other.y0) / self.pixel_m), round(
            (other.x0 - self.x0) / self.pixel_m
        )

    @property
    def transform(self) -> Any:
        """The affine transform (rasterio)."""
        from affine import Affine  # rasterio's transform type

        return Affine(self.pixel_m, 0.0, self.x0, 0.0, -self.pixel_m, self.y0)


@dataclass
class MosaicResult:
    """What :func:`write_mosaics` wrote.

    Attributes
    ----------
    outputs : dict of str to Path
        Output name (``mosaic.tif``, ``mosaic/<leg>.tif``) -> final path.
    warnings : dict of str to str
        Leg id -> why the leg is not in the mosaic.
    seconds : dict of str to float
        Leg id -> seconds spent rasterising it; ``"merge"`` for the merged mosaic.
    crs : str or None
    reused : list of str
        Legs whose mosaic of an earlier run was up to date (same file, settings, CRS).
    """

    outputs: dict[str, Path] = field(default_factory=dict)
    warnings: dict[str, str] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    crs: str | None = None
    reused: list[str] = field(default_factory=list)


# ----------------------------------------------------------------------------- kernels


def _footprint(geo: Any, max_range_m: float) -> tuple[float, float, float, float]:
    """Bounding box (xmin, ymin, xmax, ymax) of a leg's swath: its track and both far edges."""
    pings = np.arange(geo.n_pings, dtype=np.float64)
    xs, ys = [geo.x], [geo.y]
    for side in ("port", "starboard"):
        x, y = geo.pixel_to_xy(side, pings, max_range_m)
        xs.append(x)
        ys.append(y)
    x = np.concatenate(xs)
    y = np.concatenate(ys)
    return float(x.min()), float(y.min()), float(x.max()), float(y.max())


def _oversample(geo: Any, max_range_m: float, pixel_m: float) -> int:
    """Ping oversampling factor: the largest step between pings at the swath's far edges
    (95th percentile, so a few navigation jumps do not multiply the work) at most
    ``pixel_m / sqrt(2)``."""
    if geo.n_pings < 2:
        return 1
    pings = np.arange(geo.n_pings, dtype=np.float64)
    steps = [np.hypot(np.diff(geo.x), np.diff(geo.y))]
    for side in ("port", "starboard"):
        x, y = geo.pixel_to_xy(side, pings, max_range_m)
        steps.append(np.hypot(np.diff(x), np.diff(y)))
    step = float(np.percentile(np.concatenate(steps), 95))
    return int(min(MAX_OVERSAMPLE, max(1, math.ceil(math.sqrt(2.0) * step / pixel_m))))


def _bin_max(
    x: np.ndarray, y: np.ndarray, v: np.ndarray, grid: Grid
) -> tuple[tuple[int, int, int, int], np.ndarray] | None:
    """Max-bin samples into the window of ``grid`` they cover.

    Returns ``((row0, col0, height, width), array)`` with NaN where no finite
    sample fell, or None when there is none. O(n) for n samples (``np.maximum.at``).
    """
    good = np.isfinite(x) & np.isfinite(y) & np.isfinite(v)
    if not good.any():
        return None
    col = np.floor((x[good] - grid.x0) / grid.pixel_m).astype(np.int64)
    row = np.floor((grid.y0 - y[good]) / grid.pixel_m).astype(np.int64)
    np.clip(col, 0, grid.width - 1, out=col)
    np.clip(row, 0, grid.height - 1, out=row)
    r0, c0 = int(row.min()), int(col.min())
    h, w = int(row.max()) - r0 + 1, int(col.max()) - c0 + 1
    out = np.full(h * w, -np.inf, dtype=np.float32)
    np.maximum.at(out, (row - r0) * w + (col - c0), v[good].astype(np.float32))
    out[np.isneginf(out)] = np.nan
    return (r0, c0, h, w), out.reshape(h, w)


def rasterise_leg(
    gr_leg: Any, geo: Any, grid: Grid, *, oversample: int = 1
) -> Iterator[tuple[tuple[int, int, int, int], np.ndarray]]:
    """Max-binned windows of a ground-range leg on ``grid``, block of pings by block.

    Parameters
    ----------
    gr_leg : xarray.Dataset
        A GR leg (``intensity(side, ping, ground_range)``, numpy- or dask-backed:
        only one block of pings is computed at a time).
    geo : mlo.geo.Georeferencer
        Of the leg, in the grid's CRS.
    grid : Grid
    oversample : int, default 1
        Fractional pings per ping (positions interpolated, values of the nearest ping).

    Yields
    ------
    window : tuple of int
        ``(row0, col0, height, width)`` in ``grid``.
    values : ndarray, shape (height, width), float32
        NaN where no sample of the block fell. Windows of consecutive blocks overlap:
        combine them with the maximum.
    """
    intensity = gr_leg["intensity"].transpose("side", "ping", "ground_range")
    sides = np.asarray(intensity["side"].values).astype(str)
    ranges = np.asarray(gr_leg["ground_range"].values, dtype=np.float64)
    n = int(intensity.sizes["ping"])
    k = max(1, int(oversample))
    block = max(2, BLOCK_SAMPLES // max(1, sides.size * ranges.size * k))
    for p0 in range(0, max(n - 1, 1), block - 1):
        p1 = min(n, p0 + block)  # one ping shared with the next block: no gap between blocks
        values = np.asarray(intensity.isel(ping=slice(p0, p1)).values, dtype=np.float32)
        m = p1 - p0
        frac = np.arange((m - 1) * k + 1, dtype=np.float64) / k if m > 1 else np.zeros(1)
        nearest = np.rint(frac).astype(np.int64)
        pings = p0 + frac
        x, y = geo.pixel_to_xy(sides[:, None, None], pings[None, :, None], ranges[None, None, :])
        binned = _bin_max(x.ravel(), y.ravel(), values[:, nearest, :].ravel(), grid)
        if binned is not None:
            yield binned


# ----------------------------------------------------------------------------- GeoTIFF writing


def _profile(grid: Grid, crs: Any) -> dict[str, Any]:
    return {
        "driver": "GTiff",
        "width": grid.width,
        "height": grid.height,
        "count": 1,
        "dtype": "float32",
        "crs": crs,
        "transform": grid.transform,
        "nodata": float("nan"),
        "tiled": True,
        "blockxsize": TILE,
        "blockysize": TILE,
        "sparse_ok": True,
    }


def _max_into(dst: Any, window: tuple[int, int, int, int], values: np.ndarray) -> None:
    """``dst[window] = fmax(dst[window], values)`` (read, combine, write)."""
    from rasterio.windows import Window

    r0, c0, h, w = window
    win = Window(c0, r0, w, h)
    old = dst.read(1, window=win)
    dst.write(np.fmax(old, values), 1, window=win)


def _windows(grid: Grid) -> Iterator[tuple[int, int, int, int]]:
    for r0 in range(0, grid.height, TILE):
        for c0 in range(0, grid.width, TILE):
            yield r0, c0, min(TILE, grid.height - r0), min(TILE, grid.width - c0)


def _overview_factors(grid: Grid) -> list[int]:
    factors = [2]
    while max(grid.width, grid.height) / factors[-1] > OVERVIEW_MIN_PX:
        factors.append(factors[-1] * 2)
    return factors


#: Metadata item of a leg's mosaic holding what it was made from (:func:`_leg_key`).
KEY_TAG = "MLO_MOSAIC_KEY"


def _leg_key(path: str, leg_id: str, config: Any, crs: Any) -> str | None:
    """What a leg's mosaic depends on: the file's content, the leg id, the reading,
    preprocessing, georeferencing and mosaic settings, the survey CRS (None: not cached)."""
    if not config.cache.enabled:
        return None
    import hashlib

    from pipeline.cache import file_key

    parts = [
        file_key(path, mode=config.cache.file_hash),
        leg_id,
        *(config.section_hash(s) for s in ("io", "preprocess", "geo")),
        repr(float(config.report.mosaic_pixel_m)),
        crs.to_wkt(),
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def _up_to_date(final: Path, key: str | None) -> Grid | None:
    """The grid of ``final`` when it was written under ``key`` (else None: make it again)."""
    import rasterio

    if key is None or not final.is_file():
        return None
    try:
        with rasterio.open(final) as src:
            if src.tags().get(KEY_TAG) != key:
                return None
            t = src.transform
            return Grid(t.c, t.f, t.a, src.width, src.height)
    except rasterio.errors.RasterioError:
        return None


def _finish(tmp: Path, grid: Grid, final: Path, *, key: str | None = None) -> Path:
    """Overviews into the temporary raster, then a compressed COG copy moved into place.

    ``key`` (what the raster depends on, :func:`_leg_key`) is kept as its
    :data:`KEY_TAG` metadata item, so that a re-run with the same inputs reuses the file.
    """
    import rasterio
    from rasterio.enums import Resampling
    from rasterio.shutil import copy

    with rasterio.open(tmp, "r+") as dst:
        dst.build_overviews(_overview_factors(grid), Resampling.average)
        dst.update_tags(ns="rio_overview", resampling="average")
        if key is not None:
            dst.update_tags(**{KEY_TAG: key})
    final.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(final) as out:
        if _has_cog():
            copy(
                tmp, out, driver="COG", COMPRESS="DEFLATE", PREDICTOR="YES",
                BLOCKSIZE=TILE, OVERVIEWS="FORCE_USE_EXISTING",
            )  # fmt: skip
        else:  # pragma: no cover - GDAL < 3.1
            copy(
                tmp, out, driver="GTiff", COMPRESS="DEFLATE", PREDICTOR=3, TILED=True,
                BLOCKXSIZE=TILE, BLOCKYSIZE=TILE, COPY_SRC_OVERVIEWS=True,
            )  # fmt: skip
    return final


def _has_cog() -> bool:
    import rasterio

    with rasterio.Env() as env:
        return "COG" in env.drivers()


# ----------------------------------------------------------------------------- survey


def _open_gr(path: str, leg_id: str, config: Any, stages: Mapping[str, Callable[..., Any]]) -> Any:
    # The run already reported these legs' warnings (summary.json): not again.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MLOWarning)
        leg = stages["open"](Path(path), leg_id=leg_id, **config.io.kwargs())
        return stages["preprocess"](leg, **config.preprocess.kwargs())


def _leg_raster(gr_leg: Any, crs: Any, pixel_m: float, config: Any, tmp: Path) -> tuple[Grid, Path]:
    import rasterio

    from mlo.geo import Georeferencer

    geo = Georeferencer(gr_leg, **{**config.geo.kwargs(), "crs": crs})
    reach = float(np.max(gr_leg["ground_range"].values))
    grid = Grid.covering(*_footprint(geo, reach), pixel_m)
    k = _oversample(geo, reach, pixel_m)
    with rasterio.open(tmp, "w+", **_profile(grid, crs)) as dst:
        for window, values in rasterise_leg(gr_leg, geo, grid, oversample=k):
            _max_into(dst, window, values)
    return grid, tmp


def write_mosaics(
    out_dir: str | Path,
    legs: Sequence[tuple[str, str]],
    config: Any,
    crs: Any,
    *,
    stages: Mapping[str, Callable[..., Any]] | None = None,
) -> MosaicResult:
    """Write the per-leg and merged mosaics of a survey (see the module's docstring).

    Parameters
    ----------
    out_dir : str or Path
    legs : sequence of (leg_id, path)
        The legs that completed.
    config : pipeline.config.PipelineConfig
        ``io``, ``preprocess`` and ``geo`` as for the run; ``report.mosaic_pixel_m``.
    crs : pyproj.CRS or str
        The survey's projected CRS.
    stages : mapping, optional
        The run's ``open`` and ``preprocess`` stages (default :data:`pipeline.graph.STAGES`).

    Returns
    -------
    MosaicResult
        A leg that cannot be mosaicked is in ``warnings`` (never raised); with no
        leg mosaicked nothing is written.
    """
    import pyproj
    import rasterio

    if stages is None:
        from pipeline.graph import STAGES as stages
    out_dir = Path(out_dir)
    crs = pyproj.CRS.from_user_input(crs)
    rio_crs = rasterio.crs.CRS.from_wkt(crs.to_wkt())
    pixel_m = float(config.report.mosaic_pixel_m)
    result = MosaicResult(crs=crs.to_string())
    tmp_dir = Path(tempfile.mkdtemp(prefix=f".mlo-tmp-{os.getpid()}-mosaic-", dir=out_dir))
    try:

        def one_leg(leg: tuple[str, str]) -> tuple[Grid | None, bool, str | None, float]:
            """``(grid, reused, warning, seconds)`` of one leg's mosaic (grid None: warning)."""
            leg_id, path = leg
            start = time.perf_counter()
            name = leg_file_name(leg_id)
            try:
                with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_MB):  # per thread
                    key = _leg_key(path, leg_id, config, crs)
                    grid = _up_to_date(out_dir / MOSAIC_DIR / name, key)
                    if grid is not None:
                        return grid, True, None, time.perf_counter() - start
                    gr_leg = _open_gr(path, leg_id, config, stages)
                    grid, tmp = _leg_raster(gr_leg, rio_crs, pixel_m, config, tmp_dir / name)
                    del gr_leg
                    _finish(tmp, grid, out_dir / MOSAIC_DIR / name, key=key)
                    return grid, False, None, time.perf_counter() - start
            except Exception as exc:  # one leg's failure is a warning, never a failed run
                warning = f"not in the mosaic: {type(exc).__name__}: {exc}"
                return None, False, warning, time.perf_counter() - start

        # The legs on a thread per core (at most two: each holds a block of its leg):
        # reading, gridding and GDAL's writes release the GIL for much of the time.
        with ThreadPoolExecutor(max_workers=min(cpu_cores(), 2, max(len(legs), 1))) as pool:
            per_leg = list(pool.map(one_leg, legs))
        with rasterio.Env(GDAL_CACHEMAX=GDAL_CACHE_MB):
            done: list[tuple[str, Grid, Path]] = []
            for (leg_id, _), (grid, reused, warning, seconds) in zip(legs, per_leg, strict=True):
                result.seconds[leg_id] = seconds
                if grid is None:
                    result.warnings[leg_id] = str(warning)
                    continue
                if reused:
                    result.reused.append(leg_id)
                name = f"{MOSAIC_DIR}/{leg_file_name(leg_id)}"
                result.outputs[name] = out_dir / name
                done.append((leg_id, grid, out_dir / name))
            if done:
                start = time.perf_counter()
                merged = done[0][1]
                for _, grid, _ in done[1:]:
                    merged = merged.union(grid)
                result.outputs[MOSAIC_FILE] = _merge(done, merged, rio_crs, tmp_dir, out_dir)
                result.seconds["merge"] = time.perf_counter() - start
        _remove_stale(out_dir, result)
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)
    return result


def _merge(
    done: Sequence[tuple[str, Grid, Path]], merged: Grid, crs: Any, tmp_dir: Path, out_dir: Path
) -> Path:
    """The merged mosaic, tile window by tile window of each leg's raster (maximum)."""
    import rasterio
    from rasterio.windows import Window

    tmp = tmp_dir / ".merged.tif"
    with rasterio.open(tmp, "w+", **_profile(merged, crs)) as dst:
        for _, grid, path in done:
            dr, dc = merged.offset_of(grid)
            with rasterio.open(path) as src:
                for r0, c0, h, w in _windows(grid):
                    values = src.read(1, window=Window(c0, r0, w, h))
                    if np.isnan(values).all():
                        continue
                    _max_into(dst, (r0 + dr, c0 + dc, h, w), values)
    return _finish(tmp, merged, out_dir / MOSAIC_FILE)


def _remove_stale(out_dir: Path, result: MosaicResult) -> None:
    """Per-leg mosaics of earlier runs whose legs are not in this one."""
    keep = {p.name for p in result.outputs.values()}
    for old in (out_dir / MOSAIC_DIR).glob("*.tif"):
        if old.name not in keep:
            with contextlib.suppress(OSError):
                old.unlink()


def _remove_all(out_dir: Path) -> None:
    """Every mosaic of an earlier run (the survey's and the legs')."""
    for old in [out_dir / MOSAIC_FILE, *(out_dir / MOSAIC_DIR).glob("*.tif")]:
        with contextlib.suppress(OSError):
            old.unlink()
    with contextlib.suppress(OSError):
        (out_dir / MOSAIC_DIR).rmdir()  # only if empty: other files are not ours


# ----------------------------------------------------------------------------- run hooks


def write_survey_mosaics(
    out_dir: str | Path,
    summary: Any,
    config: Any,
    *,
    stages: Mapping[str, Callable[..., Any]] | None = None,
) -> dict[str, str]:
    """The mosaics of a run's completed legs, before :func:`pipeline.report.write_outputs`.

    When ``config.report.mosaic`` is false, removes the mosaics an earlier run left in
    ``out_dir`` (an output folder holds only this run's outputs) and returns ``{}``; so
    it does when no leg completed. Otherwise records the time in ``summary.stage_seconds["mosaic"]``
    (and per leg in its ``seconds``) and a leg that could not be mosaicked as a
    warning of that leg; never raises for one leg.

    Parameters
    ----------
    out_dir : str or Path
    summary : pipeline.report.RunSummary
        Its ``crs`` (the survey CRS of the contacts; when None, :func:`mlo.geo.survey_crs`
        of the legs' tracks) and ``legs``.
    config : pipeline.config.PipelineConfig
    stages : mapping, optional
        The run's stage table (its ``open`` and ``preprocess``).

    Returns
    -------
    dict of str to str
        Output name -> SHA-256, for :func:`record_mosaics`.
    """
    if not config.report.mosaic:
        _remove_all(Path(out_dir))
        return {}
    legs = [(leg["leg_id"], leg["path"]) for leg in summary.legs if leg["status"] == "ok"]
    crs = summary.crs
    if crs is None:
        tracks = [t for t in summary.tracks if t.lon.size]
        if not tracks:
            return {}
        from mlo.geo import survey_crs

        crs = survey_crs(
            np.concatenate([t.lon for t in tracks]), np.concatenate([t.lat for t in tracks])
        )
    start = time.perf_counter()
    result = write_mosaics(out_dir, legs, config, crs, stages=stages)
    summary.stage_seconds["mosaic"] = time.perf_counter() - start
    if result.reused:
        summary.skipped = {**summary.skipped, "leg mosaics reused": len(result.reused)}
    for leg in summary.legs:
        if leg["leg_id"] in result.seconds:
            leg["seconds"] = {**leg["seconds"], "mosaic": result.seconds[leg["leg_id"]]}
        if leg["leg_id"] in result.warnings:
            leg["warnings"] = [*leg["warnings"], result.warnings[leg["leg_id"]]]
    return {name: _sha256(path) for name, path in result.outputs.items()}


def record_mosaics(out_dir: str | Path, summary: Any, hashes: Mapping[str, str]) -> None:
    """Add the mosaics to ``summary.outputs`` and rewrite ``summary.json`` (atomically)
    after :func:`pipeline.report.write_outputs`, which lists only its own files."""
    if not hashes:
        return
    import json

    from mlo.atomic import atomic_write

    summary.outputs = {**summary.outputs, **hashes}
    with atomic_write(Path(out_dir) / "summary.json", "w") as fh:
        fh.write(json.dumps(summary.to_dict(), indent=2, allow_nan=False))


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()
