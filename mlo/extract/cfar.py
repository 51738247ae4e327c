"""False-alarm control from each leg's own candidates, per seabed class (the CFAR principle).

Extraction judges each contact by a mine-against-seabed log-likelihood ratio
(:func:`mlo.extract.contacts.mine_log_lr`) and flags those under a fixed floor
(``min_log_lr``). A floor fitted on one simulator's seabeds does not transfer: a rock
outcrop or a field of sand waves makes hundreds of candidates per km2 whose ratios lie
well above it. A constant-false-alarm-rate detector sets its threshold from the
background's own statistics instead; here the background is the leg's population of
candidates on one seabed class, nearly all of which are seabed texture (mines are a
handful per km2 at most):

1. per seabed class, the log-LRs of the contacts the evidence test decides (those not
   flagged for size or position) are fitted by a normal law, robustly: the median, and
   the upper half's spread ``(Q75 - Q50) / 0.674`` (the upper tail is what the threshold
   cuts; a quarter of the population may be mines before this moves);
2. the user's rate ``r`` (false alarms per km2 of that seabed) over the class's area
   ``A`` gives the fraction of the ``N`` texture candidates allowed through,
   ``p = min(r A / N, 1/2)``, and the threshold is the law's ``1 - p`` quantile;
3. the threshold is never below the floor: where the seabed makes few candidates
   (``r A`` of them or fewer, or under ``min_population``, too few to fit) the floor
   alone decides, so plain seabed keeps every faint mine it had.

The rate is an upper bound on texture contacts passed to classification, not on mine
calls: most of those are then decided clutter by the classifier and by fusion.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy.special import ndtr, ndtri

from mlo.contact import Contact

__all__ = [
    "CFAR_DEFAULTS",
    "CFAR_KEYS",
    "apply_cfar",
    "evidence_thresholds",
    "validate_cfar_params",
]

#: Defaults of :func:`apply_cfar`.
CFAR_DEFAULTS: Mapping[str, Any] = {
    "false_alarms_per_km2": 300.0,
    "false_alarms_by_seabed": {},
    "cfar_min_population": 30,
    "cfar_max_objects_per_km2": 2000.0,
}
#: The keywords of :func:`apply_cfar`, which are also ``[detect]`` configuration keys.
CFAR_KEYS: tuple[str, ...] = (
    "false_alarms_per_km2",
    "false_alarms_by_seabed",
    "cfar_min_population",
    "cfar_max_objects_per_km2",
)
_Z75 = 0.6744897501960817  # the standard normal's 75th percentile


def validate_cfar_params(
    *,
    false_alarms_per_km2: float | None = 300.0,
    false_alarms_by_seabed: Mapping[str, float] | None = None,
    cfar_min_population: int = 30,
    cfar_max_objects_per_km2: float | None = 2000.0,
) -> None:
    """Check :func:`apply_cfar`'s parameters before any data is read.

    Raises
    ------
    ValueError
        Naming the bad value and the valid range.
    """
    rates = {
        "false_alarms_per_km2": false_alarms_per_km2,
        "cfar_max_objects_per_km2": cfar_max_objects_per_km2,
    }
    for name, value in dict(false_alarms_by_seabed or {}).items():
        if not isinstance(name, str):
            msg = f"false_alarms_by_seabed: keys must be seabed class names, got {name!r}"
            raise ValueError(msg)
        rates[f"false_alarms_by_seabed[{name!r}]"] = value
    for name, value in rates.items():
        if value is None and name in ("false_alarms_per_km2", "cfar_max_objects_per_km2"):
            continue
        number = isinstance(value, int | float) and not isinstance(value, bool)
        if not (number and np.isfinite(value) and 0.0 < float(value) <= 1e6):
            msg = f"{name} must be a number in (0, 1e6] per km2 (or None: off), got {value!r}"
            raise ValueError(msg)
    n = cfar_min_population
    integer = isinstance(n, int | np.integer) and not isinstance(n, bool)
    if not (integer and 3 <= n <= 10**6):
        msg = f"cfar_min_population must be an integer in [3, 1e6], got {n!r}"
        raise ValueError(msg)


def evidence_thresholds(
    log_lr: np.ndarray,
    groups: Sequence[str],
    area_km2: Mapping[str, float],
    *,
    floor: float,
    rate_per_km2: Mapping[str, float | None],
    min_population: int = 30,
    max_objects_per_km2: float | None = None,
) -> dict[str, dict[str, Any]]:
    """The log-LR threshold of each group (seabed class) from its own population.

    Parameters
    ----------
    log_lr : ndarray, shape (n,)
        The decided contacts' log-likelihood ratios (finite).
    groups : sequence of str, length n
        Each contact's group (its seabed class).
    area_km2 : mapping of str to float
        Each group's seabed area in the leg, km2 (a group absent here has area 0).
    floor : float
        The fixed threshold (``min_log_lr``); no threshold is set below it.
    rate_per_km2 : mapping of str to float or None
        The false-alarm rate allowed in each group; None (or a missing group): no
        adaptive threshold there.
    min_population : int, default 30
        Fewest contacts for a fit.
    max_objects_per_km2 : float or None, default None
        A bound on the density of real objects (mines and clutter). The clipping of
        :func:`_texture_law` sets aside as objects however much of the upper tail
        does not fit the texture's core; on rock that tail is the texture's own (heavy
        tailed), and the normal law underestimates it. With a bound ``D``, at most
        ``D A`` candidates are taken for objects: the threshold is raised, if need
        be, to let only the top ``r A + D A`` through. None: no bound.

    Returns
    -------
    dict of str to dict
        Per group: ``n``, ``n_texture`` (the part fitted as texture), ``area_km2``,
        ``rate_per_km2``, ``median``, ``scale``, ``p_pass`` (the fraction of the
        texture law let through), ``threshold`` (at least ``floor``) and ``adaptive``
        (whether the law set it). Computed in O(n log n).
    """
    log_lr = np.asarray(log_lr, dtype=np.float64)
    names = np.asarray(list(groups), dtype=object)
    out: dict[str, dict[str, Any]] = {}
    for group in sorted({str(g) for g in names}):
        x = log_lr[names == group]
        area = float(area_km2.get(group, 0.0))
        rate = rate_per_km2.get(group)
        record: dict[str, Any] = {
            "n": int(x.size),
            "area_km2": area,
            "rate_per_km2": rate,
            "median": float("nan"),
            "scale": float("nan"),
            "p_pass": 1.0,
            "threshold": float(floor),
            "adaptive": False,
        }
        if x.size:
            record["median"], record["scale"], record["n_texture"] = _texture_law(x)
        allowed = None if rate is None else float(rate) * area
        n_texture = record.get("n_texture", 0)
        if allowed is not None and n_texture >= min_population and n_texture > allowed:
            p = min(allowed / n_texture, 0.5)
            law = record["median"] + record["scale"] * float(ndtri(1.0 - p))
            record["p_pass"] = float(p)
            if max_objects_per_km2 is not None:
                keep = int(np.ceil(allowed + float(max_objects_per_km2) * area))
                if keep < x.size:
                    law = max(law, float(np.sort(x)[::-1][keep]))
            if law > floor:
                record["threshold"] = float(law)
                record["adaptive"] = True
        out[group] = record
    return out


def _texture_law(x: np.ndarray, *, clip: float = 2.0, n_iter: int = 20) -> tuple[float, float, int]:
    """Median, spread and size of the texture part of a population of log-LRs.

    The spread is read from the lower half, ``(Q50 - Q25) / 0.674`` (the objects,
    if any, lie in the upper tail), and values above ``median + clip * spread`` are
    set aside and the law refitted until nothing more is (at most ``n_iter`` times):
    on a dense minefield a third of the candidates may be objects, which would
    otherwise raise the median and the threshold with it.
    """
    keep = np.sort(x)
    q50 = scale = float("nan")
    # Once clipped, the kept part is the law cut at its Phi(clip) quantile: its
    # quantiles at p / Phi(clip) are the law's at p (else the fit drifts down).
    kept_fraction = 1.0
    for _ in range(n_iter):
        levels = np.array([0.25, 0.5]) / kept_fraction
        q25, q50 = (float(v) for v in np.quantile(keep, levels))
        scale = max(q50 - q25, 0.0) / _Z75
        n = int(np.searchsorted(keep, q50 + clip * scale, side="right"))
        if n == keep.size or n < 3:
            break
        keep = keep[:n]
        kept_fraction = float(ndtr(clip))
    return q50, scale, int(keep.size)


def _decided(contact: Contact) -> bool:
    """Whether the contact's fate rests on the evidence test (no size or position flag)."""
    if not np.isfinite(contact.mine_log_lr):
        return False
    reasons = contact.info.get("extract", {}).get("sizes", {}).get("reasons")
    if reasons is None:  # not judged by extraction's rules (a stand-in stage)
        return contact.false_alarm is None
    return set(reasons) <= {"evidence"}


def apply_cfar(
    contacts: Sequence[Contact],
    area_km2: Mapping[str, float],
    *,
    floor: float,
    false_alarms_per_km2: float | None = 300.0,
    false_alarms_by_seabed: Mapping[str, float] | None = None,
    cfar_min_population: int = 30,
    cfar_max_objects_per_km2: float | None = 2000.0,
) -> dict[str, Any]:
    """Flag, in place, the contacts under their seabed class's adaptive threshold.

    Parameters
    ----------
    contacts : sequence of Contact
        One leg's contacts after extraction; each one's group is ``contact.seabed``
        (``""``: one group for the leg).
    area_km2 : mapping of str to float
        Seabed area of each class in the leg, km2 (usable seabed: after the coverage
        exclusions).
    floor : float
        Extraction's fixed threshold (``min_log_lr``).
    false_alarms_per_km2 : float or None, default 300
        Texture contacts per km2 of seabed allowed through (None: off, the floor alone).
    false_alarms_by_seabed : mapping of str to float, optional
        The rate for particular seabed classes (e.g. ``{"rough": 30}``).
    cfar_min_population : int, default 30
        Fewest texture contacts of a class for its own threshold.
    cfar_max_objects_per_km2 : float or None, default 2000
        A bound on the density of real objects (``max_objects_per_km2`` of
        :func:`evidence_thresholds`); None: none. 2000 is above the densest survey
        the project simulates (the built-in survey puts about 1,450 objects per km2
        of one leg's swath); on the calibration families it cut fused false mine calls
        from 135 to 89 per km2 with the same mines called (``docs/calibration.md``).

    Returns
    -------
    dict
        ``thresholds`` (:func:`evidence_thresholds`'s records), ``flagged`` (contacts
        flagged here, per class) and ``params``.
    """
    params = {
        "false_alarms_per_km2": false_alarms_per_km2,
        "false_alarms_by_seabed": dict(false_alarms_by_seabed or {}),
        "cfar_min_population": cfar_min_population,
        "cfar_max_objects_per_km2": cfar_max_objects_per_km2,
    }
    validate_cfar_params(**params)
    decided = [c for c in contacts if _decided(c)]
    groups = [c.seabed for c in decided]
    rates = {g: params["false_alarms_by_seabed"].get(g, false_alarms_per_km2) for g in set(groups)}
    thresholds = evidence_thresholds(
        np.array([c.mine_log_lr for c in decided]),
        groups,
        area_km2,
        floor=floor,
        rate_per_km2=rates,
        min_population=cfar_min_population,
        max_objects_per_km2=cfar_max_objects_per_km2,
    )
    flagged: dict[str, int] = {}
    for c in decided:
        record = thresholds[c.seabed]
        if c.false_alarm is None and record["adaptive"] and c.mine_log_lr < record["threshold"]:
            where = f"{c.seabed} seabed" if c.seabed else "this leg's seabed"
            c.false_alarm = (
                f"mine evidence under the leg's own false-alarm threshold for {where}: log "
                f"likelihood ratio {c.mine_log_lr:.2f} < {record['threshold']:.2f} "
                f"({record['n']} candidates on {record['area_km2']:.4f} km2, "
                f"{record['rate_per_km2']:g} false alarms per km2 allowed)"
            )
            flagged[c.seabed] = flagged.get(c.seabed, 0) + 1
    return {"thresholds": thresholds, "flagged": flagged, "params": params}
