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
(``nadir_cot``); both on by default, see :func:`fuse_targets`. Measured on
calibration surveys (seeds 101-108 of :func:`mlo.sim.simulate.survey_spec`,
disjoint from the benchmark's), with two options that are off by default
because their gains there were below what those surveys resolve:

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
(``joint_weight``, ``joint_round_weight`` of :func:`fuse_targets`). Each object's fused
decision paired against the same code without them: calibration surveys 101-112, 10
mines right that were wrong, 4 wrong that were right (mines of the correct class 0.878
-> 0.917), clutter 68 -> 69 of 132; the 5 surveys of ``python -m benchmarks pipeline``,
which the ramps were not chosen on, 2 against 1 (0.815 -> 0.831). The cylinder evidence
alone (an earlier version of the search): calibration 4 against 1, benchmark 2 against
0. The sphere-against-cone evidence on top of the cylinder's: calibration 6 against 3
(tall cones called cone, spheres no longer cone; two tall cones and a sphere lost),
benchmark 1 against 1: kept for its physical case and the rich-renderer tests
(``tests/mlo/test_joint.py``), but its gain is not yet significant.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from mlo import evidence
from mlo.contact import CLASSES, Contact, axis_difference_deg, orientation_to_bearing
from mlo.errors import MLOError
from mlo.provenance import provenance_record

__all__ = [
    "CONSISTENCY_SIGMA",
    "DISCOUNTING",
    "JOINT_RAMP_M",
    "JOINT_ROUND_RAMP_M",
    "VIEW_ACCURACY_BY_COT",
    "FusionError",
    "Target",
    "consistency_mass",
    "discount_mine_class",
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


def _ramp(value: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """0 at ``lo``, 1 at ``hi``, linear between (lo > hi gives a falling ramp)."""
    return np.clip((value - lo) / (hi - lo), 0.0, 1.0)


def _by_range(contact: Contact, alpha_min: float) -> float:
    # Far views have lower signal-to-noise and coarser across-track sampling of
    # the shadow relative to its length: full trust to 30 m, alpha_min from 60 m.
    return alpha_min + (1 - alpha_min) * float(_ramp(np.float64(contact.ground_range_m), 60, 30))


def _cot_grazing(contact: Contact) -> float:
    """Cotangent of a view's grazing angle: its ground range over the sonar's altitude."""
    return float(contact.ground_range_m) / max(float(contact.geometry.altitude_m), 1e-6)


def _by_grazing(contact: Contact, alpha_min: float) -> float:
    # Shadow length is h * r / (H - h), i.e. roughly h / tan(grazing): at steep
    # grazing (near nadir) the shadow is a few pixels and says little about the
    # shape. Full trust once cot(grazing) >= 3 (grazing <= 18.4 deg), alpha_min
    # at cot(grazing) <= 0.5 (grazing >= 63 deg).
    return alpha_min + (1 - alpha_min) * float(_ramp(np.float64(_cot_grazing(contact)), 0.5, 3.0))


def _by_fit(contact: Contact, alpha_min: float) -> float:
    # The Hausdorff membership of the best-matching class: a view whose shadow no
    # model reproduces well is an unreliable witness of its class.
    fits = [float(f.omega_haus) for f in contact.fits.values() if np.isfinite(f.omega_haus)]
    if not fits:
        return alpha_min
    best = max(fits)
    return alpha_min + (1 - alpha_min) * float(np.clip(best, 0.0, 1.0))


#: Discounting options of :func:`fuse_targets` (name -> reliability(contact, alpha_min)).
DISCOUNTING: dict[str, Callable[[Contact, float], float]] = {
    "range": _by_range,
    "grazing": _by_grazing,
    "fit": _by_fit,
}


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
    ``contact.info["classify"]["initial"]["height_m"]``). The height is the same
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
    initial = contact.info.get("classify", {}).get("initial") if contact.mass is not None else None
    if initial:
        return float(initial.get("height_m", np.nan))
    return float("nan")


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
    alpha[ok] = floor + (1.0 - floor) * _ramp(ratio, lo, hi)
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
    plausible = float(_ramp(np.float64(height_m), min_height_m - ramp_m, min_height_m))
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
CONSISTENCY_SIGMA: dict[str, tuple[float, float]] = {
    "cylinder": (11.8, 180.0 / np.sqrt(12.0)),
    "sphere": (0.224, 0.260),
}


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
        Which checks to make. On the calibration surveys (with the default
        truncation discount of :func:`fuse_targets`) the sphere check raised the
        mines of the correct class from 0.808 to 0.817 (mean of 8 surveys) and
        adding the cylinder check took it back to 0.808: it turns cylinder mines
        with one stray axis into other classes about as often as it rejects a
        box.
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

    Measured on calibration surveys 101-112 (joint fits of every target with two
    or more views at ground range >= altitude from headings >= 30 degrees apart,
    with the first version of the search, the paper's cone): margin above 0.04 m
    for 56 of 59 cylinder mines (9 of the 10 whose views' fused decision was not
    cylinder) and 6 of 94 sphere and cone mines, above 0.06 m for 1 of 94; hence
    the ramp 0.04-0.10 m.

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
    support = weight * float(_ramp(np.float64(margin), lo, hi)) * plausible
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

    Measured on calibration surveys 101-112 (a brute-force joint grid over the
    targets the views called sphere or cone): margin above 0.02 m for 39 of 48 cone
    mines (8 of the 10 whose views called them sphere) and 5 of 46 spheres;
    below -0.02 m for 30 of 46 spheres and 2 of 48 cones; hence the ramp.

    Returns the mass and the margin, as :func:`joint_cylinder_mass`.
    """
    _check_joint_options(weight, ramp_m)
    margin = _margin(fits["sphere"].distance_m, fits["cone"].distance_m)
    if not np.isfinite(margin):
        return evidence.vacuous(), margin
    lo, hi = ramp_m
    support = weight * float(_ramp(np.float64(abs(margin)), lo, hi))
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


class _Combined(NamedTuple):
    """One target after its views are combined (pass 1 of :func:`fuse_targets`)."""

    group: list[Contact]
    views: np.ndarray
    mass: np.ndarray
    conflict: float
    decision: str
    height: float
    view_decisions: list[str]
    joint: dict[str, Any]  # Target.info["joint_fit"] so far
    to_fit: list[Contact]  # views of a joint fit; empty: none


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


# ---------------------------------------------------------------------- fusion


def validate_fuse_options(
    *,
    rule: str = "dempster",
    discounting: str | Callable[[Contact], float] | None = "grazing",
    alpha_min: float = 0.5,
    p_detect: float = 0.5,
    false_alarm_weight: float = 0.7,
    min_height_m: float | None = 0.3,
    height_ramp_m: float = 0.05,
    height_weight: float = 0.999,
    truncation_ramp: tuple[float, float] | None = (0.4, 0.7),
    truncation_floor: float = 0.2,
    nadir_cot: float | None = 1.0,
    joint_weight: float | None = 0.9,
    joint_ramp_m: tuple[float, float] = JOINT_RAMP_M,
    joint_min_span_deg: float = 30.0,
    joint_round_weight: float | None = 0.9,
) -> None:
    """Check the options of :func:`fuse_targets` (which calls this before any work).

    Same keywords and defaults as :func:`fuse_targets`.

    Raises
    ------
    FusionError
        On the first bad option: an unknown rule or discounting (the valid ones
        listed) or a value out of its documented range.
    """
    if rule not in evidence.RULES:
        msg = f"unknown combination rule {rule!r}; valid: {list(evidence.RULES)}"
        raise FusionError(msg)
    if discounting is not None and not callable(discounting) and discounting not in DISCOUNTING:
        msg = (
            f"unknown discounting {discounting!r}; valid: None, {sorted(DISCOUNTING)} or a callable"
        )
        raise FusionError(msg)
    if not 0.0 <= alpha_min <= 1.0:
        msg = f"alpha_min must be in [0, 1], got {alpha_min!r}"
        raise FusionError(msg)
    missed_view_mass(p_detect)
    false_alarm_view_mass(false_alarm_weight)
    if min_height_m is not None:
        low_height_mass(
            np.nan, min_height_m=min_height_m, ramp_m=height_ramp_m, weight=height_weight
        )
    if truncation_ramp is not None:
        truncation_reliability([], ramp=truncation_ramp, floor=truncation_floor)
    if joint_weight is not None:
        _check_joint_options(joint_weight, joint_ramp_m, joint_min_span_deg)
        if joint_round_weight is not None:
            _check_joint_options(joint_round_weight, JOINT_ROUND_RAMP_M)
    if nadir_cot is not None and not nadir_cot > 0:
        msg = f"nadir_cot must be positive or None, got {nadir_cot!r}"
        raise FusionError(msg)


def fuse_targets(
    contacts: Sequence[Contact],
    labels: Any,
    x: Any,
    y: Any,
    *,
    rule: str = "dempster",
    discounting: str | Callable[[Contact], float] | None = "grazing",
    alpha_min: float = 0.5,
    view_sigma_m: float = 1.6,
    covering_legs: Callable[[np.ndarray, np.ndarray], list[set[str]]] | None = None,
    p_detect: float = 0.5,
    false_alarm_weight: float = 0.7,
    min_height_m: float | None = 0.3,
    height_ramp_m: float = 0.05,
    height_weight: float = 0.999,
    view_accuracy: tuple[Sequence[float], Sequence[float]] | None = None,
    truncation_ramp: tuple[float, float] | None = (0.4, 0.7),
    truncation_floor: float = 0.2,
    consistency: Sequence[str] = (),
    consistency_sigma: Mapping[str, tuple[float, float]] | None = None,
    nadir_cot: float | None = 1.0,
    joint_weight: float | None = 0.9,
    joint_ramp_m: tuple[float, float] = JOINT_RAMP_M,
    joint_min_span_deg: float = 30.0,
    joint_round_weight: float | None = 0.9,
    joint_map: Callable[[Callable[[Any], Any], list[Any]], list[Any]] | None = None,
) -> list[Target]:
    """Fuse each labelled group of views into a :class:`Target`.

    Parameters
    ----------
    contacts : sequence of Contact, length n
        Georeferenced views (``lat``/``lon`` finite), classified (``mass`` set)
        or flagged as false alarms by extraction (see ``false_alarm_weight``).
    labels : array_like of int, shape (n,)
        Target label of each view (from :func:`pipeline.associate.associate`).
    x, y : array_like, shape (n,)
        Projected positions of the views, metres.
    rule : {"dempster", "yager", "dubois_prade"}, default "dempster"
        Combination rule (:func:`mlo.evidence.combine_many`).
    discounting : {"range", "grazing", "fit"}, callable or None, default "grazing"
        Per-view reliability discounting (see :func:`view_reliability`). The
        default, with ``nadir_cot`` 1.0, was measured against no discounting and
        ``nadir_cot`` 0.5 (the former defaults) on simulated surveys, each object's
        fused decision paired across the two: on calibration surveys 101-112 mines
        of the correct class 130 -> 137 of 156 (7 right that were wrong, none
        wrong that was right), clutter rejection 68 -> 68 of 132, false mine calls
        36.7 -> 27.0 per km2; on the 5 surveys of ``python -m benchmarks pipeline``,
        which the choice did not see, 52 -> 53 of 65 (2 right, 1 wrong), clutter
        25 -> 24 of 55. Pooled: 9 against 1 (sign test p = 0.02). Each alone on
        the calibration surveys: 5 against 1 (grazing), 3 against 0 (nadir_cot
        1.0); ``nadir_cot`` 1.5 with grazing gave the same decisions as 1.0.
    alpha_min : float, default 0.5
        Floor of the named reliabilities.
    view_sigma_m : float, default 1.6
        Prior per-axis position error of one view (see :func:`fuse_position`).
    covering_legs : callable or None, default None
        ``covering_legs(x, y) -> list of set of leg ids`` (e.g. from
        :func:`swath_coverage`): the legs whose swath covered each fused
        position. Every covering leg with no view in the target adds the
        missed-view evidence :func:`missed_view_mass` (``p_detect``) before the
        combination. None: no missed-view evidence.
    p_detect : float, default 0.5
        Probability that a leg covering a mine yields a classified contact of it.
        Measured trade-off on the outputs of the built-in ``mlo demo`` survey
        (re-fused from its contacts.nc, legs covering 8-46 m): without missed
        views 1787 false mine calls per km2, clutter rejection 0.00, mines of
        the correct class 0.909; with p_detect 0.5: 836, 0.36, 0.727; with 0.8:
        116, 0.45, 0.636. Off by default: it trades mines for false alarms
        until the per-view detection rate is higher.

    false_alarm_weight : float, default 0.7
        Views that extraction flagged as false alarms and that were not
        classified (``false_alarm`` set, ``mass`` None) count as the evidence
        :func:`false_alarm_view_mass` with this weight on {clutter}. Measured on
        the outputs of the built-in ``mlo demo`` survey (re-associated and
        re-fused from its contacts.nc): fusing the 81 flagged views with weight
        0.5-0.7 raises the fused clutter rejection from 0.00 to 0.385 and
        mine/not-mine from 0.50 to 0.67, mines of the correct class unchanged
        at 0.909 (0.9 costs one mine: 0.818).
    min_height_m, height_ramp_m, height_weight
        Visible-height evidence (:func:`low_height_mass`); ``min_height_m``
        None for none.
    view_accuracy : (knots, accuracies) or None, default None
        Discount every classified view by :func:`geometry_reliability` of this
        table (e.g. :data:`VIEW_ACCURACY_BY_COT`), on top of ``discounting``;
        None for none.
    truncation_ramp : (float, float) or None, default (0.4, 0.7)
        Discount what every classified view says about the mine class
        (:func:`discount_mine_class`) by :func:`truncation_reliability` (its
        shadow height against its target's) with this ramp; None for none.
    truncation_floor : float, default 0.2
        Reliability of a view whose height ratio is at or below the ramp's start.
    consistency : sequence of {"cylinder", "sphere"}, default ()
        Cross-view parameter agreement checks (:func:`consistency_mass`) for
        each target; empty for none.
    consistency_sigma : mapping or None, default None
        Their spreads (default :data:`CONSISTENCY_SIGMA`).

        Measured on calibration surveys 101-108 (re-fused from their views;
        mean over the 8 surveys of mines of the correct class / mine-not-mine /
        clutter rejection): none of the three 0.788 / 0.781 / 0.591;
        ``truncation_ramp`` 0.808 / 0.781 / 0.591 (the default);
        ``view_accuracy=VIEW_ACCURACY_BY_COT`` 0.798 / 0.771 / 0.591;
        ``consistency=("sphere",)`` with either discounting 0.817, mine-not-mine
        unchanged by it; ``("sphere", "cylinder")`` with the truncation discount
        0.808 / 0.781. Of these only the truncation discount is on by default (the
        grazing discount and ``nadir_cot`` 1.0, measured later, are too): the other
        gains are one target in 104 mines, below what these surveys can resolve.
    nadir_cot : float or None, default 1.0
        A classified view nearer nadir than this, ``ground_range / altitude <
        nadir_cot`` (grazing steeper than 45 degrees at 1.0), says nothing about which
        mine it saw (:func:`discount_mine_class` with reliability 0), only mine or
        clutter: there a 0.5 m object's shadow is at most about half a metre, a few pixels
        that most shapes fit (views at ground ranges under 8 m, about the altitude,
        chose the right class for 40 % of the mines of calibration surveys 101-112,
        against 75 % at 8-15 m and 85 % at 15-35 m). The former default 0.5 was
        the nadir gap of ``benchmarks.detect``; on calibration surveys 101-106 it
        raised mines of the correct class from 0.769 to 0.795 over no such discount,
        false mine calls 34.6 -> 27.0 per km2. 1.0 (ground range under the
        altitude), with the grazing discount: see ``discounting``. None for no such
        discount.
    joint_weight : float or None, default 0.9
        Joint-fit evidence (:func:`joint_cylinder_mass` with this weight and
        ``joint_ramp_m``) for each target whose views' fused decision is sphere or
        cone and that has two or more views to fit (:func:`mlo.joint.joint_views`)
        among those whose say on which mine is trusted fully (truncation and nadir
        reliabilities 1) from headings at least ``joint_min_span_deg`` apart as
        axes (views from opposite headings see the same aspect). Targets decided
        cylinder or clutter are not fitted (``info["joint_fit"]`` says why, the run
        summary counts them). When the decision is then cylinder, the target's
        parameters are the joint fit's. None for no joint fits.
    joint_round_weight : float or None, default 0.9
        Weight of the same fits' sphere-against-cone evidence
        (:func:`joint_round_mass`); None for none (the cylinder evidence alone).
        See the module docstring for what each changed.
    joint_map : callable or None, default None
        ``joint_map(fn, items) -> list``, how the joint fits of all targets are
        computed (the pipeline passes one that runs them as tasks of its dask
        cluster); None: one after the other.

    Returns
    -------
    list of Target
        One per label, in label order.

    Notes
    -----
    Fused parameters are those of the decided class, each view weighted by its
    own belief in that class (a view that thinks the object is something else
    says little about its dimensions as that class); when no view has positive
    belief in it (possible after fusion of views that each only plausibly
    support it), the views' plausibilities of that class are the weights.
    Cost O(n) masses combined, O(n_views) per target.
    """
    validate_fuse_options(
        rule=rule,
        discounting=discounting,
        alpha_min=alpha_min,
        p_detect=p_detect,
        false_alarm_weight=false_alarm_weight,
        min_height_m=min_height_m,
        height_ramp_m=height_ramp_m,
        height_weight=height_weight,
        truncation_ramp=truncation_ramp,
        truncation_floor=truncation_floor,
        nadir_cot=nadir_cot,
        joint_weight=joint_weight,
        joint_ramp_m=joint_ramp_m,
        joint_min_span_deg=joint_min_span_deg,
        joint_round_weight=joint_round_weight,
    )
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
    named = discounting is None or isinstance(discounting, str)
    params_record = {
        "rule": rule,
        "discounting": discounting if named else repr(discounting),
        "alpha_min": alpha_min,
        "view_sigma_m": view_sigma_m,
        "missed_views": covering_legs is not None,
        "p_detect": p_detect,
        "false_alarm_weight": false_alarm_weight,
        "min_height_m": min_height_m,
        "height_ramp_m": height_ramp_m,
        "height_weight": height_weight,
        "view_accuracy": None if view_accuracy is None else [list(v) for v in view_accuracy],
        "truncation_ramp": None if truncation_ramp is None else list(truncation_ramp),
        "nadir_cot": nadir_cot,
        "truncation_floor": truncation_floor,
        "joint_weight": joint_weight,
        "joint_ramp_m": list(joint_ramp_m),
        "joint_min_span_deg": joint_min_span_deg,
        "joint_round_weight": joint_round_weight,
        "consistency": list(consistency),
        "consistency_sigma": {
            k: [float(v) for v in pair]
            for k, pair in (
                CONSISTENCY_SIGMA if consistency_sigma is None else consistency_sigma
            ).items()
        },
    }
    consistency = tuple(consistency)
    _check_consistency_options(consistency, consistency_sigma)
    if view_accuracy is not None and n:
        geometry_reliability(contacts[0], view_accuracy)  # validates the table before any work
    if n == 0:
        return []
    fa_mass = false_alarm_view_mass(false_alarm_weight)
    masses = np.stack(
        [
            fa_mass
            if c.mass is None
            else evidence.validate_mass(c.mass, name=f"mass of {c.contact_id}")
            for c in contacts
        ]
    )
    reliab = np.array([view_reliability(c, discounting, alpha_min=alpha_min) for c in contacts])
    if view_accuracy is not None:
        reliab = reliab * np.array(
            [1.0 if c.mass is None else geometry_reliability(c, view_accuracy) for c in contacts]
        )
    order = np.argsort(labels, kind="stable")
    uniq, starts = np.unique(labels[order], return_index=True)
    members = np.split(order, starts[1:])
    masses = evidence.discount(masses, reliab)
    class_reliab = np.ones(n)
    if truncation_ramp is not None:
        for idx in members:
            class_reliab[idx] = truncation_reliability(
                [contacts[i] for i in idx], ramp=truncation_ramp, floor=truncation_floor
            )
    if nadir_cot is not None:
        cot = np.array([np.inf if c.mass is None else _cot_grazing(c) for c in contacts])
        class_reliab = np.where(cot < nadir_cot, 0.0, class_reliab)
    masses = discount_mine_class(masses, class_reliab)  # the identity where reliability is 1
    view_bel = evidence.singleton_beliefs(masses)
    view_pl = evidence.singleton_plausibilities(masses)
    lat = np.array([c.lat for c in contacts], dtype=np.float64)
    lon = np.array([c.lon for c in contacts], dtype=np.float64)
    positions = [
        fuse_position(xa[idx], ya[idx], lat[idx], lon[idx], view_sigma_m=view_sigma_m)
        for idx in members
    ]
    missed: list[list[str]] = [[] for _ in members]
    if covering_legs is not None:
        missed_mass = missed_view_mass(p_detect)
        covered = covering_legs(
            np.array([p[0] for p in positions]), np.array([p[1] for p in positions])
        )
        for j, idx in enumerate(members):
            seen = {contacts[i].leg_id for i in idx}
            missed[j] = sorted(set(covered[j]) - seen)

    # Pass 1: each target's views combined; which targets get a joint fit.
    combined: list[_Combined] = []
    for idx, missed_legs in zip(members, missed, strict=True):
        group = [contacts[i] for i in idx]
        views = masses[idx]
        if missed_legs:
            views = np.concatenate([views, np.tile(missed_mass, (len(missed_legs), 1))])
        height = target_visible_height(group)
        if min_height_m is not None:
            height_mass = low_height_mass(
                height, min_height_m=min_height_m, ramp_m=height_ramp_m, weight=height_weight
            )
            if height_mass[evidence.THETA] < 1.0:  # vacuous evidence would only add rounding
                views = np.concatenate([views, height_mass[None]])
        view_decisions = [str(evidence.decide(m)) for m in masses[idx]]
        if consistency:
            agreement = consistency_mass(
                group, view_decisions, checks=consistency, sigma=consistency_sigma
            )
            if agreement[evidence.THETA] < 1.0:
                views = np.concatenate([views, agreement[None]])
        mass, conflict = evidence.combine_many(views, rule=rule)
        decision = str(evidence.decide(mass))
        joint: dict[str, Any] = {"skipped": "off"}
        to_fit: list[Contact] = []
        if joint_weight is not None:
            why, text, to_fit = _joint_request(
                group, decision, class_reliab[idx], min_span_deg=joint_min_span_deg
            )
            joint = {"skipped": text, "why": why} if why else {}
        combined.append(
            _Combined(group, views, mass, conflict, decision, height, view_decisions, joint, to_fit)
        )
    # The joint fits, the costly part, all at once (``joint_map`` may run them in parallel).
    todo = [t for t, item in enumerate(combined) if item.to_fit]
    fits = (joint_map or _serial_map)(_guarded_joint_fits, [combined[t].to_fit for t in todo])
    fitted = dict(zip(todo, fits, strict=True))

    # Pass 2: the targets.
    targets = []
    for t, (label, idx, position) in enumerate(zip(uniq, members, positions, strict=True)):
        group, views, mass, conflict, decision, height, view_decisions, joint_info, _ = combined[t]
        missed_legs = missed[t]
        joint_params: dict[str, float] | None = None
        if isinstance(fitted.get(t), str):  # the fit failed: no evidence
            joint_info = {"error": fitted[t], "why": "failed"}
        elif t in fitted:
            joint_info, joint_mass, joint_params = _joint_result(
                fitted[t],
                weight=float(joint_weight),
                ramp_m=joint_ramp_m,
                round_weight=joint_round_weight,
            )
            if joint_mass is not None:
                views = np.concatenate([views, joint_mass[None]])
                mass, conflict = evidence.combine_many(views, rule=rule)
                decision = str(evidence.decide(mass))
        bel = evidence.singleton_beliefs(mass)
        pl = evidence.singleton_plausibilities(mass)
        fx, fy, flat, flon, sigma = position
        params: dict[str, float] = {}
        weights = np.zeros(len(idx))
        if decision == "cylinder" and joint_params is not None:
            params = joint_params
        elif decision in CLASSES:
            k = evidence.FRAME.index(decision)
            w = view_bel[idx, k]
            if not np.any(w > 0):
                w = view_pl[idx, k]
            params, weights = fuse_parameters(group, decision, w)
        target = Target(
            target_id=f"T{int(label) + 1:04d}",
            contact_ids=[c.contact_id for c in group],
            legs=[c.leg_id for c in group],
            mass=mass,
            beliefs=dict(zip(evidence.FRAME, map(float, bel), strict=True)),
            plausibilities=dict(zip(evidence.FRAME, map(float, pl), strict=True)),
            decision=decision,
            conflict=float(conflict),
            x=fx,
            y=fy,
            lat=flat,
            lon=flon,
            position_sigma_m=sigma,
            params=params,
            rule=rule,
            info={
                "reliability": reliab[idx].tolist(),
                "class_reliability": class_reliab[idx].tolist(),
                "param_weights": weights.tolist(),
                "view_decisions": view_decisions,
                "missed_legs": missed_legs,
                "visible_height_m": height,
                "joint_fit": joint_info,
            },
        )
        target.provenance.append(provenance_record("fuse", params_record))
        targets.append(target)
    return targets
