"""Model-based classification of one contact (paper sections 3.4, 3.5; DESIGN 4.4, 4.5).

For each shape model of :data:`mlo.shapes.SHAPES` (cylinder, sphere, truncated
cone; one table entry per shape, DESIGN 4.8) the classifier searches
the parameters whose line-of-sight shadow (:mod:`mlo.shadow` over a height map of
:mod:`mlo.shapes`) best matches the contact's extracted shadow in the Hausdorff
sense (:mod:`mlo.match`), then turns the best distance, the fitted dimensions and
the highlight's elongation into fuzzy memberships (eq. 2) and those into a mass
function (:func:`mlo.evidence.mass_from_memberships`).

Search
------
*Initial values* come from the image moments of the highlight
(:func:`skimage.measure.regionprops` in metres: ellipse axes, orientation,
elongation) and from the shadow: its length ``L`` behind an object at ground
range ``r`` seen from altitude ``H`` gives the object's visible height
``h = L H / (r + L)`` (similar triangles, ``L = h r / (H - h)``); the burial is
then the class's full height at the initial radius minus ``h``.

The *parameter space* is discretised over wide margins around the initial
values (``radius_margin``, ``length_margin``: factors below and above, capped at
1.25 x the largest plausible mine size), burial from 0 to the full height, and
every axis orientation in [0, 180). A coarse grid (steps no finer than the larger
pixel size, at most ``max_steps`` values per size axis) is searched first, then a
pixel-step grid within half a coarse step of the coarse best (``refine``).
Sphere and cone (radius x burial) are searched exhaustively on both grids; the
4-D cylinder by coordinate descent, a greedy maximum-likelihood-style search
(the Hausdorff distance as negative log-likelihood): every value of one axis is
evaluated with the others fixed (one vectorised batch), the best is taken, axes
in turn until a full sweep improves nothing, from the moment-based start and from
a restart with the axis turned by 90 degrees (a highlight is ambiguous between the
length and the diameter of a cylinder seen end-on), then on the pixel-step grid.

*Position* is not a search parameter: every synthetic shadow is registered to the
real one by an integer-pixel translation (rows: the centre of the shadow's row
extent; columns: the median over ping lines of the shadow's near edge), after
simulating the object at a nominal centre on a grid padded by ``pad_px``; a
candidate that needs a shift of more than 2 columns (a cylinder pointing at the
sonar casts its shadow from its far end) is simulated again at the shifted range.
The simulation and the match work on the bounding box of the contact's highlight
and shadow plus ``crop_margin_m``: cells further away cannot improve a match.
The crop ends at the last recorded column of the snippet: a shadow that runs past
the swath's far end is cut there in the image, and the synthetic shadows are cut
at the same place (``contact.info["classify"]["shadow_censored"]`` records when
the real shadow reaches it; its length is then a lower bound; calibration effect:
docs/calibration.md).
For the built-in shapes the simulation, registration, perimeter and lower bound of
each candidate are one loop compiled by numba (``_batch_source``), over the
candidate's own footprint and the cells its shadow covers, with the numpy path's
arithmetic in the same precision: the same shadows bit for bit, without the
whole-window arrays of the numpy path (other shape models take that path; timing
side by side: ``python -m benchmarks classify``).
The modified (mean) Hausdorff distance of each class's best fit is recorded in
``contact.info["classify"]["mean_distance_m"]`` for review; it is not used.

*Ties* (equal best distance, within 1e-9 m) go to the most mine-like dimensions:
the largest ``omega_par``, then the nearest to the middle of the plausible ranges.

Memberships
-----------
- ``omega_haus(H)``: one-sided Gaussians around a non-zero expected Hausdorff
  distance (the paper's, relaxed for what the simple simulator leaves out): the
  expected distance of a contact is the larger of a fixed modelling error and the
  best distance any still-possible class reached on it; see :func:`omega_haus`.
- ``omega_par(Theta)``: product over the fitted dimensions of trapezoids (1 inside
  the plausible range for real mines, linear to 0 over a ramp), see
  :data:`MINE_DIMENSIONS`.
- ``omega_high(alpha)``: piecewise-linear in the highlight elongation ``alpha``
  (major / minor ellipse axis): rising for the cylinder, falling for sphere and
  cone, see :data:`ELONGATION`.
- ``omega_final`` = the product. A class whose cheap factors are already zero
  (``omega_high``, or ``omega_par`` everywhere on its search grid) is not searched
  at all: the product would be zero whatever the Hausdorff distance. The skip is
  lossless; it is recorded in ``ClassFit.skipped`` (``ClassFit.skip_code``
  ``"cheap_factors_zero"``) and counted in ``contact.info["classify"]``.

Each fit's factors are data (``ClassFit.factors``, ``{"haus", "par", "high"}``);
the mass function takes the ``omega_final`` of each model's ``evidence`` class
(:mod:`mlo.shapes`). The classifier also sets ``Contact.estimates`` (the
:class:`InitialEstimates`, also recorded as ``info["classify"]["initial"]``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import types
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from skimage.measure import regionprops

from mlo.contact import CLASSES, FACTORS, SKIP_REASONS, ClassFit, Contact
from mlo.errors import ConfigError, MLOError
from mlo.evidence import MassError, decide, mass_from_memberships, ramp, validate_mass_parameters
from mlo.match import ShadowMatcher
from mlo.provenance import provenance_record
from mlo.shadow import object_shadow_range_first
from mlo.shapes import CLUTTER_SHAPES, SHAPES, ShapeModel, local, size_cap

__all__ = [
    "CONE_MODELS",
    "DERIVED_PARAMETERS",
    "ELONGATION",
    "FLAT_CAP_DIMENSIONS",
    "MINE_DIMENSIONS",
    "ClassificationError",
    "InitialEstimates",
    "classify_contact",
    "classify_contacts",
    "fit_class",
    "initial_estimates",
    "omega_haus",
    "omega_high",
    "omega_par",
    "validate_classify_parameters",
]

Table = Mapping[str, Mapping[str, tuple[float, float, float]]]

#: Plausible dimensions of real mines per class: parameter -> (low, high, ramp), metres,
#: read-only (each shape model's own row, :data:`mlo.shapes.SHAPES`).
#: ``omega_par`` is 1 on [low, high] and falls linearly to 0 at ``low - ramp`` and
#: ``high + ramp``. The paper's "general mine-like dimensions", chosen (not fitted):
#: cylindrical ground mines of radius 0.2-0.6 m and length 1-3.5 m, spherical mines of
#: radius 0.3-1.0 m, truncated cones of base radius 0.4-1.2 m. Pass another table as
#: ``dimensions`` to :func:`classify_contact` for a mission-specific classifier (e.g.
#: :data:`FLAT_CAP_DIMENSIONS`). Burial is not constrained.
MINE_DIMENSIONS: Table = types.MappingProxyType({c: SHAPES[c].dimensions for c in CLASSES})

#: :data:`MINE_DIMENSIONS` plus a ``visible_height_ratio`` row per class: the height
#: the fitted object shows above the seabed over its (base) radius, ``(2 r - burial) / r``
#: for the cylinder and sphere, ``(height - burial) / r`` for the cone (derived, see
#: :data:`DERIVED_PARAMETERS`). A mine proud or sunk by up to 40 % of its diameter shows
#: at least 1.2 radii (factor 0 below 0.8), a truncated cone at least half its base
#: radius (0 below 0.35): low flat clutter (tyres, flat rocks) is matched only at
#: burials that leave flatter caps. Not the default: it costs mines whose extracted
#: shadows are short (calibration: docs/calibration.md). Use it where the shadows'
#: length is trusted (e.g. hand-checked contacts, or an extraction that keeps full
#: shadow lengths). Read-only.
FLAT_CAP_DIMENSIONS: Table = types.MappingProxyType(
    {
        cls: types.MappingProxyType({**MINE_DIMENSIONS[cls], "visible_height_ratio": row})
        for cls, row in (
            ("cylinder", (1.2, 2.0, 0.4)),
            ("sphere", (1.2, 2.0, 0.4)),
            ("cone", (0.5, 1.5, 0.15)),
        )
    }
)

#: Quantities :func:`omega_par` derives from a class's fitted parameters when a
#: dimension table names them (and the parameters do not hold them already).
DERIVED_PARAMETERS: tuple[str, ...] = ("visible_height_ratio",)

#: ``omega_high`` per class as (alpha_at_0, alpha_at_1, floor): linear between the
#: elongations where it is ``floor`` and 1 (rising when ``alpha_at_1 > alpha_at_0``,
#: falling otherwise), constant outside. A floor > 0 keeps a class possible whatever
#: the highlight says: an end-on cylinder's highlight is short (elongation 1.3-2.2 in
#: the simulator), a sphere's crescent is elongated (1.7-3.3), so elongation is weak
#: evidence; calibrated together with :func:`omega_haus` (see there). Read-only (each
#: shape model's own row).
ELONGATION: Mapping[str, tuple[float, float, float]] = types.MappingProxyType(
    {c: SHAPES[c].elongation for c in CLASSES}
)

#: Cone models: the paper's one-parameter cone (top = 0.5 x base, height = 0.8 x base)
#: or a three-parameter cone with the top and height ratios searched too
#: (:data:`mlo.shapes.CONE_TOP_RATIOS`, :data:`mlo.shapes.CONE_HEIGHT_RATIOS`).
CONE_MODELS: tuple[str, str] = ("paper", "three_parameter")

_TIE_M = 1e-9
_MOVE_PX = 2  # column shifts above this re-simulate the object at the shifted range
_BATCH = 64  # candidates simulated per vectorised call (memory ~ 64 x crop cells)


class ClassificationError(MLOError):
    """A contact cannot be classified (bad geometry or masks)."""


# ---------------------------------------------------------------------------
# Memberships


def omega_haus(
    hausdorff_m: float | np.ndarray,
    *,
    best_m: float | None = None,
    expected_m: float = 0.1,
    sigma_m: float = 0.6,
    relative_sigma_m: float = 0.2,
) -> np.ndarray:
    """Membership of a best Hausdorff distance (paper section 3.5, relaxed).

    The paper's simple simulator leaves Gaussian-distributed, non-zero distances
    even for the right class. Here the expected distance of a contact is
    ``max(expected_m, best_m)``: at least the modelling error every view has, and at
    least what the best-fitting plausible class achieved on this very contact
    (beam spreading, ripples and extraction make some views fit worse than others).
    Two one-sided Gaussians: an absolute one on the best fit (a contact that no
    class fits is clutter-like) and a relative one on how much worse this class
    fits than the best::

        omega = g(best - expected_m; sigma_m) * g(H - max(expected_m, best); relative_sigma_m)
        g(x; s) = exp(-x+^2 / (2 s^2))

    Parameters
    ----------
    hausdorff_m : float or ndarray
        Best Hausdorff distance(s) of the class, metres (inf gives 0).
    best_m : float, optional
        Best distance over the classes of the contact still possible after the cheap
        factors; default ``hausdorff_m`` itself (no relative term).
    expected_m : float, default 0.1
        Modelling error expected of every view (one pixel of 0.1 m), metres.
    sigma_m : float, default 0.6
        Absolute fall-off of the best fit beyond ``expected_m``.
    relative_sigma_m : float, default 0.2
        Fall-off of this class's distance beyond the contact's expected distance.

    Returns
    -------
    ndarray
        Memberships in [0, 1], shape of ``hausdorff_m``.

    Notes
    -----
    The defaults here and in :data:`ELONGATION` were calibrated on simulated single
    views not used by the benchmark's accuracy figures (docs/calibration.md).
    """
    raw = np.asarray(hausdorff_m, dtype=np.float64)
    finite = np.isfinite(raw)
    h = np.where(finite, raw, 0.0)  # inf -> membership 0 below, without inf - inf
    best = h if best_m is None or not np.isfinite(best_m) else np.minimum(np.float64(best_m), h)
    # z-scores are capped at 40 (exp(-800) is already 0 in float64) so that an
    # astronomically large but finite distance gives 0, not an overflow warning.
    z_abs = np.minimum(np.maximum(best - expected_m, 0.0) / sigma_m, 40.0)
    absolute = np.exp(-0.5 * z_abs**2)
    excess = np.maximum(h - np.maximum(expected_m, best), 0.0)
    relative = np.exp(-0.5 * np.minimum(excess / relative_sigma_m, 40.0) ** 2)
    return np.where(finite, absolute * relative, 0.0)


def omega_par(
    cls: str,
    params: Mapping[str, float | np.ndarray],
    *,
    dimensions: Table = MINE_DIMENSIONS,
    shapes: Mapping[str, ShapeModel] = SHAPES,
) -> np.ndarray:
    """Plausibility of fitted dimensions for a real mine of class ``cls``.

    Parameters
    ----------
    cls : str
        A shape of ``shapes`` (by default ``"cylinder"``, ``"sphere"`` or ``"cone"``).
    params : mapping of str to float or ndarray
        Fitted parameters, metres: at least those in ``dimensions[cls]``, except the
        :data:`DERIVED_PARAMETERS`, which are computed from ``radius_m``, ``burial_m``
        (and the cone's ``height_m``) when ``params`` does not hold them; as in
        :mod:`mlo.shapes`, a missing ``burial_m`` is 0 (proud) and a missing cone
        ``height_m`` the paper's ``CONE_HEIGHT_RATIO * radius_m``.
    dimensions : mapping, default :data:`MINE_DIMENSIONS`
        ``cls -> parameter -> (low, high, ramp)``; a shape it does not name takes its
        model's own row (:attr:`mlo.shapes.ShapeModel.dimensions`).
    shapes : mapping, default :data:`mlo.shapes.SHAPES`

    Returns
    -------
    ndarray
        Product of one trapezoid per parameter, in [0, 1].
    """
    _check_class(cls, shapes)
    out = np.float64(1.0)
    for name, (lo, hi, width) in _row(dimensions, cls, shapes, "dimensions").items():
        value = params[name] if name in params else _derived(cls, name, params, shapes)
        x = np.asarray(value, dtype=np.float64)
        out = out * np.minimum(ramp(x, lo - width, lo), ramp(x, hi + width, hi))
    return np.asarray(out)


def _row(table: Mapping[str, Any], cls: str, shapes: Mapping[str, ShapeModel], attr: str) -> Any:
    """``table[cls]``, else the shape model's own row (``attr`` of its model)."""
    return table[cls] if cls in table else getattr(shapes[cls], attr)


def _derived(
    cls: str,
    name: str,
    params: Mapping[str, float | np.ndarray],
    shapes: Mapping[str, ShapeModel] = SHAPES,
) -> np.ndarray:
    """A :data:`DERIVED_PARAMETERS` quantity from fitted parameters (see MINE_DIMENSIONS)."""
    if name != "visible_height_ratio":
        msg = (
            f"omega_par: parameter {name!r} of class {cls!r} is neither given nor derivable; "
            f"derivable: {list(DERIVED_PARAMETERS)}"
        )
        raise ConfigError(msg)
    # Defaults as in mlo.shapes: proud (burial 0) and the paper's cone height.
    r = np.asarray(params["radius_m"], dtype=np.float64)
    full = shapes[cls].params_full_height(params)
    return (full - np.asarray(params.get("burial_m", 0.0), dtype=np.float64)) / r


def omega_high(
    cls: str,
    elongation: float,
    *,
    elongation_table: Mapping[str, tuple[float, float, float]] = ELONGATION,
    shapes: Mapping[str, ShapeModel] = SHAPES,
) -> float:
    """Membership of the highlight elongation ``alpha`` (>= 1) for class ``cls``.

    Parameters
    ----------
    cls : str
        A shape of ``shapes`` (by default ``"cylinder"``, ``"sphere"`` or ``"cone"``).
    elongation : float
        Major over minor axis of the highlight's moment ellipse; NaN (no usable
        highlight) gives 1: no evidence either way.
    elongation_table : mapping, default :data:`ELONGATION`
        A shape it does not name takes its model's own row.
    shapes : mapping, default :data:`mlo.shapes.SHAPES`

    Returns
    -------
    float
        Membership in [0, 1].
    """
    _check_class(cls, shapes)
    if not np.isfinite(elongation):
        return 1.0
    a0, a1, floor = _row(elongation_table, cls, shapes, "elongation")
    return float(floor + (1.0 - floor) * ramp(elongation, a0, a1))


def _check_class(cls: str, shapes: Mapping[str, ShapeModel] = SHAPES) -> None:
    if cls not in shapes:
        msg = f"unknown class {cls!r}; valid classes: {list(shapes)}"
        raise ConfigError(msg)


# ---------------------------------------------------------------------------
# Initial estimates


@dataclasses.dataclass(frozen=True)
class InitialEstimates:
    """What the highlight and shadow say before any simulation.

    Attributes
    ----------
    major_m, minor_m : float
        Highlight moment-ellipse axes (full lengths), metres (NaN without highlight).
    orientation_deg : float
        Highlight major-axis angle from along track towards away-from-sonar, [0, 180).
    elongation : float
        ``major_m / minor_m`` (minor at least one pixel), NaN without highlight.
    shadow_length_m : float
        Shadow length along range (90th percentile over ping lines), metres.
    shadow_width_m : float
        Along-track extent of the shadow, metres.
    near_range_m : float
        Ground range of the shadow's near edge (median over ping lines), metres.
    height_m : float
        Visible object height from the shadow, ``L H / (r + L)``, metres.
    center_row, near_col : float
        Shadow row-extent centre and near-edge column (snippet pixels).
    """

    major_m: float
    minor_m: float
    orientation_deg: float
    elongation: float
    shadow_length_m: float
    shadow_width_m: float
    near_range_m: float
    height_m: float
    center_row: float
    near_col: float


def initial_estimates(contact: Contact) -> InitialEstimates:
    """Moment- and shadow-based first guesses for a contact (paper section 3.4).

    Raises
    ------
    ClassificationError
        If the shadow mask is empty.
    """
    g = contact.geometry
    pa, pc = g.pixel_along_m, g.pixel_across_m
    shadow = np.asarray(contact.shadow_mask, dtype=bool)
    if not shadow.any():
        msg = f"contact {contact.contact_id}: empty shadow mask, nothing to match"
        raise ClassificationError(msg)
    rows = np.nonzero(shadow.any(axis=1))[0]
    per_row = shadow[rows]
    first = np.argmax(per_row, axis=1)
    last = per_row.shape[1] - 1 - np.argmax(per_row[:, ::-1], axis=1)
    lengths = (last - first + 1) * pc
    shadow_length = float(np.percentile(lengths, 90))
    near_col = float(np.median(first))
    near_range = g.range0_m + near_col * pc
    altitude = g.altitude_m
    height = shadow_length * altitude / (near_range + shadow_length)

    highlight = np.asarray(contact.highlight_mask, dtype=bool)
    if highlight.sum() >= 3:
        props = regionprops(highlight.astype(np.uint8), spacing=(pa, pc))[0]
        major = float(props.axis_major_length)
        minor = float(props.axis_minor_length)
        orientation = float(np.rad2deg(props.orientation) % 180.0)
        orientation = 0.0 if orientation >= 180.0 - 1e-9 else orientation  # -0 wraps to 180
        elongation = major / max(minor, min(pa, pc))
    else:
        major = minor = orientation = elongation = float("nan")
    return InitialEstimates(
        major_m=major,
        minor_m=minor,
        orientation_deg=orientation,
        elongation=elongation,
        shadow_length_m=shadow_length,
        shadow_width_m=float((rows[-1] - rows[0] + 1) * pa),
        near_range_m=float(near_range),
        height_m=float(height),
        center_row=float(0.5 * (rows[0] + rows[-1])),
        near_col=near_col,
    )


# ---------------------------------------------------------------------------
# The prepared problem: crop, padded simulation grid, matcher, registration


class _Problem:
    """One contact's shadow, prepared for batches of candidates."""

    def __init__(
        self, contact: Contact, est: InitialEstimates, *, crop_margin_m: float, pad_px: int
    ):
        g = contact.geometry
        self.pa, self.pc = g.pixel_along_m, g.pixel_across_m
        self.altitude = g.altitude_m
        shadow = np.asarray(contact.shadow_mask, dtype=bool)
        union = shadow | np.asarray(contact.highlight_mask, dtype=bool)
        rr, cc = np.nonzero(union)
        mr = int(np.ceil(crop_margin_m / self.pa))
        mc = int(np.ceil(crop_margin_m / self.pc))
        n_rows, n_cols = shadow.shape
        self.r0, self.r1 = max(rr.min() - mr, 0), min(rr.max() + mr + 1, n_rows)
        self.c0, self.c1 = max(cc.min() - mc, 0), min(cc.max() + mc + 1, n_cols)
        # Nothing was recorded beyond the swath's far end (NaN columns): a shadow
        # running past it is cut there in the image, so the crop ends at the last
        # recorded column and every synthetic shadow is cut at the same place (the
        # crop's border counts as outside for both perimeters, see mlo.match).
        recorded = np.flatnonzero(np.isfinite(np.asarray(contact.snippet)).any(axis=0))
        if recorded.size and recorded[-1] + 1 > self.c0:
            self.c1 = min(self.c1, int(recorded[-1]) + 1)
        #: Whether the real shadow reaches the last recorded column (its length is
        #: then a lower bound).
        self.censored = bool(shadow[:, self.c1 - 1 :].any()) and self.c1 < n_cols
        real = shadow[self.r0 : self.r1, self.c0 : self.c1]
        self.real = real  # the real shadow on the crop
        self.matcher = ShadowMatcher(real, self.pa, self.pc)
        self.shape = real.shape
        self.pad = int(pad_px)
        # Padded grid; columns may not reach behind nadir.
        self.pad_c0 = min(self.pad, int(np.floor((g.range0_m + self.c0 * self.pc) / self.pc)))
        cols = np.arange(self.c0 - self.pad_c0, self.c1 + self.pad)
        self.ground = (g.range0_m + cols * self.pc).astype(np.float32)
        self.ground = np.maximum(self.ground, 0.0)
        # Nominal centre (padded-grid pixels): shadow row centre, shadow near edge.
        self.center_rc = (est.center_row - self.r0 + self.pad, est.near_col - self.c0 + self.pad_c0)
        n_pr = self.shape[0] + 2 * self.pad
        # Range-first layout (columns, candidates, rows): see _simulate.
        self.dy = ((np.arange(n_pr) - self.center_rc[0]) * self.pa).astype(np.float32)
        self.dx = ((np.arange(cols.size) - self.center_rc[1]) * self.pc).astype(np.float32)
        # Registration targets, in padded-grid pixels.
        rows = np.nonzero(real.any(axis=1))[0]
        self.target_row = 0.5 * (rows[0] + rows[-1]) + self.pad
        self.target_col = float(np.median(np.argmax(real[rows], axis=1))) + self.pad_c0
        # The compiled path (_batch_source) needs the tangent form of the elevation
        # everywhere (no nadir in the grid) and a flat seabed whose elevation grows
        # strictly with range (a flat cell beyond the object is lit once one is).
        ground64 = self.ground.astype(np.float64)
        near = ground64 > 0  # (nadir cells, if any, disable the compiled path below)
        self.flat = np.where(near, -np.float64(self.altitude) / np.where(near, ground64, 1.0), 0.0)
        self.compiled = bool(
            ground64[0] > 0 and np.all(np.diff(self.flat) > 0) and not self.matcher.empty
        )
        # The compiled kernel's arguments that do not change within the contact.
        self._kernel_args = (
            self.dy,
            self.dx,
            ground64,
            self.flat,
            float(self.altitude),
            (float(self.pa), float(self.pc)),
            (float(self.center_rc[0]), float(self.center_rc[1])),
            (self.pad, self.pad_c0),
            (float(self.target_row), float(self.target_col)),
            _MOVE_PX,
            self.matcher.distance_map_m,
        )

    def _simulate(
        self, shape: ShapeModel, p: np.ndarray, move_c: np.ndarray
    ) -> tuple[np.ndarray, int, int]:
        """Shadows of candidates ``p`` centred ``move_c`` columns beyond the nominal centre.

        Heights are built only over the window of the grid the batch's objects can
        cover (their footprints' extents), in the range-first layout
        ``(columns, candidates, rows)`` of :func:`mlo.shadow.object_shadow_range_first`,
        which extends the shadow over the flat seabed beyond the window. Returns the
        shadows ``(n_cols, n, rb - ra)`` of rows ``ra .. rb`` of the padded grid
        (other rows have none) and ``ra``, ``rb``.
        """
        ext_r, ext_c = shape.extent(p)
        n_pr, n_pc = self.dy.size, self.dx.size
        hr = int(np.ceil(ext_r.max() / self.pa)) + 1
        hc = int(np.ceil(ext_c.max() / self.pc)) + 1
        cr, cc = round(self.center_rc[0]), round(self.center_rc[1])
        ra, rb = max(cr - hr, 0), min(cr + hr + 1, n_pr)
        ca = int(np.clip(cc + np.floor(move_c.min()) - hc, 0, n_pc - 1))
        cb = int(np.clip(cc + np.ceil(move_c.max()) + hc + 1, ca + 1, n_pc))
        dy = self.dy[None, None, ra:rb]
        if np.all(move_c == move_c[0]):  # one shared grid for the batch
            dx = (self.dx[ca:cb] - np.float32(move_c[0] * self.pc))[:, None, None]
        else:
            dx = self.dx[ca:cb, None, None] - (move_c * self.pc).astype(np.float32)[None, :, None]
        heights = _heights(dy, dx, shape, p)
        shadow = object_shadow_range_first(
            heights, ca, self.ground, self.altitude, check_input=False
        )
        return shadow, ra, rb

    def _register(self, sh: np.ndarray, ra: int, rb: int) -> tuple[np.ndarray, np.ndarray]:
        """Integer (row, col) shifts that align each shadow with the real one (0 if empty).

        ``sh`` has the range-first layout ``(n_cols, n, rows)`` of :meth:`_simulate`.
        """
        n_pc = sh.shape[0]
        has_row = sh.any(axis=0)  # (n, rows)
        any_shadow = has_row.any(axis=1)
        top = ra + np.argmax(has_row, axis=1)
        bottom = rb - 1 - np.argmax(has_row[:, ::-1], axis=1)
        first = np.where(has_row, np.argmax(sh, axis=0), n_pc).astype(np.float64)
        first.sort(axis=1)
        mid = np.maximum((has_row.sum(axis=1) - 1) // 2, 0)
        near = np.take_along_axis(first, mid[:, None], axis=1)[:, 0]
        dr = np.where(any_shadow, np.rint(self.target_row - 0.5 * (top + bottom)), 0)
        dc = np.where(any_shadow, np.rint(self.target_col - near), 0)
        return dr.astype(np.intp), dc.astype(np.intp)

    def _paste(
        self,
        out: np.ndarray,
        sel: np.ndarray,
        sh: np.ndarray,
        ra: int,
        rb: int,
        dr: np.ndarray,
        dc: np.ndarray,
    ) -> None:
        """Shift shadows into the crop: padded cell (s, t) -> crop (s - pad + dr, t - pad_c0 + dc).

        ``sh`` is range-first ``(n_cols, len(sel), rows)``; ``out`` is (n, rows, cols).
        One slice copy per candidate (a fancy-index gather over the batch is several
        times slower).
        """
        n_r, n_c = self.shape
        n_pc = sh.shape[0]
        for i, k in enumerate(sel):
            r_off = ra - self.pad + int(dr[i])
            c_off = -self.pad_c0 + int(dc[i])
            s0, s1 = max(0, -r_off), min(rb - ra, n_r - r_off)
            t0, t1 = max(0, -c_off), min(n_pc, n_c - c_off)
            if s1 > s0 and t1 > t0:
                out[k, s0 + r_off : s1 + r_off, t0 + c_off : t1 + c_off] = sh[t0:t1, i, s0:s1].T

    def shadows(self, shape: ShapeModel | str, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Registered synthetic shadows on the crop (n, rows, cols), and the object shifts (n, 2).

        See :meth:`_shadows_numpy`; a built-in shape takes the compiled path
        (:meth:`_compiled_batch`), which gives the same shadows bit for bit.
        """
        shape = _model(shape)
        code = _CELL_CODES.get(shape.kernel) if self.compiled else None
        if code is None:
            return self._shadows_numpy(shape, p)
        *_, shifts, masks = self._compiled_batch(code, p, masks=True)
        return masks, shifts

    def _shadows_numpy(
        self, shape: ShapeModel | str, p: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Registered synthetic shadows on the crop, and the (row, col) object shifts.

        Pass 1 simulates every candidate at the nominal centre and measures the
        registration shift. A candidate whose column shift exceeds ``_MOVE_PX``
        (e.g. a cylinder pointing at the sonar, whose shadow starts at its far end)
        is simulated again with the object itself moved by that shift, so that its
        shadow is cast from the right range; the residual shift is then applied to
        the image (clipped to the padding).
        """
        shape = _model(shape)
        n = len(p)
        move = np.zeros(n)
        sh, ra, rb = self._simulate(shape, p, move)
        dr, dc = self._register(sh, ra, rb)
        out = np.zeros((n, *self.shape), dtype=bool)
        small = np.abs(dc) <= _MOVE_PX
        dr = np.clip(dr, -self.pad, self.pad)
        self._paste(out, np.nonzero(small)[0], sh[:, small], ra, rb, dr[small], dc[small])
        shift_r, shift_c = dr.astype(np.float64), dc.astype(np.float64)
        big = np.nonzero(~small)[0]
        if big.size:
            move[big] = dc[big]
            sh2, ra2, rb2 = self._simulate(shape, p[big], move[big])
            dr2, dc2 = self._register(sh2, ra2, rb2)
            dr2 = np.clip(dr2, -self.pad, self.pad)
            dc2 = np.clip(dc2, -self.pad_c0, self.pad)
            self._paste(out, big, sh2, ra2, rb2, dr2, dc2)
            shift_r[big] = dr2
            shift_c[big] = move[big] + dc2
        return out, np.stack([shift_r, shift_c], axis=1)

    def _compiled_batch(
        self, code: int, p: np.ndarray, *, masks: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_shadows_numpy` and the matcher's perimeters and lower bounds, compiled.

        The same shadows, bit for bit, as :meth:`_shadows_numpy` followed by
        :func:`mlo.match.perimeter` and the distance-map lower bound of
        :meth:`mlo.match.ShadowMatcher.match` (see :func:`_batch_source`), for a
        built-in shape (``code``, :data:`_CELL_CODES`). Returns the lower bounds
        (n,), the perimeter offsets (n + 1,), the perimeter points (m, 2) in metres
        (row-major per candidate), the registration shifts (n, 2) and, with
        ``masks``, the shadows (n, rows, cols) (else an empty array).
        """
        cols = np.zeros((len(p), 4), dtype=np.float32)
        cols[:, : p.shape[1]] = p
        # As cylinder_heights on the float32 column of _heights (elementwise, same bits).
        theta = np.deg2rad(p[:, 2].astype(np.float32)) if code == 0 else np.zeros(0, np.float32)
        return _batch_kernel()(
            code,
            cols,
            np.cos(theta),
            np.sin(theta),
            masks,
            *self._kernel_args,
        )

    def distances(
        self,
        shape: ShapeModel | str,
        p: np.ndarray,
        *,
        best_m: float = np.inf,
        early_abandon: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, float]:
        """Hausdorff distances of candidates ``p`` (n, k) of a shape to the real shadow.

        ``shape`` is a :class:`mlo.shapes.ShapeModel` (or the name of one of
        :data:`mlo.shapes.SHAPES`); ``p`` holds its :attr:`~mlo.shapes.ShapeModel.columns`.

        Candidates buried to their full height (no object) get inf. The others are
        simulated in batches of similar size (a tight simulation window each), in
        that order; with ``early_abandon`` a candidate that cannot beat the best
        distance so far (starting at ``best_m``) is abandoned (inf).

        Returns
        -------
        distances : ndarray (n,)
        shifts : ndarray (n, 2)
            Registration shift (rows, cols) of each candidate's object.
        order : ndarray of int
            The candidates evaluated, in evaluation order.
        n_abandoned : int
        best_m : float
            The best distance after them.
        """
        shape = _model(shape)
        dist = np.full(len(p), np.inf)
        shifts = np.zeros((len(p), 2))
        valid = p[:, shape.burial_column] < shape.full_height(p) - 1e-6
        idx = np.nonzero(valid)[0]
        # Batches of similar size share a tight simulation window.
        idx = idx[np.argsort(shape.size(p[idx]), kind="stable")]
        best, n_abandoned = best_m, 0
        code = _CELL_CODES.get(shape.kernel) if self.compiled else None
        for start in range(0, idx.size, _BATCH):
            sel = idx[start : start + _BATCH]
            if code is None:
                masks, shifts[sel] = self._shadows_numpy(shape, p[sel])
                res = self.matcher.match(masks, best_m=best, early_abandon=early_abandon)
            else:
                lower, starts, points, shifts[sel], _ = self._compiled_batch(code, p[sel])
                res = self.matcher.match_points(
                    lower, starts, points, best_m=best, early_abandon=early_abandon
                )
            n_abandoned += int(res.abandoned.sum())
            dist[sel] = res.distance_m
            best = min(best, res.best_m)
        return dist, shifts, idx, n_abandoned, best


#: The built-in shapes' height kernels (by identity) -> their per-cell formula in
#: :func:`_batch_source`. A model with another kernel takes the numpy path.
_CELL_CODES: Mapping[Any, int] = types.MappingProxyType(
    {
        SHAPES["cylinder"].kernel: 0,
        SHAPES["sphere"].kernel: 1,
        SHAPES["cone"].kernel: 2,
        CLUTTER_SHAPES["torus"].kernel: 3,
    }
)


def _simulate_rows(
    code, phase, move, r_lo, r_hi, span, rows, dy, dx, flat, ground, altitude, sh, shape
):  # pragma: no cover - runs compiled (numba)
    """One simulation pass over the padded rows ``r_lo <= i < r_hi`` of a candidate.

    Phases 0 and 2 compute each line's footprint span (the columns within ``margin``
    of the outline; ``span`` is ``(c64, s64, lh, margin, cen_c, pc)``) and follow
    its line of sight from the start, marking the shadow cells in ``sh``; phase 0
    stops each line at its first shadow cell, which phase 1 resumes. The heights are
    ``cylinder_heights``, ``sphere_heights``, ``cone_heights`` or ``torus_heights`` of one cell
    (``shape`` is ``(ct, st, l_half, r64, c1, c3, rt, height)``). ``rows`` is
    ``(span_lo, span_hi, first, run_end, stop_j, stop_run)``, updated in place:
    beyond the footprint the shadow is the flat-seabed run below the running maximum.
    """
    span_lo, span_hi, first, run_end, stop_j, stop_run = rows
    c64, s64, lh, margin, cen_c, pc = span
    ct, st, l_half, r64, c1, c3, rt, height = shape
    n_pc = dx.size
    shift_x = np.float32(move * pc)
    for i in range(r_lo, r_hi):
        dyi = dy[i]
        if phase == 1:
            if stop_j[i] < 0:
                continue  # done in phase 0
            a, b = span_lo[i], span_hi[i]
            j = stop_j[i]
            running = stop_run[i]
            f = first[i]
        else:
            # Columns within `margin` of the outline on this line (offsets x).
            y = np.float64(dyi)
            x_lo, x_hi = -math.inf, math.inf
            if code == 0:  # |y cos + x sin| <= L / 2 and |x cos - y sin| <= r
                if abs(s64) > 1e-2:
                    u, v = (-lh - y * c64) / s64, (lh - y * c64) / s64
                    x_lo, x_hi = max(x_lo, min(u, v)), min(x_hi, max(u, v))
                elif abs(y * c64) > lh + margin:
                    x_lo = math.inf
                if abs(c64) > 1e-2:
                    u, v = (y * s64 - r64) / c64, (y * s64 + r64) / c64
                    x_lo, x_hi = max(x_lo, min(u, v)), min(x_hi, max(u, v))
                elif abs(y * s64) > r64 + margin:
                    x_lo = math.inf
            else:  # a disc of radius r
                reach = (r64 + margin) ** 2 - y * y
                if reach < 0:
                    x_lo = math.inf
                else:
                    x_hi = math.sqrt(reach)
                    x_lo = -x_hi
            a = b = 0
            if x_lo <= x_hi:
                base = cen_c + move
                a = min(max(math.floor(base + (x_lo - margin) / pc), 0), n_pc)
                b = min(max(math.floor(base + (x_hi + margin) / pc) + 1, a), n_pc)
            span_lo[i], span_hi[i] = a, b
            j = a
            running = flat[a - 1] if a > 0 else -math.inf
            f = -1
        stopped = False
        while j < b:
            dxj = dx[j] - shift_x
            h = 0.0
            if code == 0:  # cylinder_heights
                along = dyi * ct + dxj * st
                off = dxj * ct - dyi * st
                under = r64 * r64 - np.float64(off * off)
                if under >= 0 and abs(along) <= l_half:
                    h = max((r64 - np.float64(c3)) + math.sqrt(max(under, 0.0)), 0.0)
            elif code == 1:  # sphere_heights
                under = r64 * r64 - np.float64(dyi * dyi + dxj * dxj)
                if under >= 0:
                    h = max((r64 - np.float64(c1)) + math.sqrt(max(under, 0.0)), 0.0)
            elif code == 2:  # cone_heights (rho in float32: the sqrt of a float32 sum)
                rho = np.float32(math.sqrt(np.float64(dyi * dyi + dxj * dxj)))
                frac = min(max((r64 - np.float64(rho)) / (r64 - rt), 0.0), 1.0)
                h = max(height * frac - np.float64(c1), 0.0)
            else:  # torus_heights (tube radius rt; rho in float32 as the cone's)
                rho = np.float32(math.sqrt(np.float64(dyi * dyi + dxj * dxj)))
                d = np.float64(rho) - (r64 - rt)
                under = rt * rt - d * d
                if under >= 0:
                    h = max((rt - np.float64(c1)) + math.sqrt(max(under, 0.0)), 0.0)
            # (0 - altitude) / ground is flat[j] exactly: no division off the object.
            angle = flat[j] if h == 0.0 else (h - altitude) / ground[j]
            j += 1
            if angle < running:
                sh[i, j - 1] = True
                if f < 0:
                    f = j - 1
                    if phase == 0:
                        stopped = True
                        break
            elif angle > running:
                running = angle
        first[i] = f
        if stopped:
            stop_j[i], stop_run[i] = j, running
            continue
        stop_j[i] = -1
        # Flat seabed from b on: in shadow while below the running maximum.
        end = b
        if b < n_pc and flat[b] < running:
            end = max(np.searchsorted(flat, running), b)
        run_end[i] = end
        if f < 0 and end > b:
            first[i] = b


def _register_rows(
    first, firsts, r_lo, r_hi, target_row, target_col
):  # pragma: no cover - runs compiled (numba)
    """Registration shift ``(dr, dc)`` of :meth:`_Problem._register` (unclipped): rows
    to the centre of the row extent, columns to the lower median of the near edges."""
    count = 0
    top = -1
    bottom = -1
    for i in range(r_lo, r_hi):
        if first[i] >= 0:
            firsts[count] = first[i]
            count += 1
            if top < 0:
                top = i
            bottom = i
    if count:
        near = np.sort(firsts[:count])[(count - 1) // 2]
        dr = int(np.rint(target_row - 0.5 * (top + bottom)))
        dc = int(np.rint(target_col - near))
    else:
        dr = 0
        dc = 0
    return dr, dc


def _paste_rows(
    rows, sh, crop, runs, r_lo, r_hi, pad, dr, c_off
):  # pragma: no cover - runs compiled (numba)
    """Paste the registered shadow into the crop (padded ``(i, j)`` -> ``(i - pad + dr,
    j + c_off)``), clearing ``sh``; records each crop row's pasted columns and run in
    ``runs`` = ``(crop_lo, crop_hi, crop_run0, crop_end)``. Returns the rows
    ``(b_r0, b_r1)`` pasted (empty when ``b_r0 > b_r1``)."""
    span_lo, span_hi, first, run_end = rows[0], rows[1], rows[2], rows[3]
    crop_lo, crop_hi, crop_run0, crop_end = runs
    n_r, n_c = crop.shape
    b_r0, b_r1 = n_r, -1
    for i in range(r_lo, r_hi):
        ri = i - pad + dr
        a, b = span_lo[i], span_hi[i]
        if first[i] >= 0 and 0 <= ri < n_r:
            lo, hi = n_c, -1
            for j in range(max(first[i], a), b):
                cj = j + c_off
                if sh[i, j] and 0 <= cj < n_c:
                    crop[ri, cj] = True
                    lo, hi = min(lo, cj), max(hi, cj)
            run0 = min(max(b + c_off, 0), n_c)
            end = min(max(run_end[i] + c_off, run0), n_c)
            for cj in range(run0, end):
                crop[ri, cj] = True
            if end > run0:
                lo, hi = min(lo, run0), end - 1
            crop_lo[ri], crop_hi[ri] = lo, hi
            crop_run0[ri], crop_end[ri] = run0, end
            b_r0, b_r1 = min(b_r0, ri), max(b_r1, ri)
        for j in range(a, b):
            sh[i, j] = False
    return b_r0, b_r1


def _perimeter_rows(
    crop, runs, b_r0, b_r1, distance_map, pa, pc, points, m
):  # pragma: no cover - runs compiled (numba)
    """Perimeter of the crop (:func:`mlo.match.perimeter`) appended to ``points`` from
    ``m`` (grown when full) in metres, row-major, and the distance map's maximum on it.

    Row by row over the pasted columns; a cell of a row's run whose neighbours above
    and below are in their rows' runs is interior: those cells are skipped unvisited.
    Returns ``(low, points, m)``.
    """
    crop_lo, crop_hi, crop_run0, crop_end = runs
    n_r, n_c = crop.shape
    low = -math.inf
    for r in range(b_r0, b_r1 + 1):
        inner = n_c
        stop = 0
        if 0 < r < n_r - 1:
            inner = max(crop_run0[r] + 1, crop_run0[r - 1], crop_run0[r + 1])
            stop = min(crop_end[r - 1], crop_end[r + 1], crop_end[r] - 1)
        c = crop_lo[r]
        while c <= crop_hi[r]:
            if inner <= c < stop:
                c = stop
                continue
            if crop[r, c] and (
                r == 0
                or c == 0
                or r == n_r - 1
                or c == n_c - 1
                or not crop[r - 1, c]
                or not crop[r + 1, c]
                or not crop[r, c - 1]
                or not crop[r, c + 1]
            ):
                if m == points.shape[0]:
                    grown = np.empty((2 * m, 2))
                    grown[:m] = points
                    points = grown
                points[m, 0] = r * pa
                points[m, 1] = c * pc
                m += 1
                low = max(low, distance_map[r, c])
            c += 1
    return low, points, m


def _clear_crop(
    crop, runs, b_r0, b_r1, masks, k, want_masks
):  # pragma: no cover - runs compiled (numba)
    """Copy the crop's pasted rows into ``masks[k]`` (with ``want_masks``) and clear
    them, with their columns and runs, for the next candidate."""
    crop_lo, crop_hi, crop_run0, crop_end = runs
    n_c = crop.shape[1]
    for r in range(b_r0, b_r1 + 1):
        for c in range(crop_lo[r], crop_hi[r] + 1):
            if want_masks:
                masks[k, r, c] = crop[r, c]
            crop[r, c] = False
        crop_lo[r], crop_hi[r], crop_run0[r], crop_end[r] = n_c, -1, n_c, 0


def _batch_source(
    code,
    cols,
    cos_t,
    sin_t,
    want_masks,
    dy,
    dx,
    ground,
    flat,
    altitude,
    sampling,
    center,
    pads,
    target,
    move_px,
    distance_map,
):  # pragma: no cover - runs compiled (numba)
    """Registered shadows, perimeters and lower bounds of a batch (see :func:`_batch_kernel`).

    Per candidate ``k`` (row ``cols[k]``, float32, of a shape's columns), as
    :meth:`_Problem._shadows_numpy` then :meth:`mlo.match.ShadowMatcher.match`:

    - heights only on the cells of each ping line within a quarter pixel of the
      shape's outline (every other cell has height 0 exactly on both paths, and the
      numpy path's window is wider only by such cells);
    - the line of sight along each ping line, the running maximum of
      ``(h - altitude) / ground``; beyond the footprint the seabed is flat and its
      elevation ``flat`` grows strictly, so the shadow there is the run of cells
      below the running maximum (found by bisection);
    - the registration of :meth:`_Problem._register` (rows: centre of the row
      extent; columns: lower median of the near edges). It needs each ping line
      only up to its first shadow cell, so the first simulation stops there and
      resumes only if the column shift is at most ``move_px``; otherwise the object
      is simulated again at the shifted range and registered again;
    - the paste into the crop, its perimeter (4-neighbours, the border outside;
      the interior of the flat-seabed runs is skipped) and the distance map's
      maximum over it.

    Every float operation that decides a cell is the numpy path's, in the same
    precision (float32 offsets and parameters, float64 heights and angles), so the
    shadows are the same bit for bit. Returns ``(lower, starts, points, shifts,
    masks)``: perimeter points row-major per candidate, ``masks`` (n, rows, cols)
    with ``want_masks``, else empty.
    """
    n = cols.shape[0]
    n_pr, n_pc = dy.size, dx.size
    n_r, n_c = distance_map.shape
    pa, pc = sampling
    cen_r, cen_c = center
    pad, pad_c0 = pads
    target_row, target_col = target
    half = np.float32(0.5)
    margin = 0.25 * min(pa, pc)  # of the footprint spans, metres (float32 error ~1e-6 m)
    # Scratch: footprint shadow cells (padded grid); per padded row its footprint
    # span [a, b), first shadow column, end of the flat-seabed run and where the
    # first simulation stopped; per crop row the pasted columns and the run.
    sh = np.zeros((n_pr, n_pc), np.bool_)
    span_lo = np.zeros(n_pr, np.int64)
    span_hi = np.zeros(n_pr, np.int64)
    first = np.zeros(n_pr, np.int64)
    run_end = np.zeros(n_pr, np.int64)
    stop_j = np.zeros(n_pr, np.int64)
    stop_run = np.zeros(n_pr, np.float64)
    rows = (span_lo, span_hi, first, run_end, stop_j, stop_run)
    firsts = np.zeros(n_pr, np.float64)
    crop = np.zeros((n_r, n_c), np.bool_)
    crop_lo = np.full(n_r, n_c, np.int64)  # pasted columns [lo, hi]: empty when lo > hi
    crop_hi = np.full(n_r, -1, np.int64)
    crop_run0 = np.full(n_r, n_c, np.int64)  # the run [run0, end) of each crop row
    crop_end = np.zeros(n_r, np.int64)
    runs = (crop_lo, crop_hi, crop_run0, crop_end)
    lower = np.full(n, np.inf)
    shifts = np.zeros((n, 2))
    starts = np.zeros(n + 1, np.int64)
    points = np.empty((4096, 2))
    masks = np.zeros((n if want_masks else 0, n_r, n_c), np.bool_)
    m = 0
    for k in range(n):
        c0, c1, c2, c3 = cols[k, 0], cols[k, 1], cols[k, 2], cols[k, 3]
        r64 = np.float64(c0)
        ct = st = l_half = np.float32(0.0)
        rt = height = 0.0
        c64 = s64 = lh = 0.0
        if code == 0:
            ct, st = cos_t[k], sin_t[k]
            l_half = half * c1
            c64, s64, lh = np.float64(ct), np.float64(st), np.float64(l_half)
            ext_r = lh * abs(c64) + r64 * abs(s64)
        else:
            ext_r = r64
            if code == 2:
                rt = np.float64(c0 * c2)
                height = np.float64(c0 * c3)
            elif code == 3:  # the torus's tube radius
                rt = np.float64(c0 * c2)
        shape = (ct, st, l_half, r64, c1, c3, rt, height)
        span = (c64, s64, lh, margin, cen_c, pc)
        r_lo = min(max(math.floor(cen_r - (ext_r + margin) / pa), 0), n_pr)
        r_hi = max(min(math.ceil(cen_r + (ext_r + margin) / pa) + 1, n_pr), r_lo)
        move = 0
        dr = 0
        dc = 0
        # phase 0: first simulation up to each line's first shadow cell; 1: the rest
        # of it (no move); 2: the second simulation at the shifted range.
        phase = 0
        while True:
            _simulate_rows(
                code, phase, move, r_lo, r_hi, span, rows, dy, dx, flat, ground, altitude, sh, shape
            )
            if phase == 1:
                break
            dr, dc = _register_rows(first, firsts, r_lo, r_hi, target_row, target_col)
            if phase == 0 and abs(dc) <= move_px:
                dr = min(max(dr, -pad), pad)
                shifts[k, 0] = dr
                shifts[k, 1] = dc
                phase = 1
                continue
            if phase == 2:
                dr = min(max(dr, -pad), pad)
                dc = min(max(dc, -pad_c0), pad)
                shifts[k, 0] = dr
                shifts[k, 1] = move + dc
                break
            for i in range(r_lo, r_hi):  # simulate again at the shifted range
                for j in range(span_lo[i], span_hi[i]):
                    sh[i, j] = False
            move = dc
            phase = 2
        # Paste into the crop: padded cell (i, j) -> (i - pad + dr, j - pad_c0 + dc).
        b_r0, b_r1 = _paste_rows(rows, sh, crop, runs, r_lo, r_hi, pad, dr, dc - pad_c0)
        # Perimeter (mlo.match.perimeter) and h(V, Y), the distance map's maximum on it.
        low, points, m = _perimeter_rows(crop, runs, b_r0, b_r1, distance_map, pa, pc, points, m)
        _clear_crop(crop, runs, b_r0, b_r1, masks, k, want_masks)
        if b_r1 >= 0:
            lower[k] = low
        starts[k + 1] = m
    return lower, starts, points[:m], shifts, masks


#: The functions :func:`_batch_source` calls, compiled with it by :func:`_batch_kernel`.
_BATCH_PARTS = (
    _simulate_rows,
    _register_rows,
    _paste_rows,
    _perimeter_rows,
    _clear_crop,
)


@functools.cache
def _batch_kernel() -> Any:
    """:func:`_batch_source` compiled by numba, on first use (importing numba takes ~1 s).

    numba because a candidate's shadow is a loop over its own footprint and the
    cells its shadow covers (a few hundred), where the numpy path builds whole
    windows for the batch and spends most of its time in dozens of small calls per
    step (heights, running maximum, registration, paste, perimeter): ~250 us per
    candidate against ~10 us. ``cache=True`` keeps the machine code beside the module.
    """
    import numba

    jit = numba.njit(cache=True, nogil=True)
    # The parts it calls, compiled alike, under their names (numba resolves them there).
    globals().update({f.__name__: jit(f) for f in _BATCH_PARTS})
    return jit(_batch_source)


# ---------------------------------------------------------------------------
# The search over one shape model's parameters


def _model(shape: ShapeModel | str) -> ShapeModel:
    """A shape model, or the model of that name in :data:`mlo.shapes.SHAPES`."""
    return SHAPES[shape] if isinstance(shape, str) else shape


def _heights(dy: np.ndarray, dx: np.ndarray, shape: ShapeModel | str, p: np.ndarray) -> np.ndarray:
    """Batch of height maps for parameters ``p`` (n, k), range-first: (cols, n, rows)."""
    col = [p[None, :, i, None].astype(np.float32) for i in range(p.shape[1])]
    return _model(shape).kernel(dy, dx, col)


class _Search:
    """Evaluates candidates of one shape, keeps the best with the mine-like tie-break."""

    def __init__(
        self,
        problem: _Problem,
        shape: ShapeModel | str,
        *,
        early_abandon: bool,
        dimensions: Table,
        shapes: Mapping[str, ShapeModel] = SHAPES,
    ):
        self.problem = problem
        self.shape = _model(shape)
        self.cls = self.shape.name
        self.early_abandon = early_abandon
        self.n_evaluated = 0
        self.n_abandoned = 0
        self.best_h = np.inf
        self.best_p: np.ndarray | None = None
        self.best_key: tuple[float, float] | None = (-np.inf, -np.inf)
        self.best_shift = np.zeros(2)
        self.dimensions = {self.cls: _row(dimensions, self.cls, shapes, "dimensions")}
        self.shapes = {self.cls: self.shape}
        row = self.dimensions[self.cls]
        sizes = {k: v for k, v in row.items() if k not in DERIVED_PARAMETERS}
        mid = {k: 0.5 * (lo + hi) for k, (lo, hi, _) in sizes.items()}
        span = {k: max(hi - lo, 1e-9) for k, (lo, hi, _) in sizes.items()}
        self._mid, self._span = mid, span

    def _tie_key(self, p: np.ndarray) -> tuple[float, float]:
        d = self.shape.to_params(p)
        typical = -sum(abs(d[k] - self._mid[k]) / self._span[k] for k in self._mid)
        par = omega_par(self.cls, d, dimensions=self.dimensions, shapes=self.shapes)
        return (float(par), typical)

    def evaluate(self, p: np.ndarray, best_m: float) -> tuple[np.ndarray, float]:
        """Distances of candidates ``p`` (n, k); returns (distances, best after them)."""
        dist, shifts, order, n_abandoned, best = self.problem.distances(
            self.shape, p, best_m=best_m, early_abandon=self.early_abandon
        )
        self.n_evaluated += order.size
        self.n_abandoned += n_abandoned
        for k in order[np.isfinite(dist[order])]:  # in evaluation order, for the tie-break
            self._offer(dist[k], p[k], shifts[k])
        return dist, best

    def _offer(self, h: float, p: np.ndarray, shift: np.ndarray) -> None:
        if h < self.best_h - _TIE_M:
            # The best's tie key is computed when a tie first needs it (most bests
            # are never tied): the same keys, compared in the same order.
            self.best_h, self.best_p, self.best_key = h, p.copy(), None
            self.best_shift = shift
        elif h <= self.best_h + _TIE_M:
            key = self._tie_key(p)
            if self.best_key is None:
                self.best_key = self._tie_key(self.best_p)
            if key > self.best_key:
                self.best_h, self.best_p, self.best_key = h, p.copy(), key
                self.best_shift = shift


def _grids(
    shape: ShapeModel,
    est: InitialEstimates,
    step: float,
    *,
    radius_margin: float,
    length_margin: float,
    max_steps: int,
    cone_model: str,
    row: Mapping[str, tuple[float, float, float]],
) -> tuple[dict[str, float], dict[str, np.ndarray], list[tuple[float, ...]]]:
    """Start, coarse search axes (wide margins around the start) and variants of a shape."""

    def cap(name: str) -> float:
        return size_cap(row, name)

    start = shape.start(est, step, cap)
    variants = shape.variants(cone_model)
    grids = shape.grids(
        start,
        step,
        cap,
        radius_margin=radius_margin,
        length_margin=length_margin,
        max_steps=max_steps,
        variants=variants,
    )
    return start, grids, variants


def fit_class(
    contact: Contact,
    cls: str,
    *,
    estimates: InitialEstimates | None = None,
    radius_margin: float = 2.5,
    length_margin: float = 2.0,
    max_steps: int = 10,
    max_sweeps: int = 2,
    crop_margin_m: float = 1.0,
    pad_px: int = 8,
    cone_model: str = "paper",
    early_abandon: bool = True,
    refine: bool = True,
    dimensions: Table = MINE_DIMENSIONS,
    shapes: Mapping[str, ShapeModel] = SHAPES,
    _problem: _Problem | None = None,
) -> tuple[dict[str, float], float, dict[str, Any]]:
    """Best-matching parameters of one class for a contact's shadow.

    The shape model (``shapes[cls]``) says how: an exhaustive search of every
    (radius, burial) of its grid and every variant (the cone's ratios), or a
    coordinate descent over its axes from its starts; then the same on a pixel-step
    grid around the best (``refine``).

    Parameters
    ----------
    contact : Contact
    cls : str
        A shape of ``shapes`` (by default ``"cylinder"``, ``"sphere"`` or ``"cone"``).
    estimates : InitialEstimates, optional
        Default :func:`initial_estimates` of the contact.
    radius_margin, length_margin : float, default 2.5 and 2.0
        Coarse search from initial / margin to initial x margin (capped at 1.25 x the
        largest plausible mine size).
    max_steps : int, default 10
        Most values per size axis of the coarse grid (its step is the pixel size or
        coarser); the refinement then searches pixel steps within half a coarse step
        of the coarse best.
    max_sweeps : int, default 2
        Coordinate-descent sweeps per start (cylinder): 2 as the better trade of
        decisions against time (calibration: docs/calibration.md).
    crop_margin_m : float, default 1.0
        Margin around the highlight and shadow's bounding box, metres.
    pad_px : int, default 8
        Padding of the simulation grid, pixels: the largest registration shift.
    cone_model : {"paper", "three_parameter"}
    early_abandon : bool, default True
        Stop candidates that can no longer beat the best (exact: same result).
    refine : bool, default True
        Pixel-step refinement around the coarse best.
    dimensions : mapping, default :data:`MINE_DIMENSIONS`
        Plausible mine dimensions: they cap the search sizes and break ties (a shape
        the table does not name takes its model's own row).
    shapes : mapping, default :data:`mlo.shapes.SHAPES`
        The shape models by name.

    Returns
    -------
    params : dict of str to float
        Best parameters (empty if nothing cast a shadow).
    hausdorff_m : float
        Best symmetric Hausdorff distance, metres (inf if nothing matched).
    info : dict
        ``n_evaluated``, ``n_abandoned``, ``shift_rc`` (registration of the best) and
        ``center_rc`` (the fitted object's centre in snippet pixels).
    """
    _check_class(cls, shapes)
    _check_choice("cone_model", cone_model, CONE_MODELS)
    shape = shapes[cls]
    est = initial_estimates(contact) if estimates is None else estimates
    g = contact.geometry
    problem = _problem or _Problem(contact, est, crop_margin_m=crop_margin_m, pad_px=pad_px)
    step = max(g.pixel_along_m, g.pixel_across_m)
    row = _row(dimensions, cls, shapes, "dimensions")
    start, grids, variants = _grids(
        shape,
        est,
        step,
        radius_margin=radius_margin,
        length_margin=length_margin,
        max_steps=max_steps,
        cone_model=cone_model,
        row=row,
    )
    search = _Search(problem, shape, early_abandon=early_abandon, dimensions={cls: row})
    if shape.search == "descent":
        axes = [grids[n] for n in shape.columns]
        for point in shape.starts(start):
            first = [point[n] for n in shape.columns]
            _coordinate_descent(search, axes, first, max_sweeps=max_sweeps)
        if refine and search.best_p is not None:
            fine = shape.fine(axes, search.best_p, step)
            _coordinate_descent(search, fine, list(search.best_p), max_sweeps=max_sweeps)
    else:
        _exhaustive(search, grids["radius_m"], grids["burial_m"], variants)
        if refine and search.best_p is not None:
            best = search.best_p
            _exhaustive(
                search,
                local(grids["radius_m"], best[0], step, lo=step),
                local(grids["burial_m"], best[1], step, lo=0.0),
                [tuple(best[2:])],
            )
    info: dict[str, Any] = {"n_evaluated": search.n_evaluated, "n_abandoned": search.n_abandoned}
    if search.best_p is None:
        return {}, float("inf"), info
    dr, dc = (int(v) for v in search.best_shift)
    best_mask, _ = problem.shadows(shape, search.best_p[None])
    info["mean_distance_m"] = problem.matcher.mean_distance(best_mask[0])
    info["shift_rc"] = [dr, dc]
    info["center_rc"] = [
        problem.center_rc[0] + dr - problem.pad + problem.r0,
        problem.center_rc[1] + dc - problem.pad_c0 + problem.c0,
    ]
    return shape.to_params(search.best_p), float(search.best_h), info


def _exhaustive(
    search: _Search,
    radius: np.ndarray,
    burial: np.ndarray,
    variants: list[tuple[float, ...]],
) -> None:
    """Every (radius, burial[, variant]) combination, in one batched evaluation."""
    mesh = np.stack(np.meshgrid(radius, burial, indexing="ij"), -1).reshape(-1, 2)
    if len(search.shape.columns) > 2:
        mesh = np.concatenate(
            [np.column_stack([mesh, np.tile(v, (len(mesh), 1))]) for v in variants]
        )
    search.evaluate(mesh, search.best_h)


def _coordinate_descent(
    search: _Search, axes: list[np.ndarray], start: list[float], *, max_sweeps: int
) -> None:
    """Greedy axis-by-axis descent of the Hausdorff distance over a 4-D grid.

    Every value of one axis is evaluated with the others fixed (one batch), the
    best is kept, and the axes are visited in turn until a sweep improves nothing.
    Visited grid points are cached.
    """
    idx = [int(np.argmin(np.abs(ax - v))) for ax, v in zip(axes, start, strict=True)]
    seen: dict[tuple[int, ...], float] = {}
    best = np.inf
    for _ in range(max_sweeps):
        moved = False
        for a, ax in enumerate(axes):
            keys = [tuple([*idx[:a], v, *idx[a + 1 :]]) for v in range(ax.size)]
            todo = [k for k in keys if k not in seen]
            if todo:
                p = np.array([[axes[i][k[i]] for i in range(len(axes))] for k in todo])
                dist, best = search.evaluate(p, best)
                seen.update(zip(todo, dist.tolist(), strict=True))
            line = np.array([seen[k] for k in keys])
            current = seen.get(tuple(idx), np.inf)
            if np.isfinite(line.min()) and line.min() < current - _TIE_M:
                idx[a] = int(np.argmin(line))
                moved = True
        if not moved:
            break


def _check_choice(name: str, value: str, valid: Iterable[str]) -> None:
    valid = tuple(valid)
    if value not in valid:
        msg = f"{name} must be one of {list(valid)}, got {value!r}"
        raise ConfigError(msg)


def _check_tables(
    dimensions: Table,
    elongation_table: Mapping[str, tuple[float, float, float]],
    shapes: Mapping[str, ShapeModel] = SHAPES,
) -> None:
    """Both membership tables cover every shape with usable entries.

    A table must name each mine class (:data:`mlo.contact.CLASSES`); another shape
    (a clutter or toy model) it leaves out takes its model's own rows.
    """
    needed = {name: model.required for name, model in shapes.items()}
    problems = []
    for table, label in ((dimensions, "dimensions"), (elongation_table, "elongation_table")):
        if not isinstance(table, Mapping):
            msg = f"{label} must be a table {{class: ...}}, got {table!r}"
            raise ConfigError(msg)
        unknown = sorted(str(k) for k in table if k not in needed)
        if unknown:
            problems.append(f"{label} has unknown class(es) {unknown}; valid: {list(needed)}")
    for cls, names in needed.items():
        own = cls not in CLASSES  # a shape the table may leave out
        entry = dimensions.get(cls, shapes[cls].dimensions if own else {})
        if not isinstance(entry, Mapping):
            problems.append(
                f"dimensions[{cls!r}] must be a table {{parameter: [low, high, ramp]}}, "
                f"got {entry!r}"
            )
            entry = {}
        for name in names:
            if name not in entry:
                problems.append(f"dimensions[{cls!r}] needs {name!r}")
        known = (*shapes[cls].fitted, *DERIVED_PARAMETERS)
        for name, value in entry.items():
            if name not in known:
                problems.append(
                    f"dimensions[{cls!r}] has unknown parameter {name!r}; valid: {list(known)}"
                )
            if not (_is_triple(value) and 0 <= value[0] <= value[1] and value[2] > 0):
                problems.append(
                    f"dimensions[{cls!r}][{name!r}] must be (low, high, ramp) "
                    f"with 0 <= low <= high and ramp > 0, got {value!r}"
                )
        el = elongation_table.get(cls, shapes[cls].elongation if own else None)
        if not _is_triple(el) or el[0] == el[1] or not 0 <= el[2] <= 1:
            problems.append(
                f"elongation_table[{cls!r}] must be (alpha_at_0, alpha_at_1, floor) "
                f"with distinct alphas and floor in [0, 1], got {el!r}"
            )
    if problems:
        msg = "; ".join(problems)
        raise ConfigError(msg)


def validate_classify_parameters(
    *,
    clutter_threshold: float = 0.18,
    haus_expected_m: float = 0.1,
    haus_sigma_m: float = 0.6,
    haus_relative_sigma_m: float = 0.2,
    skip_cheap_zero: bool = True,
    early_abandon: bool = True,
    radius_margin: float = 2.5,
    length_margin: float = 2.0,
    max_steps: int = 10,
    max_sweeps: int = 2,
    crop_margin_m: float = 1.0,
    pad_px: int = 8,
    cone_model: str = "paper",
    refine: bool = True,
    dimensions: Table = MINE_DIMENSIONS,
    elongation_table: Mapping[str, tuple[float, float, float]] = ELONGATION,
    shapes: Mapping[str, ShapeModel] = SHAPES,
    clutter_shapes: Sequence[str] = (),
    clutter_margin_m: float = 0.0,
) -> None:
    """Check the keywords of :func:`classify_contact` (which calls this first).

    Same keywords and defaults as :func:`classify_contact`; the clutter threshold is
    checked by :func:`mlo.evidence.validate_mass_parameters`.

    Raises
    ------
    ConfigError
        On the first bad value, naming the keyword (and, for a table, the entry).
    """
    _check_choice("cone_model", cone_model, CONE_MODELS)
    try:
        validate_mass_parameters(clutter_threshold=clutter_threshold)
    except MassError as exc:
        raise ConfigError(exc.problem) from None
    numbers = {
        "haus_expected_m": haus_expected_m,
        "haus_sigma_m": haus_sigma_m,
        "haus_relative_sigma_m": haus_relative_sigma_m,
        "crop_margin_m": crop_margin_m,
        "radius_margin": radius_margin,
        "length_margin": length_margin,
    }
    for name, value in numbers.items():
        least = 1 if name.endswith("_margin") else 0
        if not (_is_number(value) and np.isfinite(value) and value > least):
            msg = f"{name} must be a finite number > {least}, got {value!r}"
            raise ConfigError(msg)
    for name, value, least in (
        ("max_steps", max_steps, 1),
        ("max_sweeps", max_sweeps, 1),
        ("pad_px", pad_px, 0),
    ):
        if not (_is_number(value) and int(value) == value and value >= least):
            msg = f"{name} must be an integer >= {least}, got {value!r}"
            raise ConfigError(msg)
    for name, value in (
        ("skip_cheap_zero", skip_cheap_zero),
        ("early_abandon", early_abandon),
        ("refine", refine),
    ):
        if not isinstance(value, (bool, np.bool_)):
            msg = f"{name} must be a boolean, got {value!r}"
            raise ConfigError(msg)
    if isinstance(clutter_shapes, str) or not all(isinstance(n, str) for n in clutter_shapes):
        msg = f"clutter_shapes must be a list of names, got {clutter_shapes!r}"
        raise ConfigError(msg)
    unknown = sorted(set(clutter_shapes) - set(CLUTTER_SHAPES))
    if unknown:
        msg = f"unknown clutter shape(s) {unknown}; valid: {list(CLUTTER_SHAPES)}"
        raise ConfigError(msg)
    taken = sorted(set(clutter_shapes) & set(shapes))
    if taken:
        msg = f"clutter shape(s) {taken} are already among the shapes fitted"
        raise ConfigError(msg)
    if not (
        _is_number(clutter_margin_m) and np.isfinite(clutter_margin_m) and clutter_margin_m >= 0
    ):
        msg = f"clutter_margin_m must be a finite number >= 0, got {clutter_margin_m!r}"
        raise ConfigError(msg)
    _check_shapes(shapes)
    _check_tables(dimensions, elongation_table, shapes)


def _check_shapes(shapes: Mapping[str, ShapeModel]) -> None:
    """``shapes`` maps names to :class:`mlo.shapes.ShapeModel` of that name."""
    if not isinstance(shapes, Mapping) or not shapes:
        msg = f"shapes must be a non-empty table {{name: ShapeModel}}, got {shapes!r}"
        raise ConfigError(msg)
    for name, model in shapes.items():
        if not isinstance(model, ShapeModel) or model.name != name:
            msg = f"shapes[{name!r}] must be a ShapeModel named {name!r}, got {model!r}"
            raise ConfigError(msg)
        if model.evidence is not None and model.evidence not in CLASSES:
            msg = (
                f"shapes[{name!r}].evidence must be one of {list(CLASSES)} or None, "
                f"got {model.evidence!r}"
            )
            raise ConfigError(msg)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def _is_triple(value: Any) -> bool:
    """Whether ``value`` is a sequence of three finite numbers."""
    return (
        isinstance(value, (tuple, list, np.ndarray))
        and len(value) == 3
        and all(_is_number(v) and np.isfinite(v) for v in value)
    )


def _check_contact(contact: Contact) -> None:
    g = contact.geometry
    problems = []
    if not (np.isfinite(g.altitude_m) and g.altitude_m > 0):
        problems.append(f"altitude_m must be finite and > 0, got {g.altitude_m}")
    for name in ("pixel_along_m", "pixel_across_m"):
        v = getattr(g, name)
        if not (np.isfinite(v) and v > 0):
            problems.append(f"{name} must be finite and > 0, got {v}")
    if not (np.isfinite(g.range0_m) and g.range0_m >= 0):
        problems.append(f"range0_m must be finite and >= 0, got {g.range0_m}")
    if problems:
        msg = f"contact {contact.contact_id}: " + "; ".join(problems)
        raise ClassificationError(msg)


# ---------------------------------------------------------------------------
# Public entry points


def classify_contact(
    contact: Contact,
    *,
    clutter_threshold: float = 0.18,
    haus_expected_m: float = 0.1,
    haus_sigma_m: float = 0.6,
    haus_relative_sigma_m: float = 0.2,
    skip_cheap_zero: bool = True,
    early_abandon: bool = True,
    radius_margin: float = 2.5,
    length_margin: float = 2.0,
    max_steps: int = 10,
    max_sweeps: int = 2,
    crop_margin_m: float = 1.0,
    pad_px: int = 8,
    cone_model: str = "paper",
    refine: bool = True,
    dimensions: Table = MINE_DIMENSIONS,
    elongation_table: Mapping[str, tuple[float, float, float]] = ELONGATION,
    shapes: Mapping[str, ShapeModel] = SHAPES,
    clutter_shapes: Sequence[str] = (),
    clutter_margin_m: float = 0.0,
) -> Contact:
    """Classify one contact: per-class shadow fits, memberships and a mass function.

    Parameters
    ----------
    contact : Contact
        Needs ``shadow_mask``, ``highlight_mask`` and ``geometry``.
    clutter_threshold : float, default 0.18
        Passed to :func:`mlo.evidence.mass_from_memberships` (the paper's threshold).
    haus_expected_m, haus_sigma_m, haus_relative_sigma_m : float, default 0.1, 0.6, 0.2
        :func:`omega_haus` parameters (``expected_m``, ``sigma_m``, ``relative_sigma_m``).
    skip_cheap_zero : bool, default True
        Do not search a class whose ``omega_high`` or best possible ``omega_par`` on
        its grid is zero (lossless).
    early_abandon : bool, default True
        Early abandonment in the Hausdorff matcher (lossless).
    radius_margin, length_margin, max_steps, max_sweeps, crop_margin_m, pad_px, cone_model, refine
        Search settings, see :func:`fit_class`.
    dimensions : mapping, default :data:`MINE_DIMENSIONS`
        Plausible mine dimensions (``omega_par``, search caps, ties): e.g. a
        mission-specific table of the mines expected. It must name the mine classes;
        another shape it leaves out takes its model's own row.
    elongation_table : mapping, default :data:`ELONGATION`
        ``omega_high`` per class (the same rule).
    shapes : mapping, default :data:`mlo.shapes.SHAPES`
        The shape models to fit, by name: add a shape with
        ``shapes={**SHAPES, name: model}`` (recorded in the provenance when not the
        default).
    clutter_shapes : sequence of str, default ()
        Clutter models of :data:`mlo.shapes.CLUTTER_SHAPES` to fit as well (added to
        ``shapes``), e.g. ``("cuboid", "torus", "long_cylinder", "rock")``; fitted
        only where the mine shapes leave doubt (their memberships decide a mine
        class), else skipped with ``skip_code`` ``"mines_decided_clutter"``.
    clutter_margin_m : float, default 0
        How much better a shape with ``evidence=None`` (a clutter model) must fit
        than the mine shapes before it lowers their ``omega_haus``: its distance
        enters the reference distance plus this margin (metres, >= 0). With no such
        shape it changes nothing.

    Returns
    -------
    Contact
        A copy with ``fits`` (shape name -> :class:`~mlo.contact.ClassFit`), ``mass``
        (16,) from :func:`mlo.evidence.mass_from_memberships` (each model's
        ``omega_final`` given to its ``evidence`` class), ``estimates`` (the
        :class:`InitialEstimates`), ``info["classify"]`` (initial estimates, skipped
        classes, evaluations, time) and a provenance record. A contact with an empty
        shadow gets zero memberships for every class (and no estimates).

    Raises
    ------
    ClassificationError
        Bad geometry (altitude or pixel size not positive, ...).
    ConfigError
        Bad keyword values.

    Examples
    --------
    A proud sphere of radius 0.5 m, its shadow cast by line of sight:

    >>> import numpy as np
    >>> from mlo.contact import Contact, ContactGeometry
    >>> from mlo.evidence import decide
    >>> from mlo.shadow import line_of_sight_shadow
    >>> from mlo.shapes import sphere_height
    >>> geom = ContactGeometry(8.0, 18.5, 0.08, 0.05, 0.0, "starboard")
    >>> h = sphere_height((60, 140), 0.08, 0.05, radius_m=0.5, center_rc=(30, 30))
    >>> shadow = line_of_sight_shadow(h, geom.ground_range(140), 8.0)
    >>> snippet = np.ones((60, 140), np.float32)
    >>> c = Contact("c1", "L", "starboard", 30.0, 20.0, geom, snippet, (h > 0) & ~shadow, shadow)
    >>> out = classify_contact(c)
    >>> list(out.fits), decide(out.mass)
    (['cylinder', 'sphere', 'cone'], 'sphere')
    """
    params = {
        "clutter_threshold": clutter_threshold,
        "haus_expected_m": haus_expected_m,
        "haus_sigma_m": haus_sigma_m,
        "haus_relative_sigma_m": haus_relative_sigma_m,
        "skip_cheap_zero": skip_cheap_zero,
        "early_abandon": early_abandon,
        "radius_margin": radius_margin,
        "length_margin": length_margin,
        "max_steps": max_steps,
        "max_sweeps": max_sweeps,
        "crop_margin_m": crop_margin_m,
        "pad_px": pad_px,
        "cone_model": cone_model,
        "refine": refine,
        "dimensions": dimensions,
        "elongation_table": elongation_table,
        "clutter_shapes": list(clutter_shapes),
        "clutter_margin_m": clutter_margin_m,
    }
    validate_classify_parameters(**params, shapes=shapes)
    given = shapes
    if clutter_shapes:
        shapes = {**shapes, **{name: CLUTTER_SHAPES[name] for name in clutter_shapes}}
    _check_contact(contact)
    t0 = time.perf_counter()
    record: dict[str, Any] = {
        "skipped": [],
        "n_evaluated": {},
        "n_abandoned": {},
        "center_rc": {},
        "mean_distance_m": {},
    }
    est = None
    if not np.asarray(contact.shadow_mask).any():
        fits = {
            cls: ClassFit(
                np.inf,
                {},
                factors=dict.fromkeys(FACTORS, 0.0),
                skipped=SKIP_REASONS["empty_shadow"],
                skip_code="empty_shadow",
            )
            for cls in shapes
        }
        record["skipped"].extend(shapes)
        record["initial"] = None
    else:
        est = initial_estimates(contact)
        record["initial"] = dataclasses.asdict(est)
        search = {k: params[k] for k in _SEARCH_KEYWORDS}
        haus = {
            "expected_m": haus_expected_m,
            "sigma_m": haus_sigma_m,
            "relative_sigma_m": haus_relative_sigma_m,
        }
        tables = {"dimensions": dimensions, "elongation_table": elongation_table}
        fits = _fit_shapes(
            contact,
            est,
            record,
            shapes,
            tables,
            search,
            haus,
            skip_cheap_zero,
            clutter_margin_m,
            deferred=tuple(clutter_shapes),
            clutter_threshold=clutter_threshold,
        )
    record["n_skipped"] = len(record["skipped"])
    record["time_s"] = time.perf_counter() - t0
    mass = _mass(fits, shapes, clutter_threshold)
    info_out = {**contact.info, "classify": record}
    recorded = {k: _plain(v) for k, v in params.items()}
    if given is not SHAPES:
        recorded["shapes"] = list(given)
    prov = [*contact.provenance, provenance_record("classify", recorded)]
    return dataclasses.replace(
        contact, fits=fits, mass=mass, info=info_out, provenance=prov, estimates=est
    )


#: Keywords of :func:`classify_contact` that :func:`fit_class` takes.
_SEARCH_KEYWORDS = (
    "radius_margin",
    "length_margin",
    "max_steps",
    "max_sweeps",
    "crop_margin_m",
    "pad_px",
    "cone_model",
    "early_abandon",
    "refine",
)


def _fit_shapes(
    contact: Contact,
    est: InitialEstimates,
    record: dict[str, Any],
    shapes: Mapping[str, ShapeModel],
    tables: Mapping[str, Any],
    search: Mapping[str, Any],
    haus: Mapping[str, float],
    skip_cheap_zero: bool,
    clutter_margin_m: float = 0.0,
    deferred: Sequence[str] = (),
    clutter_threshold: float = 0.18,
) -> dict[str, ClassFit]:
    """Every shape's fit and memberships (a shape whose cheap factors are zero skipped).

    The ``deferred`` shapes (the clutter models of ``clutter_shapes``) are fitted only
    when the other shapes' memberships decide a mine class: where they already decide
    clutter, a clutter model could only lower the mine memberships further.
    """
    dimensions, elongation_table = tables["dimensions"], tables["elongation_table"]
    problem = _Problem(contact, est, crop_margin_m=search["crop_margin_m"], pad_px=search["pad_px"])
    record["shadow_censored"] = problem.censored
    step = max(contact.geometry.pixel_along_m, contact.geometry.pixel_across_m)
    fits: dict[str, ClassFit] = {}
    searched: dict[str, tuple[dict[str, float], float, dict[str, Any]]] = {}
    cheap: dict[str, tuple[float, float]] = {}

    def search_shapes(names: Iterable[str]) -> None:
        for cls in names:
            shape = shapes[cls]
            w_high = omega_high(
                cls, est.elongation, elongation_table=elongation_table, shapes=shapes
            )
            row = _row(dimensions, cls, shapes, "dimensions")
            _, grids, _ = _grids(
                shape,
                est,
                step,
                radius_margin=search["radius_margin"],
                length_margin=search["length_margin"],
                max_steps=search["max_steps"],
                cone_model=search["cone_model"],
                row=row,
            )
            best_par = _best_par(row, grids)
            cheap[cls] = (w_high, best_par)
            if skip_cheap_zero and w_high * best_par == 0.0:
                reason = (
                    f"{SKIP_REASONS['cheap_factors_zero']} "
                    f"(omega_high={w_high:.3g}, max omega_par={best_par:.3g})"
                )
                factors = {"haus": 0.0, "par": best_par, "high": w_high}
                fits[cls] = ClassFit(
                    np.inf, {}, factors=factors, skipped=reason, skip_code="cheap_factors_zero"
                )
                record["skipped"].append(cls)
                continue
            searched[cls] = fit_class(
                contact,
                cls,
                estimates=est,
                **search,
                dimensions=dimensions,
                shapes=shapes,
                _problem=problem,
            )

    def memberships() -> None:
        # The reference fit: the best distance among the classes the cheap factors
        # leave possible (so that skipping them changes nothing); a clutter model's
        # plus the margin by which it must fit better.
        possible = [
            searched[c][1] + (clutter_margin_m if shapes[c].evidence is None else 0.0)
            for c in searched
            if cheap[c][0] * cheap[c][1] > 0
        ]
        best_h = min(possible, default=np.inf)
        record["best_hausdorff_m"] = best_h
        for cls, (fitted, h, info) in searched.items():
            w_haus = float(omega_haus(h, best_m=best_h, **haus))
            par = omega_par(cls, fitted, dimensions=dimensions, shapes=shapes) if fitted else 0.0
            factors = {"haus": w_haus, "par": float(par), "high": cheap[cls][0]}
            fits[cls] = ClassFit(h, fitted, factors=factors, n_evaluated=info["n_evaluated"])
            record["n_evaluated"][cls] = info["n_evaluated"]
            record["n_abandoned"][cls] = info["n_abandoned"]
            if "center_rc" in info:
                record["center_rc"][cls] = info["center_rc"]
                record["mean_distance_m"][cls] = info["mean_distance_m"]

    search_shapes(c for c in shapes if c not in deferred)
    if deferred:
        memberships()
        provisional = _mass(fits, shapes, clutter_threshold)
        if decide(provisional) == "clutter":
            for cls in deferred:
                fits[cls] = ClassFit(
                    np.inf,
                    {},
                    factors=dict.fromkeys(FACTORS, 0.0),
                    skipped=SKIP_REASONS["mines_decided_clutter"],
                    skip_code="mines_decided_clutter",
                )
                record["skipped"].append(cls)
        else:
            search_shapes(deferred)
    memberships()
    return {cls: fits[cls] for cls in shapes}


def _best_par(row: Mapping[str, tuple[float, float, float]], grids: Mapping[str, Any]) -> float:
    """The largest ``omega_par`` a shape's grid allows (an upper bound: lossless skip)."""
    best_par = 1.0
    for name, (lo, hi, width) in row.items():
        if name not in grids:
            # A derived ratio (e.g. visible_height_ratio) has no grid axis of its
            # own; its factor is bounded by 1, which keeps the skip lossless.
            continue
        tr = np.minimum(ramp(grids[name], lo - width, lo), ramp(grids[name], hi + width, hi))
        best_par *= float(tr.max())
    return best_par


def _plain(value: Any) -> Any:
    """Nested read-only tables as dicts (for the provenance record)."""
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _mass(
    fits: Mapping[str, ClassFit], shapes: Mapping[str, ShapeModel], clutter_threshold: float
) -> np.ndarray:
    """The mass function: each mine class's membership from the models that support it.

    Several models of one class give it their largest ``omega_final``; a model with
    ``evidence=None`` gives none (see :mod:`mlo.shapes`).
    """
    omega: dict[str, float] = {}
    for cls, fit in fits.items():
        evidence = shapes[cls].evidence
        if evidence is not None:
            w = fit.omega_final
            omega[evidence] = w if evidence not in omega else max(omega[evidence], w)
    return mass_from_memberships(
        *(omega.get(c, 0.0) for c in CLASSES), clutter_threshold=clutter_threshold
    )


def classify_contacts(contacts: Iterable[Contact], **kwargs: Any) -> list[Contact]:
    """:func:`classify_contact` over many contacts (same keywords)."""
    return [classify_contact(c, **kwargs) for c in contacts]
