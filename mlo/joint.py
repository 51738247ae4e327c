"""Joint fits: one shape with one set of dimensions for every view of an object.

Each view's own fit (:mod:`mlo.classify`) chooses the dimensions, and the
cylinder's axis, that best explain that view alone. A real object has one set of
dimensions and one axis bearing. A *joint fit* searches parameters shared by all
the views of a target, the cylinder's axis as a true bearing (turned into each
view's snippet frame with its heading and side), and scores them by the mean over
the views of each view's Hausdorff distance. Every view's synthetic shadows are
simulated under that view's own geometry and registered to its own real shadow,
as in the per-view search: the views' navigation errors differ.

Why: a cylinder 1.2-1.6 m long and 0.6-1 m across casts, from one aspect, a
shadow a sphere or cone fits about as well as a cylinder, and its highlight is
hardly elongated; its views then vote sphere or cone. Seen from two or more
aspects its shadows' along-track widths differ, which one sphere or cone cannot
give: the joint sphere and cone fits are then much worse than the joint cylinder
fit. A body of revolution fits all its views with one radius. Likewise a
truncated cone taller than the paper's one-parameter cone (0.8 x its base
radius) is fitted best by a sphere in many single views; one cone of one height
for all the views explains them better than one sphere. See
:func:`pipeline.fuse.joint_cylinder_mass` and :func:`pipeline.fuse.joint_round_mass`
for the evidence this gives and what it changed.

Search
------
Shared parameters: cylinder ``(radius_m, length_m, bearing_deg, burial
fraction)`` with the length at least the diameter (an elongated body: a shorter
"cylinder" is a disc that mimics a sphere), sphere ``(radius_m, burial
fraction)``, cone ``(radius_m, burial fraction, top / base, height / base)``.
The burial is a fraction of the full height, so every point is a valid object;
the cone's ratios are searched, unlike the per-view search's paper cone: with one
height for all the views a tall cone is no longer free to mimic a sphere in
each. Radii span the plausible mine dimensions with their ramps
(:data:`mlo.classify.MINE_DIMENSIONS`), the cylinder's length runs out to the
per-view search's size cap (a pipe is fitted at its length, and the evidence
then gives it nothing). A coarse grid (the cylinder's at the views' own fitted
axis bearings and every 60 degrees), each view's own fit of the class as a seed,
then a compass search from the best point (one step up and down each parameter;
the steps halved when no step improves). Cost, per view of a target: about 140
simulated shadows for the cylinder, 50 for the sphere, 120 for the cone; on this
machine about 0.15 ms each, the Hausdorff matching most of it.

The views' shadow problems, the simulation, registration and matching are the
per-view classifier's own (``mlo.classify._Problem.distances``): one
implementation of the forward model, so joint and per-view distances are the
same quantity. Each shape's shared parameters, bounds, coarse grid, seeds and
steps are its :class:`mlo.shapes.JointModel` (``SHAPES[cls].joint``): this module
is generic over them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mlo import classify as _classify
from mlo.contact import CLASSES, Contact, bearing_to_orientation
from mlo.errors import MLOError
from mlo.shapes import SHAPES, ShapeModel

__all__ = [
    "JointFit",
    "JointFitError",
    "bearing_to_orientation",
    "joint_fit",
    "joint_fits",
    "joint_views",
]


class JointFitError(MLOError, ValueError):
    """The views cannot be fitted jointly (too few usable views, unknown class)."""


@dataclasses.dataclass(frozen=True)
class JointFit:
    """Best shared parameters of one class over the views of one object.

    Attributes
    ----------
    cls : str
        ``"cylinder"``, ``"sphere"`` or ``"cone"``.
    params : dict of str to float
        Shared parameters, metres: ``radius_m`` and ``burial_m``, the cylinder's
        ``length_m`` and ``bearing_deg`` (axis, degrees true, modulo 180), the
        cone's ``top_radius_m`` and ``height_m``.
    distance_m : float
        Mean over the views of the Hausdorff distance at ``params`` (inf when no
        candidate casts a shadow in every view).
    view_distances_m : tuple of float
        Each view's distance at ``params``, in the order of the views.
    own_distances_m : tuple of float
        Each view's best distance over the whole search (its own best, on the
        joint search's candidates): ``distance_m - mean(own)`` is what sharing the
        parameters costs.
    contact_ids : tuple of str
    n_evaluated : int
        Synthetic shadows simulated and matched.
    """

    cls: str
    params: dict[str, float]
    distance_m: float
    view_distances_m: tuple[float, ...]
    own_distances_m: tuple[float, ...]
    contact_ids: tuple[str, ...]
    n_evaluated: int


def joint_views(contacts: Sequence[Contact], *, min_cot: float | None = 1.0) -> list[Contact]:
    """The views of a target a joint fit can use.

    Classified views (``mass`` set) with a non-empty shadow and highlight, and,
    when ``min_cot`` is given, with ``ground_range / altitude >= min_cot``:
    nearer nadir a mine's shadow is a few pixels that most shapes fit (the
    fusion's ``nadir_cot``, :func:`pipeline.fuse.fuse_targets`).
    """
    out = []
    for c in contacts:
        if c.mass is None or c.shadow_mask is None or c.highlight_mask is None:
            continue
        if not (np.any(c.shadow_mask) and np.any(c.highlight_mask)):
            continue
        if min_cot is not None and c.ground_range_m / max(c.geometry.altitude_m, 1e-6) < min_cot:
            continue
        out.append(c)
    return out


class _View:
    """One view's prepared shadow problem (the per-view classifier's)."""

    def __init__(self, contact: Contact, *, crop_margin_m: float, pad_px: int):
        est = _classify.initial_estimates(contact)
        self.contact = contact
        self.problem = _classify._Problem(contact, est, crop_margin_m=crop_margin_m, pad_px=pad_px)

    def distances(self, shape: ShapeModel, shared: np.ndarray) -> np.ndarray:
        """Hausdorff distances (m) of shared-parameter rows ``shared`` in this view."""
        g = self.contact.geometry
        rows = shape.joint.view_rows(shared, g.heading_deg, self.contact.side)
        return self.problem.distances(shape, rows)[0]


def _bounds(shape: ShapeModel) -> list[tuple[float, float]]:
    """(low, high) of each shared parameter: from the plausible mine dimensions.

    Radius and length: :data:`mlo.classify.MINE_DIMENSIONS` (ramps included; a shape
    it does not name: its model's own row); the cylinder's length out to the
    per-view search's size cap, so that a pipe or log is fitted at its length and its
    ``omega_par`` is 0.
    """
    dims = _classify.MINE_DIMENSIONS.get(shape.name, shape.dimensions)
    return shape.joint.bounds(dims)


def _seeds(shape: ShapeModel, views: Sequence[Contact]) -> np.ndarray:
    """Each view's own fit of the class, as shared-parameter rows."""
    rows = []
    for c in views:
        fit = c.fits.get(shape.name) if c.fits else None
        if fit is None or not fit.params or not np.isfinite(fit.hausdorff_m):
            continue
        p = fit.params
        r = float(p.get("radius_m", np.nan))
        if not (np.isfinite(r) and r > 0):
            continue
        rows.append(shape.joint.seed(p, r, c.geometry.heading_deg, c.side))
    if not rows:
        return np.zeros((0, len(shape.joint.shared)))
    return _clip(shape, np.asarray(rows, dtype=np.float64))


def _clip(shape: ShapeModel, rows: np.ndarray) -> np.ndarray:
    for k, (lo, hi) in enumerate(_bounds(shape)):
        if np.isfinite(lo):
            rows[:, k] = np.clip(rows[:, k], lo, hi)
    return shape.joint.constrain(rows)


def _neighbours(shape: ShapeModel, centre: np.ndarray, scale: float) -> np.ndarray:
    """``centre`` moved one step up and down each axis (the coarse steps times ``scale``)."""
    steps = list(shape.joint.steps)
    moves = np.concatenate([np.diag(steps), -np.diag(steps)]) * scale
    return _clip(shape, centre[None, :] + moves)


def joint_fit(
    contacts: Sequence[Contact],
    cls: str,
    *,
    n_refine: int = 4,
    crop_margin_m: float = 1.0,
    pad_px: int = 8,
    shapes: Mapping[str, ShapeModel] = SHAPES,
    _views: Sequence[_View] | None = None,
) -> JointFit:
    """Fit one object of class ``cls`` with parameters shared by ``contacts``.

    Parameters
    ----------
    contacts : sequence of Contact
        Views of one object, each classified and with a shadow and a highlight
        (see :func:`joint_views`); at least two.
    cls : str
        A shape of ``shapes`` with a joint model (by default ``"cylinder"``,
        ``"sphere"`` or ``"cone"``).
    n_refine : int, default 4
        Step halvings of a compass search after the coarse grid and the seeds: the
        best point moves one step up or down one parameter while that is better
        (at most ``2 n_refine`` moves), else the steps are halved.
    crop_margin_m, pad_px
        As in :func:`mlo.classify.classify_contact`.
    shapes : mapping, default :data:`mlo.shapes.SHAPES`
        The shape models by name.

    Returns
    -------
    JointFit

    Raises
    ------
    JointFitError
        Fewer than two views, an unusable view, or an unknown class (or one without
        a joint model).
    """
    valid = [name for name, model in shapes.items() if model.joint is not None]
    if cls not in valid:
        msg = f"unknown class {cls!r}; valid classes: {valid}"
        raise JointFitError(msg)
    shape = shapes[cls]
    if n_refine < 0:
        msg = f"n_refine must be >= 0, got {n_refine!r}"
        raise JointFitError(msg)
    views = list(_views) if _views is not None else _prepare(contacts, crop_margin_m, pad_px)
    seen: dict[tuple[float, ...], np.ndarray] = {}  # candidate -> its distance in each view
    best: list[Any] = [None, np.inf]  # best candidate's key and mean distance (inf: none yet)

    def run(rows: np.ndarray) -> None:
        keys = [tuple(np.round(r, 6)) for r in rows]
        new = [i for i, k in enumerate(keys) if k not in seen]
        if not new:
            return
        per_view = np.stack([v.distances(shape, rows[new]) for v in views], axis=1)
        for i, d in zip(new, per_view, strict=True):
            seen[keys[i]] = d
            mean = float(np.mean(d))  # inf in any view -> inf
            if mean < best[1] or best[0] is None:
                best[:] = [keys[i], mean]

    seeds = _seeds(shape, [v.contact for v in views])
    run(shape.joint.coarse(_bounds(shape), seeds))
    run(seeds)
    # Compass search: move while a step improves (at most 2 n_refine moves), else halve.
    scale, halvings, moves = 1.0, 0, 0
    while halvings < n_refine:
        before = best[1]
        run(_neighbours(shape, np.asarray(best[0]), scale))
        if best[1] < before and moves < 2 * n_refine:
            moves += 1
        else:
            scale, halvings = 0.5 * scale, halvings + 1
    dist = seen[best[0]]
    own = np.min(np.stack(list(seen.values())), axis=0)
    return JointFit(
        cls=cls,
        params=shape.joint.to_params(np.asarray(best[0])),
        distance_m=float(np.mean(dist)),
        view_distances_m=tuple(float(d) for d in dist),
        own_distances_m=tuple(float(d) for d in own),
        contact_ids=tuple(v.contact.contact_id for v in views),
        n_evaluated=len(seen) * len(views),
    )


def _prepare(contacts: Sequence[Contact], crop_margin_m: float, pad_px: int) -> list[_View]:
    contacts = list(contacts)
    if len(contacts) < 2:
        msg = f"a joint fit needs at least two views, got {len(contacts)}"
        raise JointFitError(msg)
    for c in contacts:
        if not (np.any(c.shadow_mask) and np.any(c.highlight_mask)):
            msg = f"contact {c.contact_id} has no shadow or no highlight to fit"
            raise JointFitError(msg)
    return [_View(c, crop_margin_m=crop_margin_m, pad_px=pad_px) for c in contacts]


def joint_fits(
    contacts: Sequence[Contact],
    classes: Sequence[str] = CLASSES,
    *,
    n_refine: int = 4,
    crop_margin_m: float = 1.0,
    pad_px: int = 8,
    shapes: Mapping[str, ShapeModel] = SHAPES,
) -> dict[str, JointFit]:
    """:func:`joint_fit` of each class in ``classes`` over the same views (prepared once)."""
    views = _prepare(contacts, crop_margin_m, pad_px)
    return {
        cls: joint_fit(contacts, cls, n_refine=n_refine, shapes=shapes, _views=views)
        for cls in classes
    }
