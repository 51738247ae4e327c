"""Seabed characterisation per leg: type and complexity per tile of the ground-range image.

The detector's false-alarm control adapts to each leg's own seabed (DESIGN 4.7): false
mine calls come mostly from rock, boulders and ripples. This module gives a cheap map of
seabed type and complexity, tile by tile (about ``tile_m`` metres a side), from texture
statistics of the image normalised by its slow mean.

- :func:`tile_statistics` (numpy kernel, one side's image ``(n_ping, n_col)``): the
  statistics below per tile.
- :func:`classify_tiles`: a class code and a complexity per tile from them.
- :func:`seabed_map`: both sides of a ground-range leg as an :class:`xarray.Dataset`
  (dims ``side, tile_ping, tile_col``), numpy- or dask-backed.
- :func:`seabed_at`, :func:`class_area_km2`: look-ups on a map.

Statistics (of ``y = x / slow mean``, the slow mean a NaN-aware box mean ``smooth_m``
wide, so that TVG, beam pattern and sediment patches wider than that do not matter)
---------------------------------------------------------------------------------
``gamma_shape``
    Method-of-moments Gamma shape ``k = mean**2 / var`` of ``y``. Fully developed
    speckle gives the sonar's number of looks ``L`` (1 for single-look intensity, more
    after any averaging: the two real and simulated sonars used here give 3-13);
    textured seabed gives less.
``speckle_shape``
    The speckle's own shape ``L``, from ping-to-ping differences:
    ``1 / L = mean((y[i] - y[i+1])**2) / (2 mean(y[i] y[i+1]))``. For ``y = T S``
    (texture ``T`` correlated over more than one ping, speckle ``S`` independent from
    ping to ping, mean 1) this is ``var(S)`` whatever ``T`` is.
``texture``
    The texture's own normalised variance (inverse K-distribution shape ``1 / nu``),
    ``v = (1 + 1/k) / (1 + 1/L) - 1`` (the second moment of a product of independent
    factors is the product of theirs). 0 for pure speckle, whatever the number of
    looks; this is what makes one threshold hold for sonars with different ``L``.
``lacunarity``
    Gliding-box lacunarity ``E[B**2] / E[B]**2`` of the box means ``B`` of ``y`` over
    boxes ``lacunarity_m`` wide (Allain and Cloitre 1991): 1 for a homogeneous
    texture, larger for gappy, clustered ones (boulders and their shadows).
``anisotropy``, ``orientation_deg``
    From the structure tensor ``J`` (gradients at scale ``gradient_m``, integrated over
    the tile with a Hann window): ``(l1 - l2) / (l1 + l2)`` of its eigenvalues (0
    isotropic speckle, 1 parallel stripes) and the direction of the crests (normal to
    the dominant gradient), degrees in [0, 180) from along track (increasing ping)
    towards increasing ground range.
``periodicity``, ``wavelength_m``
    Along the dominant gradient direction, the tile's autocorrelation (normalised, 1
    at lag 0) is searched for a rise after a trough at lags within
    ``wavelength_band_m``: ``max(acf(t) - min(acf(s), s <= t)) / 2``. A sinusoid that
    carries a share ``s`` of the variance gives ``s`` (its acf swings from ``-s`` at
    half a wavelength to ``+s`` at one); white speckle, a step or a smooth correlated
    texture give about 0 (their acf falls and stays down). ``wavelength_m`` is the
    peak of the spectrum projected on that direction, within the band.
``shadow_fraction``, ``highlight_fraction``, ``shadow_density``
    With MRF labels (0 shadow, 1 background, 2 highlight): the tile's fractions of
    shadow and highlight pixels, and the number of shadow components (8-connected, at
    least ``min_shadow_px`` pixels) touching the tile per 100 m^2 of valid seabed.
    NaN without labels.
``valid_fraction``, ``valid_pixels``
    Finite positive pixels of the tile (fraction of the full tile, count).

Classes (:data:`SEABED_CLASSES`; codes are the indices)
-------------------------------------------------------
0 ``"none"``: ``valid_fraction < min_valid_fraction``, too little data to say.
1 ``"smooth"``: neither of the below; speckle over sediment.
2 ``"rippled"``: ``periodicity >= ripple_periodicity`` and
  ``anisotropy >= ripple_anisotropy`` (an oriented periodic texture). Tested first:
  ripples with shadowed troughs are heavy-tailed too, but rock is not periodic.
3 ``"rough"``: ``texture >= rough_texture``, or (labels given)
  ``shadow_density >= rough_shadow_density``: rock, boulders, wrecks.

``complexity = e / (1 + e)`` with ``e = texture / rough_texture +
periodicity * anisotropy / (ripple_periodicity * ripple_anisotropy) +
shadow_density / rough_shadow_density`` (the last term only with labels): 0 for pure
speckle, 0.5 where one cue alone reaches its class threshold, towards 1 as cues add up.

Cost: per side, three box filters, one connected-component labelling and one FFT of
each tile (the structure tensor, the autocorrelation and the spectrum all come from
the tile's power spectrum, by Parseval and Wiener-Khinchin), O(n log n) in the tile
size; a few per cent of :func:`mlo.detect.detect`'s time on the same leg.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import xarray as xr
from scipy import fft, ndimage

from mlo.leg import SIDES
from mlo.provenance import stamp

__all__ = [
    "CLASSIFY_DEFAULTS",
    "SEABED_CLASSES",
    "STATISTICS",
    "STATISTICS_DEFAULTS",
    "class_area_km2",
    "classify_tiles",
    "seabed_at",
    "seabed_context",
    "seabed_map",
    "tile_statistics",
    "validate_seabed_params",
]

#: Seabed class names; a tile's code is the index of its name.
SEABED_CLASSES: tuple[str, ...] = ("none", "smooth", "rippled", "rough")

#: Statistics of :func:`tile_statistics`, in the order of the map's variables, with units.
STATISTICS: dict[str, str] = {
    "valid_fraction": "1",
    "valid_pixels": "1",
    "gamma_shape": "1",
    "speckle_shape": "1",
    "texture": "1",
    "lacunarity": "1",
    "anisotropy": "1",
    "orientation_deg": "degree",
    "periodicity": "1",
    "wavelength_m": "m",
    "shadow_fraction": "1",
    "highlight_fraction": "1",
    "shadow_density": "per 100 m2",
}

#: Defaults of the keywords of :func:`tile_statistics` (reasons in its docstring).
STATISTICS_DEFAULTS: dict[str, Any] = {
    "tile_m": 10.0,
    "smooth_m": 6.0,
    "lacunarity_m": 0.5,
    "gradient_m": 0.1,
    "wavelength_band_m": (0.4, 2.5),
    "min_shadow_px": 3,
}

#: Defaults of the keywords of :func:`classify_tiles` (reasons in its docstring).
CLASSIFY_DEFAULTS: dict[str, float] = {
    "min_valid_fraction": 0.2,
    "rough_texture": 0.25,
    "rough_shadow_density": 5.0,
    "ripple_periodicity": 0.4,
    "ripple_anisotropy": 0.5,
}

_SHADOW, _HIGHLIGHT = 0, 2


def _positive(name: str, value: Any) -> None:
    ok = isinstance(value, (int, float, np.number)) and not isinstance(value, bool)
    if not (ok and np.isfinite(value) and value > 0):
        msg = f"seabed: {name} must be a positive finite number, got {value!r}"
        raise ValueError(msg)


def validate_seabed_params(
    *,
    tile_m: float = 10.0,
    smooth_m: float = 6.0,
    lacunarity_m: float = 0.5,
    gradient_m: float = 0.1,
    wavelength_band_m: tuple[float, float] = (0.4, 2.5),
    min_shadow_px: int = 3,
    min_valid_fraction: float = 0.2,
    rough_texture: float = 0.25,
    rough_shadow_density: float = 5.0,
    ripple_periodicity: float = 0.4,
    ripple_anisotropy: float = 0.5,
) -> None:
    """Check every keyword of :func:`seabed_map` before any work.

    Raises
    ------
    ValueError
        Naming the parameter, its valid values and the value given.
    """
    for name, value in (
        ("tile_m", tile_m),
        ("smooth_m", smooth_m),
        ("lacunarity_m", lacunarity_m),
        ("gradient_m", gradient_m),
        ("rough_texture", rough_texture),
        ("rough_shadow_density", rough_shadow_density),
    ):
        _positive(name, value)
    try:
        lo, hi = (float(v) for v in wavelength_band_m)
    except (TypeError, ValueError):
        lo = hi = float("nan")
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
        msg = (
            "seabed: wavelength_band_m must be (lo, hi) metres with 0 < lo < hi, "
            f"got {wavelength_band_m!r}"
        )
        raise ValueError(msg)
    if not (isinstance(min_shadow_px, (int, np.integer)) and min_shadow_px >= 1):
        msg = f"seabed: min_shadow_px must be an integer >= 1, got {min_shadow_px!r}"
        raise ValueError(msg)
    for name, value in (
        ("min_valid_fraction", min_valid_fraction),
        ("ripple_periodicity", ripple_periodicity),
        ("ripple_anisotropy", ripple_anisotropy),
    ):
        _positive(name, value)
        if value > 1:
            msg = f"seabed: {name} must be in (0, 1], got {value!r}"
            raise ValueError(msg)


class _Grid(NamedTuple):
    """Pixel sizes of the tiles and lacunarity boxes of one image (a tile is whole boxes)."""

    tile: tuple[int, int]
    box: tuple[int, int]
    n_tiles: tuple[int, int]

    @property
    def padded(self) -> tuple[int, int]:
        return self.n_tiles[0] * self.tile[0], self.n_tiles[1] * self.tile[1]


def _grid(shape: tuple[int, int], pixel: tuple[float, float], tile_m: float, box_m: float) -> _Grid:
    """Tiles of about ``tile_m`` (whole boxes of about ``box_m``, at least 4 pixels a side)."""
    box = tuple(max(1, round(box_m / p)) for p in pixel)
    tile = tuple(
        b * max(-(-4 // b), 2, round(tile_m / (p * b))) for b, p in zip(box, pixel, strict=True)
    )
    n_tiles = tuple(-(-n // t) for n, t in zip(shape, tile, strict=True))
    return _Grid(tile=tile, box=box, n_tiles=n_tiles)  # type: ignore[arg-type]


def _pad(a: np.ndarray, grid: _Grid, fill: Any, dtype: Any) -> np.ndarray:
    """``a`` padded with ``fill`` to whole tiles."""
    out = np.full(grid.padded, fill, dtype=dtype)
    out[: a.shape[0], : a.shape[1]] = a
    return out


def _block_sum(a: np.ndarray, block: tuple[int, int]) -> np.ndarray:
    """Sums of ``a`` (shape a multiple of ``block``) over blocks, float64."""
    rows, cols = a.shape
    br, bc = block
    # rows first (whole-row vector adds), then the shorter columns
    inner = a.reshape(rows // br, br, cols).sum(axis=1, dtype=np.float64)
    return inner.reshape(rows // br, cols // bc, bc).sum(axis=2)


def _upsample(small: np.ndarray, block: tuple[int, int], shape: tuple[int, int]) -> np.ndarray:
    """Bilinear interpolation of block-centred values ``small`` to every pixel of ``shape``."""
    out = small
    # columns first, on the coarse rows; then rows, gathered whole (contiguous copies)
    for axis in (1, 0):
        nb, b, n = small.shape[axis], block[axis], shape[axis]
        pos = (np.arange(n) + 0.5) / b - 0.5
        i0 = np.clip(np.floor(pos), 0, nb - 1).astype(np.intp)
        i1 = np.minimum(i0 + 1, nb - 1)
        f = np.clip(pos - i0, 0.0, 1.0).astype(np.float32)
        if axis == 0:
            out = out[i0] * (1 - f)[:, None] + out[i1] * f[:, None]
        else:
            out = out[:, i0] * (1 - f) + out[:, i1] * f
    return out


def _normalised(x: np.ndarray, grid: _Grid, smooth_px: float) -> tuple[np.ndarray, np.ndarray]:
    """``(y, w)``: ``x`` over its slow mean (0 where invalid) and the 0/1 validity, float32.

    The slow mean is a box mean ``smooth_px`` pixels wide, computed on the grid of
    lacunarity boxes (NaN-aware: box sums of data over box sums of valid pixels) and
    interpolated bilinearly back to the pixels: a few passes over the image, not a
    full-resolution filter.
    """
    valid = np.isfinite(x) & (x > 0)
    w = valid.astype(np.float32)
    x0 = np.where(valid, x, 0.0).astype(np.float32)
    s_x, s_w = _block_sum(x0, grid.box), _block_sum(w, grid.box)
    size = tuple(2 * max(1, round(smooth_px / (2 * b))) + 1 for b in grid.box)
    num = ndimage.uniform_filter(s_x, size, mode="constant")
    den = ndimage.uniform_filter(s_w, size, mode="constant")
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_box = np.where(den > 1e-3, num / den, np.nan).astype(np.float32)
        mean = _upsample(mean_box, grid.box, grid.padded)
        ok = valid & (mean > 0)
        y = np.where(ok, x0 / mean, 0.0).astype(np.float32)
    return y, ok.astype(np.float32)


def _moments(
    y: np.ndarray, w: np.ndarray, grid: _Grid, n: np.ndarray, mean: np.ndarray
) -> dict[str, np.ndarray]:
    """Gamma shape, speckle shape, texture variance and lacunarity per tile.

    ``n`` and ``mean`` are the tiles' valid pixel counts and mean of ``y``.
    """
    tile = grid.tile
    pair = w[1:] * w[:-1]
    d2 = np.zeros_like(y)
    prod = np.zeros_like(y)
    d2[:-1] = pair * (y[1:] - y[:-1]) ** 2
    prod[:-1] = pair * y[1:] * y[:-1]
    box_sum = _block_sum(y, grid.box)
    box_full = _block_sum(w, grid.box) >= grid.box[0] * grid.box[1] - 0.5
    b = np.where(box_full, box_sum / (grid.box[0] * grid.box[1]), 0.0)
    box_tile = (tile[0] // grid.box[0], tile[1] // grid.box[1])
    with np.errstate(invalid="ignore", divide="ignore"):
        var = _block_sum(y * y, tile) / n - mean**2
        shape = mean**2 / var
        inv_looks = _block_sum(d2, tile) / (2.0 * _block_sum(prod, tile))
        texture = (1.0 + 1.0 / shape) / (1.0 + inv_looks) - 1.0
        nb = _block_sum(box_full.astype(np.float64), box_tile)
        lac = (_block_sum(b * b, box_tile) / nb) / (_block_sum(b, box_tile) / nb) ** 2
        speckle_shape = 1.0 / inv_looks  # inf on a constant image (no speckle)
    return {
        "gamma_shape": shape,
        "speckle_shape": speckle_shape,
        "texture": np.maximum(texture, 0.0),
        "lacunarity": lac,
    }


def _spectral(
    y: np.ndarray,
    w: np.ndarray,
    grid: _Grid,
    pixel: tuple[float, float],
    mean: np.ndarray,
    *,
    gradient_m: float,
    band: tuple[float, float],
) -> dict[str, np.ndarray]:
    """Structure tensor, periodicity and wavelength per tile from one FFT of each tile.

    The structure tensor integrated over a (Hann-windowed) tile is, by Parseval,
    ``J = sum_f (2 pi f)(2 pi f)^T |Y(f)|^2 |G(f)|^2`` with ``G`` the Gaussian of the
    derivative scale: computed from the power spectrum that the periodicity needs
    anyway, instead of three full-resolution filters and products
    (``skimage.feature.structure_tensor``, Sobel derivatives at pixel scale, has no
    derivative scale and would cost about as much as the rest together).
    """
    pa, pc = pixel
    (n_tp, n_tc), (tr, tc) = grid.n_tiles, grid.tile
    mean = np.nan_to_num(mean).astype(np.float32)
    y4 = y.reshape(n_tp, tr, n_tc, tc)
    w4 = w.reshape(n_tp, tr, n_tc, tc)
    hann_r = np.hanning(tr + 2)[1:-1].astype(np.float32)[None, :, None, None]
    hann_c = np.hanning(tc + 2)[1:-1].astype(np.float32)
    z = (y4 - mean[:, None, :, None]) * w4 * hann_r * hann_c
    spec = fft.rfft2(z, axes=(1, 3))
    fr = fft.fftfreq(tr, pa)[None, :, None, None]
    fc = fft.rfftfreq(tc, pc)
    fmag = np.hypot(fr, fc)
    # Half plane of a real signal's spectrum: mirrored columns count twice; keep the
    # isotropic disc inside both Nyquist limits, weighted by the derivative Gaussian.
    half = np.where((fc > 0) & (fc < 0.5 / pc), 2.0, 1.0)
    keep = (fmag <= 0.5 / max(pa, pc)) & (fmag > 0)
    weight = (half * keep * np.exp(-((2 * np.pi * gradient_m * fmag) ** 2))).astype(np.float32)
    s = (spec.real**2 + spec.imag**2) * weight
    # sum over column frequencies by matrix-vector products, then over row frequencies
    k2 = (2 * np.pi) ** 2
    f_r = fr[0, :, 0, 0][None, :, None]
    fc32 = fc.astype(np.float32)
    jrr = k2 * (f_r**2 * s.sum(axis=3, dtype=np.float64)).sum(axis=1)
    jrc = k2 * (f_r * (s @ fc32)).sum(axis=1)
    jcc = k2 * (s @ fc32**2).sum(axis=1, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        aniso = np.hypot(jrr - jcc, 2 * jrc) / (jrr + jcc)
    phi = 0.5 * np.arctan2(2 * jrc, jrr - jcc)  # dominant gradient, from the ping axis
    orientation = np.degrees(phi + 0.5 * np.pi) % 180.0
    per, wavelength = _periodicity(s, (fr, fc), phi, pixel=pixel, band=band)
    return {
        "anisotropy": aniso,
        "orientation_deg": orientation,
        "periodicity": per,
        "wavelength_m": wavelength,
    }


def _periodicity(
    s: np.ndarray,
    freqs: tuple[np.ndarray, np.ndarray],
    phi: np.ndarray,
    *,
    pixel: tuple[float, float],
    band: tuple[float, float],
) -> tuple[np.ndarray, np.ndarray]:
    """Autocorrelation rise and spectral-peak wavelength along ``phi``, per tile.

    The power spectrum ``s`` (n_tp, n_fr, n_tc, n_fc) is projected on the direction
    ``u = (cos phi, sin phi)`` (bins of ``f . u``, a quarter of the finer frequency
    step): the autocorrelation along ``u`` is the cosine transform of that projection
    (Wiener-Khinchin), evaluated at lags of half a pixel.
    """
    fr, fc = freqs
    n_tp, n_fr, n_tc, _ = s.shape
    steps = [abs(float(fr[0, 1, 0, 0])) if n_fr > 1 else np.inf]
    steps.append(float(fc[1]) if fc.size > 1 else np.inf)
    step_f = 0.25 * min(steps)
    n_bins = 2 * int(np.ceil(0.75 / min(pixel) / step_f)) + 1
    cos_phi = (np.cos(phi) / step_f).astype(np.float32)[:, None, :, None]
    sin_phi = (np.sin(phi) / step_f).astype(np.float32)[:, None, :, None]
    proj_f = fr.astype(np.float32) * cos_phi + fc.astype(np.float32) * sin_phi
    idx = np.rint(proj_f).astype(np.intp) + n_bins // 2
    offset = (np.arange(n_tp * n_tc) * n_bins).reshape(n_tp, 1, n_tc, 1)
    proj = np.bincount((idx + offset).ravel(), weights=s.ravel(), minlength=n_tp * n_tc * n_bins)
    proj = proj.reshape(n_tp * n_tc, n_bins)
    f_bins = (np.arange(n_bins) - n_bins // 2) * step_f
    lo = max(band[0], 3.0 * max(pixel))
    lags = np.arange(0.0, band[1] + 0.25 * min(pixel), 0.5 * min(pixel))
    acf = proj @ np.cos(2 * np.pi * np.outer(f_bins, lags))
    with np.errstate(invalid="ignore", divide="ignore"):
        acf = acf / acf[:, :1]
    rise = 0.5 * (acf - np.minimum.accumulate(acf, axis=1))
    rise[:, lags < lo] = 0.0
    per = rise.max(axis=1)
    f_abs = np.abs(f_bins)
    in_band = (f_abs >= 1.0 / band[1]) & (f_abs <= 1.0 / lo)
    peak = np.where(in_band, proj, -1.0).argmax(axis=1)
    wavelength = 1.0 / np.maximum(f_abs[peak], 1e-12) if in_band.any() else np.nan + per
    return per.reshape(n_tp, n_tc), np.asarray(wavelength).reshape(n_tp, n_tc)


def _label_stats(
    labels: np.ndarray,
    w: np.ndarray,
    grid: _Grid,
    n: np.ndarray,
    *,
    pixel_m2: float,
    min_shadow_px: int,
) -> dict[str, np.ndarray]:
    """Shadow and highlight fractions and shadow-component density per tile."""
    valid = w > 0
    shadow = valid & (labels == _SHADOW)
    comp, n_comp = ndimage.label(shadow, structure=np.ones((3, 3), dtype=bool))
    flat = comp.ravel()
    sizes = np.bincount(flat, minlength=n_comp + 1)
    # scipy numbers components in raster order: a component's first pixel is where the
    # label exceeds every label before it; it anchors the component in one tile
    first = np.flatnonzero(flat > np.maximum.accumulate(np.concatenate([[0], flat[:-1]])))
    first = first[sizes[flat[first]] >= min_shadow_px]
    rows, cols = np.divmod(first, comp.shape[1])
    (tr, tc), n_tc = grid.tile, grid.n_tiles[1]
    counts = np.bincount((rows // tr) * n_tc + cols // tc, minlength=n.size).reshape(n.shape)
    highlight = (valid & (labels == _HIGHLIGHT)).astype(np.float32)
    with np.errstate(invalid="ignore", divide="ignore"):
        return {
            "shadow_fraction": _block_sum(shadow.astype(np.float32), grid.tile) / n,
            "highlight_fraction": _block_sum(highlight, grid.tile) / n,
            "shadow_density": 100.0 * counts / (n * pixel_m2),
        }


def tile_statistics(
    image: np.ndarray,
    *,
    pixel_along_m: float,
    pixel_across_m: float,
    labels: np.ndarray | None = None,
    tile_m: float = 10.0,
    smooth_m: float = 6.0,
    lacunarity_m: float = 0.5,
    gradient_m: float = 0.1,
    wavelength_band_m: tuple[float, float] = (0.4, 2.5),
    min_shadow_px: int = 3,
) -> dict[str, np.ndarray]:
    """Texture statistics per tile of one side's ground-range image.

    Parameters
    ----------
    image : ndarray, shape (n_ping, n_col)
        Linear intensity (any scale); NaN, zero or negative where there is no data.
    pixel_along_m, pixel_across_m : float
        Pixel size along track (ping spacing) and across track, metres.
    labels : ndarray of int, shape (n_ping, n_col), optional
        MRF labels (0 shadow, 1 background, 2 highlight) of ``image``
        (:func:`mlo.detect.detect`). Without them the label statistics are NaN.
    tile_m : float, default 10.0
        Tile side, metres (rounded to whole pixels, at least 4). Large enough to hold
        four wavelengths of the longest ripples searched and hundreds of speckle cells
        (moments to a few per cent), small enough to resolve a rock outcrop or the
        patch around a wreck.
    smooth_m : float, default 6.0
        Width of the box mean that normalises the image, metres. Wider than twice the
        longest wavelength searched (a box ``2.4 x`` a wavelength passes under 10 % of
        it to the mean, so ripples stay in ``y``), narrower than the scale of TVG and
        beam-pattern residuals and of sediment patches (tens of metres).
    lacunarity_m : float, default 0.5
        Gliding-box size of the lacunarity, metres: about a boulder, several speckle
        cells (so speckle alone adds only ``1 / (L n_box)`` to it).
    gradient_m : float, default 0.1
        Gaussian derivative scale of the structure tensor and smoothing of the
        autocorrelation, metres: about one pixel of a 0.1 m image, which damps the
        pixel-scale speckle gradients while passing 60 % of the power of a 0.9 m ripple
        and 20 % of a 0.5 m one.
    wavelength_band_m : (float, float), default (0.4, 2.5)
        Ripple wavelengths searched, metres. Current and wave ripples run 0.1-2 m;
        finer than about 3 pixels cannot be resolved (the lower limit is raised to 3
        pixels), and over 1/4 of the tile gives too few crests to call a period.
    min_shadow_px : int, default 3
        Smallest shadow component counted in ``shadow_density``, pixels (one or two
        dark speckle pixels are not a shadow).

    Returns
    -------
    dict of str to ndarray, each of shape (n_tile_ping, n_tile_col)
        The keys of :data:`STATISTICS` (see the module docstring), float64;
        ``n_tile_ping = ceil(n_ping / tile_pings)``, the last tiles partial.

    Raises
    ------
    ValueError
        If a parameter is out of range (message lists the valid values), ``image`` is
        not 2-D or ``labels`` has another shape.
    """
    validate_seabed_params(
        tile_m=tile_m,
        smooth_m=smooth_m,
        lacunarity_m=lacunarity_m,
        gradient_m=gradient_m,
        wavelength_band_m=wavelength_band_m,
        min_shadow_px=min_shadow_px,
    )
    _positive("pixel_along_m", pixel_along_m)
    _positive("pixel_across_m", pixel_across_m)
    x = np.asarray(image, dtype=np.float64)
    if x.ndim != 2:
        msg = f"seabed: image must be 2-D (n_ping, n_col), got shape {x.shape}"
        raise ValueError(msg)
    if labels is not None and np.shape(labels) != x.shape:
        msg = f"seabed: labels shape {np.shape(labels)} differs from the image's {x.shape}"
        raise ValueError(msg)
    pa, pc = float(pixel_along_m), float(pixel_across_m)
    grid = _grid(x.shape, (pa, pc), tile_m, lacunarity_m)
    y, w = _normalised(_pad(x, grid, np.nan, np.float32), grid, smooth_m / max(pa, pc))
    n = _block_sum(w, grid.tile)
    out: dict[str, np.ndarray] = {
        "valid_fraction": n / (grid.tile[0] * grid.tile[1]),
        "valid_pixels": n,
    }
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = _block_sum(y, grid.tile) / n
    out.update(_moments(y, w, grid, n, mean))
    band = (float(wavelength_band_m[0]), float(wavelength_band_m[1]))
    out.update(_spectral(y, w, grid, (pa, pc), mean, gradient_m=gradient_m, band=band))
    if labels is None:
        for name in ("shadow_fraction", "highlight_fraction", "shadow_density"):
            out[name] = np.full(n.shape, np.nan)
    else:
        lab = _pad(np.asarray(labels), grid, 1, np.uint8)
        out.update(
            _label_stats(lab, w, grid, n, pixel_m2=pa * pc, min_shadow_px=int(min_shadow_px))
        )
    few = n < 2
    return {
        k: out[k] if k in ("valid_fraction", "valid_pixels") else np.where(few, np.nan, out[k])
        for k in STATISTICS
    }


def classify_tiles(
    stats: dict[str, np.ndarray],
    *,
    min_valid_fraction: float = 0.2,
    rough_texture: float = 0.25,
    rough_shadow_density: float = 5.0,
    ripple_periodicity: float = 0.4,
    ripple_anisotropy: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """Seabed class code and complexity per tile from :func:`tile_statistics`.

    Parameters
    ----------
    stats : dict of str to ndarray
        Output of :func:`tile_statistics` (any common shape).
    min_valid_fraction : float, default 0.2
        Tiles whose valid pixels are fewer than this fraction of a full tile's are
        ``"none"``: under a fifth of a 10 m tile (~1500 pixels of 0.11 m, a few hundred
        independent speckle cells) the Gamma shape is only known to ~10 % and the
        autocorrelation is noisy, and the tile is mostly water column or beyond the
        swath. A partial tile at the end of the leg or swath counts by its pixels.
    rough_texture : float, default 0.25
        ``texture`` (``1 / nu`` of the K distribution) at and above which a tile is
        rough: ``nu <= 4``, the spiky regime of K-distributed clutter, a texture whose
        rms is half its mean (+-3 dB at sub-tile scale, after the slow mean is
        divided out). Sediment patchiness within a tile stays under about +-1.5 dB
        (``texture`` < 0.1); rock, boulders and wrecks scatter far more unevenly.
    rough_shadow_density : float, default 5.0
        Shadow components per 100 m^2 at and above which a tile is rough (with
        labels): one every 20 m^2, far denser than mines are ever laid, so they are
        the seabed's own (boulders, outcrop relief), not targets.
    ripple_periodicity : float, default 0.4
        ``periodicity`` for rippled: a periodic component carrying at least 40 % of
        the tile's smoothed variance. White speckle, steps and correlated but aperiodic
        texture give a few per cent (autocorrelation noise ~ 1 / sqrt(cells)); a
        seabed of scattered highlight-shadow pairs (rock, boulders) gives a negative
        lobe at the pair's spacing and a return to about zero, a rise of at most half
        the lobe (~0.25), so the threshold sits above that.
    ripple_anisotropy : float, default 0.5
        ``anisotropy`` for rippled: gradient energy across the crests at least three
        times that along them (``(l1 - l2) / (l1 + l2) = 0.5``); isotropic speckle
        gives ~0, straight crests ~1.

    Returns
    -------
    codes : ndarray of uint8
        Indices into :data:`SEABED_CLASSES`.
    complexity : ndarray of float64
        In [0, 1] (NaN for ``"none"``), see the module docstring.

    Raises
    ------
    ValueError
        If a threshold is out of range (message lists the valid values).
    """
    validate_seabed_params(
        min_valid_fraction=min_valid_fraction,
        rough_texture=rough_texture,
        rough_shadow_density=rough_shadow_density,
        ripple_periodicity=ripple_periodicity,
        ripple_anisotropy=ripple_anisotropy,
    )
    texture = np.nan_to_num(np.asarray(stats["texture"], dtype=np.float64))
    per = np.nan_to_num(np.asarray(stats["periodicity"], dtype=np.float64))
    aniso = np.nan_to_num(np.asarray(stats["anisotropy"], dtype=np.float64))
    density = np.nan_to_num(np.asarray(stats["shadow_density"], dtype=np.float64))
    none = ~(np.asarray(stats["valid_fraction"]) >= min_valid_fraction)
    rippled = (per >= ripple_periodicity) & (aniso >= ripple_anisotropy)
    rough = (texture >= rough_texture) | (density >= rough_shadow_density)
    codes = np.select(
        [none, rippled, rough],
        [SEABED_CLASSES.index(c) for c in ("none", "rippled", "rough")],
        default=SEABED_CLASSES.index("smooth"),
    ).astype(np.uint8)
    excess = (
        texture / rough_texture
        + per * aniso / (ripple_periodicity * ripple_anisotropy)
        + density / rough_shadow_density
    )
    complexity = np.where(none, np.nan, excess / (1.0 + excess))
    return codes, complexity


def _side_kernel(*arrays: np.ndarray, pixel: tuple[float, float], stat_kw: dict, class_kw: dict):
    """Every statistic, the class code and the complexity of one side, stacked.

    ``arrays`` is ``(image,)`` or ``(image, labels)``, each (n_ping, n_col).
    """
    image = arrays[0]
    labels = arrays[1] if len(arrays) > 1 else None
    stats = tile_statistics(
        image, pixel_along_m=pixel[0], pixel_across_m=pixel[1], labels=labels, **stat_kw
    )
    codes, complexity = classify_tiles(stats, **class_kw)
    return np.stack([*(stats[k] for k in STATISTICS), codes.astype(np.float64), complexity])


def _check_gr_leg(gr_leg: xr.Dataset) -> tuple[float, float]:
    """The pixel sizes of a ground-range leg; ValueError naming what is missing."""
    missing = [a for a in ("pixel_along_m", "pixel_across_m") if a not in gr_leg.attrs]
    dims = set(gr_leg["intensity"].dims) if "intensity" in gr_leg else set()
    if missing or dims != {"side", "ping", "ground_range"}:
        msg = (
            "seabed_map needs a ground-range leg (intensity dims side, ping, ground_range "
            f"and attrs pixel_along_m, pixel_across_m); got dims {sorted(dims)}, "
            f"missing attrs {missing}"
        )
        raise ValueError(msg)
    return float(gr_leg.attrs["pixel_along_m"]), float(gr_leg.attrs["pixel_across_m"])


def seabed_map(
    gr_leg: xr.Dataset,
    *,
    labels: xr.DataArray | np.ndarray | None = None,
    tile_m: float = 10.0,
    smooth_m: float = 6.0,
    lacunarity_m: float = 0.5,
    gradient_m: float = 0.1,
    wavelength_band_m: tuple[float, float] = (0.4, 2.5),
    min_shadow_px: int = 3,
    min_valid_fraction: float = 0.2,
    rough_texture: float = 0.25,
    rough_shadow_density: float = 5.0,
    ripple_periodicity: float = 0.4,
    ripple_anisotropy: float = 0.5,
) -> xr.Dataset:
    """Seabed class, complexity and texture statistics per tile of both sides of a leg.

    Parameters
    ----------
    gr_leg : xarray.Dataset
        A ground-range leg (:func:`mlo.preprocess.preprocess`): ``intensity(side, ping,
        ground_range)``, attrs ``pixel_along_m``, ``pixel_across_m``. Numpy- or
        dask-backed; a dask-backed leg stays lazy, one task per side (each side's
        image is one block: the slow mean and the tiles cross any ping chunking,
        so chunked and unchunked legs give identical maps).
    labels : xarray.DataArray or ndarray, optional
        MRF labels with the dims of ``intensity`` (``mlo.detect.detect(gr_leg).labels``).
    tile_m, smooth_m, lacunarity_m, gradient_m, wavelength_band_m, min_shadow_px
        See :func:`tile_statistics`.
    min_valid_fraction, rough_texture, rough_shadow_density, ripple_periodicity, ripple_anisotropy
        See :func:`classify_tiles`.

    Returns
    -------
    xarray.Dataset
        Dims ``(side, tile_ping, tile_col)``: one float64 variable per statistic
        (:data:`STATISTICS`, with ``units``), ``seabed`` (uint8 codes into
        :data:`SEABED_CLASSES`, CF ``flag_values``/``flag_meanings``) and
        ``complexity`` (0-1). Coords ``ping_center`` (ping index of the tile centre),
        ``ping_start``/``ping_stop`` (index range), ``ground_range_center`` and
        ``ground_range_start``/``ground_range_stop`` (m). Attrs: every parameter,
        ``tile_pings``, ``tile_cols``, the pixel sizes, ``seabed_classes``, the leg's
        ``leg_id``, ``software_version`` and provenance stage ``"seabed_map"``.

    Raises
    ------
    ValueError
        If a parameter is out of range (the message lists the valid values), the leg
        is not a ground-range leg, or ``labels`` has other dims.
    """
    stat_kw = {
        "tile_m": tile_m,
        "smooth_m": smooth_m,
        "lacunarity_m": lacunarity_m,
        "gradient_m": gradient_m,
        "wavelength_band_m": wavelength_band_m,
        "min_shadow_px": min_shadow_px,
    }
    class_kw = {
        "min_valid_fraction": min_valid_fraction,
        "rough_texture": rough_texture,
        "rough_shadow_density": rough_shadow_density,
        "ripple_periodicity": ripple_periodicity,
        "ripple_anisotropy": ripple_anisotropy,
    }
    validate_seabed_params(**stat_kw, **class_kw)
    stat_kw["wavelength_band_m"] = tuple(float(v) for v in wavelength_band_m)
    pixel = _check_gr_leg(gr_leg)
    intensity = gr_leg["intensity"].transpose("side", "ping", "ground_range")
    inputs = [intensity.drop_vars(list(intensity.coords))]
    if labels is not None:
        lab = (
            labels
            if isinstance(labels, xr.DataArray)
            else xr.DataArray(labels, dims=intensity.dims)
        )
        if set(lab.dims) != set(intensity.dims) or lab.shape != intensity.shape:
            msg = (
                f"seabed_map: labels must have the intensity's dims {intensity.dims} and "
                f"shape {intensity.shape}, got {lab.dims} {lab.shape}"
            )
            raise ValueError(msg)
        lab = lab.transpose(*intensity.dims)
        inputs.append(lab.drop_vars(list(lab.coords)))
    if any(hasattr(a.data, "dask") for a in inputs):
        inputs = [a.chunk({"side": 1, "ping": -1, "ground_range": -1}) for a in inputs]
    n_ping, n_col = intensity.shape[1:]
    grid = _grid((n_ping, n_col), pixel, tile_m, lacunarity_m)
    stacked = xr.apply_ufunc(
        _side_kernel,
        *inputs,
        input_core_dims=[["ping", "ground_range"]] * len(inputs),
        output_core_dims=[["variable", "tile_ping", "tile_col"]],
        vectorize=True,
        dask="parallelized",
        output_dtypes=[np.float64],
        dask_gufunc_kwargs={
            "output_sizes": {
                "variable": len(STATISTICS) + 2,
                "tile_ping": grid.n_tiles[0],
                "tile_col": grid.n_tiles[1],
            }
        },
        kwargs={"pixel": pixel, "stat_kw": stat_kw, "class_kw": class_kw},
    )
    return _map_dataset(gr_leg, stacked, grid, pixel, {**stat_kw, **class_kw})


def _map_dataset(
    gr_leg: xr.Dataset,
    stacked: xr.DataArray,
    grid: _Grid,
    pixel: tuple[float, float],
    params: dict[str, Any],
) -> xr.Dataset:
    """The labelled map from the stacked kernel output (variable, side, tile_ping, tile_col)."""
    dims = ("side", "tile_ping", "tile_col")
    stacked = stacked.transpose("variable", *dims)
    data_vars: dict[str, Any] = {
        name: (dims, stacked.data[i], {"units": units})
        for i, (name, units) in enumerate(STATISTICS.items())
    }
    codes = list(range(len(SEABED_CLASSES)))
    data_vars["seabed"] = (
        dims,
        stacked.data[len(STATISTICS)].astype(np.uint8),
        {
            "long_name": "seabed class",
            "flag_values": np.asarray(codes, dtype=np.uint8),
            "flag_meanings": " ".join(SEABED_CLASSES),
        },
    )
    data_vars["complexity"] = (
        dims,
        stacked.data[len(STATISTICS) + 1],
        {"units": "1", "long_name": "seabed complexity, 0 (speckle) to 1"},
    )
    (tr, tc), (n_tp, n_tc) = grid.tile, grid.n_tiles
    n_ping, n_col = gr_leg.sizes["ping"], gr_leg.sizes["ground_range"]
    p0 = np.arange(n_tp) * tr
    p1 = np.minimum(p0 + tr, n_ping)
    ground = np.asarray(gr_leg["ground_range"].values, dtype=np.float64)
    g_start = float(ground[0] - 0.5 * pixel[1]) if ground.size else 0.0
    c0 = np.arange(n_tc) * tc
    c1 = np.minimum(c0 + tc, n_col)
    coords = {
        "side": ("side", list(SIDES)),
        "ping_start": ("tile_ping", p0),
        "ping_stop": ("tile_ping", p1),
        "ping_center": ("tile_ping", 0.5 * (p0 + p1 - 1)),
        "ground_range_start": ("tile_col", g_start + c0 * pixel[1], {"units": "m"}),
        "ground_range_stop": ("tile_col", g_start + c1 * pixel[1], {"units": "m"}),
        "ground_range_center": ("tile_col", g_start + 0.5 * (c0 + c1) * pixel[1], {"units": "m"}),
    }
    attrs: dict[str, Any] = {
        "leg_id": str(gr_leg.attrs.get("leg_id", "")),
        "seabed_classes": " ".join(SEABED_CLASSES),
        "tile_pings": tr,
        "tile_cols": tc,
        "pixel_along_m": pixel[0],
        "pixel_across_m": pixel[1],
        "ground_range_start_m": g_start,
    }
    for key, value in params.items():
        attrs[key] = list(value) if isinstance(value, tuple) else value
    if "provenance" in gr_leg.attrs:
        attrs["provenance"] = gr_leg.attrs["provenance"]  # the leg's stages, then this one
    ds = xr.Dataset(data_vars, coords=coords, attrs=attrs)
    return stamp(ds, "seabed_map", params)


def _tile_index(
    smap: xr.Dataset, side: Any, ping: Any, ground_range_m: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Side index and tile row / column (unbounded) of positions, broadcast together."""
    side_arr, ping_arr, gr_arr = np.broadcast_arrays(
        np.asarray(side),
        np.asarray(ping, dtype=np.float64),
        np.asarray(ground_range_m, dtype=np.float64),
    )
    bad = sorted(set(np.unique(side_arr).tolist()) - set(SIDES))
    if bad:
        msg = f"seabed_at: side must be one of {list(SIDES)}, got {bad}"
        raise ValueError(msg)
    tile_w = smap.attrs["tile_cols"] * smap.attrs["pixel_across_m"]
    i = np.floor(ping_arr / smap.attrs["tile_pings"]).astype(np.intp)
    j = np.floor((gr_arr - smap.attrs["ground_range_start_m"]) / tile_w).astype(np.intp)
    return np.where(side_arr == SIDES[0], 0, 1), i, j


def seabed_at(smap: xr.Dataset, side: Any, ping: Any, ground_range_m: Any) -> tuple[Any, Any]:
    """Seabed class name and complexity at positions of the leg.

    Parameters
    ----------
    smap : xarray.Dataset
        Output of :func:`seabed_map` (computed or lazy; it is loaded here).
    side : str or array_like of str
        ``"port"`` or ``"starboard"``, one per position or one for all.
    ping : float or array_like
        Ping index (0-based position in the leg).
    ground_range_m : float or array_like
        Ground range, metres.

    Returns
    -------
    names : str or ndarray of str
        Class names (:data:`SEABED_CLASSES`); ``"none"`` outside the map.
    complexity : float or ndarray of float
        NaN outside the map and in ``"none"`` tiles.

    Raises
    ------
    ValueError
        If a side is not one of :data:`mlo.leg.SIDES`.
    """
    k, i, j = _tile_index(smap, side, ping, ground_range_m)
    inside = (i >= 0) & (i < smap.sizes["tile_ping"]) & (j >= 0) & (j < smap.sizes["tile_col"])
    ii = np.where(inside, i, 0)
    jj = np.where(inside, j, 0)
    codes = np.asarray(smap["seabed"].transpose("side", "tile_ping", "tile_col").values)
    cplx = np.asarray(smap["complexity"].transpose("side", "tile_ping", "tile_col").values)
    code = np.where(inside, codes[k, ii, jj], SEABED_CLASSES.index("none"))
    names = np.asarray(SEABED_CLASSES)[code]
    values = np.where(inside, cplx[k, ii, jj], np.nan)
    if np.ndim(code) == 0:
        return str(names), float(values)
    return names, values


def seabed_context(
    smap: xr.Dataset, side: Any, ping: Any, ground_range_m: Any, *, radius_tiles: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """The seabed *around* positions of the leg: class and complexity of the neighbouring tiles.

    A mine-sized object makes its own tile look rough (a bright highlight and a dark
    shadow are exactly the heavy tail and the shadow components the rough class
    reads), so the seabed a contact lies on is judged from the tiles around its own:
    the ``(2 radius_tiles + 1)**2 - 1`` neighbours of the same side that are not
    ``"none"``. The class is the most frequent among them (a tie goes to the more
    complex class, later in :data:`SEABED_CLASSES`), the complexity their median. A
    position with no such neighbour falls back on its own tile (:func:`seabed_at`).

    Parameters
    ----------
    smap : xarray.Dataset
        Output of :func:`seabed_map`.
    side, ping, ground_range_m : array_like
        As :func:`seabed_at`, one per position (or broadcast).
    radius_tiles : int, default 1
        Neighbourhood half-width in tiles (1: the 8 tiles around).

    Returns
    -------
    names : ndarray of str
    complexity : ndarray of float
        NaN where neither the neighbours nor the own tile are characterised.
    """
    if isinstance(radius_tiles, bool) or not isinstance(radius_tiles, int | np.integer):
        msg = f"seabed_context: radius_tiles must be an integer in [1, 10], got {radius_tiles!r}"
        raise ValueError(msg)
    if not 1 <= radius_tiles <= 10:
        msg = f"seabed_context: radius_tiles must be an integer in [1, 10], got {radius_tiles!r}"
        raise ValueError(msg)
    own_names, own_cplx = seabed_at(smap, side, ping, ground_range_m)
    own_names = np.atleast_1d(own_names)
    own_cplx = np.atleast_1d(np.asarray(own_cplx, dtype=np.float64))
    sides, i0, j0 = (np.atleast_1d(a) for a in _tile_index(smap, side, ping, ground_range_m))
    codes = np.asarray(smap["seabed"].transpose("side", "tile_ping", "tile_col").values)
    cplx = np.asarray(smap["complexity"].transpose("side", "tile_ping", "tile_col").values)
    n_i, n_j = codes.shape[1:]
    none = SEABED_CLASSES.index("none")
    names = own_names.astype(object).copy()
    values = own_cplx.copy()
    for n, (k, i, j) in enumerate(zip(sides, i0, j0, strict=True)):
        rows = slice(max(i - radius_tiles, 0), max(min(i + radius_tiles + 1, n_i), 0))
        cols = slice(max(j - radius_tiles, 0), max(min(j + radius_tiles + 1, n_j), 0))
        near_codes = codes[k, rows, cols].astype(np.int64)
        near_cplx = cplx[k, rows, cols]
        keep = near_codes != none
        if 0 <= i < n_i and 0 <= j < n_j:  # the own tile is not its own context
            keep[i - rows.start, j - cols.start] = False
        if not keep.any():
            continue
        counts = np.bincount(near_codes[keep], minlength=len(SEABED_CLASSES))
        names[n] = SEABED_CLASSES[int(np.flatnonzero(counts == counts.max())[-1])]
        values[n] = float(np.median(near_cplx[keep]))
    return names.astype(str), values


def class_area_km2(smap: xr.Dataset) -> xr.DataArray:
    """Seabed area of each class per side and in total, km^2 (valid pixels only).

    Parameters
    ----------
    smap : xarray.Dataset
        Output of :func:`seabed_map`.

    Returns
    -------
    xarray.DataArray
        Dims ``(side, seabed)``: sides ``"port"``, ``"starboard"``, ``"total"``;
        classes :data:`SEABED_CLASSES`. A tile's area is its valid pixel count times
        ``pixel_along_m * pixel_across_m``.
    """
    codes = np.asarray(smap["seabed"].transpose("side", "tile_ping", "tile_col").values)
    pixels = np.asarray(smap["valid_pixels"].transpose("side", "tile_ping", "tile_col").values)
    pixel_km2 = smap.attrs["pixel_along_m"] * smap.attrs["pixel_across_m"] * 1e-6
    area = np.zeros((len(SIDES) + 1, len(SEABED_CLASSES)))
    for k in range(len(SIDES)):
        area[k] = np.bincount(
            codes[k].ravel(), weights=pixels[k].ravel(), minlength=len(SEABED_CLASSES)
        )[: len(SEABED_CLASSES)]
    area[-1] = area[:-1].sum(axis=0)
    return xr.DataArray(
        area * pixel_km2,
        dims=("side", "seabed"),
        coords={"side": [*SIDES, "total"], "seabed": list(SEABED_CLASSES)},
        attrs={"units": "km2", "long_name": "seabed area per class"},
    )
