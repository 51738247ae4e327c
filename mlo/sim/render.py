"""Image formation: sidescan pings of a scene, by ray casting.

Per ping and side, the horizontal beam is split into a few sub-beams (azimuth
offsets weighted by the two-way horizontal beam pattern). Each sub-beam is a
fan of rays in its vertical plane, one ray per seabed sample along ground
range (one per recorded-sample spacing, randomly jittered, staggered between
sub-beams so that together they sample the seabed finer than a range bin).
For each ray:

- the seabed sample is visible when no nearer seabed sample of the same fan
  rises above the ray (running minimum of the depression angle: seabed
  self-shadowing behind ripples and rocks);
- every object whose bounding sphere is near the fan is intersected
  analytically (:mod:`mlo.sim.solids`); a ray that enters an object before it
  reaches the seabed returns from the object (unless the seabed hides that
  point: buried parts, ripple crests in front) and leaves the seabed sample in
  shadow. Shadows are never painted: they are the seabed samples no ray reaches.

The energy of each hit is ``sigma(incidence) * area * B(depression)^2 *
w_sub * R^-4 * 10^(-2 a R / 10)``: Lambert plus specular backscatter on the
local normal (rough, rippled seabed), the vertical beam pattern tilted by roll,
two-way spreading and absorption. Hit energies are summed into raw
slant-range bins with volume reverberation in the water column and electronic
noise, spread over the pulse envelope and summed to the recorded samples. Each
recorded envelope is the root of that power times fully developed speckle
(independent Rayleigh looks per raw bin, averaged over a window slightly wider
than a recorded sample, as a recorder averaging its oversampled envelope;
matched to the real Scotsman leg's flat-seabed statistics); with the seabed's
gamma texture in the power the returns are K-distributed. A time-varied gain
that does not match the true losses (an imperfect TVG, as in real systems) is
applied. Output is envelope amplitude in counts.

Everything is vectorised over pings, sides, sub-beams and samples (blocks of
pings bound the memory); the only Python loops are over ping blocks and objects.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from mlo.sim.scene import Scene

__all__ = [
    "RenderResult",
    "SonarSpec",
    "mean_seabed_level",
    "object_masks",
    "quantise",
    "render_pings",
    "tvg_amplitude",
]

_LN2 = np.log(2.0)


@dataclass(frozen=True)
class SonarSpec:
    """The sonar and the signal chain.

    Attributes
    ----------
    frequency_hz, sound_speed_m_s : float
        Recorded in the legs (sound speed also sets nothing else: isovelocity).
    slant_range_max_m : float
        Range of the last recorded sample.
    n_samples : int
        Recorded samples per side.
    oversample : int
        Raw range bins per recorded sample (the envelope is averaged over them).
    ground_step : float
        Seabed sample spacing along each fan, as a fraction of a recorded sample
        (the sub-beams' samples are staggered, so together they are denser).
    horizontal_beamwidth_deg : float
        One-way -3 dB horizontal beam width.
    vertical_beamwidth_deg, depression_deg : float
        One-way -3 dB vertical beam width and the depression of the beam axis.
    sidelobe_level : float
        One-way power floor of the vertical pattern (so nadir still returns).
    absorption_db_m : float
        True one-way absorption.
    tvg_log_factor, tvg_absorption_db_m : float
        The gain applied: ``tvg_log_factor * log10(R) + 2 * tvg_absorption * R`` dB
        (power); true losses are ``40 log10 R + 2 a R`` less the growing footprint,
        so the mismatch leaves a range trend, as in real data.
    volume_scatter : float
        Water-column reverberation per raw bin at 1 m (before spreading).
    noise_power : float
        Electronic noise power per raw bin (before TVG).
    pulse_bins : float
        Width of the Hann pulse envelope, in raw bins.
    looks : int
        Independent speckle looks averaged into each recorded sample (a recorder
        that averages its oversampled envelope; 1 = single-look Rayleigh).
    speckle_overlap : float
        Weight, in each recorded sample's speckle average, of the raw bins it shares
        with its neighbours (sets the speckle correlation along range).
    counts_gain : float
        Amplitude gain to counts (recorded values are uint16 counts).
    """

    frequency_hz: float = 600e3
    sound_speed_m_s: float = 1500.0
    slant_range_max_m: float = 50.0
    n_samples: int = 1000
    oversample: int = 2
    ground_step: float = 1.0
    horizontal_beamwidth_deg: float = 0.8
    vertical_beamwidth_deg: float = 50.0
    depression_deg: float = 15.0
    sidelobe_level: float = 0.02
    absorption_db_m: float = 0.15
    tvg_log_factor: float = 27.0
    tvg_absorption_db_m: float = 0.10
    volume_scatter: float = 8e-10
    noise_power: float = 5e-15
    pulse_bins: float = 3.0
    looks: int = 1
    speckle_overlap: float = 0.4
    counts_gain: float = 3.0e7

    def __post_init__(self) -> None:
        if self.n_samples < 2 or self.oversample < 1 or self.slant_range_max_m <= 0:
            msg = "n_samples >= 2, oversample >= 1 and slant_range_max_m > 0 are required"
            raise ValueError(msg)

    @property
    def slant_range(self) -> np.ndarray:
        """Recorded sample centres, metres, shape (n_samples,)."""
        d = self.slant_range_max_m / self.n_samples
        return (np.arange(self.n_samples) + 0.5) * d

    def subbeams(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Sub-beam azimuth offsets (rad), weights and azimuth width each represents (rad)."""
        beta = np.deg2rad(self.horizontal_beamwidth_deg)
        offsets = np.array([-0.5, 0.0, 0.5]) * beta
        weights = np.exp(-8.0 * _LN2 * (offsets / beta) ** 2)  # two-way power pattern
        return offsets, weights, beta / 2.0


@dataclass
class RenderResult:
    """What :func:`render_pings` returns.

    Attributes
    ----------
    amplitude : ndarray, shape (2, n_pings, n_samples)
        Envelope after TVG, in counts (float, not yet rounded).
    slant_range : ndarray, shape (n_samples,)
    components : dict of str to ndarray (2, n_pings, n_samples)
        With ``components=True``: expected (speckle-free) power per recorded
        sample of the visible seabed (``"seabed"``), of the objects
        (``"objects"``), and of the seabed with objects removed
        (``"seabed_unoccluded"``), before TVG.
    """

    amplitude: np.ndarray
    slant_range: np.ndarray
    components: dict[str, np.ndarray] = field(default_factory=dict)


def mean_seabed_level(seabed: np.ndarray, *, smooth_px: float) -> np.ndarray:
    """Mean over the pings (axis -2) of a seabed power, Gaussian-smoothed along the columns.

    Returns shape (..., 1, n_cols). ``smooth_px`` is the sigma in columns (at least 1).

    Parameters
    ----------
    seabed : ndarray, shape (..., n_pings, n_cols)
        Speckle-free seabed power.
    smooth_px : float
        Gaussian sigma along the columns (at least 1).

    Returns
    -------
    ndarray, shape (..., 1, n_cols)
    """
    mean = np.nanmean(seabed, axis=-2)
    return ndimage.gaussian_filter1d(mean, max(float(smooth_px), 1.0), axis=-1, mode="nearest")[
        ..., None, :
    ]


def object_masks(
    components: dict[str, np.ndarray], *, seabed_mean: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The objects' true highlight and shadow in rendered components.

    Parameters
    ----------
    components : dict of str to ndarray, each shape (..., n_pings, n_cols)
        :attr:`RenderResult.components` (slant range) or the same resampled to
        ground range; the rule needs ``"seabed"``, ``"objects"`` and
        ``"seabed_unoccluded"``.
    seabed_mean : ndarray, shape (..., 1, n_cols)
        The mean seabed level of each column, :func:`mean_seabed_level` of the
        ``"seabed_unoccluded"`` component (smoothed so that a heavy-tailed seabed
        texture does not make column stripes).

    Returns
    -------
    highlight, shadow : ndarray of bool, shape of the components
        Highlight: an object returns at least the mean seabed level of its column.
        Shadow: the visible seabed and objects together return under half of what
        the seabed would without the objects. Columns without seabed (the water
        column) hold neither.
    """
    objects = components["objects"]
    highlight = (objects >= seabed_mean) & (objects > 0)
    shadow = ((components["seabed"] + objects) < 0.5 * components["seabed_unoccluded"]) & ~highlight
    return highlight, shadow


def quantise(amplitude: np.ndarray) -> np.ndarray:
    """Round and clip to the uint16 range, as float32 (exact through an XTF round trip).

    Parameters
    ----------
    amplitude : ndarray

    Returns
    -------
    ndarray of float32
        Same shape, integer values in [0, 65535].
    """
    return np.clip(np.rint(amplitude), 0, 65535).astype(np.float32)


def tvg_amplitude(spec: SonarSpec, slant_range_m: np.ndarray) -> np.ndarray:
    """Amplitude gain (counts per unit envelope) applied at each slant range, metres.

    Parameters
    ----------
    spec : SonarSpec
    slant_range_m : ndarray

    Returns
    -------
    ndarray
        Same shape as ``slant_range_m``.
    """
    r = np.asarray(slant_range_m, dtype=np.float64)
    tvg_db = spec.tvg_log_factor * np.log10(r) + 2.0 * spec.tvg_absorption_db_m * r
    return spec.counts_gain * 10 ** (tvg_db / 20.0)


def _vertical_pattern(alpha: np.ndarray, axis: np.ndarray, spec: SonarSpec) -> np.ndarray:
    """One-way power of the vertical beam pattern at depression ``alpha`` (rad)."""
    bw = np.deg2rad(spec.vertical_beamwidth_deg)
    main = np.exp(-4.0 * _LN2 * ((alpha - axis) / bw) ** 2)
    return spec.sidelobe_level + (1.0 - spec.sidelobe_level) * main


def render_pings(
    scene: Scene,
    position: np.ndarray,
    heading_deg: np.ndarray,
    *,
    altitude_m: np.ndarray,
    pitch_deg: np.ndarray | None = None,
    roll_deg: np.ndarray | None = None,
    spec: SonarSpec | None = None,
    rng: np.random.Generator,
    ground_window_m: tuple[float, float] | None = None,
    sides: Sequence[str] = ("port", "starboard"),
    components: bool = False,
    block_pings: int = 96,
) -> RenderResult:
    """Render sidescan pings of a scene.

    Parameters
    ----------
    scene : Scene
    position : ndarray, shape (n_pings, 3)
        True sonar position (x east, y north, z up), scene metres.
    heading_deg : ndarray, shape (n_pings,)
        Vehicle heading (grid bearing); the beams are perpendicular to it.
    altitude_m : ndarray, shape (n_pings,)
        Height of the sonar above the seabed below it (sets the nominal ray tube).
    pitch_deg, roll_deg : ndarray, shape (n_pings,), optional
        Attitude (default 0). Pitch shifts the footprint along track, roll tilts
        the vertical beam pattern (positive = starboard down).
    spec : SonarSpec, optional
        Default ``SonarSpec()``.
    rng : numpy.random.Generator
        All randomness (jitter, speckle, noise) comes from it.
    ground_window_m : (float, float), optional
        Only seabed samples in this ground-range interval are cast (for small
        views); default from 0 to the ground range of the last sample.
    sides : sequence of {"port", "starboard"}
        Sides to render; the others are left as noise only.
    components : bool
        Also return the speckle-free power components (see :class:`RenderResult`).
    block_pings : int
        Pings rendered at once (memory bound).

    Returns
    -------
    RenderResult

    Raises
    ------
    ValueError
        If a side is unknown, an attitude array's shape differs from ``position``'s, or
        an altitude is not positive.
    """
    spec = SonarSpec() if spec is None else spec
    bad = [s for s in sides if s not in ("port", "starboard")]
    if bad:
        msg = f"unknown side(s) {bad}; valid: ['port', 'starboard']"
        raise ValueError(msg)
    position = np.asarray(position, dtype=np.float64)
    n_pings = position.shape[0]
    heading = np.asarray(heading_deg, dtype=np.float64)
    altitude = np.asarray(altitude_m, dtype=np.float64)
    pitch = np.zeros(n_pings) if pitch_deg is None else np.asarray(pitch_deg, dtype=np.float64)
    roll = np.zeros(n_pings) if roll_deg is None else np.asarray(roll_deg, dtype=np.float64)
    for name, arr in (("heading_deg", heading), ("altitude_m", altitude), ("pitch", pitch)):
        if arr.shape != (n_pings,):
            msg = f"{name} has shape {arr.shape}, expected ({n_pings},) like position"
            raise ValueError(msg)
    if np.any(altitude <= 0):
        msg = "altitude_m must be positive"
        raise ValueError(msg)

    n_raw = spec.n_samples * spec.oversample
    d_raw = spec.slant_range_max_m / n_raw
    dg = spec.ground_step * spec.slant_range_max_m / spec.n_samples
    g_far = float(np.sqrt(max(spec.slant_range_max_m**2 - altitude.min() ** 2, 1.0)))
    g_lo, g_hi = (0.0, g_far) if ground_window_m is None else ground_window_m
    g_hi = min(g_hi, g_far)
    n_g = max(int(np.ceil((g_hi - g_lo) / dg)), 1)
    offsets, weights, dphi = spec.subbeams()
    side_sign = np.array([-1.0, 1.0])
    active = np.array([s in sides for s in ("port", "starboard")])

    power_raw = np.zeros((2, n_pings, n_raw))
    comp = {k: np.zeros((2, n_pings, n_raw)) for k in ("seabed", "objects", "seabed_unoccluded")}
    r_raw = (np.arange(n_raw) + 0.5) * d_raw
    for start in range(0, n_pings, block_pings):
        sl = slice(start, min(start + block_pings, n_pings))
        _render_block(
            scene,
            position[sl],
            heading[sl],
            altitude[sl],
            pitch[sl],
            roll[sl],
            spec=spec,
            rng=rng,
            g_lo=g_lo,
            dg=dg,
            n_g=n_g,
            d_raw=d_raw,
            n_raw=n_raw,
            offsets=offsets,
            weights=weights,
            dphi=dphi,
            side_sign=side_sign,
            active=active,
            power_out=power_raw[:, sl],
            comp_out={k: v[:, sl] for k, v in comp.items()} if components else None,
        )
    # water-column volume reverberation (everywhere, dominant only before the bottom
    # return) and electronic noise
    vol = spec.volume_scatter * d_raw / r_raw**2 * 10 ** (-2 * spec.absorption_db_m * r_raw / 10)
    power_raw += vol[None, None, :] + spec.noise_power
    # pulse envelope: the returns of a bin spread over the pulse length (power kernel, sum 1)
    n_k = max(int(np.ceil(spec.pulse_bins)), 1)
    kernel = np.hanning(n_k + 2)[1:-1] ** 2
    kernel /= kernel.sum()
    power_raw = ndimage.convolve1d(power_raw, kernel, axis=-1, mode="constant")
    power = power_raw.reshape(2, n_pings, spec.n_samples, spec.oversample).sum(axis=-1)
    # speckle: the recorded envelope is the root of the expected power times the mean of
    # `looks` independent Rayleigh looks (unit mean square) per raw bin, averaged over a
    # window one raw bin wider than a sample whose end bins, shared with the neighbours,
    # weigh `speckle_overlap` (so neighbouring samples share a little speckle, as the
    # pulse makes them do); with the seabed's gamma texture in the power
    # the returns are K-distributed
    raw = rng.rayleigh(scale=np.sqrt(0.5), size=(spec.looks, 2, n_pings, n_raw)).mean(axis=0)
    window = np.ones(spec.oversample + 1)
    window[[0, -1]] = spec.speckle_overlap
    window /= window.sum()
    raw = ndimage.convolve1d(raw, window, axis=-1, mode="nearest")
    start = spec.oversample // 2
    speckle = raw[..., start :: spec.oversample][..., : spec.n_samples]
    envelope = np.sqrt(power) * speckle
    r = spec.slant_range
    amplitude = envelope * tvg_amplitude(spec, r)[None, None, :]
    out_comp = {}
    if components:
        for k, v in comp.items():
            out_comp[k] = v.reshape(2, n_pings, spec.n_samples, spec.oversample).sum(axis=-1)
    return RenderResult(amplitude=amplitude, slant_range=r, components=out_comp)


def _render_block(
    scene: Scene,
    pos: np.ndarray,
    heading: np.ndarray,
    altitude: np.ndarray,
    pitch: np.ndarray,
    roll: np.ndarray,
    *,
    spec: SonarSpec,
    rng: np.random.Generator,
    g_lo: float,
    dg: float,
    n_g: int,
    d_raw: float,
    n_raw: int,
    offsets: np.ndarray,
    weights: np.ndarray,
    dphi: float,
    side_sign: np.ndarray,
    active: np.ndarray,
    power_out: np.ndarray,
    comp_out: dict[str, np.ndarray] | None,
) -> None:
    """Cast the rays of a block of pings and add their returns into ``power_out``."""
    n_p = pos.shape[0]
    n_k = offsets.size
    shape = (n_p, 2, n_k, n_g)
    # the per-ray arrays are float32 (metres to ~1e-5 over the scene, energies far
    # from float32 limits): half the memory traffic of float64
    f32 = np.float32
    hd = np.deg2rad(heading)[:, None, None]
    bearing = hd + side_sign[None, :, None] * np.pi / 2 + offsets[None, None, :]  # (P, 2, K)
    ux, uy = np.sin(bearing).astype(f32), np.cos(bearing).astype(f32)
    ax, ay = np.sin(hd).astype(f32), np.cos(hd).astype(f32)
    shift = (altitude * np.tan(np.deg2rad(pitch)))[:, None, None].astype(f32)  # footprint shift
    stagger = (np.arange(n_k) / n_k)[None, None, :, None]
    g = (g_lo + dg * (np.arange(n_g) + stagger + rng.uniform(0.0, 1.0 / n_k, shape))).astype(f32)
    sx = pos[:, 0, None, None, None].astype(f32)
    sy = pos[:, 1, None, None, None].astype(f32)
    sz = pos[:, 2, None, None, None].astype(f32)
    px = sx + g * ux[..., None] + (shift * ax)[..., None]
    py = sy + g * uy[..., None] + (shift * ay)[..., None]
    h, hx, hy, lam, tex = scene.seabed.sample(px, py)
    gh = np.sqrt(g * g + shift[..., None] ** 2)
    dz = sz - h
    rng_sb = np.sqrt(gh * gh + dz * dz)
    alpha = np.arctan2(dz, gh)
    run_min = np.minimum.accumulate(alpha, axis=-1)
    visible = alpha <= run_min
    # local normal and incidence
    nz = 1.0 / np.sqrt(1.0 + hx * hx + hy * hy)
    vx, vy, vz = (sx - px) / rng_sb, (sy - py) / rng_sb, dz / rng_sb
    cos_i = np.clip((-hx * vx - hy * vy + vz) * nz, 0.0, 1.0)
    inc = np.arccos(cos_i)
    sigma = lam * tex * cos_i**2 + scene.seabed.specular * np.exp(
        -0.5 * (inc / np.deg2rad(scene.seabed.specular_width_deg)) ** 2
    )
    axis = (
        np.deg2rad(spec.depression_deg)
        + side_sign[None, :, None, None] * np.deg2rad(roll)[:, None, None, None]
    )
    beam2 = (_vertical_pattern(alpha, axis, spec) ** 2).astype(f32)
    w = weights[None, None, :, None]
    loss = rng_sb ** f32(-4) * f32(10) ** (f32(-0.2 * spec.absorption_db_m) * rng_sb)
    area = g * f32(dphi * dg) / nz
    e_sb = sigma * area * beam2 * w * loss
    e_sb = np.where(visible & (cos_i > 0), e_sb, f32(0.0))
    e_sb[:, ~active] = 0.0

    # objects: analytic intersection of the rays of the fans that pass near each one
    t_obj = np.full(shape, np.inf)
    e_obj = np.zeros(shape)
    alt = altitude[:, None, None, None]
    r_nom = np.sqrt(g * g + alt * alt)
    omega = g * alt * dg * dphi / r_nom**3  # solid angle of each ray tube (flat reference)
    for solid in scene.solids:
        c = solid.center
        rel_x = c[0] - pos[:, 0, None, None]
        rel_y = c[1] - pos[:, 1, None, None]
        fwd = rel_x * ux + rel_y * uy
        perp = rel_x * uy - rel_y * ux
        near = (np.abs(perp) < solid.bound_radius + np.abs(shift) + 0.05) & (
            fwd > -solid.bound_radius
        )
        near &= active[None, :, None]
        if not near.any():
            continue
        ip, isd, ik = np.nonzero(near)
        # rays that can reach the object: seabed sample beyond its near side, and the ray
        # not yet above the object's bounding sphere at its far side
        gg = g[ip, isd, ik]
        zs = pos[ip, 2][:, None]
        f_c = fwd[ip, isd, ik][:, None]
        reach = solid.bound_radius
        z_top = c[2] + reach
        can = (gg >= f_c - reach) & (zs - (f_c + reach) * (zs - h[ip, isd, ik]) / gg <= z_top)
        ci, cj = np.nonzero(can)
        if ci.size == 0:
            continue
        sel = (ip[ci], isd[ci], ik[ci], cj)
        o = pos[ip[ci]]
        tx = px[sel] - o[:, 0]
        ty = py[sel] - o[:, 1]
        tz = h[sel] - o[:, 2]
        dist = np.sqrt(tx * tx + ty * ty + tz * tz)
        d = np.stack([tx, ty, tz], axis=-1) / dist[:, None]
        t, nrm = solid.intersect(o, d)
        closer = t < np.minimum(dist, t_obj[sel]) - 1e-6
        if not closer.any():
            continue
        sel = tuple(v[closer] for v in sel)
        t, nrm, d = t[closer], nrm[closer], d[closer]
        # is the hit hidden by seabed in front of it (or is it below the seabed)?
        a_ray = alpha[sel]
        g_hit = t * np.cos(a_ray)
        idx = np.clip(((g_hit - g_lo) / dg).astype(np.intp), 0, n_g - 1)
        hidden = run_min[sel[0], sel[1], sel[2], idx] < a_ray - 1e-9
        cos_o = np.clip(-np.einsum("ij,ij->i", nrm, d), 0.0, 1.0)
        e = (
            solid.material.sigma_over_cos(cos_o)
            * omega[sel]
            * beam2[sel]
            * weights[sel[2]]
            * t**-2
            * 10 ** (-2 * spec.absorption_db_m * t / 10)
        )
        t_obj[sel] = t
        e_obj[sel] = np.where(hidden | (cos_o <= 0), 0.0, e)

    occluded = t_obj < rng_sb
    e_sb_vis = np.where(occluded, 0.0, e_sb)
    _accumulate(power_out, rng_sb, e_sb_vis, d_raw, n_raw, comp_out, "seabed")
    has_obj = np.isfinite(t_obj) & (e_obj > 0)
    if has_obj.any():
        _accumulate(
            power_out, np.where(has_obj, t_obj, 0.0), e_obj, d_raw, n_raw, comp_out, "objects"
        )
    if comp_out is not None:
        _accumulate(None, rng_sb, e_sb, d_raw, n_raw, comp_out, "seabed_unoccluded")


def _accumulate(
    power_out: np.ndarray | None,
    ranges: np.ndarray,
    energy: np.ndarray,
    d_raw: float,
    n_raw: int,
    comp_out: dict[str, np.ndarray] | None,
    name: str,
) -> None:
    """Sum ray energies (shape (P, 2, K, G)) into raw slant-range bins (2, P, n_raw)."""
    n_p = ranges.shape[0]
    # every ray is binned (no boolean compaction): rays beyond the last bin go to one
    # spare bin per (side, ping) that is dropped, and rays without a return carry 0
    b = np.minimum((ranges * (1.0 / d_raw)).astype(np.int32), n_raw)
    row = (np.arange(2)[None, :] * n_p + np.arange(n_p)[:, None]).astype(np.int32) * (n_raw + 1)
    flat = (b + row[:, :, None, None]).ravel()
    binned = np.bincount(flat, weights=energy.ravel(), minlength=2 * n_p * (n_raw + 1))
    binned = binned.reshape(2, n_p, n_raw + 1)[..., :n_raw]
    if comp_out is not None:
        comp_out[name] += binned
    if power_out is not None:
        power_out += binned
