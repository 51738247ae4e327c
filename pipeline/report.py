"""Outputs of a survey run, written atomically.

:func:`write_outputs` writes into ``out_dir``:

``targets.csv``
    One row per fused target: ``target_id, lat, lon, decision, bel_cylinder,
    bel_sphere, bel_cone, bel_clutter, n_views``, then ``pl_*`` (plausibilities),
    ``conflict``, ``radius_m, length_m, orientation_deg, burial_m``, ``position_sigma_m``,
    ``visible_height_m`` (the object's height above the seabed from its views' shadows,
    :func:`pipeline.fuse.target_visible_height`: what the ``[fuse] min_height_m``
    evidence weighs), ``joint_fit`` (``fitted``, ``skipped: <why>`` or ``error: <what>``, see
    :func:`pipeline.fuse.fuse_targets`), ``joint_cylinder_margin_m`` and
    ``joint_round_margin_m`` (the joint fits' margins, :func:`pipeline.fuse.joint_cylinder_mass`
    and :func:`pipeline.fuse.joint_round_mass`; empty when not fitted), ``legs`` and
    ``contact_ids`` (``;``-separated), then ``evidence_<name>`` for each evidence source
    that reports something of some target (:meth:`pipeline.fuse.EvidenceSource.report`;
    none by default), ``reasons`` (why the target was decided so, in short sentences
    joined by ``;``: :func:`pipeline.review_page.decision_reasons`, e.g. the low-height
    evidence that made clutter of views called mines), and last ``first_seen`` and
    ``last_seen``: the UTC times of the target's first and last views (ISO 8601 to the
    millisecond, like ``time`` below).
``contacts.csv``
    One row per view: ``contact_id, target_id, leg, lat, lon, decision, bel_*``,
    then ``pl_*``, ``side, ping, ground_range_m, object_ground_range_m, false_alarm``,
    ``mine_log_lr`` (extraction's mine-against-seabed evidence,
    :func:`mlo.extract.contacts.mine_log_lr`; flagged below its threshold),
    ``shadow_height_m`` (the view's own height estimate from its shadow length,
    :attr:`mlo.classify.InitialEstimates.height_m`; empty for views not classified), ``seabed`` and
    ``seabed_complexity`` (the class and complexity of the seabed tile the contact lies
    in, :mod:`mlo.seabed`; empty when not characterised), ``error`` (why the
    classifier refused the contact, if it did: such a contact has no mass and no
    target), and per class
    ``<class>_hausdorff_m``, ``<class>_omega_haus``, ``<class>_omega_par``,
    ``<class>_omega_high``, ``<class>_omega_final``, ``<class>_skipped`` and the
    fitted parameters ``<class>_<param>`` (e.g. ``cylinder_length_m``), and last
    ``time`` (UTC time of the contact's ping, ISO 8601 to the millisecond,
    ``2013-09-10T15:21:03.250Z``; empty when the leg has no times) and ``file_ping``
    (the file's own ping index, as OpenSidescan ``.hits`` and SonarWiz count, at the
    contact's fractional ``ping``; ``ping`` counts the leg's pings, which start after
    any pings the reader dropped, so ``file_ping`` is usually ``ping + 1`` or more).
    Both are interpolated along the leg at ``ping`` when georeferencing.
    Contacts flagged as false alarms by extraction have no target (empty
    ``target_id``); when they were not classified their beliefs are empty and
    their decision is ``clutter`` (the extractor already called them not-mine).
``targets.geojson``
    RFC 7946 FeatureCollection of Points (``[lon, lat]``, WGS84, no ``crs``), each
    feature's ``id`` its target id, properties as in ``targets.csv`` (NaN as null);
    written by GDAL (:func:`pipeline.gis.write_geojson`).
``targets.gpkg``
    GeoPackage with the layers ``targets`` and ``contacts`` (WGS84 points, one feature
    per CSV row, ``fid`` 1..n in the CSV's order, a typed schema with text ids;
    contacts without a position have an empty geometry): :func:`pipeline.gis.write_geopackage`.
``targets.kml``
    KML 2.2 for Google Earth: a placemark per target, named by its id, coloured by
    decision (:data:`DECISION_COLOURS`), decision, beliefs, views and legs in its
    balloon, with its best snippet (``<img src="snippets/...">``, relative to the KML
    file) when it is on the review page (:func:`pipeline.gis.write_kml`).
``contacts.nc``
    NetCDF4 (h5netcdf engine), a CF-1.8 discrete-sampling-geometry point dataset
    (``featureType = "point"``, ``Conventions = "CF-1.8, ACDD-1.3"``): dimension
    ``contact`` with coordinates ``time`` (``seconds since 1970-01-01T00:00:00Z``, float64,
    NaN for unknown), ``lat`` (``degrees_north``) and ``lon`` (``degrees_east``); per
    contact the snippet, highlight and shadow masks (each ``n_rows`` x ``n_cols``, row by
    row, contact after contact along the ``pixel`` dimension: a CF contiguous ragged
    array with ``pixel_count`` per contact; :func:`read_snippets` gives one contact's),
    the mass function, geometry, ``ping`` and ``file_ping``; per target its fused mass.
    Every variable has a ``long_name`` (and
    ``units``, ``standard_name`` where they apply); global ACDD attributes ``title``,
    ``summary``, ``history`` (time and command), ``source``, ``software_version``,
    ``date_created``, ``geospatial_*`` and ``time_coverage_*``, and ``config`` (the run's
    configuration as JSON).
``survey.png``
    Tracks, swaths and targets coloured by decision.
``review.html``
    The analyst's review page (:mod:`pipeline.review_page`), one self-contained HTML
    file (pictures inline, no external address): the run's facts, the survey overview
    (the mosaic ``mosaic.tif`` when there is one, else the tracks) with the targets,
    and a section per target by mine belief (at most ``[report] review_max_targets``)
    with its beliefs, dimensions, the reasons of its decision and a picture of each
    view with its highlight, shadow and synthetic-shadow outlines. Not written when
    ``[report] review`` is false (an older page and its snippets are then removed).
``snippets/<target>_<contact>.png``
    The pictures of the page's views as PNG files
    (:func:`pipeline.review_page.snippet_file_name`), each listed in ``summary.json``'s
    ``outputs``; the placemarks of ``targets.kml`` show their target's best one.
    Snippets of an earlier run that this run did not write are removed.
``summary.json``
    The run summary (:class:`RunSummary`) with the SHA-256 of every other output.

Precision: the numbers of every table output (the CSV files and the GIS layers,
:func:`csv_rounded`, :data:`CSV_DECIMALS`) are rounded to a fixed number of decimals:
``lat``/``lon`` 8 (about 1 mm), ``ping``/``file_ping`` 2, metres (``*_m``) and degrees
(``*_deg``) 3, everything else (beliefs, plausibilities, memberships, conflict,
``mine_log_lr``) 6; times to the millisecond.

In both CSV files a text cell starting with ``=``, ``+``, ``-``, ``@``, tab,
carriage return or ``'`` is prefixed with ``'`` against formula injection
(:func:`csv_escape`, each item of the ``;``-separated ``legs`` and
``contact_ids``; undone by :func:`csv_unescape`); numbers are not.

Atomicity: everything is first written into a hidden temporary folder inside
``out_dir``; then the old ``summary.json`` is removed, every file is moved into
place with :func:`mlo.atomic.move_into_place` (atomic on one file system), and ``summary.json``
comes last. A run that crashes or is killed leaves the previous outputs (or
none): never a half-written file. ``summary.json`` is the mark of a complete set,
and its ``outputs`` hashes tell which run each file came from.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import pandas as pd
import xarray as xr

from mlo.atomic import move_into_place
from mlo.contact import CLASSES, FACTORS, Contact
from mlo.errors import MLOError
from mlo.evidence import FRAME, decide, singleton_beliefs, singleton_plausibilities
from mlo.provenance import jsonable
from pipeline import gis

__all__ = [
    "DECISION_COLOURS",
    "FRAME",
    "OUTPUT_FILES",
    "WRITERS",
    "RunSummary",
    "Track",
    "check_output_backends",
    "contacts_table",
    "csv_escape",
    "csv_rounded",
    "csv_safe",
    "csv_unescape",
    "iter_snippets",
    "read_snippets",
    "targets_table",
    "write_outputs",
]

#: Colour of each decision on the survey picture.
DECISION_COLOURS: Mapping[str, str] = MappingProxyType(
    {"cylinder": "#d62728", "sphere": "#ff7f0e", "cone": "#9467bd", "clutter": "#7f7f7f"}
)

#: Every output file, in the order they are written; summary.json is always last.
OUTPUT_FILES: tuple[str, ...] = (
    "targets.csv",
    "contacts.csv",
    "targets.geojson",
    "targets.gpkg",
    "targets.kml",
    "contacts.nc",
    "survey.png",
    "review.html",
    "summary.json",
)

_TMP_PREFIX = ".mlo-tmp-"


@dataclass
class Track:
    """A leg's navigation track for the survey picture.

    Attributes
    ----------
    leg_id : str
    lat, lon, heading : ndarray, shape (n,)
        WGS84 degrees and degrees true, subsampled along the leg.
    swath_m : float
        Largest ground range imaged on each side, metres.
    """

    leg_id: str
    lat: np.ndarray
    lon: np.ndarray
    heading: np.ndarray
    swath_m: float

    @classmethod
    def from_leg(cls, leg: xr.Dataset, *, swath_m: float, max_points: int = 400) -> Track:
        """The track of a Leg (or ground-range leg), at most ``max_points`` points."""
        n = leg.sizes["ping"]
        idx = np.unique(np.linspace(0, max(n - 1, 0), min(n, max_points)).round().astype(int))
        lat = np.asarray(leg["lat"].values, dtype=np.float64)[idx]
        lon = np.asarray(leg["lon"].values, dtype=np.float64)[idx]
        heading = np.asarray(leg["heading"].values, dtype=np.float64)[idx]
        return cls(str(leg.attrs["leg_id"]), lat, lon, heading, float(swath_m))


@dataclass
class RunSummary:
    """What a run did: legs, counts, time per stage, work skipped, failures, provenance.

    Attributes
    ----------
    legs : list of dict
        Per leg: ``leg_id``, ``path``, ``status`` (``"ok"`` or ``"failed"``),
        ``n_contacts``, ``n_false_alarms``, ``reused`` (cached stages), ``seconds``
        (per stage), ``skipped`` (reason -> count), ``error`` (None or a dict
        with ``stage``, ``type``, ``message``), ``warnings`` (messages of the
        warnings its stages issued, e.g. navigation repaired) and ``detection``
        (the area excluded per reason and the false-alarm thresholds per seabed
        class: :func:`pipeline.graph.detection_record`).
    n_contacts, n_targets : int
    stage_seconds : dict of str to float
        Seconds per stage, summed over legs for per-leg stages (so they can exceed
        the wall time when legs run in parallel).
    wall_seconds : float
    skipped : dict of str to int
        Work not done, by reason (empty tiles, class searches, cached stages, ...).
    failures : list of dict
        One per failed leg: ``leg_id``, ``path``, ``stage``, ``type``, ``message``.
    provenance : dict
        Software, version, configuration, scheduler and times of the run.
    crs : str or None
        The projected CRS used for association.
    outputs : dict of str to str
        Output file -> SHA-256 (filled in by :func:`write_outputs`).
    tracks : list of Track
        Not written to JSON; drawn on the survey picture.
    """

    legs: list[dict[str, Any]] = field(default_factory=list)
    n_contacts: int = 0
    n_targets: int = 0
    stage_seconds: dict[str, float] = field(default_factory=dict)
    wall_seconds: float = 0.0
    skipped: dict[str, int] = field(default_factory=dict)
    failures: list[dict[str, Any]] = field(default_factory=list)
    provenance: dict[str, Any] = field(default_factory=dict)
    crs: str | None = None
    outputs: dict[str, str] = field(default_factory=dict)
    tracks: list[Track] = field(default_factory=list, repr=False)

    @property
    def n_legs(self) -> int:
        """Number of legs given to the run (failed ones included)."""
        return len(self.legs)

    @property
    def n_failed(self) -> int:
        """Number of legs that failed."""
        return len(self.failures)

    @property
    def coverage(self) -> dict[str, float]:
        """Seabed area over all legs, km2: ``data`` and each exclusion reason."""
        total: dict[str, float] = {}
        for leg in self.legs:
            cov = leg.get("detection", {}).get("coverage")
            if not cov:
                continue
            total["data"] = total.get("data", 0.0) + float(cov["data_km2"])
            for reason, km2 in cov["excluded_km2"].items():
                total[reason] = total.get(reason, 0.0) + float(km2)
        return total

    @property
    def warnings(self) -> list[dict[str, str]]:
        """The legs' warnings, each as ``{"leg_id": ..., "message": ...}``."""
        return [
            {"leg_id": leg["leg_id"], "message": message}
            for leg in self.legs
            for message in leg.get("warnings", ())
        ]

    def to_dict(self) -> dict[str, Any]:
        """The JSON-able summary (tracks left out)."""
        return jsonable(
            {
                "n_legs": self.n_legs,
                "n_failed": self.n_failed,
                "n_contacts": self.n_contacts,
                "n_targets": self.n_targets,
                "wall_seconds": self.wall_seconds,
                "stage_seconds": self.stage_seconds,
                "skipped": self.skipped,
                "coverage_km2": self.coverage,
                "failures": self.failures,
                "warnings": self.warnings,
                "legs": self.legs,
                "crs": self.crs,
                "provenance": self.provenance,
                "outputs": self.outputs,
            }
        )

    def format(self) -> str:
        """A few human-readable lines: counts, reuse, skips, failures, time per stage."""
        lines = [
            f"{self.n_legs} legs ({self.n_failed} failed), {self.n_contacts} contacts, "
            f"{self.n_targets} targets in {self.wall_seconds:.1f} s"
        ]
        reused = [
            f"{leg['leg_id']} ({', '.join(leg['reused'])})" for leg in self.legs if leg["reused"]
        ]
        if reused:
            lines.append("reused from cache: " + "; ".join(reused))
        if self.skipped:
            lines.append(
                "work skipped: " + ", ".join(f"{k}: {v}" for k, v in sorted(self.skipped.items()))
            )
        cov = self.coverage
        if cov.get("total"):
            reasons = ", ".join(
                f"{k} {v:.4f}" for k, v in cov.items() if k not in ("data", "total") and v > 0
            )
            lines.append(
                f"seabed excluded: {cov['total']:.4f} of {cov['data']:.4f} km2 ({reasons})"
            )
        raised = sorted(
            {
                name
                for leg in self.legs
                for name, th in leg.get("detection", {}).get("false_alarm_thresholds", {}).items()
                if th.get("adaptive")
            }
        )
        if raised:
            lines.append(
                "false-alarm threshold set by the leg's own candidates on: " + ", ".join(raised)
            )
        lines.extend(f"warning {w['leg_id']}: {w['message']}" for w in self.warnings)
        for failure in self.failures:
            lines.append(
                f"FAILED {failure['leg_id']} at {failure['stage']}: "
                f"{failure['type']}: {failure['message']}"
            )
        if self.stage_seconds:
            lines.append(
                "seconds per stage: "
                + ", ".join(f"{k} {v:.2f}" for k, v in self.stage_seconds.items())
            )
        return "\n".join(lines)


# ----------------------------------------------------------------------------- tables


def _iso_utc(t: Any) -> str | None:
    """A time as UTC ISO 8601 to the millisecond (``2013-09-10T15:21:03.250Z``); None for NaT."""
    t = np.datetime64(t, "ns")
    if np.isnat(t):
        return None
    ms = (int(t.astype(np.int64)) + 500_000) // 1_000_000  # rounded, not truncated
    return str(np.datetime_as_string(np.datetime64(ms, "ms"), unit="ms")) + "Z"


def _contact_times(contacts: Sequence[Contact]) -> np.ndarray:
    """``Contact.time`` of each contact as ``datetime64[ns]`` (NaT when unknown)."""
    nat = np.datetime64("NaT", "ns")
    return np.array(
        [nat if c.time is None else np.datetime64(c.time, "ns") for c in contacts],
        dtype="datetime64[ns]",
    ).reshape(len(contacts))


#: Decimals of the numbers written to ``targets.csv`` and ``contacts.csv``, by column
#: name (exact) or name ending (``_m``, ``_deg``); every other float column gets
#: :data:`CSV_DEFAULT_DECIMALS`. See the module docstring.
CSV_DECIMALS: Mapping[str, int] = MappingProxyType(
    {"lat": 8, "lon": 8, "ping": 2, "file_ping": 2, "_m": 3, "_deg": 3}
)
#: Decimals of the other float columns of the CSV files (beliefs, memberships, ...).
CSV_DEFAULT_DECIMALS = 6


def _decimals(name: str) -> int:
    if name in CSV_DECIMALS:
        return CSV_DECIMALS[name]
    for ending in ("_m", "_deg"):
        if name.endswith(ending):
            return CSV_DECIMALS[ending]
    return CSV_DEFAULT_DECIMALS


def csv_rounded(table: pd.DataFrame) -> pd.DataFrame:
    """A copy of ``table`` whose float columns are rounded as :data:`CSV_DECIMALS` says.

    Text, integer and NaN cells are unchanged; ``-0.0`` becomes ``0.0``. O(cells).
    """
    out = table.copy()
    for name in out.columns:
        if pd.api.types.is_float_dtype(out[name].dtype):
            out[name] = out[name].round(_decimals(str(name))) + 0.0
    return out


def _evidence(mass: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
    """Beliefs and plausibilities of the singletons, and the decision, of one mass."""
    return singleton_beliefs(mass), singleton_plausibilities(mass), decide(mass)


def _target_of(targets: Iterable[Any]) -> dict[str, str]:
    return {cid: t.target_id for t in targets for cid in t.contact_ids}


def _fuse_options(target: Any) -> dict[str, Any]:
    """The ``[fuse]`` options of a target's fusion (its ``fuse`` provenance record) that
    :func:`pipeline.review_page.decision_reasons` needs; the defaults of
    :class:`pipeline.fuse.LowHeight` and :class:`pipeline.fuse.Truncation` when unrecorded."""
    from pipeline.fuse import LowHeight, Truncation

    recorded: dict[str, Any] = {}
    for record in getattr(target, "provenance", None) or ():
        if isinstance(record, Mapping) and record.get("stage") == "fuse":
            recorded = dict(record.get("params") or {})
    low, trunc = LowHeight(), Truncation()
    ramp = recorded.get("truncation_ramp", trunc.ramp)
    return {
        "min_height_m": recorded.get("min_height_m", low.min_height_m),
        "height_ramp_m": float(recorded.get("height_ramp_m", low.ramp_m)),
        "truncation_ramp": None if ramp is None else tuple(float(v) for v in ramp),
    }


def targets_table(
    targets: Sequence[Any],
    contacts: Sequence[Contact] = (),
    *,
    contact_rows: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """One row per target (see the module docstring for the columns).

    Parameters
    ----------
    targets : sequence of pipeline.fuse.Target
    contacts : sequence of Contact, optional
        The contacts of the run: the first and last times a target was seen
        (``first_seen``, ``last_seen``) are over its views' :attr:`Contact.time`
        (empty without them), and the ``reasons`` read their rows.
    contact_rows : DataFrame, optional, keyword-only
        :func:`contacts_table` of ``contacts`` and ``targets`` when already made
        (made here otherwise).

    Notes
    -----
    O(targets + contacts): ``reasons`` are :func:`pipeline.review_page.decision_reasons`
    of each target's row and its views' rows, with the options of its fusion.
    """
    from pipeline.review_page import decision_reasons

    time_of = dict(zip([c.contact_id for c in contacts], _contact_times(contacts), strict=True))
    if contact_rows is None:
        contact_rows = contacts_table(contacts, targets) if len(contacts) else pd.DataFrame()
    rows_of: dict[str, dict[str, Any]] = {}
    if len(contact_rows):
        rows_of = {str(r["contact_id"]): r for r in contact_rows.to_dict(orient="records")}
    rows = []
    for t in targets:
        bel, pl, decision = _evidence(np.asarray(t.mass, dtype=np.float64))
        row: dict[str, Any] = {
            "target_id": t.target_id,
            "lat": float(t.lat),
            "lon": float(t.lon),
            "decision": decision,
        }
        row.update({f"bel_{c}": float(b) for c, b in zip(FRAME, bel, strict=True)})
        row["n_views"] = len(t.contact_ids)
        row.update({f"pl_{c}": float(p) for c, p in zip(FRAME, pl, strict=True)})
        row["conflict"] = float(t.conflict)
        params = t.params or {}
        for key in ("radius_m", "length_m", "orientation_deg", "burial_m"):
            row[key] = float(params.get(key, np.nan))
        row["position_sigma_m"] = float(t.position_sigma_m)
        info = getattr(t, "info", None) or {}
        row["visible_height_m"] = float(info.get("visible_height_m", np.nan))
        joint = info.get("joint_fit", {})
        row["joint_fit"] = _joint_status(joint)
        row["joint_cylinder_margin_m"] = float(joint.get("margin_m", np.nan))
        row["joint_round_margin_m"] = float(joint.get("round_margin_m", np.nan))
        row["legs"] = ";".join(t.legs)
        row["contact_ids"] = ";".join(t.contact_ids)
        reported = (getattr(t, "info", None) or {}).get("evidence", {})
        row.update({f"evidence_{name}": value for name, value in reported.items()})
        views = [rows_of[cid] for cid in t.contact_ids if cid in rows_of]
        row["reasons"] = ";".join(decision_reasons(row, views, **_fuse_options(t)))
        seen = np.array([time_of.get(cid, np.datetime64("NaT", "ns")) for cid in t.contact_ids])
        seen = seen[~np.isnat(seen)] if seen.size else seen
        row["first_seen"] = _iso_utc(seen.min()) if seen.size else None
        row["last_seen"] = _iso_utc(seen.max()) if seen.size else None
        rows.append(row)
    columns = [
        "target_id",
        "lat",
        "lon",
        "decision",
        *(f"bel_{c}" for c in FRAME),
        "n_views",
        *(f"pl_{c}" for c in FRAME),
        "conflict",
        "radius_m",
        "length_m",
        "orientation_deg",
        "burial_m",
        "position_sigma_m",
        "visible_height_m",
        "joint_fit",
        "joint_cylinder_margin_m",
        "joint_round_margin_m",
        "legs",
        "contact_ids",
    ]
    # what evidence sources report of a target (pipeline.fuse.EvidenceSource.report)
    columns.extend(dict.fromkeys(k for row in rows for k in row if k.startswith("evidence_")))
    columns += ["reasons", "first_seen", "last_seen"]
    return pd.DataFrame(rows, columns=columns)


def _joint_status(joint: dict[str, Any]) -> str:
    """``fitted``, why a target was not jointly fitted, or its fit's error (see fuse_targets)."""
    if "error" in joint:
        return f"error: {joint['error']}"
    if "skipped" in joint:
        return f"skipped: {joint['skipped']}"
    return "fitted" if "margin_m" in joint else ""


def _shadow_height(contact: Contact) -> float:
    """A classified view's own height estimate from its shadow (NaN when not classified)."""
    if contact.mass is None or contact.estimates is None:
        return float("nan")
    return float(contact.estimates.height_m)


def _error_text(record: dict[str, str] | None) -> str:
    return "" if record is None else f"{record['type']}: {record['message']}"


def contacts_table(contacts: Sequence[Contact], targets: Sequence[Any] = ()) -> pd.DataFrame:
    """One row per contact (see the module docstring for the columns).

    Parameters
    ----------
    contacts : sequence of Contact
        Georeferenced, and classified unless flagged as false alarms.
    targets : sequence of pipeline.fuse.Target
        Gives each contact its ``target_id`` (empty when it is in no target).
    """
    target_of = _target_of(targets)
    # Per shape (the mine classes first, then any other shape model fitted): its
    # membership factors (omega_<factor>) and fitted parameters, in order of appearance.
    param_names: dict[str, list[str]] = {c: [] for c in CLASSES}
    factor_names: dict[str, list[str]] = {c: list(FACTORS) for c in CLASSES}
    for contact in contacts:
        for cls, fit in contact.fits.items():
            for names, keys in ((param_names, fit.params), (factor_names, fit.factors)):
                for key in keys:
                    if key not in names.setdefault(cls, []):
                        names[cls].append(key)
    rows = []
    for c in contacts:
        row: dict[str, Any] = {
            "contact_id": c.contact_id,
            "target_id": target_of.get(c.contact_id, ""),
            "leg": c.leg_id,
            "lat": float(c.lat),
            "lon": float(c.lon),
        }
        if c.mass is not None:
            bel, pl, decision = _evidence(np.asarray(c.mass, dtype=np.float64))
        else:
            bel = pl = np.full(len(FRAME), np.nan)
            decision = "clutter"
        row["decision"] = decision
        row.update({f"bel_{k}": float(b) for k, b in zip(FRAME, bel, strict=True)})
        row.update({f"pl_{k}": float(p) for k, p in zip(FRAME, pl, strict=True)})
        row.update(
            {
                "side": c.side,
                "ping": float(c.ping),
                "ground_range_m": float(c.ground_range_m),
                "object_ground_range_m": float(c.object_ground_range_m),
                "false_alarm": c.false_alarm or "",
                "mine_log_lr": float(c.mine_log_lr),
                "shadow_height_m": _shadow_height(c),
                "seabed": c.seabed,
                "seabed_complexity": float(c.seabed_complexity),
                "error": _error_text(c.info.get("classify_error")),
            }
        )
        for cls in param_names:
            fit = c.fits.get(cls)
            row[f"{cls}_hausdorff_m"] = np.nan if fit is None else float(fit.hausdorff_m)
            for name in factor_names[cls]:
                value = np.nan if fit is None else fit.factors.get(name, np.nan)
                row[f"{cls}_omega_{name}"] = float(value)
            row[f"{cls}_omega_final"] = np.nan if fit is None else float(fit.omega_final)
            row[f"{cls}_skipped"] = "" if fit is None or fit.skipped is None else fit.skipped
            for key in param_names[cls]:
                value = np.nan if fit is None else fit.params.get(key, np.nan)
                row[f"{cls}_{key}"] = float(value)
        row["time"] = _iso_utc(c.time if c.time is not None else np.datetime64("NaT"))
        row["file_ping"] = float(c.file_ping)
        rows.append(row)
    if rows:
        return pd.DataFrame(rows)
    columns = ["contact_id", "target_id", "leg", "lat", "lon", "decision"]
    columns += [f"bel_{k}" for k in FRAME]
    return pd.DataFrame(columns=columns)


# ----------------------------------------------------------------------------- writers


@dataclass
class _Run:
    """Everything the writers need."""

    targets: Sequence[Any]
    contacts: Sequence[Contact]
    summary: RunSummary
    targets_df: pd.DataFrame
    contacts_df: pd.DataFrame
    dpi: int
    #: The review page's targets and snippet files (None: no page, ``[report] review`` off).
    review: Any = None
    #: ``mosaic.tif`` for the page's overview (None: none, draw the tracks).
    mosaic: Path | None = None
    review_max_targets: int = 500


#: First characters that make a spreadsheet read a cell as a formula (OWASP, CSV
#: injection): ``=``, ``+``, ``-``, ``@``, tab and carriage return; and the quote that
#: escapes them, so that escaping can be undone (:func:`csv_unescape`).
_FORMULA_STARTS: tuple[str, ...] = ("=", "+", "-", "@", "\t", "\r", "'")

#: Text columns holding ``;``-separated lists: every item is escaped (a spreadsheet
#: that splits on ``;`` would otherwise see an item as a cell).
_LIST_COLUMNS: frozenset[str] = frozenset({"legs", "contact_ids"})


def csv_escape(text: str) -> str:
    """``text`` with a ``'`` in front when it starts like a spreadsheet formula.

    A cell starting with ``=``, ``+``, ``-``, ``@``, tab or carriage return is
    prefixed with a single quote (OWASP's defence against CSV formula injection: a
    leg named ``=HYPERLINK(...)`` stays text), and so is one starting with ``'``,
    which makes the escaping reversible (:func:`csv_unescape`). O(len(text)).
    """
    return "'" + text if text.startswith(_FORMULA_STARTS) else text


def csv_unescape(text: str, *, items: bool = False) -> str:
    """The text :func:`csv_escape` was given: one leading quote removed if it added one.

    With ``items=True`` each item of a ``;``-separated list (the ``legs`` and
    ``contact_ids`` columns) is unescaped. O(len(text)).
    """
    if items:
        return ";".join(csv_unescape(item) for item in text.split(";"))
    return text[1:] if text.startswith("'") and text[1:].startswith(_FORMULA_STARTS) else text


def _escape_cell(value: Any, *, items: bool) -> Any:
    if not isinstance(value, str):
        return value
    if items:
        return ";".join(csv_escape(item) for item in value.split(";"))
    return csv_escape(value)


def csv_safe(table: pd.DataFrame) -> pd.DataFrame:
    """A copy of ``table`` whose text cells are escaped with :func:`csv_escape`.

    Only ``str`` cells change (in the items of the ``;``-separated ``legs`` and
    ``contact_ids`` lists, each item); numbers, NaN and numeric columns are left
    as they are, so a negative longitude stays a number. O(cells).
    """
    out = table.copy()
    for name in out.columns:
        if out[name].dtype == object or pd.api.types.is_string_dtype(out[name].dtype):
            items = name in _LIST_COLUMNS
            out[name] = out[name].map(lambda v, items=items: _escape_cell(v, items=items))
    return out


def csv_restore(table: pd.DataFrame) -> pd.DataFrame:
    """A copy of a table read back from a CSV written with :func:`csv_safe`, unescaped.

    The inverse of :func:`csv_safe` on its ``str`` cells (:func:`csv_unescape`, per
    item in the ``legs`` and ``contact_ids`` lists). O(cells).
    """
    out = table.copy()
    for name in out.columns:
        if out[name].dtype == object or pd.api.types.is_string_dtype(out[name].dtype):
            items = name in _LIST_COLUMNS
            out[name] = out[name].map(
                lambda v, items=items: csv_unescape(v, items=items) if isinstance(v, str) else v
            )
    return out


def _write_targets_csv(run: _Run, path: Path) -> None:
    """``targets.csv``: text cells escaped against formula injection (:func:`csv_safe`)."""
    csv_safe(run.targets_df).to_csv(path, index=False)


def _write_contacts_csv(run: _Run, path: Path) -> None:
    """``contacts.csv``: text cells escaped against formula injection (:func:`csv_safe`)."""
    csv_safe(run.contacts_df).to_csv(path, index=False)


def _write_geojson(run: _Run, path: Path) -> None:
    """``targets.geojson``: RFC 7946 through GDAL (:func:`pipeline.gis.write_geojson`)."""
    gis.write_geojson(run.targets_df, path)


def _write_gpkg(run: _Run, path: Path) -> None:
    """``targets.gpkg``: targets and contacts layers (:func:`pipeline.gis.write_geopackage`)."""
    gis.write_geopackage(run.targets_df, run.contacts_df, path)


def _write_kml(run: _Run, path: Path) -> None:
    """``targets.kml``: placemarks coloured by decision (:func:`pipeline.gis.write_kml`),
    with the best snippet of each target on the review page."""
    snippets = run.review.best if run.review is not None else None
    gis.write_kml(run.targets_df, path, colours=DECISION_COLOURS, snippets=snippets)


def _write_review(run: _Run, path: Path) -> None:
    """``review.html`` and its ``snippets/*.png`` (:func:`pipeline.review_page.write_review`)."""
    from pipeline.review_page import decision_reasons_of, write_review

    write_review(
        path.parent,
        run.targets_df,
        run.contacts_df,
        run.contacts,
        summary=run.summary,
        colours=DECISION_COLOURS,
        reasons=decision_reasons_of(run.targets_df),
        plan=run.review,
        mosaic=run.mosaic,
        max_targets=run.review_max_targets,
    )


#: CF units of ``time`` in ``contacts.nc`` (float64 seconds: millisecond precision and more).
NC_TIME_UNITS = "seconds since 1970-01-01T00:00:00Z"


def _command_line() -> str:
    """The command that runs this process, as a shell would show it."""
    import sys

    if not sys.argv:
        return ""
    return " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])


def _nc_global_attrs(run: _Run, lat: np.ndarray, lon: np.ndarray, times: np.ndarray) -> dict:
    """CF-1.8 and ACDD-1.3 global attributes of ``contacts.nc``."""
    import datetime

    from mlo import __version__

    created = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    command = str(run.summary.provenance.get("command") or _command_line())
    legs = [str(leg.get("leg_id", "")) for leg in run.summary.legs]
    attrs: dict[str, Any] = {
        "Conventions": "CF-1.8, ACDD-1.3",
        "featureType": "point",
        "title": "mlo contacts: snippets, masks and masses",
        "summary": (
            "Sidescan-sonar contacts (one per view of an object in one leg) detected and "
            "classified by mlo: per contact its WGS84 position, UTC time, ping, ground-range "
            "snippet, highlight and shadow masks and Dempster-Shafer mass function over "
            "subsets of {" + ",".join(FRAME) + "}; per fused target its mass and conflict."
        ),
        "history": f"{created} {command} (mlo {__version__})".replace("  ", " "),
        "source": "sidescan sonar legs" + (f": {', '.join(legs)}" if legs else ""),
        "software": "mlo",
        "software_version": __version__,
        "date_created": created,
        "cdm_data_type": "Point",
        "frame": ",".join(FRAME),
        "mask_convention": "1 inside the region, 0 outside or padding",
        "config": json.dumps(jsonable(run.summary.provenance.get("config", {})), sort_keys=True),
    }
    good = np.isfinite(lat) & np.isfinite(lon)
    if good.any():
        attrs.update(
            geospatial_lat_min=float(lat[good].min()),
            geospatial_lat_max=float(lat[good].max()),
            geospatial_lon_min=float(lon[good].min()),
            geospatial_lon_max=float(lon[good].max()),
            geospatial_lat_units="degrees_north",
            geospatial_lon_units="degrees_east",
        )
    known = times[~np.isnat(times)]
    if known.size:
        attrs.update(
            time_coverage_start=_iso_utc(known.min()), time_coverage_end=_iso_utc(known.max())
        )
    return attrs


def _seconds_since_epoch(times: np.ndarray) -> np.ndarray:
    """``datetime64`` times as float64 seconds since 1970-01-01 UTC (NaN for NaT)."""
    times = np.asarray(times, dtype="datetime64[ns]")
    out = times.astype(np.int64).astype(np.float64) / 1e9
    out[np.isnat(times)] = np.nan
    return out


def _snippet_arrays(contacts: Sequence[Contact]) -> tuple[np.ndarray, ...]:
    """Snippets and masks of the contacts as contiguous ragged arrays, and their masses.

    Each contact's snippet (and its masks) is flattened row by row and the contacts
    follow one another along one ``pixel`` dimension (CF's contiguous ragged array:
    ``pixel_count`` per contact). Padding every snippet to the largest would cost
    contacts x the largest snippet: on a rock-outcrop survey 2,735 x 688 x 385 pixels,
    2.9 GB for 2.6 % of data, and most of the report's time in compressing the padding.
    """
    n = len(contacts)
    n_rows = np.array([c.snippet.shape[0] for c in contacts], dtype=np.int32)
    n_cols = np.array([c.snippet.shape[1] for c in contacts], dtype=np.int32)
    count = n_rows.astype(np.int64) * n_cols
    if n:
        snippet = np.concatenate([c.snippet.ravel() for c in contacts]).astype(np.float32)
        highlight = np.concatenate([c.highlight_mask.ravel() for c in contacts]).astype(np.int8)
        shadow = np.concatenate([c.shadow_mask.ravel() for c in contacts]).astype(np.int8)
    else:
        snippet = np.zeros(0, dtype=np.float32)
        highlight = np.zeros(0, dtype=np.int8)
        shadow = np.zeros(0, dtype=np.int8)
    mass = np.full((n, 16), np.nan, dtype=np.float64)
    for i, c in enumerate(contacts):
        if c.mass is not None:
            mass[i] = c.mass
    return n_rows, n_cols, count, snippet, highlight, shadow, mass


def read_snippets(ds: xr.Dataset, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One contact's snippet, highlight mask and shadow mask from a ``contacts.nc`` dataset.

    Parameters
    ----------
    ds : xarray.Dataset
        ``xr.open_dataset("contacts.nc")`` (lazily loaded: only this contact's pixels are
        read).
    index : int
        Position of the contact along the ``contact`` dimension.

    Returns
    -------
    snippet : ndarray of float32, shape (n_rows, n_cols)
    highlight, shadow : ndarray of bool, shape (n_rows, n_cols)
    """
    count = ds["pixel_count"].values.astype(np.int64)
    if not 0 <= index < count.size:
        msg = f"contact index {index} out of range for {count.size} contacts"
        raise IndexError(msg)
    start = int(count[:index].sum())
    shape = (int(ds["n_rows"].values[index]), int(ds["n_cols"].values[index]))
    return _contact_pixels(ds, start, int(count[index]), shape)


def iter_snippets(
    ds: xr.Dataset, *, block: int = 256
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Every contact's snippet, highlight and shadow mask of a ``contacts.nc``, in order.

    What :func:`read_snippets` gives for each index, read ``block`` contacts at a time
    (one slice of each ragged array per block, the offsets computed once): reading
    every contact by index costs a file read per contact and sums the counts before
    each one, quadratic in the number of contacts.
    """
    count = ds["pixel_count"].values.astype(np.int64)
    ends = np.cumsum(count)
    n_rows, n_cols = ds["n_rows"].values, ds["n_cols"].values
    for first in range(0, count.size, block):
        last = min(first + block, count.size)
        lo, hi = int(ends[first] - count[first]), int(ends[last - 1])
        arrays = [ds[name][lo:hi].values for name in ("snippet", "highlight_mask", "shadow_mask")]
        for i in range(first, last):
            shape = (int(n_rows[i]), int(n_cols[i]))
            a, b = int(ends[i] - count[i]) - lo, int(ends[i]) - lo
            snippet, highlight, shadow = (x[a:b].reshape(shape) for x in arrays)
            yield snippet, highlight == 1, shadow == 1


def _contact_pixels(
    ds: xr.Dataset, start: int, count: int, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    window = slice(start, start + count)
    snippet = ds["snippet"][window].values.reshape(shape)
    highlight = ds["highlight_mask"][window].values.reshape(shape) == 1
    shadow = ds["shadow_mask"][window].values.reshape(shape) == 1
    return snippet, highlight, shadow


def _nc_coords(
    run: _Run,
    times: np.ndarray,
    lat: np.ndarray,
    lon: np.ndarray,
    per_contact: Callable[[list[Any], Any], np.ndarray],
) -> dict[str, Any]:
    """The coordinates of ``contacts.nc``: time, position, ids and indices, subsets, targets."""
    contacts = run.contacts
    target_of = _target_of(run.targets)
    return {
        "time": (
            ("contact",),
            _seconds_since_epoch(times),
            {
                "long_name": "UTC time of the contact's ping",
                "standard_name": "time",
                "units": NC_TIME_UNITS,
                "calendar": "standard",
                "axis": "T",
            },
        ),
        "lat": (
            ("contact",),
            lat,
            {
                "long_name": "latitude of the contact (WGS84)",
                "standard_name": "latitude",
                "units": "degrees_north",
            },
        ),
        "lon": (
            ("contact",),
            lon,
            {
                "long_name": "longitude of the contact (WGS84)",
                "standard_name": "longitude",
                "units": "degrees_east",
            },
        ),
        "contact_id": (
            ("contact",),
            per_contact([c.contact_id for c in contacts], object),
            {"long_name": "contact id", "cf_role": "point_id"},
        ),
        "leg": (
            ("contact",),
            per_contact([c.leg_id for c in contacts], object),
            {"long_name": "leg id"},
        ),
        "target_id": (
            ("contact",),
            per_contact([target_of.get(c.contact_id, "") for c in contacts], object),
            {"long_name": "id of the target the contact is a view of (empty: none)"},
        ),
        "side": (
            ("contact",),
            per_contact([c.side for c in contacts], object),
            {"long_name": "sonar side (port or starboard)"},
        ),
        "ping": (
            ("contact",),
            per_contact([c.ping for c in contacts], np.float64),
            {"long_name": "fractional ping index in the leg of the highlight centroid"},
        ),
        "file_ping": (
            ("contact",),
            per_contact([c.file_ping for c in contacts], np.float64),
            {"long_name": "fractional ping index in the file (the file's own numbering)"},
        ),
        "ground_range_m": (
            ("contact",),
            per_contact([c.ground_range_m for c in contacts], np.float64),
            {"units": "m", "long_name": "ground range of the highlight centroid"},
        ),
        "object_ground_range_m": (
            ("contact",),
            per_contact([c.object_ground_range_m for c in contacts], np.float64),
            {"units": "m", "long_name": "ground range of the highlight-shadow boundary"},
        ),
        "subset": (
            ("subset",),
            np.arange(16, dtype=np.int8),
            {
                "long_name": "subset of the frame as a bitmask (bit i: "
                + ", ".join(f"{i} {c}" for i, c in enumerate(FRAME))
                + ")",
                "flag_masks": np.array([1 << i for i in range(len(FRAME))], dtype=np.int8),
                "flag_meanings": " ".join(FRAME),
            },
        ),
        "target": (
            ("target",),
            np.asarray([t.target_id for t in run.targets], dtype=object).reshape(-1),
            {"long_name": "target id"},
        ),
    }


def _contacts_dataset(run: _Run) -> xr.Dataset:
    """``contacts.nc`` as a CF-1.8 discrete-sampling-geometry point dataset (ACDD-1.3).

    Dimension ``contact`` is the point (observation) dimension, with coordinates
    ``time``, ``lat`` and ``lon``; every variable has a ``long_name`` (``units`` and
    ``standard_name`` where they apply). The target variables share no dimension
    with the contacts (``target``).
    """
    contacts = run.contacts
    n = len(contacts)
    n_rows, n_cols, count, snippet, highlight, shadow, mass = _snippet_arrays(contacts)

    def per_contact(values: list[Any], dtype: Any) -> np.ndarray:
        return np.asarray(values, dtype=dtype).reshape(n)

    lat = per_contact([c.lat for c in contacts], np.float64)
    lon = per_contact([c.lon for c in contacts], np.float64)
    times = _contact_times(contacts)
    mask_attrs = {"flag_values": np.array([0, 1], dtype=np.int8), "flag_meanings": "outside inside"}
    geometry_attrs = {
        "altitude_m": {"long_name": "sonar altitude above the seabed at the contact", "units": "m"},
        "range0_m": {"long_name": "ground range of snippet column 0", "units": "m"},
        "pixel_along_m": {"long_name": "snippet pixel size along track", "units": "m"},
        "pixel_across_m": {"long_name": "snippet pixel size across track", "units": "m"},
        "heading_deg": {
            "long_name": "vehicle heading at the contact",
            "standard_name": "platform_orientation",
            "units": "degree",
        },
    }
    geometry = {
        key: (
            ("contact",),
            per_contact([getattr(c.geometry, key) for c in contacts], np.float64),
            attrs,
        )
        for key, attrs in geometry_attrs.items()
    }
    ds = xr.Dataset(
        {
            "snippet": (
                ("pixel",),
                snippet,
                {
                    "long_name": "normalised ground-range intensity around the contact, "
                    "each contact's n_rows x n_cols snippet row by row, contact after "
                    "contact (contiguous ragged array, pixel_count per contact)",
                    "units": "1",
                },
            ),
            "highlight_mask": (
                ("pixel",),
                highlight,
                {"long_name": "highlight region of the snippet (as snippet)", **mask_attrs},
            ),
            "shadow_mask": (
                ("pixel",),
                shadow,
                {"long_name": "shadow region of the snippet (as snippet)", **mask_attrs},
            ),
            "pixel_count": (
                ("contact",),
                count,
                {
                    "long_name": "number of snippet pixels of the contact (n_rows x n_cols)",
                    "sample_dimension": "pixel",
                },
            ),
            "mass": (
                ("contact", "subset"),
                mass,
                {
                    "long_name": "mass function over bitmask subsets of " + ",".join(FRAME),
                    "units": "1",
                },
            ),
            "n_rows": (("contact",), n_rows, {"long_name": "snippet rows (pings) used"}),
            "n_cols": (("contact",), n_cols, {"long_name": "snippet columns (ground ranges) used"}),
            "row0": (
                ("contact",),
                per_contact([c.row0 for c in contacts], np.int64),
                {"long_name": "ping index in the leg of snippet row 0"},
            ),
            **geometry,
            "target_mass": (
                ("target", "subset"),
                np.asarray([t.mass for t in run.targets], dtype=np.float64).reshape(-1, 16),
                {"long_name": "fused mass function of the target", "units": "1"},
            ),
            "target_conflict": (
                ("target",),
                np.asarray([t.conflict for t in run.targets], dtype=np.float64),
                {"long_name": "conflict of the target's fusion (mass of the empty set)"},
            ),
        },
        coords=_nc_coords(run, times, lat, lon, per_contact),
        attrs=_nc_global_attrs(run, lat, lon, times),
    )
    return ds


def _write_contacts_nc(run: _Run, path: Path) -> None:
    ds = _contacts_dataset(run)
    # Byte shuffle before gzip level 1: on the rock-outcrop survey's 18.9 M pixels 1.1 s and
    # 32.7 MB, against 2.6 s and 50.9 MB with gzip level 4 alone (speckle compresses badly
    # byte by byte; its exponent bytes, shuffled together, compress well).
    encoding: dict[str, dict[str, Any]] = {
        name: {
            "compression": "gzip",
            "compression_opts": 1,
            "shuffle": True,
            "chunksizes": (1 << 18,),
        }
        for name in ("snippet", "highlight_mask", "shadow_mask")
        if ds[name].size
    }
    for name, enc in encoding.items():
        enc["chunksizes"] = (min(enc["chunksizes"][0], ds[name].size),)
    encoding["time"] = {"_FillValue": np.nan}
    ds.to_netcdf(path, engine="h5netcdf", encoding=encoding, invalid_netcdf=False)


def _swath_polygon(track: Track) -> tuple[np.ndarray, np.ndarray]:
    """Lon/lat of the swath outline: starboard edge forward, port edge back."""
    from pyproj import Geod

    geod = Geod(ellps="WGS84")
    dist = np.full(track.lon.shape, track.swath_m)
    slon, slat, _ = geod.fwd(track.lon, track.lat, track.heading + 90.0, dist)
    plon, plat, _ = geod.fwd(track.lon, track.lat, track.heading - 90.0, dist)
    return np.concatenate([slon, plon[::-1]]), np.concatenate([slat, plat[::-1]])


def _figure_size(polygons: list, targets: pd.DataFrame) -> tuple[float, float]:
    """8 inches wide, as tall as the survey's shape asks (4 to 11 inches)."""
    lon = np.concatenate([p[1] for p in polygons] + [targets["lon"].to_numpy(dtype=float)])
    lat = np.concatenate([p[2] for p in polygons] + [targets["lat"].to_numpy(dtype=float)])
    good = np.isfinite(lon) & np.isfinite(lat)
    if good.sum() < 2:
        return (8.0, 8.0)
    lon, lat = lon[good], lat[good]
    width = np.ptp(lon) * math.cos(math.radians(float(np.mean(lat))))
    height = np.ptp(lat)
    ratio = height / width if width > 0 else 1.0
    return (8.0, float(np.clip(7.0 * ratio + 1.2, 4.0, 11.0)))


def _write_png(run: _Run, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    polygons = [(t, *_swath_polygon(t)) for t in run.summary.tracks if t.lon.size]
    fig = Figure(figsize=_figure_size(polygons, run.targets_df), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    lats: list[np.ndarray] = []
    for i, (track, xs, ys) in enumerate(polygons):
        ax.fill(xs, ys, color="#1f77b4", alpha=0.12, linewidth=0, label="swath" if i == 0 else None)
        ax.plot(track.lon, track.lat, color="#1f77b4", lw=1.0, label="track" if i == 0 else None)
        ax.annotate(track.leg_id, (track.lon[0], track.lat[0]), fontsize=7, color="#1f77b4")
        lats.append(track.lat)
    df = run.targets_df
    for decision, colour in DECISION_COLOURS.items():
        sel = df[df["decision"] == decision]
        if len(sel):
            ax.scatter(
                sel["lon"],
                sel["lat"],
                s=20 + 15 * sel["n_views"].to_numpy(dtype=float),
                c=colour,
                edgecolors="black",
                linewidths=0.5,
                label=f"{decision} ({len(sel)})",
                zorder=3,
            )
    lats.append(df["lat"].to_numpy(dtype=float))
    all_lat = np.concatenate(lats) if lats else np.array([])
    all_lat = all_lat[np.isfinite(all_lat)]
    if all_lat.size:
        # equal metres on both axes near the survey's latitude
        ax.set_aspect(1.0 / math.cos(math.radians(float(np.mean(all_lat)))))
    ax.set_xlabel("longitude (degrees east)")
    ax.set_ylabel("latitude (degrees north)")
    ax.ticklabel_format(useOffset=False)
    s = run.summary
    ax.set_title(
        f"{s.n_legs} legs, {s.n_contacts} contacts, {s.n_targets} targets "
        "(marker size: number of views)"
    )
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=8)
    ax.grid(True, lw=0.3)
    fig.savefig(path, dpi=run.dpi)


def _write_summary(run: _Run, path: Path) -> None:
    path.write_text(json.dumps(run.summary.to_dict(), indent=2, allow_nan=False))


#: Output file -> writer(run, path); summary.json must stay last.
WRITERS: dict[str, Callable[[_Run, Path], None]] = {
    "targets.csv": _write_targets_csv,
    "contacts.csv": _write_contacts_csv,
    "targets.geojson": _write_geojson,
    "targets.gpkg": _write_gpkg,
    "targets.kml": _write_kml,
    "contacts.nc": _write_contacts_nc,
    "survey.png": _write_png,
    "review.html": _write_review,
    "summary.json": _write_summary,
}


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale_temporaries(out_dir: Path) -> None:
    """Remove temporary folders left by runs that were killed while writing."""
    for tmp in out_dir.glob(_TMP_PREFIX + "*"):
        pid_text = tmp.name[len(_TMP_PREFIX) :].split("-", 1)[0]
        if not pid_text.isdigit() or not _pid_alive(int(pid_text)) or int(pid_text) == os.getpid():
            shutil.rmtree(tmp, ignore_errors=True)


def check_output_backends() -> None:
    """Fail before a run, not after it, when an output cannot be written.

    Raises
    ------
    MLOError
        When the NetCDF4 writer of ``contacts.nc`` (h5netcdf, which writes through
        h5py) is not installed.
    """
    import importlib.util

    missing = [m for m in ("h5netcdf", "h5py") if importlib.util.find_spec(m) is None]
    if missing:
        msg = (
            f"contacts.nc is written with h5netcdf through h5py; not installed: {missing} "
            f"(pip install {' '.join(missing)})"
        )
        raise MLOError(msg)


def _report_options(
    summary: RunSummary, review: bool | None, review_max_targets: int | None
) -> tuple[bool, int, bool]:
    """``review``, ``review_max_targets`` and ``mosaic`` of the run: the arguments when
    given, else the run's ``[report]`` configuration recorded in ``summary.provenance``
    (validated by :class:`pipeline.config.ReportConfig`), else its defaults."""
    import dataclasses

    from pipeline.config import ReportConfig

    recorded = (summary.provenance.get("config") or {}).get("report") or {}
    known = {f.name for f in dataclasses.fields(ReportConfig)}
    options = ReportConfig(**{k: v for k, v in recorded.items() if k in known})
    return (
        options.review if review is None else bool(review),
        options.review_max_targets if review_max_targets is None else int(review_max_targets),
        options.mosaic,
    )


def _remove_stale_review(out_dir: Path, keep: set[str]) -> None:
    """Snippets of earlier runs not written by this one (and the page when ``keep`` lacks it)."""
    from pipeline.review_page import REVIEW_FILE, SNIPPET_DIR

    if REVIEW_FILE not in keep:
        with contextlib.suppress(FileNotFoundError):
            (out_dir / REVIEW_FILE).unlink()
    folder = out_dir / SNIPPET_DIR
    if not folder.is_dir():
        return
    for old in folder.glob("*.png"):
        if f"{SNIPPET_DIR}/{old.name}" not in keep:
            with contextlib.suppress(OSError):
                old.unlink()
    with contextlib.suppress(OSError):
        folder.rmdir()  # only when empty


def write_outputs(
    out_dir: str | Path,
    targets: Sequence[Any],
    contacts: Sequence[Contact],
    summary: RunSummary,
    *,
    dpi: int = 120,
    review: bool | None = None,
    review_max_targets: int | None = None,
) -> dict[str, Path]:
    """Write every output of a run into ``out_dir``, atomically.

    In ``targets.csv`` and ``contacts.csv`` every text cell that starts like a
    spreadsheet formula (``=``, ``+``, ``-``, ``@``, tab, carriage return) or with
    ``'`` gets a ``'`` in front (:func:`csv_escape`, OWASP's defence against CSV
    injection; each item of the ``;``-separated ``legs`` and ``contact_ids``), so
    an input named ``=HYPERLINK(...).xtf`` is shown, not run; numeric cells are
    never changed (``-68.8`` stays a number). Readers undo it with
    :func:`csv_unescape`. The other outputs hold the text as it is.

    Parameters
    ----------
    out_dir : str or Path
        Created if needed. Other files in it (cache, legs, the mosaics) are left
        alone; ``mosaic.tif``, written before, is the review page's overview.
    targets : sequence of pipeline.fuse.Target
    contacts : sequence of Contact
        Every contact of every leg that completed, georeferenced.
    summary : RunSummary
        Its ``outputs`` is filled in with each file's SHA-256.
    dpi : int, default 120
        Resolution of ``survey.png``.
    review : bool, optional
        Write ``review.html`` and ``snippets/``; None: as the run's ``[report] review``
        recorded in ``summary.provenance["config"]`` says (default true).
    review_max_targets : int, optional
        Most targets on the review page; None: the recorded ``[report]
        review_max_targets`` (default 500).

    Returns
    -------
    dict of str to Path
        Output name -> final path, for every file of :data:`OUTPUT_FILES` written
        (``review.html`` only with ``review``) and every snippet
        (``snippets/<name>.png``).
    """
    from pipeline.review_page import REVIEW_FILE, SNIPPET_DIR, plan_review

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    _remove_stale_temporaries(out_dir)
    review, max_targets, mosaic_on = _report_options(summary, review, review_max_targets)
    contacts_df = contacts_table(contacts, targets)
    # rounded once, so that every output holds the same numbers as the CSV files
    targets_df = csv_rounded(targets_table(targets, contacts, contact_rows=contacts_df))
    contacts_df = csv_rounded(contacts_df)
    plan = plan_review(targets_df, contacts_df, max_targets=max_targets) if review else None
    mosaic = out_dir / "mosaic.tif"
    run = _Run(
        targets,
        contacts,
        summary,
        targets_df,
        contacts_df,
        dpi,
        review=plan,
        mosaic=mosaic if mosaic_on and mosaic.is_file() else None,
        review_max_targets=max_targets,
    )
    tmp = Path(tempfile.mkdtemp(prefix=f"{_TMP_PREFIX}{os.getpid()}-", dir=out_dir))
    try:
        staged: dict[str, Path] = {}
        for name, writer in WRITERS.items():
            if name == "summary.json" or (name == REVIEW_FILE and not review):
                continue
            writer(run, tmp / name)
            staged[name] = tmp / name
        # the review page's snippets, written beside it
        for png in sorted((tmp / SNIPPET_DIR).glob("*.png")):
            staged[f"{SNIPPET_DIR}/{png.name}"] = png
        summary.outputs = {name: _sha256(p) for name, p in staged.items()}
        WRITERS["summary.json"](run, tmp / "summary.json")
        staged["summary.json"] = tmp / "summary.json"
        # Commit: withdraw the old completeness mark, move files in, mark complete.
        with contextlib.suppress(FileNotFoundError):
            (out_dir / "summary.json").unlink()
        final = {}
        snippets = [name for name in staged if name.startswith(f"{SNIPPET_DIR}/")]
        if snippets:
            (out_dir / SNIPPET_DIR).mkdir(exist_ok=True)
        for name in [*snippets, *(n for n in OUTPUT_FILES if n in staged)]:
            if name == "summary.json":  # last: the page and snippets of before go first
                _remove_stale_review(out_dir, set(staged))
            move_into_place(staged[name], out_dir / name)
            final[name] = out_dir / name
        return final
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
