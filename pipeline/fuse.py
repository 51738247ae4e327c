"""Fusion of the views of each target: Dempster-Shafer masses, position, parameters.

For each group of contacts that :func:`pipeline.associate.associate` labelled
as one object, :func:`fuse_targets` combines the views' mass functions with
:func:`mlo.evidence.combine_many` (Dempster's rule by default; Yager or
Dubois-Prade as conflict-robust options), optionally after discounting each view
by a reliability, and reports the conflict, the beliefs and plausibilities, the
maximum-belief decision, a fused position with its uncertainty and fused shape
parameters.

Deviation from the paper: besides the views, each target gets one more piece of
evidence from a parameter that every leg measures of the same object, its
visible height above the seabed (:func:`target_visible_height`, from the shadow
lengths): a target lower than any plausible ground mine is clutter
(:func:`low_height_mass`). The paper fuses the views only.

The same height also tells which views saw all of the object's shadow: a view
whose own height estimate is well below the target's saw a truncated shadow and
is discounted (:func:`truncation_reliability`, on by default). So is every view
by its grazing geometry (``discounting="grazing"``, :func:`view_reliability`)
and, for which mine it saw, every view nearer nadir than its altitude
(``nadir_cot``); both on by default. Two options are off by default because their
gains on the calibration surveys (seeds 101-112 of :func:`mlo.sim.simulate.survey_spec`,
disjoint from the benchmark's) were below what those surveys resolve:

- discounting every view by the measured accuracy of views at its grazing
  geometry (:func:`geometry_reliability`, :data:`VIEW_ACCURACY_BY_COT`);
- the agreement across views of a parameter that a real object of a class has
  once (:func:`consistency_mass`: one sphere radius, one cylinder axis), as a
  likelihood ratio of the views' spread against the per-view error.

A second deviation: a target whose views' fused decision is sphere or cone and that
was seen from two or more aspects is fitted once more, with one shape, one set of
dimensions and one axis bearing for all its views (:mod:`mlo.joint`). When one
cylinder explains the views clearly better than one sphere or one cone (a short
cylinder, whose views alone look round), that is evidence for the cylinder
(:func:`joint_cylinder_mass`); when one truncated cone of one height explains them
better than one sphere (a cone taller than the paper's), evidence against the sphere,
and the other way round (:func:`joint_round_mass`). Both on by default
(:class:`JointFits`): they set right more mines than they set wrong.

Each piece of evidence is an :class:`EvidenceSource` (a small validated object, one
class each, listed in :data:`EVIDENCE_SOURCES`); :func:`fuse_targets` applies a tuple
of them. The measurements behind the defaults are in ``docs/calibration.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import Any, ClassVar, NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from mlo import evidence
from mlo.contact import CLASSES, Contact, axis_difference_deg, orientation_to_bearing
from mlo.errors import MLOError
from mlo.provenance import provenance_record

__all__ = [
    "CLUTTER_FIT_RAMPS_M",
    "CONSISTENCY_SIGMA",
    "DISCOUNTING",
    "EVIDENCE_SOURCES",
    "JOINT_RAMP_M",
    "JOINT_ROUND_RAMP_M",
    "VIEW_ACCURACY_BY_COT",
    "ClutterFits",
    "Consistency",
    "EvidenceSource",
    "FalseAlarmViews",
    "FusionError",
    "GeometryAccuracy",
    "JointFits",
    "LowHeight",
    "MissedViews",
    "Nadir",
    "Target",
    "TargetViews",
    "Truncation",
    "ViewDiscount",
    "clutter_fit_margin",
    "clutter_fit_mass",
    "consistency_mass",
    "discount_mine_class",
    "evidence_sources",
    "false_alarm_view_mass",
    "fuse_parameters",
    "fuse_position",
    "fuse_targets",
    "geometry_reliability",
    "joint_cylinder_mass",
    "joint_round_mass",
    "low_height_mass",
    "missed_view_mass",
    "swath_coverage",
    "target_visible_height",
    "truncation_reliability",
    "validate_fuse_options",
    "view_reliability",
]


class FusionError(MLOError, ValueError):
    """Bad input to fusion (unclassified contact, mismatched labels, bad option)."""


@dataclass
class Target:
    """One seabed object: an associated group of views and their fused evidence.

    Attributes
    ----------
    target_id : str
        ``"T0001"``, ... in order of the association labels.
    contact_ids : list of str
        The views, at most one per leg.
    legs : list of str
        Leg of each view (same order as ``contact_ids``).
    mass : ndarray, shape (16,)
        Fused mass over bitmask subsets (see :mod:`mlo.evidence`).
    beliefs, plausibilities : dict of str to float
        Bel and Pl of each class of :data:`mlo.evidence.FRAME`.
    decision : str
        Class of maximum belief.
    conflict : float
        Total conflict K of the views (0 for a single view).
    x, y : float
        Fused easting and northing in the survey CRS, metres.
    lat, lon : float
        Fused WGS84 position, degrees.
    position_sigma_m : float
        Radial 1-sigma uncertainty of the fused position, metres.
    params : dict of str to float
        Fused parameters of the decided class (``radius_m``, ``length_m``,
        ``orientation_deg`` as a true bearing in [0, 180), ``burial_m``, and
        ``top_radius_m``/``height_m`` where fitted); empty for clutter.
    rule : str
        Combination rule used.
    info : dict
        Per-view reliabilities and parameter weights.
    provenance : list of dict
    """

    target_id: str
    contact_ids: list[str]
    legs: list[str]
    mass: np.ndarray
    beliefs: dict[str, float]
    plausibilities: dict[str, float]
    decision: str
    conflict: float
    x: float
    y: float
    lat: float
    lon: float
    position_sigma_m: float
    params: dict[str, float] = field(default_factory=dict)
    rule: str = "dempster"
    info: dict[str, Any] = field(default_factory=dict)
    provenance: list[dict[str, Any]] = field(default_factory=list)

    @property
    def n_views(self) -> int:
        """Number of views fused."""
        return len(self.contact_ids)


# ------------------------------------------------------------------ reliabilities


def _by_range(contact: Contact, alpha_min: float) -> float:
    # Far views have lower signal-to-noise and coarser across-track sampling of
    # the shadow relative to its length: full trust to 30 m, alpha_min from 60 m.
    return alpha_min + (1 - alpha_min) * float(
        evidence.ramp(np.float64(contact.ground_range_m), 60, 30)
    )


def _cot_grazing(contact: Contact) -> float:
    """Cotangent of a view's grazing angle: its ground range over the sonar's altitude."""
    return float(contact.ground_range_m) / max(float(contact.geometry.altitude_m), 1e-6)


def _by_grazing(contact: Contact, alpha_min: float) -> float:
    # Shadow length is h * r / (H - h), i.e. roughly h / tan(grazing): at steep
    # grazing (near nadir) the shadow is a few pixels and says little about the
    # shape. Full trust once cot(grazing) >= 3 (grazing <= 18.4 deg), alpha_min
    # at cot(grazing) <= 0.5 (grazing >= 63 deg).
    return alpha_min + (1 - alpha_min) * float(
        evidence.ramp(np.float64(_cot_grazing(contact)), 0.5, 3.0)
    )


def _by_fit(contact: Contact, alpha_min: float) -> float:
    # The Hausdorff membership of the best-matching class: a view whose shadow no
    # model reproduces well is an unreliable witness of its class.
    fits = [float(f.omega_haus) for f in contact.fits.values() if np.isfinite(f.omega_haus)]
    if not fits:
        return alpha_min
    best = max(fits)
    return alpha_min + (1 - alpha_min) * float(np.clip(best, 0.0, 1.0))


#: Discounting options of :func:`fuse_targets` (name -> reliability(contact, alpha_min)).
DISCOUNTING: Mapping[str, Callable[[Contact, float], float]] = MappingProxyType(
    {
        "range": _by_range,
        "grazing": _by_grazing,
        "fit": _by_fit,
    }
)


def view_reliability(
    contact: Contact,
    discounting: str | Callable[[Contact], float] | None,
    *,
    alpha_min: float = 0.5,
) -> float:
    """Reliability alpha in [0, 1] of one view for Shafer discounting.

    Parameters
    ----------
    contact : Contact
    discounting : {"range", "grazing", "fit"}, callable or None
        ``None``: 1. ``"range"``: 1 up to 30 m ground range falling linearly to
        ``alpha_min`` at 60 m. ``"grazing"``: rises with the cotangent of the
        grazing angle (range / altitude), ``alpha_min`` at 0.5 to 1 at 3.
        ``"fit"``: ``alpha_min + (1 - alpha_min) * max_j omega_haus_j``.
        A callable gets the contact and returns alpha.
    alpha_min : float, default 0.5
        Floor of the named reliabilities, in [0, 1].
    """
    if discounting is None:
        return 1.0
    if callable(discounting):
        alpha = float(discounting(contact))
    else:
        alpha = DISCOUNTING[discounting](contact, alpha_min)
    if not 0.0 <= alpha <= 1.0:
        msg = f"reliability of contact {contact.contact_id} is {alpha!r}, not in [0, 1]"
        raise FusionError(msg)
    return alpha


#: Fraction of mine views whose own decision is the mine's true class, by the
#: cotangent of the grazing angle (ground range / altitude) at the view: knots
#: (bin centres) and accuracies. Measured on the classified views of the mines of
#: calibration surveys 101-108 (:func:`mlo.sim.simulate.survey_spec`, 388 views;
#: bins 0-0.75, 0.75-1.5, 1.5-2.25, 2.25-3, 3-4, 4-5, 5-6, 6-10 with 15, 61, 72, 69,
#: 60, 37, 45, 29 views; binomial s.e. 0.04-0.13). Steep views cast shadows of a
#: few pixels, far ones are faint and coarsely sampled across their length.
VIEW_ACCURACY_BY_COT: tuple[tuple[float, ...], tuple[float, ...]] = (
    (0.5, 1.125, 1.875, 2.625, 3.5, 4.5, 5.5, 7.0),
    (0.53, 0.75, 0.85, 0.90, 0.85, 0.70, 0.47, 0.45),
)


def _check_accuracy(
    accuracy: tuple[Sequence[float], Sequence[float]], n_classes: int
) -> tuple[np.ndarray, np.ndarray]:
    """The knots and accuracies of a table of :func:`geometry_reliability`, checked."""
    knots = np.asarray(accuracy[0], dtype=np.float64)
    acc = np.asarray(accuracy[1], dtype=np.float64)
    if (
        knots.ndim != 1
        or knots.shape != acc.shape
        or len(knots) < 1
        or np.any(np.diff(knots) <= 0)
        or not np.all(np.isfinite(acc))
        or np.any(acc > 1.0)
        or np.max(acc) <= 1.0 / n_classes
    ):
        msg = (
            "accuracy must be (knots, accuracies) of equal length with increasing knots, "
            f"accuracies <= 1 and some above 1 / n_classes; got {accuracy!r}"
        )
        raise FusionError(msg)
    return knots, acc


def geometry_reliability(
    contact: Contact,
    accuracy: tuple[Sequence[float], Sequence[float]] = VIEW_ACCURACY_BY_COT,
    *,
    n_classes: int = 3,
) -> float:
    """Reliability of one view from the measured accuracy of views at its geometry.

    Model: a view is reliable with probability ``alpha`` (its mass is right) and
    otherwise a guess among the ``n_classes`` mine classes, so its decision is
    right with probability ``a = alpha + (1 - alpha) / n_classes``, i.e.
    ``alpha = (n_classes a - 1) / (n_classes - 1)``. The returned reliability is
    that ``alpha`` relative to the best geometry's (so views at the best grazing
    angles keep the mass the classifier gave them, which already expresses its
    own doubt), clipped to [0, 1].

    Parameters
    ----------
    contact : Contact
        A view; its grazing geometry is ``cot = ground_range_m / altitude_m``.
    accuracy : (knots, accuracies), default :data:`VIEW_ACCURACY_BY_COT`
        Accuracy of views against ``cot``, linearly interpolated (constant beyond
        the end knots). Knots increasing; accuracies in (1 / n_classes, 1].
    n_classes : int, default 3
        Number of mine classes a failing view guesses among.

    Returns
    -------
    float
        Reliability in [0, 1].
    """
    knots, acc = _check_accuracy(accuracy, n_classes)
    a = float(np.interp(_cot_grazing(contact), knots, acc))
    alpha = (n_classes * a - 1.0) / (n_classes * float(np.max(acc)) - 1.0)
    return float(np.clip(alpha, 0.0, 1.0))


# ------------------------------------------------------------- position and parameters


def fuse_position(
    x: np.ndarray,
    y: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    *,
    view_sigma_m: float = 1.6,
) -> tuple[float, float, float, float, float]:
    """Mean position of a target's views and its radial 1-sigma uncertainty.

    Parameters
    ----------
    x, y : ndarray, shape (n,)
        Projected positions of the views, metres.
    lat, lon : ndarray, shape (n,)
        WGS84 positions of the same views, degrees (averaged with the same
        weights; over a target's few metres this equals inverse-projecting the
        projected mean to well under a millimetre).
    view_sigma_m : float, default 1.6
        Prior per-axis error of one view (navigation and detection, as in
        :func:`pipeline.associate.association_gate`).

    Returns
    -------
    x, y, lat, lon, sigma_m : float
        ``sigma_m`` is ``sqrt(2 * s2 / n)`` with the per-axis variance
        ``s2 = ((n - 1) * sample_var + view_sigma^2) / n``: the views' own scatter
        (pooled over both axes), shrunk towards the prior with the weight of one
        view, so one view gives ``sqrt(2) * view_sigma`` and many views their
        standard error.
    """
    n = len(x)
    lon = np.asarray(lon, dtype=np.float64)
    lon = lon[0] + (lon - lon[0] + 180.0) % 360.0 - 180.0  # unwrap around the first view
    sample_var = 0.0
    if n > 1:
        sample_var = 0.5 * (np.var(x, ddof=1) + np.var(y, ddof=1))
    s2 = ((n - 1) * sample_var + view_sigma_m**2) / n
    lon_mean = (float(np.mean(lon)) + 180.0) % 360.0 - 180.0
    return (
        float(np.mean(x)),
        float(np.mean(y)),
        float(np.mean(lat)),
        lon_mean,
        float(np.sqrt(2.0 * s2 / n)),
    )


def fuse_parameters(
    contacts: Sequence[Contact], decision: str, weights: np.ndarray
) -> tuple[dict[str, float], np.ndarray]:
    """Weighted parameters of the decided class over a target's views.

    Parameters
    ----------
    contacts : sequence of Contact
        The views (with ``fits``).
    decision : str
        Decided class; clutter gives no parameters.
    weights : ndarray, shape (n,)
        Each view's weight (its belief in the decided class, see
        :func:`fuse_targets`).

    Returns
    -------
    params : dict of str to float
        Weighted means; ``orientation_deg`` is converted per view to a true
        bearing (:func:`mlo.contact.orientation_to_bearing`) and averaged as an
        axis (circular mean of twice the angle, halved, modulo 180).
    weights : ndarray, shape (n,)
        The weights actually used (0 for views without a fit of the class).
    """
    if decision not in CLASSES:
        return {}, np.zeros(len(contacts))
    fits = [c.fits.get(decision) for c in contacts]
    has = np.array([f is not None and bool(f.params) for f in fits])
    w = np.where(has, np.asarray(weights, dtype=np.float64), 0.0)
    if not np.any(w > 0):
        return {}, w
    keys = sorted({k for f, h in zip(fits, has, strict=True) if h for k in f.params})
    params: dict[str, float] = {}
    for key in keys:
        values = np.array(
            [f.params.get(key, np.nan) if h else np.nan for f, h in zip(fits, has, strict=True)]
        )
        if key == "orientation_deg":
            values = np.array(
                [
                    orientation_to_bearing(v, c.geometry.heading_deg, c.side)
                    if np.isfinite(v)
                    else np.nan
                    for v, c in zip(values, contacts, strict=True)
                ]
            )
        ok = np.isfinite(values) & (w > 0)
        if not np.any(ok):
            continue
        if key == "orientation_deg":
            doubled = np.deg2rad(2.0 * values[ok])
            angle = np.arctan2(np.sum(w[ok] * np.sin(doubled)), np.sum(w[ok] * np.cos(doubled)))
            params[key] = float(np.mod(np.rad2deg(angle) / 2.0, 180.0))
        else:
            params[key] = float(np.average(values[ok], weights=w[ok]))
    return params, w


# ------------------------------------------------------------- missed views


def swath_coverage(
    tracks: Mapping[str, tuple[Any, Any]],
    *,
    min_range_m: float,
    max_range_m: float,
) -> Callable[[np.ndarray, np.ndarray], list[set[str]]]:
    """Which legs' swaths cover given points: a function for :func:`fuse_targets`.

    Parameters
    ----------
    tracks : mapping of leg id to (x, y)
        Each leg's sonar track in the survey CRS (metres), one point per ping.
        Pings without a finite position cover nothing; a leg with fewer than 3
        positioned pings covers nothing.
    min_range_m, max_range_m : float
        Ground ranges between which a leg is expected to detect an object (the
        nadir gap and the usable swath edge).

    Returns
    -------
    callable
        ``covering(x, y) -> list of set of leg ids``, one set per point: the
        legs whose nearest track point is an interior ping (the point is abeam
        the leg, not beyond its ends) at a distance in
        ``[min_range_m, max_range_m]``. For a straight-ish track the nearest
        point is the foot of the perpendicular, so that distance is the ground
        range. One KD-tree per leg: O(n_pings log n_pings) to build,
        O(n_points log n_pings) per leg to query.
    """
    if not 0.0 <= min_range_m < max_range_m:
        msg = f"need 0 <= min_range_m < max_range_m, got {min_range_m!r}, {max_range_m!r}"
        raise FusionError(msg)
    trees = {}
    for leg, (tx, ty) in tracks.items():
        pts = np.column_stack([np.asarray(tx, dtype=np.float64), np.asarray(ty, dtype=np.float64)])
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts) >= 3:
            trees[str(leg)] = (cKDTree(pts), len(pts))

    def covering(x: np.ndarray, y: np.ndarray) -> list[set[str]]:
        pts = np.column_stack([np.atleast_1d(x), np.atleast_1d(y)]).astype(np.float64)
        out: list[set[str]] = [set() for _ in range(len(pts))]
        for leg, (tree, n) in trees.items():
            dist, idx = tree.query(pts)
            inside = (idx > 0) & (idx < n - 1) & (dist >= min_range_m) & (dist <= max_range_m)
            for i in np.flatnonzero(inside):
                out[i].add(leg)
        return out

    return covering


def false_alarm_view_mass(weight: float) -> np.ndarray:
    """Evidence of a view that extraction rejected (its shadow grew past mine size).

    A simple support function on {clutter} with ``weight`` in [0, 1), the rest
    on Theta: the rejection is strong but fallible evidence that the object is
    not mine-like (a mine beside a seabed feature can be rejected too), so it
    must not veto the other views.
    """
    if not 0.0 <= weight < 1.0:
        msg = f"false_alarm_weight must be in [0, 1), got {weight!r}"
        raise FusionError(msg)
    return evidence.mass_from_dict({"clutter": weight, "Theta": 1.0 - weight})


def missed_view_mass(p_detect: float) -> np.ndarray:
    """Evidence of one leg that covered a target but reported no contact of it.

    The likelihood of "no contact" is ``1 - p_detect`` for a mine in the swath
    and about 1 for a false alarm (a speckle or seabed feature that one look
    happened to make mine-like is not seen again). The consonant mass of that
    likelihood ratio (Smets' generalised Bayesian theorem for a two-valued
    observation) supports "not a mine", here {clutter}, with weight
    ``1 - (1 - p_detect) / 1 = p_detect``; the rest stays on Theta.
    """
    if not 0.0 <= p_detect < 1.0:
        msg = f"p_detect must be in [0, 1), got {p_detect!r}"
        raise FusionError(msg)
    return evidence.mass_from_dict({"clutter": p_detect, "Theta": 1.0 - p_detect})


# ------------------------------------------------------------- visible height


def target_visible_height(contacts: Sequence[Contact]) -> float:
    """Visible height of one object above the seabed from its views' shadows, metres.

    Each classified view estimates the height from its shadow length ``L`` behind
    the object at ground range ``r`` seen from altitude ``H``:
    ``h = L H / (r + L)`` (:func:`mlo.classify.initial_estimates`, recorded as
    ``contact.estimates.height_m``). The height is the same
    from every leg, but a view's estimate is mostly *too low* (an extracted shadow
    is truncated by speckle and by the seabed brightening behind it, and a view at
    steep grazing casts a shadow of a few pixels), rarely too high. So the target's
    height is the second largest of its views' estimates (robust to one shadow
    that merged with a dark seabed patch), the only one with a single view.

    Parameters
    ----------
    contacts : sequence of Contact
        The target's views; views without a classification record (false alarms,
        empty shadows) are ignored.

    Returns
    -------
    float
        Height in metres; NaN when no view has an estimate.
    """
    heights = [h for h in map(_view_height, contacts) if np.isfinite(h)]
    if not heights:
        return float("nan")
    heights.sort()
    return heights[-2] if len(heights) > 1 else heights[-1]


def _view_height(contact: Contact) -> float:
    if contact.mass is None or contact.estimates is None:
        return float("nan")
    return float(contact.estimates.height_m)


def truncation_reliability(
    contacts: Sequence[Contact],
    *,
    ramp: tuple[float, float] = (0.4, 0.7),
    floor: float = 0.2,
) -> np.ndarray:
    """Reliability of each view of one object from how much of its shadow it saw.

    Every view estimates the same visible height (:func:`target_visible_height`).
    A view whose own estimate is well below the object's saw a truncated shadow
    (far range, where the shadow is faint and coarsely sampled, or a shadow cut
    by the seabed), and the shape that its classification fitted is then that of
    part of the object. With ``ratio = view height / object height``, the
    reliability is ``floor`` up to ``ramp[0]``, 1 from ``ramp[1]``, linear
    between.

    Measured on the classified views of the mines of calibration surveys 101-108
    (388 views): the view's own decision is the mine's class for 43 % of the 69
    views with ratio below 0.55 and for 80 % of the others; with a failing view
    guessing among the 3 mine classes (see :func:`geometry_reliability`) that is
    a relative reliability ``(3 * 0.43 - 1) / (3 * 0.80 - 1) = 0.21``, the
    default floor. Those views are nearly all at far range (cot(grazing) > 5),
    but of far views, the few that saw a full-height shadow were right as often
    as near ones: the ratio says which far views to trust.

    Parameters
    ----------
    contacts : sequence of Contact
        The views of one target.
    ramp : (float, float), default (0.4, 0.7)
        Height ratios at which the reliability starts rising and reaches 1;
        0 <= ramp[0] < ramp[1].
    floor : float, default 0.2
        Reliability of a view at or below ``ramp[0]``, in [0, 1].

    Returns
    -------
    ndarray, shape (n,)
        1 for views without a height estimate (unclassified ones) and for every
        view when the object's height is unknown or not positive.
    """
    lo, hi = (float(v) for v in ramp)
    if not (0.0 <= lo < hi and 0.0 <= floor <= 1.0):
        msg = f"need 0 <= ramp[0] < ramp[1] and floor in [0, 1], got {ramp!r}, {floor!r}"
        raise FusionError(msg)
    heights = np.array([_view_height(c) for c in contacts], dtype=np.float64)
    alpha = np.ones(len(contacts))
    target = target_visible_height(contacts)
    if not (np.isfinite(target) and target > 0):
        return alpha
    ok = np.isfinite(heights)
    ratio = heights[ok] / target
    alpha[ok] = floor + (1.0 - floor) * evidence.ramp(ratio, lo, hi)
    return alpha


#: Bitmasks of the non-empty subsets of the mine classes {cylinder, sphere, cone}.
_MINE_SUBSETS = np.array(
    [i for i in range(1, evidence.THETA + 1) if not i & evidence.bit("clutter")]
)
_MINES = evidence.THETA - evidence.bit("clutter")


def discount_mine_class(m: Any, reliability: Any) -> np.ndarray:
    """Discount what views say about *which* mine class, not whether it is a mine.

    Contextual discounting (Mercier, Quost and Denoeux, 2008) on the coarsening
    {mine, clutter}: with reliability ``alpha`` the mass of every subset of the
    mine classes keeps a share ``alpha`` and moves the rest to
    {cylinder, sphere, cone}; mass on sets containing clutter is unchanged. It
    fits views that are as reliable as any about mine against not-mine but not
    about the shape: of the classified views of calibration surveys 101-108 whose
    shadow was truncated (:func:`truncation_reliability` ratio below 0.55), 97 %
    of the mines' were called a mine class (99 % of the others) and 11 % of the
    clutter objects' were called clutter (11 % of the others), while the right
    mine class fell from 80 % to 43 %.

    Parameters
    ----------
    m : array_like, shape (..., 16)
    reliability : float or array_like broadcastable to ``m.shape[:-1]``
        alpha in [0, 1]; 1 keeps ``m``.

    Returns
    -------
    ndarray, shape (..., 16)
    """
    arr = evidence.validate_mass(m)
    alpha = np.asarray(reliability, dtype=np.float64)
    if not np.all(np.isfinite(alpha)) or np.any((alpha < 0) | (alpha > 1)):
        msg = f"reliability must be in [0, 1], got {reliability!r}"
        raise FusionError(msg)
    alpha = np.broadcast_to(alpha, arr.shape[:-1])[..., None]
    out = arr.copy()
    moved = np.sum(arr[..., _MINE_SUBSETS] * (1.0 - alpha), axis=-1)
    out[..., _MINE_SUBSETS] *= alpha
    out[..., _MINES] += moved
    return out


def low_height_mass(
    height_m: float, *, min_height_m: float, ramp_m: float, weight: float
) -> np.ndarray:
    """Evidence of a target's visible height against the smallest plausible mine.

    A trapezoid like :func:`mlo.classify.omega_par`: a height at or above
    ``min_height_m`` is plausible for a mine (no evidence, all mass on Theta); the
    plausibility falls linearly to 0 at ``min_height_m - ramp_m``, and the
    implausible part ``1 - plausibility`` supports {clutter} with ``weight``
    (the rest on Theta). NaN heights give no evidence.

    The weight is near 1 because it has to hold against the fused views: Dempster's
    rule treats the views as independent, so four views that each find a cone
    leave almost no mass on Theta, and a moderate {clutter} support changes no
    decision (measured: ``weight`` 0.9 changes none on the calibration surveys,
    0.999 rejects the low ones). It is below 1 so that a target is never certain.
    """
    if not 0.0 <= weight < 1.0:
        msg = f"height_weight must be in [0, 1), got {weight!r}"
        raise FusionError(msg)
    if not (min_height_m >= 0.0 and ramp_m > 0.0):
        msg = f"need min_height_m >= 0 and height_ramp_m > 0, got {min_height_m!r}, {ramp_m!r}"
        raise FusionError(msg)
    if not np.isfinite(height_m):
        return evidence.vacuous()
    plausible = float(evidence.ramp(np.float64(height_m), min_height_m - ramp_m, min_height_m))
    support = weight * (1.0 - plausible)
    return evidence.mass_from_dict({"clutter": support, "Theta": 1.0 - support})


# ------------------------------------------------------------- parameter consistency

#: Spread of one object's per-view fits of a parameter, for :func:`consistency_mass`:
#: ``(sigma_in, sigma_out)``, the per-axis standard deviation of a view's value
#: about the mean of the object's views when the object is of the class
#: (``sigma_in``) and when it is not (``sigma_out``). Pooled over the targets of
#: calibration surveys 101-108 (root mean square deviation about each target's
#: mean with n - 1 degrees of freedom per target):
#:
#: - ``"cylinder"``: fitted axis as a true bearing, degrees, views calling
#:   cylinder: 11.8 over cylinder mines (75 dof); for other objects the axis of
#:   a cylinder fit is arbitrary, uniform over 180 degrees, 180 / sqrt(12) = 52.0
#:   (measured 37 over 12 dof);
#: - ``"sphere"``: fitted sphere radius, metres, views calling sphere or cone
#:   (round shadows): 0.224 over sphere mines (82 dof), 0.260 over other
#:   objects (174 dof). The medians of the per-target spreads differ more (0.08
#:   against 0.25 for cones) than these pooled values: a sphere's views agree
#:   but for an occasional gross misfit, which the Gaussian model weighs fully.
CONSISTENCY_SIGMA: Mapping[str, tuple[float, float]] = MappingProxyType(
    {
        "cylinder": (11.8, 180.0 / np.sqrt(12.0)),
        "sphere": (0.224, 0.260),
    }
)


def _axial_deviation(bearings_deg: np.ndarray) -> np.ndarray:
    """Deviations (degrees, in [-90, 90)) of axes from their circular mean axis."""
    doubled = np.deg2rad(2.0 * bearings_deg)
    mean = np.rad2deg(np.arctan2(np.mean(np.sin(doubled)), np.mean(np.cos(doubled)))) / 2.0
    return axis_difference_deg(bearings_deg, mean)


def _check_consistency_options(
    checks: Sequence[str], sigma: Mapping[str, tuple[float, float]] | None
) -> dict[str, tuple[float, float]]:
    table = dict(CONSISTENCY_SIGMA if sigma is None else sigma)
    for cls in checks:
        if cls not in CONSISTENCY_SIGMA:
            msg = f"unknown consistency check {cls!r}; valid: {sorted(CONSISTENCY_SIGMA)}"
            raise FusionError(msg)
        pair = table.get(cls)
        ok = pair is not None and len(pair) == 2 and all(np.isfinite(v) and v > 0 for v in pair)
        if not ok:
            msg = f"consistency sigma of {cls!r} must be two positive numbers, got {pair!r}"
            raise FusionError(msg)
    return table


def consistency_mass(
    contacts: Sequence[Contact],
    view_decisions: Sequence[str],
    *,
    checks: Sequence[str] = ("sphere",),
    sigma: Mapping[str, tuple[float, float]] | None = None,
) -> np.ndarray:
    """Evidence from the agreement of one object's parameters across its views.

    A real cylinder has one axis, a real sphere one radius: the views that fit
    the class measure the same value within their per-view error. With
    ``n >= 2`` such views, deviations ``d_i`` from their mean and
    ``S = sum(d_i^2)``, the Gaussian likelihood of the spread (``n - 1`` degrees
    of freedom) is ``L(s) ~ s^-(n-1) exp(-S / (2 s^2))`` with ``s = sigma_in``
    for an object of the class and ``sigma_out`` for any other. The evidence is
    the consonant mass of that likelihood ratio (Smets' generalised Bayesian
    theorem, as for :func:`missed_view_mass`) on the side of "not the class":
    when ``L_in < L_out`` the complement of the class gets ``1 - L_in / L_out``
    and Theta the rest; an agreeing spread gives no evidence (it is what a
    sphere's views do, but a cone's often do too).

    Checks:

    - ``"cylinder"``: the fitted axis as a true bearing
      (:func:`mlo.contact.orientation_to_bearing`) of the views whose own
      decision is cylinder (deviations from the circular mean axis);
    - ``"sphere"``: the fitted sphere radius of the views whose own decision is
      sphere or cone.

    Parameters
    ----------
    contacts : sequence of Contact
        The target's views (unclassified ones are ignored).
    view_decisions : sequence of str
        Each view's own decision (:func:`mlo.evidence.decide` of its mass;
        anything for an unclassified view).
    checks : sequence of {"cylinder", "sphere"}, default ("sphere",)
        Which checks to make. The cylinder check turns cylinder mines with one stray
        axis into other classes about as often as it rejects a box
        (``docs/calibration.md``).
    sigma : mapping of check to (sigma_in, sigma_out), optional
        Default :data:`CONSISTENCY_SIGMA`.

    Returns
    -------
    ndarray, shape (16,)
        The combined evidence of the checks (vacuous when no check has two views).
    """
    table = _check_consistency_options(checks, sigma)
    values: dict[str, list[float]] = {cls: [] for cls in checks}
    for c, d in zip(contacts, view_decisions, strict=True):
        if c.mass is None:
            continue
        cyl = c.fits.get("cylinder")
        if "cylinder" in values and d == "cylinder" and cyl is not None:
            orientation = cyl.params.get("orientation_deg", np.nan)
            if np.isfinite(orientation):
                values["cylinder"].append(
                    orientation_to_bearing(orientation, c.geometry.heading_deg, c.side)
                )
        sph = c.fits.get("sphere")
        if "sphere" in values and d in ("sphere", "cone") and sph is not None:
            radius = sph.params.get("radius_m", np.nan)
            if np.isfinite(radius):
                values["sphere"].append(float(radius))
    m = evidence.vacuous()
    for cls, vals in values.items():
        if len(vals) < 2:
            continue
        v = np.asarray(vals, dtype=np.float64)
        dev = _axial_deviation(v) if cls == "cylinder" else v - v.mean()
        s_in, s_out = table[cls]
        dof = len(v) - 1
        log_ratio = dof * np.log(s_out / s_in) - 0.5 * np.sum(dev**2) * (s_in**-2 - s_out**-2)
        against = 1.0 - float(np.exp(min(log_ratio, 0.0)))
        if against <= 0.0:
            continue
        piece = {evidence.THETA - evidence.bit(cls): against, "Theta": 1.0 - against}
        m, _ = evidence.combine(m, evidence.mass_from_dict(piece))
    return m


#: Margin ramp of :func:`joint_cylinder_mass`: (no support, full support), metres.
JOINT_RAMP_M: tuple[float, float] = (0.04, 0.10)
#: Margin ramp of :func:`joint_round_mass`, metres.
JOINT_ROUND_RAMP_M: tuple[float, float] = (0.02, 0.06)


def _aspect_span(contacts: Sequence[Contact]) -> float:
    """Largest difference of the views' headings as axes (degrees, in [0, 90])."""
    h = np.array([c.geometry.heading_deg for c in contacts], dtype=np.float64)
    d = np.abs(axis_difference_deg(h[:, None], h[None, :]))
    return float(d.max()) if h.size else 0.0


def _check_joint_options(weight: float, ramp_m: tuple[float, float], span: float = 0.0) -> None:
    ok_ramp = len(ramp_m) == 2 and all(np.isfinite(v) for v in ramp_m) and ramp_m[1] > ramp_m[0]
    if not (0.0 <= weight < 1.0 and ok_ramp and 0.0 <= span <= 90.0):
        msg = (
            "joint fit evidence needs 0 <= weight < 1, a margin ramp (lo, hi) with lo < hi "
            f"and a heading span in [0, 90] degrees; got {weight!r}, {ramp_m!r}, {span!r}"
        )
        raise FusionError(msg)


def _margin(worse: float, better: float) -> float:
    """``worse - better`` of two joint-fit distances; NaN unless both are finite."""
    return float(worse - better) if np.isfinite(worse) and np.isfinite(better) else float("nan")


def joint_cylinder_mass(
    fits: Mapping[str, Any],
    *,
    ramp_m: tuple[float, float] = JOINT_RAMP_M,
    weight: float = 0.9,
) -> tuple[np.ndarray, float]:
    """Support for {cylinder} from joint fits (:func:`mlo.joint.joint_fits`) of a target.

    The margin ``min(J_sphere, J_cone) - J_cylinder`` of the joint fits' mean
    Hausdorff distances: how much better one elongated cylinder with one axis
    explains all the views than one sphere or one cone. A simple support
    function ``{cylinder: s, Theta: 1 - s}`` with ``s = weight x ramp(margin) x
    omega_par`` of the joint cylinder's radius and length
    (:func:`mlo.classify.omega_par`: a pipe or log fitted at its length gets none).

    The ramp 0.04-0.10 m separates the margins of cylinder mines from those of
    sphere and cone mines on the calibration surveys (``docs/calibration.md``).

    Returns
    -------
    mass : ndarray, shape (16,)
    margin : float
        The margin, metres (NaN when a fit found no shadow-casting candidate;
        likewise for :func:`joint_round_mass`).
    """
    from mlo.classify import omega_par

    _check_joint_options(weight, ramp_m)
    lo, hi = ramp_m
    others = min(fits["sphere"].distance_m, fits["cone"].distance_m)
    margin = _margin(others, fits["cylinder"].distance_m)
    if not np.isfinite(margin):
        return evidence.vacuous(), margin
    cyl = fits["cylinder"].params
    plausible = float(omega_par("cylinder", {k: cyl[k] for k in ("radius_m", "length_m")}))
    support = weight * float(evidence.ramp(np.float64(margin), lo, hi)) * plausible
    return evidence.mass_from_dict({"cylinder": support, "Theta": 1.0 - support}), margin


def _joint_request(
    group: Sequence[Contact], decision: str, reliability: np.ndarray, *, min_span_deg: float
) -> tuple[str | None, str, list[Contact]]:
    """Whether a target gets a joint fit: ``(why not, as text, views to fit)``.

    ``why`` is None (fit these views) or a code for the run summary: ``"decision"``,
    ``"views"`` (fewer than two to fit) or ``"aspect"``. Only views whose say on
    which mine fusion trusts fully (``reliability``: the truncation and nadir
    discounts, so no view nearer nadir than ``nadir_cot``) are fitted: a view that
    saw a cut shadow would pull the shared parameters towards a smaller object in
    every class.
    """
    from mlo.joint import joint_views

    if decision not in ("sphere", "cone"):
        text = f"decision {decision}: it only tells a cylinder from a sphere or cone"
        return "decision", text, []
    trusted = [c for c, r in zip(group, reliability, strict=True) if r >= 1.0 - 1e-9]
    views = joint_views(trusted, min_cot=None)  # the reliability holds the nadir discount
    if len(views) < 2:
        return "views", f"{len(views)} view(s) to fit (two needed)", []
    span = _aspect_span(views)
    if span < min_span_deg:
        return "aspect", f"headings span {span:.0f} deg as axes (< {min_span_deg:g})", []
    return None, "", views


def joint_round_mass(
    fits: Mapping[str, Any],
    *,
    ramp_m: tuple[float, float] = JOINT_ROUND_RAMP_M,
    weight: float = 0.9,
) -> tuple[np.ndarray, float]:
    """Evidence against {sphere} or against {cone} from joint fits of a target.

    The margin ``J_sphere - J_cone`` of the joint fits' mean Hausdorff distances,
    the joint cone with its top and height ratios searched (:mod:`mlo.joint`):
    positive when one truncated cone, of one height for all the views, explains
    them better than one sphere. A positive margin puts ``weight x ramp(margin)``
    on "not a sphere" (Theta minus {sphere}), a negative one ``weight x
    ramp(-margin)`` on "not a cone", the rest on Theta: it says nothing about
    cylinder or clutter, so it never conflicts with :func:`joint_cylinder_mass`.
    Per view, a cone taller than the paper's (0.8 x its base radius) is often
    fitted best by a sphere; with one height for all the views it is not.

    The ramp 0.02-0.06 m separates the margins of cone mines from those of spheres
    on the calibration surveys (``docs/calibration.md``).

    Returns the mass and the margin, as :func:`joint_cylinder_mass`.
    """
    _check_joint_options(weight, ramp_m)
    margin = _margin(fits["sphere"].distance_m, fits["cone"].distance_m)
    if not np.isfinite(margin):
        return evidence.vacuous(), margin
    lo, hi = ramp_m
    support = weight * float(evidence.ramp(np.float64(abs(margin)), lo, hi))
    against = "sphere" if margin > 0 else "cone"
    piece = {evidence.THETA - evidence.bit(against): support, "Theta": 1.0 - support}
    return evidence.mass_from_dict(piece), margin


def _joint_result(
    fits: Mapping[str, Any],
    *,
    weight: float,
    ramp_m: tuple[float, float],
    round_weight: float | None,
) -> tuple[dict[str, Any], np.ndarray | None, dict[str, float]]:
    """Record, evidence (None if vacuous) and target parameters of a target's joint fits."""
    mass, margin = joint_cylinder_mass(fits, ramp_m=ramp_m, weight=weight)
    round_margin = float("nan")
    if round_weight is not None:
        round_mass, round_margin = joint_round_mass(fits, weight=round_weight)
        mass, _ = evidence.combine(mass, round_mass)  # no conflict: see joint_round_mass
    cyl = fits["cylinder"].params
    info = {
        "views": list(fits["cylinder"].contact_ids),
        "distance_m": {k: f.distance_m for k, f in fits.items()},
        "margin_m": margin,
        "round_margin_m": round_margin,
        "support": float(mass[evidence.bit("cylinder")]),
        "support_against": {
            k: float(mass[evidence.THETA - evidence.bit(k)]) for k in ("sphere", "cone")
        },
        "cylinder": dict(cyl),
        "n_evaluated": int(sum(f.n_evaluated for f in fits.values())),
    }
    params = {
        "radius_m": cyl["radius_m"],
        "length_m": cyl["length_m"],
        "orientation_deg": cyl["bearing_deg"],
        "burial_m": cyl["burial_m"],
    }
    return info, (None if mass[evidence.THETA] >= 1.0 else mass), params


def _guarded_joint_fits(views: list[Contact]) -> dict[str, Any] | str:
    """:func:`mlo.joint.joint_fits`, or the error's text: one target's failed fit never
    stops the fusion of the others (it is recorded in that target's info)."""
    from mlo.joint import joint_fits

    try:
        return joint_fits(views)
    except Exception as exc:  # any failure of one target's fit is reported, not raised
        ids = ", ".join(c.contact_id for c in views)
        return f"joint fit of views {ids} failed: {type(exc).__name__}: {exc}"


def _serial_map(fn: Callable[[Any], Any], items: list[Any]) -> list[Any]:
    return [fn(x) for x in items]


# --------------------------------------------------------------------- evidence sources


@dataclass(frozen=True)
class TargetViews:
    """One target's views as fusion holds them before combining them.

    What :meth:`EvidenceSource.target_mass` and :meth:`EvidenceSource.request` are given.

    Attributes
    ----------
    contacts : list of Contact
        The views.
    masses : ndarray, shape (k, 16)
        Their masses after the per-view and mine-class discounts.
    view_decisions : list of str
        Each view's own decision (:func:`mlo.evidence.decide` of its row of ``masses``).
    class_reliability : ndarray, shape (k,)
        Each view's mine-class reliability (:meth:`EvidenceSource.class_reliability`).
    visible_height_m : float
        :func:`target_visible_height` of the views.
    missed_legs : list of str
        Legs whose swath covered the target without a view of it (``covering_legs`` of
        :func:`fuse_targets`; empty without it).
    """

    contacts: list[Contact]
    masses: np.ndarray
    view_decisions: list[str]
    class_reliability: np.ndarray
    visible_height_m: float
    missed_legs: list[str]


@dataclass(frozen=True)
class EvidenceSource:
    """One kind of evidence of :func:`fuse_targets` (this base class contributes none).

    A source is a small frozen dataclass that checks its parameters in
    ``__post_init__`` and overrides the hooks it needs; :func:`fuse_targets` calls
    them in the order of its sources (products of reliabilities, rows of evidence
    combined in that order):

    - :meth:`view_mass`: the evidence of a view that has no mass of its own;
    - :meth:`view_reliability`: Shafer reliability of each view (:func:`mlo.evidence.discount`);
    - :meth:`class_reliability`: reliability of what each view of one target says about
      which mine (:func:`discount_mine_class`);
    - :meth:`target_mass`: evidence about one target, combined with its views;
    - :meth:`request`, :meth:`work`, :meth:`result`: costly evidence computed for all
      targets at once after their views are combined (the joint fits), then combined too.

    Attributes
    ----------
    name : str (class attribute)
        The source's name: key of :data:`EVIDENCE_SOURCES`, of the target's
        ``info`` for :meth:`request`'s record and of ``info["evidence"]`` for
        :meth:`report` (column ``evidence_<name>`` of targets.csv).
    options : mapping of str to str (class attribute)
        Option name (the ``[fuse]`` key of :class:`pipeline.config.FuseConfig`, the
        keyword of :func:`evidence_sources`) -> field of the dataclass.
    """

    name: ClassVar[str] = ""
    options: ClassVar[Mapping[str, str]] = MappingProxyType({})

    def record(self) -> dict[str, Any]:
        """The source's parameters by option name (JSON-able), for the targets' provenance."""
        return {key: getattr(self, attr) for key, attr in self.options.items()}

    def view_mass(self, contact: Contact) -> np.ndarray | None:
        """Mass, shape (16,), of a view without one (``contact.mass`` None), or None."""
        return None

    def view_reliability(self, contacts: Sequence[Contact]) -> np.ndarray | None:
        """Reliability in [0, 1] of each view, shape (n,), or None (all 1)."""
        return None

    def class_reliability(self, contacts: Sequence[Contact]) -> np.ndarray | None:
        """Mine-class reliability in [0, 1] of each view of one target, or None (all 1)."""
        return None

    def target_mass(self, target: TargetViews) -> np.ndarray | None:
        """Evidence about one target, shape (16,) or (m, 16), or None for none."""
        return None

    def report(self, mass: np.ndarray) -> str | float | None:
        """What targets.csv shows of :meth:`target_mass`'s evidence (None: nothing)."""
        return None

    def request(self, target: TargetViews, decision: str) -> tuple[dict[str, Any] | None, Any]:
        """``(record, item)``: the work wanted for one target after its first combination.

        ``record`` (None for none) becomes ``target.info[name]``; ``item`` (None for no
        work) is given to :meth:`work`, for all targets at once through ``joint_map``.
        """
        return None, None

    def work(self, item: Any) -> Any:
        """The costly part of one target's evidence (a picklable callable)."""
        msg = f"evidence source {self.name!r} requested work but defines no work()"
        raise TypeError(msg)

    def result(self, outcome: Any) -> tuple[dict[str, Any], np.ndarray | None, dict[str, Any]]:
        """``(record, mass or None, parameters by class)`` from :meth:`work`'s outcome."""
        msg = f"evidence source {self.name!r} requested work but defines no result()"
        raise TypeError(msg)


@dataclass(frozen=True)
class ViewDiscount(EvidenceSource):
    """Per-view reliability discounting (:func:`view_reliability`).

    Attributes
    ----------
    discounting : {"range", "grazing", "fit"}, callable or None, default "grazing"
        Reliability of each view; None for none. Grazing with ``nadir_cot`` 1.0 beat
        no discounting on the calibration surveys (see ``docs/calibration.md``).
    alpha_min : float, default 0.5
        Floor of the named reliabilities, in [0, 1].
    """

    name: ClassVar[str] = "discounting"
    options: ClassVar[Mapping[str, str]] = MappingProxyType(
        {"discounting": "discounting", "alpha_min": "alpha_min"}
    )
    discounting: str | Callable[[Contact], float] | None = "grazing"
    alpha_min: float = 0.5

    def __post_init__(self) -> None:
        d = self.discounting
        if d is not None and not callable(d) and d not in DISCOUNTING:
            msg = f"unknown discounting {d!r}; valid: None, {sorted(DISCOUNTING)} or a callable"
            raise FusionError(msg)
        if not 0.0 <= self.alpha_min <= 1.0:
            msg = f"alpha_min must be in [0, 1], got {self.alpha_min!r}"
            raise FusionError(msg)

    def record(self) -> dict[str, Any]:
        d = self.discounting
        named = d is None or isinstance(d, str)
        return {"discounting": d if named else repr(d), "alpha_min": self.alpha_min}

    def view_reliability(self, contacts: Sequence[Contact]) -> np.ndarray:
        d, floor = self.discounting, self.alpha_min
        return np.array([view_reliability(c, d, alpha_min=floor) for c in contacts])


@dataclass(frozen=True)
class FalseAlarmViews(EvidenceSource):
    """Views that extraction flagged and that were not classified: clutter evidence.

    Attributes
    ----------
    weight : float, default 0.7
        Option ``false_alarm_weight``: mass on {clutter} of such a view
        (:func:`false_alarm_view_mass`), in [0, 1). 0.5-0.7 raised the fused clutter
        rejection without costing mines on the demo survey (``docs/calibration.md``).
    """

    name: ClassVar[str] = "false_alarms"
    options: ClassVar[Mapping[str, str]] = MappingProxyType({"false_alarm_weight": "weight"})
    weight: float = 0.7

    def __post_init__(self) -> None:
        false_alarm_view_mass(self.weight)

    @cached_property
    def _mass(self) -> np.ndarray:
        return false_alarm_view_mass(self.weight)

    def view_mass(self, contact: Contact) -> np.ndarray | None:
        return None if contact.false_alarm is None else self._mass


@dataclass(frozen=True)
class GeometryAccuracy(EvidenceSource):
    """Discounting of every classified view by the accuracy of views at its geometry.

    Attributes
    ----------
    table : (knots, accuracies) or None, default None
        Option ``view_accuracy``: the table of :func:`geometry_reliability` (e.g.
        :data:`VIEW_ACCURACY_BY_COT`), on top of ``discounting``; None for none (its
        gain on the calibration surveys was below what they resolve).
    """

    name: ClassVar[str] = "view_accuracy"
    options: ClassVar[Mapping[str, str]] = MappingProxyType({"view_accuracy": "table"})
    table: tuple[Sequence[float], Sequence[float]] | None = None

    def __post_init__(self) -> None:
        if self.table is not None:
            _check_accuracy(self.table, 3)

    def record(self) -> dict[str, Any]:
        return {"view_accuracy": None if self.table is None else [list(v) for v in self.table]}

    def view_reliability(self, contacts: Sequence[Contact]) -> np.ndarray | None:
        if self.table is None:
            return None
        return np.array(
            [1.0 if c.mass is None else geometry_reliability(c, self.table) for c in contacts]
        )


@dataclass(frozen=True)
class Truncation(EvidenceSource):
    """Mine-class discount of views that saw a truncated shadow (:func:`truncation_reliability`).

    Attributes
    ----------
    ramp : (float, float) or None, default (0.4, 0.7)
        Option ``truncation_ramp``: height ratios of the ramp; None for no discount.
    floor : float, default 0.2
        Option ``truncation_floor``: reliability at or below the ramp's start.
    """

    name: ClassVar[str] = "truncation"
    options: ClassVar[Mapping[str, str]] = MappingProxyType(
        {"truncation_ramp": "ramp", "truncation_floor": "floor"}
    )
    ramp: tuple[float, float] | None = (0.4, 0.7)
    floor: float = 0.2

    def __post_init__(self) -> None:
        if self.ramp is not None:
            truncation_reliability([], ramp=self.ramp, floor=self.floor)

    def record(self) -> dict[str, Any]:
        ramp = None if self.ramp is None else list(self.ramp)
        return {"truncation_ramp": ramp, "truncation_floor": self.floor}

    def class_reliability(self, contacts: Sequence[Contact]) -> np.ndarray | None:
        if self.ramp is None:
            return None
        return truncation_reliability(contacts, ramp=self.ramp, floor=self.floor)


@dataclass(frozen=True)
class Nadir(EvidenceSource):
    """Views nearer nadir than ``cot`` say mine or clutter, not which mine.

    Attributes
    ----------
    cot : float or None, default 1.0
        Option ``nadir_cot``: a classified view with ``ground_range / altitude < cot``
        (grazing steeper than 45 degrees at 1.0) gets mine-class reliability 0
        (:func:`discount_mine_class`): there a mine's shadow is a few pixels that most
        shapes fit. None for no such discount.
    """

    name: ClassVar[str] = "nadir"
    options: ClassVar[Mapping[str, str]] = MappingProxyType({"nadir_cot": "cot"})
    cot: float | None = 1.0

    def __post_init__(self) -> None:
        if self.cot is not None and not self.cot > 0:
            msg = f"nadir_cot must be positive or None, got {self.cot!r}"
            raise FusionError(msg)

    def class_reliability(self, contacts: Sequence[Contact]) -> np.ndarray | None:
        if self.cot is None:
            return None
        cot = np.array([np.inf if c.mass is None else _cot_grazing(c) for c in contacts])
        return np.where(cot < self.cot, 0.0, 1.0)


@dataclass(frozen=True)
class MissedViews(EvidenceSource):
    """Legs that covered a target without a view of it (:func:`missed_view_mass`).

    Used when :func:`fuse_targets` is given ``covering_legs``. Off by default in the
    pipeline (``[fuse] missed_views``): it trades mines for false alarms until the
    per-view detection rate is higher (``docs/calibration.md``).

    Attributes
    ----------
    p_detect : float, default 0.5
        Probability that a leg covering a mine yields a classified contact of it, in [0, 1).
    """

    name: ClassVar[str] = "missed_views"
    options: ClassVar[Mapping[str, str]] = MappingProxyType({"p_detect": "p_detect"})
    p_detect: float = 0.5

    def __post_init__(self) -> None:
        missed_view_mass(self.p_detect)

    def target_mass(self, target: TargetViews) -> np.ndarray | None:
        if not target.missed_legs:
            return None
        return np.tile(missed_view_mass(self.p_detect), (len(target.missed_legs), 1))


@dataclass(frozen=True)
class LowHeight(EvidenceSource):
    """A target lower than any plausible ground mine is clutter (:func:`low_height_mass`).

    Attributes
    ----------
    min_height_m : float or None, default 0.3
        Option ``min_height_m``; None for no such evidence.
    ramp_m : float, default 0.05
        Option ``height_ramp_m``.
    weight : float, default 0.999
        Option ``height_weight``.
    """

    name: ClassVar[str] = "low_height"
    options: ClassVar[Mapping[str, str]] = MappingProxyType(
        {"min_height_m": "min_height_m", "height_ramp_m": "ramp_m", "height_weight": "weight"}
    )
    min_height_m: float | None = 0.3
    ramp_m: float = 0.05
    weight: float = 0.999

    def __post_init__(self) -> None:
        if self.min_height_m is not None:
            self._mass(np.nan)

    def _mass(self, height_m: float) -> np.ndarray:
        return low_height_mass(
            height_m, min_height_m=self.min_height_m, ramp_m=self.ramp_m, weight=self.weight
        )

    def target_mass(self, target: TargetViews) -> np.ndarray | None:
        if self.min_height_m is None:
            return None
        mass = self._mass(target.visible_height_m)
        # vacuous evidence would only add rounding
        return mass if mass[evidence.THETA] < 1.0 else None


def seabed_context_mass(complexity: float, *, weight: float) -> np.ndarray:
    """Evidence of the seabed a target lies on: complex seabed supports {clutter}.

    An operator discounts contacts in a rock field or a boulder field: there the
    seabed itself makes mine-sized highlights and shadows, so a mine-like view is
    weaker evidence of a mine. ``weight * complexity`` supports {clutter} (the rest
    on Theta); plain seabed (complexity 0) and an uncharacterised one (NaN) give no
    evidence. See :class:`SeabedContext` for the views' discount that goes with it.
    """
    if not 0.0 <= weight < 1.0:
        msg = f"seabed_weight must be in [0, 1), got {weight!r}"
        raise FusionError(msg)
    if not np.isfinite(complexity):
        return evidence.vacuous()
    support = weight * float(np.clip(complexity, 0.0, 1.0))
    return evidence.mass_from_dict({"clutter": support, "Theta": 1.0 - support})


@dataclass(frozen=True)
class SeabedContext(EvidenceSource):
    """Seabed context: views on complex seabed count for less, and support clutter.

    Each view is discounted (:func:`mlo.evidence.discount`) to reliability
    ``1 - weight * c`` for its seabed tile's complexity ``c`` (:attr:`Contact.seabed_complexity`,
    from :mod:`mlo.seabed`), so three legs that each see a rock as a mine agree less
    strongly than three that see a mine on sand; and the target gets
    :func:`seabed_context_mass` of its views' median complexity. Plain seabed
    (complexity 0) and uncharacterised legs (NaN) are left as they were.

    Attributes
    ----------
    weight : float or None, default None
        Option ``seabed_weight``, in [0, 1); None (or 0) for no seabed evidence. Off
        by default: on the calibration families (flat sand, rippled, mud; ``python -m
        benchmarks.seabed --calibrate``) 0.3 cut the fused false mine calls by a third
        but cost 8 % of the mines called a mine, 0.5 and 0.7 more (see
        ``docs/calibration.md``); an operator who would rather lose mines on rock than
        review its false calls can set it.
    """

    name: ClassVar[str] = "seabed"
    options: ClassVar[Mapping[str, str]] = MappingProxyType({"seabed_weight": "weight"})
    weight: float | None = None

    def __post_init__(self) -> None:
        if self.weight is not None:
            seabed_context_mass(0.0, weight=self.weight)

    def view_reliability(self, contacts: Sequence[Contact]) -> np.ndarray | None:
        if not self.weight:
            return None
        c = np.array([c.seabed_complexity for c in contacts], dtype=np.float64)
        return np.where(np.isfinite(c), 1.0 - self.weight * np.clip(c, 0.0, 1.0), 1.0)

    def target_mass(self, target: TargetViews) -> np.ndarray | None:
        if not self.weight:
            return None
        c = np.array([c.seabed_complexity for c in target.contacts], dtype=np.float64)
        c = c[np.isfinite(c)]
        if not c.size or np.median(c) <= 0.0:
            return None
        return seabed_context_mass(float(np.median(c)), weight=self.weight)

    def report(self, mass: np.ndarray) -> float | None:
        support = float(mass[1 << evidence.FRAME.index("clutter")])  # m({clutter})
        return support if support > 0 else None


#: Margin ramps of :func:`clutter_fit_mass`, per clutter model: ``(full support, none)``,
#: metres of the mean over a target's views of the model's Hausdorff distance minus the
#: best mine shape's. Chosen, not fitted: support only where the clutter model fits
#: clearly better than every mine shape (full at 0.05 m better, half a pixel of the
#: built-in survey). On the calibration surveys (built-in survey seeds 101-108) no mine
#: target called a mine has a negative torus margin once ties are left out; a ramp that
#: also gave support to small positive margins (the torus nearly as good as the mines)
#: rejected more clutter there, but only through ties and near-ties of shadows too small
#: to tell the shapes apart, i.e. through size, not shape (docs/calibration.md). Only the
#: torus: the other models, fitted on the same views, told clutter from mines no better
#: than chance.
CLUTTER_FIT_RAMPS_M: Mapping[str, tuple[float, float]] = MappingProxyType({"torus": (-0.05, 0.0)})

#: Distances closer than this are a tie (metres): a tie says nothing about the shape.
_CLUTTER_FIT_TIE_M = 1e-6


def clutter_fit_margin(contacts: Sequence[Contact], model: str, *, min_cot: float = 1.0) -> float:
    """Mean over a target's views of ``model``'s Hausdorff distance minus the best mine shape's.

    Views that fitted the clutter model (``contact.fits[model]`` with a finite
    distance: :func:`mlo.classify.classify_contact` with ``clutter_shapes``) and a mine
    shape, at ``ground_range / altitude >= min_cot`` (nearer nadir a shadow is a few
    pixels that most shapes fit), and where the two distances differ: when they tie
    (a shadow too small for the shapes to differ, or a distance set by one stray cell
    that no shape explains) the view says nothing about the shape. NaN without such a
    view.
    """
    margins = []
    for c in contacts:
        fit = (c.fits or {}).get(model)
        if fit is None or not np.isfinite(fit.hausdorff_m):
            continue
        if _cot_grazing(c) < min_cot:
            continue
        mine = min((c.fits[k].hausdorff_m for k in CLASSES if k in c.fits), default=np.inf)
        if np.isfinite(mine) and abs(fit.hausdorff_m - mine) > _CLUTTER_FIT_TIE_M:
            margins.append(fit.hausdorff_m - mine)
    return float(np.mean(margins)) if margins else float("nan")


def clutter_fit_mass(
    contacts: Sequence[Contact],
    *,
    ramps_m: Mapping[str, tuple[float, float]] = CLUTTER_FIT_RAMPS_M,
    weight: float = 0.99,
    min_cot: float = 1.0,
) -> tuple[np.ndarray, dict[str, float]]:
    """Evidence for {clutter} from clutter models that explain a target's shadows.

    A model-based classifier rejects what it has a model of. For each clutter model of
    ``ramps_m`` the margin :func:`clutter_fit_margin` (averaged over the views: one
    object, one shape) is turned into a support, 1 at or below the ramp's first value
    and 0 at or above its second; the largest support times ``weight`` goes to
    {clutter}, the rest to Theta. The paper's Table 1 gives each mine class a mass
    from how well its model fits; this is the same reasoning for a model of clutter,
    as a separate source combined by Dempster's rule. Its limit: it rejects only what
    the models describe and what the extracted shadows resolve (flat rings, rounded
    lumps); a clutter object shaped like a mine stays a mine call.

    Returns
    -------
    mass : ndarray, shape (16,)
    margins : dict of str to float
        Each model's margin (NaN where no view fitted it).
    """
    if not 0.0 <= weight < 1.0:
        msg = f"clutter_fit_weight must be in [0, 1), got {weight!r}"
        raise FusionError(msg)
    support = 0.0
    margins: dict[str, float] = {}
    for model, (full, none) in ramps_m.items():
        margin = clutter_fit_margin(contacts, model, min_cot=min_cot)
        margins[model] = margin
        if np.isfinite(margin):
            support = max(support, float(evidence.ramp(margin, none, full)))
    mass = evidence.mass_from_dict({"clutter": weight * support, "Theta": 1.0 - weight * support})
    return mass, margins


def _check_clutter_fit_ramps(ramps_m: Any) -> None:
    from mlo.shapes import CLUTTER_SHAPES

    if not isinstance(ramps_m, Mapping) or not ramps_m:
        msg = (
            f"clutter_fit_ramps_m must be a table of clutter model -> [full, none], got {ramps_m!r}"
        )
        raise FusionError(msg)
    for model, pair in ramps_m.items():
        if model not in CLUTTER_SHAPES:
            msg = (
                f"clutter_fit_ramps_m: unknown clutter model {model!r}; "
                f"valid: {list(CLUTTER_SHAPES)}"
            )
            raise FusionError(msg)
        ok = isinstance(pair, (list, tuple)) and len(pair) == 2
        ok = ok and all(isinstance(v, (int, float)) and np.isfinite(v) for v in pair)
        if not ok or not pair[0] < pair[1]:
            msg = (
                f"clutter_fit_ramps_m[{model!r}] must be [full, none] metres with full < none, "
                f"got {pair!r}"
            )
            raise FusionError(msg)


@dataclass(frozen=True)
class ClutterFits(EvidenceSource):
    """Clutter models that explain a target's shadows better than mines (:func:`clutter_fit_mass`).

    It needs views that fitted clutter models (``[classify] clutter_shapes``, e.g.
    ``["torus"]``); without them it gives nothing, so it is on by default and costs
    nothing until they are asked for.

    Attributes
    ----------
    weight : float or None, default 0.99
        Option ``clutter_fit_weight``; None for none.
    ramps_m : mapping or None, default None
        Option ``clutter_fit_ramps_m``: ``{model: [full, none]}`` (default
        :data:`CLUTTER_FIT_RAMPS_M`).
    """

    name: ClassVar[str] = "clutter_fit"
    options: ClassVar[Mapping[str, str]] = MappingProxyType(
        {"clutter_fit_weight": "weight", "clutter_fit_ramps_m": "ramps_m"}
    )
    weight: float | None = 0.99
    ramps_m: Mapping[str, tuple[float, float]] | None = None

    def __post_init__(self) -> None:
        if self.weight is not None:
            clutter_fit_mass([], ramps_m=self._ramps(), weight=self.weight)
        if self.ramps_m is not None:
            _check_clutter_fit_ramps(self.ramps_m)

    def _ramps(self) -> Mapping[str, tuple[float, float]]:
        return CLUTTER_FIT_RAMPS_M if self.ramps_m is None else self.ramps_m

    def record(self) -> dict[str, Any]:
        return {
            "clutter_fit_weight": self.weight,
            "clutter_fit_ramps_m": {
                k: [float(v) for v in pair] for k, pair in self._ramps().items()
            },
        }

    def target_mass(self, target: TargetViews) -> np.ndarray | None:
        if self.weight is None:
            return None
        mass, _ = clutter_fit_mass(target.contacts, ramps_m=self._ramps(), weight=self.weight)
        return mass if mass[evidence.THETA] < 1.0 else None

    def report(self, mass: np.ndarray) -> float | None:
        support = float(mass[1 << evidence.FRAME.index("clutter")])  # m({clutter})
        return support if support > 0 else None


@dataclass(frozen=True)
class Consistency(EvidenceSource):
    """Agreement of a target's per-view parameters (:func:`consistency_mass`).

    Attributes
    ----------
    checks : sequence of {"cylinder", "sphere"}, default ()
        Option ``consistency``; empty for none (its gain on the calibration surveys was
        below what they resolve).
    sigma : mapping or None, default None
        Option ``consistency_sigma``: the spreads (default :data:`CONSISTENCY_SIGMA`).
    """

    name: ClassVar[str] = "consistency"
    options: ClassVar[Mapping[str, str]] = MappingProxyType(
        {"consistency": "checks", "consistency_sigma": "sigma"}
    )
    checks: Sequence[str] = ()
    sigma: Mapping[str, tuple[float, float]] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "checks", tuple(self.checks))
        _check_consistency_options(self.checks, self.sigma)

    def record(self) -> dict[str, Any]:
        table = CONSISTENCY_SIGMA if self.sigma is None else self.sigma
        return {
            "consistency": list(self.checks),
            "consistency_sigma": {k: [float(v) for v in pair] for k, pair in table.items()},
        }

    def target_mass(self, target: TargetViews) -> np.ndarray | None:
        if not self.checks:
            return None
        mass = consistency_mass(
            target.contacts, target.view_decisions, checks=self.checks, sigma=self.sigma
        )
        return mass if mass[evidence.THETA] < 1.0 else None


@dataclass(frozen=True)
class JointFits(EvidenceSource):
    """One shape, one set of dimensions and one axis for all of a target's views.

    Each target whose views' fused decision is sphere or cone and that has two or more
    views to fit (:func:`mlo.joint.joint_views`) among those whose say on which mine is
    trusted fully (mine-class reliability 1), from headings at least ``min_span_deg``
    apart as axes, is fitted once more (:func:`mlo.joint.joint_fits`): evidence for the
    cylinder (:func:`joint_cylinder_mass`) and, with ``round_weight``, between sphere and
    cone (:func:`joint_round_mass`). Targets decided cylinder or clutter are not fitted
    (``info["joint_fit"]`` says why, the run summary counts them). When the decision is
    then cylinder, the target's parameters are the joint fit's. Both on by default: they
    set right more mines than they set wrong on the calibration and benchmark surveys
    (``docs/calibration.md``).

    Attributes
    ----------
    weight : float or None, default 0.9
        Option ``joint_weight``: weight of the cylinder evidence; None for no joint fits.
    ramp_m : (float, float), default :data:`JOINT_RAMP_M`
        Option ``joint_ramp_m``: its margin ramp.
    min_span_deg : float, default 30.0
        Option ``joint_min_span_deg``, in [0, 90].
    round_weight : float or None, default 0.9
        Option ``joint_round_weight``: weight of the sphere-against-cone evidence; None
        for none (the cylinder evidence alone).
    """

    name: ClassVar[str] = "joint_fit"
    options: ClassVar[Mapping[str, str]] = MappingProxyType(
        {
            "joint_weight": "weight",
            "joint_ramp_m": "ramp_m",
            "joint_min_span_deg": "min_span_deg",
            "joint_round_weight": "round_weight",
        }
    )
    weight: float | None = 0.9
    ramp_m: tuple[float, float] = JOINT_RAMP_M
    min_span_deg: float = 30.0
    round_weight: float | None = 0.9

    def __post_init__(self) -> None:
        if self.weight is not None:
            _check_joint_options(self.weight, self.ramp_m, self.min_span_deg)
            if self.round_weight is not None:
                _check_joint_options(self.round_weight, JOINT_ROUND_RAMP_M)

    def record(self) -> dict[str, Any]:
        return {**super().record(), "joint_ramp_m": list(self.ramp_m)}

    def request(self, target: TargetViews, decision: str) -> tuple[dict[str, Any] | None, Any]:
        if self.weight is None:
            return {"skipped": "off"}, None
        why, text, to_fit = _joint_request(
            target.contacts, decision, target.class_reliability, min_span_deg=self.min_span_deg
        )
        return ({"skipped": text, "why": why}, None) if why else ({}, to_fit)

    work = staticmethod(_guarded_joint_fits)

    def result(self, outcome: Any) -> tuple[dict[str, Any], np.ndarray | None, dict[str, Any]]:
        if isinstance(outcome, str):  # the fit failed: no evidence
            return {"error": outcome, "why": "failed"}, None, {}
        info, mass, params = _joint_result(
            outcome, weight=float(self.weight), ramp_m=self.ramp_m, round_weight=self.round_weight
        )
        return info, mass, {"cylinder": params}


#: The evidence sources of fusion, name -> class, in the order :func:`fuse_targets`
#: applies them. A new source is one class here plus its options as ``[fuse]`` keys
#: (:class:`pipeline.config.FuseConfig`).
EVIDENCE_SOURCES: Mapping[str, type[EvidenceSource]] = MappingProxyType(
    {
        cls.name: cls
        for cls in (
            ViewDiscount,
            FalseAlarmViews,
            GeometryAccuracy,
            Truncation,
            Nadir,
            MissedViews,
            LowHeight,
            SeabedContext,
            ClutterFits,
            Consistency,
            JointFits,
        )
    }
)


def evidence_sources(**options: Any) -> tuple[EvidenceSource, ...]:
    """One source of each class of :data:`EVIDENCE_SOURCES`, from option values.

    Parameters
    ----------
    **options
        Option name -> value (the ``options`` of the source classes, e.g.
        ``nadir_cot=None``); an absent option keeps the source's default.

    Returns
    -------
    tuple of EvidenceSource
        In the order of :data:`EVIDENCE_SOURCES`.

    Raises
    ------
    FusionError
        On an unknown option (the valid ones listed) or a bad value (from the source
        that checks it).
    """
    valid = [key for cls in EVIDENCE_SOURCES.values() for key in cls.options]
    unknown = sorted(set(options) - set(valid))
    if unknown:
        msg = f"unknown fusion option(s) {unknown}; valid: {valid}"
        raise FusionError(msg)
    return tuple(
        cls(**{attr: options[key] for key, attr in cls.options.items() if key in options})
        for cls in EVIDENCE_SOURCES.values()
    )


# ---------------------------------------------------------------------- fusion


def validate_fuse_options(*, rule: str = "dempster", **options: Any) -> None:
    """Check a combination rule and evidence-source options (:func:`evidence_sources`).

    Raises
    ------
    FusionError
        On the first bad option: an unknown rule, option or discounting (the valid
        ones listed) or a value out of its documented range.
    """
    if rule not in evidence.RULES:
        msg = f"unknown combination rule {rule!r}; valid: {list(evidence.RULES)}"
        raise FusionError(msg)
    evidence_sources(**options)


def _check_views(
    contacts: Sequence[Contact], labels: Any, x: Any, y: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``labels``, ``x`` and ``y`` as arrays, after checking them and the contacts."""
    labels = np.asarray(labels)
    xa = np.asarray(x, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    n = len(contacts)
    if labels.shape != (n,) or xa.shape != (n,) or ya.shape != (n,):
        msg = (
            f"labels, x and y must have one entry per contact ({n}), got shapes "
            f"{labels.shape}, {xa.shape}, {ya.shape}"
        )
        raise FusionError(msg)
    if n and (not np.issubdtype(labels.dtype, np.integer) or labels.min() < 0):
        msg = "labels must be non-negative integers"
        raise FusionError(msg)
    for c in contacts:
        if c.mass is None and c.false_alarm is None:
            msg = (
                f"contact {c.contact_id} has no mass function and is no false alarm "
                "(classify it first)"
            )
            raise FusionError(msg)
        if not (np.isfinite(c.lat) and np.isfinite(c.lon)):
            msg = f"contact {c.contact_id} is not georeferenced (lat/lon NaN)"
            raise FusionError(msg)
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ya))):
        msg = "x and y must be finite"
        raise FusionError(msg)
    return labels, xa, ya


def _view_masses(contacts: Sequence[Contact], sources: Sequence[EvidenceSource]) -> np.ndarray:
    """Each view's mass: its own (validated), else the first :meth:`EvidenceSource.view_mass`."""
    rows = []
    for c in contacts:
        if c.mass is not None:
            rows.append(evidence.validate_mass(c.mass, name=f"mass of {c.contact_id}"))
            continue
        given = (m for m in (s.view_mass(c) for s in sources) if m is not None)
        mass = next(given, None)
        if mass is None:
            msg = f"contact {c.contact_id} has no mass function and no evidence source gives one"
            raise FusionError(msg)
        rows.append(mass)
    return np.stack(rows)


def _product(n: int, factors: Iterable[np.ndarray | None]) -> np.ndarray:
    """The product of ``n`` ones and every factor that is not None, in order."""
    out = np.ones(n)
    for f in factors:
        if f is not None:
            out = out * f
    return out


def _missed_legs(
    covering_legs: Callable[[np.ndarray, np.ndarray], list[set[str]]] | None,
    positions: Sequence[tuple[float, ...]],
    groups: Sequence[Sequence[Contact]],
) -> list[list[str]]:
    """Per target, the covering legs without a view of it (sorted; empty without coverage)."""
    if covering_legs is None:
        return [[] for _ in groups]
    covered = covering_legs(
        np.array([p[0] for p in positions]), np.array([p[1] for p in positions])
    )
    return [
        sorted(set(legs) - {c.leg_id for c in g}) for legs, g in zip(covered, groups, strict=True)
    ]


def _positions(
    contacts: Sequence[Contact],
    x: np.ndarray,
    y: np.ndarray,
    members: Sequence[np.ndarray],
    view_sigma_m: float,
) -> list[tuple[float, float, float, float, float]]:
    """:func:`fuse_position` of each target (``members``: its views' indices)."""
    lat = np.array([c.lat for c in contacts], dtype=np.float64)
    lon = np.array([c.lon for c in contacts], dtype=np.float64)
    return [
        fuse_position(x[idx], y[idx], lat[idx], lon[idx], view_sigma_m=view_sigma_m)
        for idx in members
    ]


class _Combined(NamedTuple):
    """One target's evidence combined: rows, mass, conflict, decision, what sources report."""

    rows: np.ndarray
    mass: np.ndarray
    conflict: float
    decision: str
    reports: dict[str, Any]


def _combine(target: TargetViews, sources: Sequence[EvidenceSource], rule: str) -> _Combined:
    """The target's views and the sources' evidence about it, combined (pass 1)."""
    rows = [target.masses]
    reports: dict[str, Any] = {}
    for s in sources:
        mass = s.target_mass(target)
        if mass is not None:
            rows.append(np.atleast_2d(mass))
            report = s.report(mass)
            if report is not None:
                reports[s.name] = report
    rows = np.concatenate(rows)
    # Masses already validated (views, sources): the kernels without their checks.
    mass, conflict = evidence._combine_many_unchecked(rows, rule)
    return _Combined(rows, mass, float(conflict), evidence._decide_unchecked(mass), reports)


def _deferred(
    targets: Sequence[TargetViews],
    combined: Sequence[_Combined],
    sources: Sequence[EvidenceSource],
    joint_map: Callable[[Callable[[Any], Any], list[Any]], list[Any]] | None,
) -> list[tuple[dict[str, Any], list[np.ndarray], dict[str, Any]]]:
    """Per target, the sources' costly evidence: ``(records, masses, parameters by class)``.

    Every source's work for all targets at once (``joint_map`` may run it in parallel).
    """
    out: list[tuple[dict[str, Any], list[np.ndarray], dict[str, Any]]] = [
        ({}, [], {}) for _ in targets
    ]
    for s in sources:
        todo = []
        for t, (target, comb) in enumerate(zip(targets, combined, strict=True)):
            record, item = s.request(target, comb.decision)
            if record is not None:
                out[t][0][s.name] = record
            if item is not None:
                todo.append((t, item))
        if not todo:
            continue
        outcomes = (joint_map or _serial_map)(s.work, [item for _, item in todo])
        for (t, _), outcome in zip(todo, outcomes, strict=True):
            record, mass, params = s.result(outcome)
            out[t][0][s.name] = record
            if mass is not None:
                out[t][1].append(mass)
            out[t][2].update(params)
    return out


def fuse_targets(
    contacts: Sequence[Contact],
    labels: Any,
    x: Any,
    y: Any,
    *,
    sources: Sequence[EvidenceSource] | None = None,
    rule: str = "dempster",
    view_sigma_m: float = 1.6,
    covering_legs: Callable[[np.ndarray, np.ndarray], list[set[str]]] | None = None,
    joint_map: Callable[[Callable[[Any], Any], list[Any]], list[Any]] | None = None,
) -> list[Target]:
    """Fuse each labelled group of views into a :class:`Target`.

    Parameters
    ----------
    contacts : sequence of Contact, length n
        Georeferenced views (``lat``/``lon`` finite), classified (``mass`` set)
        or flagged as false alarms by extraction (see :class:`FalseAlarmViews`).
    labels : array_like of int, shape (n,)
        Target label of each view (from :func:`pipeline.associate.associate`).
    x, y : array_like, shape (n,)
        Projected positions of the views, metres.
    sources : sequence of EvidenceSource or None, default None
        The evidence besides the views' masses, applied in order (see
        :class:`EvidenceSource`); None: :func:`evidence_sources` with its defaults
        (:class:`pipeline.config.FuseConfig` makes them from ``[fuse]``).
    rule : {"dempster", "yager", "dubois_prade"}, default "dempster"
        Combination rule (:func:`mlo.evidence.combine_many`).
    view_sigma_m : float, default 1.6
        Prior per-axis position error of one view (see :func:`fuse_position`).
    covering_legs : callable or None, default None
        ``covering_legs(x, y) -> list of set of leg ids`` (e.g. from
        :func:`swath_coverage`): the legs whose swath covered each fused position;
        each one without a view of the target is a missed leg
        (:attr:`TargetViews.missed_legs`, evidence of :class:`MissedViews`). None:
        no missed legs.
    joint_map : callable or None, default None
        ``joint_map(fn, items) -> list``, how the deferred work of all targets (the
        joint fits, :meth:`EvidenceSource.work`) is computed (the pipeline passes one
        that runs them as tasks of its dask cluster); None: one after the other.

    Returns
    -------
    list of Target
        One per label, in label order.

    Notes
    -----
    Fused parameters are those of the decided class (or a source's, see
    :class:`JointFits`), each view weighted by its own belief in that class (a view
    that thinks the object is something else says little about its dimensions as
    that class); when no view has positive belief in it (possible after fusion of
    views that each only plausibly support it), the views' plausibilities of that
    class are the weights. Cost O(n) masses combined, O(n_views) per target.
    """
    sources = evidence_sources() if sources is None else tuple(sources)
    if not all(isinstance(s, EvidenceSource) for s in sources):
        msg = f"sources must be EvidenceSource objects, got {[type(s).__name__ for s in sources]}"
        raise FusionError(msg)
    validate_fuse_options(rule=rule)
    labels, xa, ya = _check_views(contacts, labels, x, y)
    if not contacts:
        return []
    params_record = {"rule": rule, "view_sigma_m": view_sigma_m}
    params_record["missed_views"] = covering_legs is not None
    params_record.update({k: v for s in sources for k, v in s.record().items()})
    masses = _view_masses(contacts, sources)
    reliab = _product(len(contacts), (s.view_reliability(contacts) for s in sources))
    masses = evidence.discount(masses, reliab)
    order = np.argsort(labels, kind="stable")
    uniq, starts = np.unique(labels[order], return_index=True)
    members = np.split(order, starts[1:])
    groups = [[contacts[i] for i in idx] for idx in members]
    class_reliab = np.ones(len(contacts))
    for idx, group in zip(members, groups, strict=True):
        class_reliab[idx] = _product(len(idx), (s.class_reliability(group) for s in sources))
    masses = discount_mine_class(masses, class_reliab)  # the identity where reliability is 1
    view_bel = evidence.singleton_beliefs(masses)
    view_pl = evidence.singleton_plausibilities(masses)
    positions = _positions(contacts, xa, ya, members, view_sigma_m)
    views = [
        TargetViews(
            contacts=group,
            masses=masses[idx],
            view_decisions=evidence._decide_unchecked(masses[idx]).tolist(),
            class_reliability=class_reliab[idx],
            visible_height_m=target_visible_height(group),
            missed_legs=missed,
        )
        for idx, group, missed in zip(
            members, groups, _missed_legs(covering_legs, positions, groups), strict=True
        )
    ]
    combined = [_combine(v, sources, rule) for v in views]
    deferred = _deferred(views, combined, sources, joint_map)
    targets = []
    for label, idx, position, view, comb, (records, extra, by_class) in zip(
        uniq, members, positions, views, combined, deferred, strict=True
    ):
        if extra:
            rows = np.concatenate([comb.rows, *(m[None] for m in extra)])
            mass, conflict = evidence._combine_many_unchecked(rows, rule)
            decision = evidence._decide_unchecked(mass)
            comb = comb._replace(mass=mass, conflict=conflict, decision=decision)
        belief_and_pl = (view_bel[idx], view_pl[idx])
        params, weights = _target_parameters(view, comb.decision, by_class, belief_and_pl)
        info = {
            "reliability": reliab[idx].tolist(),
            "class_reliability": view.class_reliability.tolist(),
            "param_weights": weights.tolist(),
            "view_decisions": view.view_decisions,
            "missed_legs": view.missed_legs,
            "visible_height_m": view.visible_height_m,
            **records,
        }
        if comb.reports:
            info["evidence"] = comb.reports
        target = _make_target(f"T{int(label) + 1:04d}", view, comb, position, params, rule, info)
        target.provenance.append(provenance_record("fuse", params_record))
        targets.append(target)
    return targets


def _target_parameters(
    target: TargetViews,
    decision: str,
    by_class: Mapping[str, dict[str, float]],
    belief_and_pl: tuple[np.ndarray, np.ndarray],
) -> tuple[dict[str, float], np.ndarray]:
    """The decided class's parameters (a source's, else the views' fused) and view weights.

    ``belief_and_pl``: the views' singleton beliefs and plausibilities, shape (k, 4).
    """
    if decision in by_class:
        return by_class[decision], np.zeros(len(target.contacts))
    if decision not in CLASSES:
        return {}, np.zeros(len(target.contacts))
    k = evidence.FRAME.index(decision)
    w = belief_and_pl[0][:, k]
    if not np.any(w > 0):
        w = belief_and_pl[1][:, k]
    return fuse_parameters(target.contacts, decision, w)


def _make_target(
    target_id: str,
    view: TargetViews,
    comb: _Combined,
    position: tuple[float, float, float, float, float],
    params: dict[str, float],
    rule: str,
    info: dict[str, Any],
) -> Target:
    bel = evidence.singleton_beliefs(comb.mass)
    pl = evidence.singleton_plausibilities(comb.mass)
    fx, fy, flat, flon, sigma = position
    return Target(
        target_id=target_id,
        contact_ids=[c.contact_id for c in view.contacts],
        legs=[c.leg_id for c in view.contacts],
        mass=comb.mass,
        beliefs=dict(zip(evidence.FRAME, map(float, bel), strict=True)),
        plausibilities=dict(zip(evidence.FRAME, map(float, pl), strict=True)),
        decision=comb.decision,
        conflict=float(comb.conflict),
        x=fx,
        y=fy,
        lat=flat,
        lon=flon,
        position_sigma_m=sigma,
        params=params,
        rule=rule,
        info=info,
    )
