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
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from mlo import evidence
from mlo.contact import CLASSES, Contact, orientation_to_bearing
from mlo.errors import MLOError
from mlo.provenance import provenance_record

__all__ = [
    "DISCOUNTING",
    "FusionError",
    "Target",
    "false_alarm_view_mass",
    "fuse_parameters",
    "fuse_position",
    "fuse_targets",
    "low_height_mass",
    "missed_view_mass",
    "swath_coverage",
    "target_visible_height",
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


def _by_grazing(contact: Contact, alpha_min: float) -> float:
    # Shadow length is h * r / (H - h), i.e. roughly h / tan(grazing): at steep
    # grazing (near nadir) the shadow is a few pixels and says little about the
    # shape. Full trust once cot(grazing) >= 3 (grazing <= 18.4 deg), alpha_min
    # at cot(grazing) <= 0.5 (grazing >= 63 deg).
    altitude = max(float(contact.geometry.altitude_m), 1e-6)
    cot = float(contact.ground_range_m) / altitude
    return alpha_min + (1 - alpha_min) * float(_ramp(np.float64(cot), 0.5, 3.0))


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
    m = evidence.vacuous()
    m[evidence.bit("clutter")] = weight
    m[evidence.THETA] = 1.0 - weight
    return m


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
    m = evidence.vacuous()
    m[evidence.bit("clutter")] = p_detect
    m[evidence.THETA] = 1.0 - p_detect
    return m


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
    heights = []
    for c in contacts:
        initial = c.info.get("classify", {}).get("initial") if c.mass is not None else None
        if initial and np.isfinite(initial.get("height_m", np.nan)):
            heights.append(float(initial["height_m"]))
    if not heights:
        return float("nan")
    heights.sort()
    return heights[-2] if len(heights) > 1 else heights[-1]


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
    m = evidence.vacuous()
    if not np.isfinite(height_m):
        m[evidence.THETA] = 1.0
        return m
    plausible = float(_ramp(np.float64(height_m), min_height_m - ramp_m, min_height_m))
    support = weight * (1.0 - plausible)
    m[evidence.bit("clutter")] = support
    m[evidence.THETA] = 1.0 - support
    return m


# ---------------------------------------------------------------------- fusion


def fuse_targets(
    contacts: Sequence[Contact],
    labels: Any,
    x: Any,
    y: Any,
    *,
    rule: str = "dempster",
    discounting: str | Callable[[Contact], float] | None = None,
    alpha_min: float = 0.5,
    view_sigma_m: float = 1.6,
    covering_legs: Callable[[np.ndarray, np.ndarray], list[set[str]]] | None = None,
    p_detect: float = 0.5,
    false_alarm_weight: float = 0.7,
    min_height_m: float | None = 0.3,
    height_ramp_m: float = 0.05,
    height_weight: float = 0.999,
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
    discounting : {"range", "grazing", "fit"}, callable or None, default None
        Per-view reliability discounting (see :func:`view_reliability`).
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
    }
    if min_height_m is not None:  # validates before any work
        low_height_mass(
            np.nan, min_height_m=min_height_m, ramp_m=height_ramp_m, weight=height_weight
        )
    if covering_legs is not None:
        missed_view_mass(p_detect)  # validates p_detect before any work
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
    masses = evidence.discount(masses, reliab)
    view_bel = evidence.singleton_beliefs(masses)
    view_pl = evidence.singleton_plausibilities(masses)
    lat = np.array([c.lat for c in contacts], dtype=np.float64)
    lon = np.array([c.lon for c in contacts], dtype=np.float64)

    order = np.argsort(labels, kind="stable")
    uniq, starts = np.unique(labels[order], return_index=True)
    members = np.split(order, starts[1:])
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

    targets = []
    for label, idx, position, missed_legs in zip(uniq, members, positions, missed, strict=True):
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
        mass, conflict = evidence.combine_many(views, rule=rule)
        bel = evidence.singleton_beliefs(mass)
        pl = evidence.singleton_plausibilities(mass)
        decision = evidence.decide(mass)
        fx, fy, flat, flon, sigma = position
        params: dict[str, float] = {}
        weights = np.zeros(len(idx))
        if decision in CLASSES:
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
                "param_weights": weights.tolist(),
                "view_decisions": [str(evidence.decide(m)) for m in masses[idx]],
                "missed_legs": missed_legs,
                "visible_height_m": height,
            },
        )
        target.provenance.append(provenance_record("fuse", params_record))
        targets.append(target)
    return targets
