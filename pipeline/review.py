"""The analyst's review of a run's targets (``review.csv``), carried across re-runs.

Format
------
``review.csv`` is a CSV with a header and one row per reviewed target:

``target_id``
    The target of ``targets.csv`` the row is about; empty when the row matches no
    target of the latest run (``status`` ``unmatched``).
``lat``, ``lon``
    Its position, degrees WGS 84 (required, finite): the key rows are matched by
    when target ids change between runs.
``label``
    One of :data:`LABELS`: ``accepted`` (the tool's decision is right),
    ``rejected`` (not a mine-like object, or no object at all: clutter or a false
    alarm), ``reclassed`` (an object of class ``analyst_class``).
``analyst_class``
    One of :data:`mlo.evidence.FRAME` (``cylinder``, ``sphere``, ``cone``,
    ``clutter``): required for ``reclassed``; for ``rejected`` empty or
    ``clutter``; for ``accepted`` empty, or the class that was accepted (filled in
    by :func:`pin_accepted` when the review is carried over, so that an accepted
    label keeps meaning the decision the analyst saw, not whatever a later run
    decides).
``note``, ``reviewed_at``
    Free text and the time of the review (ISO 8601 by convention); kept as they are.
``status``
    Written by :func:`carry_over`: ``matched`` or ``unmatched``; optional on read.

Other columns are kept. Text cells are written escaped against spreadsheet
formula injection like ``targets.csv`` (:func:`pipeline.report.csv_safe`).

Carry-over
----------
``mlo run`` re-labels the new targets from the review of an earlier run in the
same folder (``OUT/review.csv``) or from ``--review FILE``: each review row is
matched to the nearest new target within :data:`GATE_M` metres, one-to-one,
nearest pairs first (:func:`carry_over`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd
import pyproj
from scipy.spatial import cKDTree

from mlo.atomic import atomic_write
from mlo.errors import MLOError
from mlo.evidence import FRAME
from mlo.geo import survey_crs
from pipeline.report import csv_restore, csv_safe

__all__ = [
    "COLUMNS",
    "GATE_M",
    "LABELS",
    "REVIEW_FILE",
    "ReviewError",
    "analyst_truth",
    "carry_over",
    "pin_accepted",
    "read_review",
    "validate_review",
    "write_review",
]

#: Columns of ``review.csv``, in the order they are written (``status`` last).
COLUMNS: tuple[str, ...] = (
    "target_id",
    "lat",
    "lon",
    "label",
    "analyst_class",
    "note",
    "reviewed_at",
    "status",
)

#: Columns a review file must have.
REQUIRED: tuple[str, ...] = ("target_id", "lat", "lon", "label")

#: The analyst's labels.
LABELS: tuple[str, ...] = ("accepted", "rejected", "reclassed")

#: Default matching gate of :func:`carry_over`, metres: a re-run moves a target by
#: well under its localisation error (about 1 m median), while distinct targets of a
#: survey are rarely closer than a few metres.
GATE_M = 3.0

#: Name of the review file in a run's output folder.
REVIEW_FILE = "review.csv"

_TEXT = ("target_id", "label", "analyst_class", "note", "reviewed_at", "status")


class ReviewError(MLOError):
    """A review file is unreadable or has a row that is not a valid review."""


def _text(value: object) -> str:
    """A cell as stripped text; NaN and None as ''."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return str(value).strip()


def validate_review(review: pd.DataFrame, *, path: str | Path | None = None) -> pd.DataFrame:
    """Check a review table and return it normalised (columns of :data:`COLUMNS` first).

    Parameters
    ----------
    review : DataFrame
        Rows as in ``review.csv``.
    path : path-like, optional
        The file, named in the errors.

    Returns
    -------
    DataFrame
        Text columns as ``str`` ('' for empty), ``lat``/``lon`` as float, labels and
        classes lower-case.

    Raises
    ------
    ReviewError
        A missing column, or the first bad row, named by its number (1 = the first
        row after the header) and target id: an unknown label, a ``reclassed`` row
        without a valid ``analyst_class``, a class outside the frame, a ``rejected``
        row with a mine class, or a non-finite position.
    """
    missing = [c for c in REQUIRED if c not in review.columns]
    if missing:
        msg = f"missing column(s) {missing}; a review has columns {list(COLUMNS)}"
        raise ReviewError(msg, path=path)
    out = review.copy()
    for name in COLUMNS:
        if name not in out.columns:
            out[name] = ""
    for name in _TEXT:
        out[name] = out[name].map(_text).astype(object)
    out["label"] = out["label"].str.lower()
    out["analyst_class"] = out["analyst_class"].str.lower()
    lat = pd.to_numeric(out["lat"], errors="coerce").to_numpy(dtype=np.float64)
    lon = pd.to_numeric(out["lon"], errors="coerce").to_numpy(dtype=np.float64)
    for i, row in enumerate(out.itertuples(index=False)):
        where = f"row {i + 1} (target {row.target_id or '-'})"
        problem = None
        if row.label not in LABELS:
            problem = f"unknown label {row.label!r}; valid: {list(LABELS)}"
        elif row.analyst_class and row.analyst_class not in FRAME:
            problem = f"unknown analyst_class {row.analyst_class!r}; valid: {list(FRAME)}"
        elif row.label == "reclassed" and not row.analyst_class:
            problem = f"label 'reclassed' needs an analyst_class, one of {list(FRAME)}"
        elif row.label == "rejected" and row.analyst_class not in ("", "clutter"):
            problem = (
                f"label 'rejected' means clutter, but analyst_class is {row.analyst_class!r} "
                "(use 'reclassed' for an object of another class)"
            )
        elif not (math.isfinite(lat[i]) and math.isfinite(lon[i])):
            problem = f"no finite position (lat {row.lat!r}, lon {row.lon!r})"
        elif not (-90.0 <= lat[i] <= 90.0):
            problem = f"latitude {lat[i]!r} outside [-90, 90]"
        if problem is not None:
            msg = f"{where}: {problem}"
            raise ReviewError(msg, path=path)
    out["lat"], out["lon"] = lat, lon
    extra = [c for c in out.columns if c not in COLUMNS]
    return out[[*COLUMNS, *extra]].reset_index(drop=True)


def read_review(path: str | Path) -> pd.DataFrame:
    """Read and check a ``review.csv`` (:func:`validate_review`).

    Raises
    ------
    ReviewError
        The file is missing or unreadable, or not a valid review.
    """
    path = Path(path)
    if not path.is_file():
        msg = "no such review file"
        raise ReviewError(msg, path=path)
    try:
        table = pd.read_csv(path, dtype=str, keep_default_na=False)
    except pd.errors.EmptyDataError:
        table = pd.DataFrame(columns=list(COLUMNS))
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        msg = f"cannot read review CSV: {exc}"
        raise ReviewError(msg, path=path) from exc
    return validate_review(csv_restore(table), path=path)


def write_review(review: pd.DataFrame, path: str | Path) -> Path:
    """Write a review table to ``path`` atomically (text cells escaped: ``csv_safe``)."""
    path = Path(path)
    with atomic_write(path, "w") as fh:
        csv_safe(review).to_csv(fh, index=False)
    return path


def pin_accepted(review: pd.DataFrame, targets_df: pd.DataFrame) -> pd.DataFrame:
    """Fill the ``analyst_class`` of accepted rows with the decision they accepted.

    Parameters
    ----------
    review : DataFrame
        A validated review (:func:`validate_review`).
    targets_df : DataFrame
        The targets the review was made on (``target_id``, ``decision``).

    Returns
    -------
    DataFrame
        A copy; accepted rows with an empty ``analyst_class`` whose ``target_id`` is
        in ``targets_df`` get its decision. O(n + m).
    """
    out = review.copy()
    if not len(out) or "decision" not in targets_df.columns:
        return out
    decision = dict(zip(targets_df["target_id"].map(_text), targets_df["decision"], strict=True))
    todo = (out["label"] == "accepted") & (out["analyst_class"] == "")
    pinned = out.loc[todo, "target_id"].map(lambda t: _text(decision.get(t, "")))
    out.loc[todo, "analyst_class"] = pinned
    return out


def carry_over(review: pd.DataFrame, targets_df: pd.DataFrame, *, gate_m: float) -> pd.DataFrame:
    """Carry a review over to the targets of a new run, matching by position.

    Parameters
    ----------
    review : DataFrame
        A validated review (:func:`validate_review`, :func:`read_review`).
    targets_df : DataFrame
        The new run's ``targets.csv`` (``target_id``, ``lat``, ``lon``).
    gate_m : float
        Largest distance, metres, between a review row and the target it is
        matched to (> 0; :data:`GATE_M` by default in ``mlo run``).

    Returns
    -------
    DataFrame
        The review's rows in their order: a matched row takes its target's
        ``target_id``, ``lat`` and ``lon`` and ``status`` ``matched``; a row no
        target matches keeps its position, with an empty ``target_id`` and
        ``status`` ``unmatched``. Labels, classes, notes and times are unchanged.

    Notes
    -----
    Positions are projected to the survey's CRS (:func:`mlo.geo.survey_crs` of all
    positions, one pyproj Transformer); the pairs within the gate come from a
    :class:`scipy.spatial.cKDTree` and are matched greedily, nearest first, each
    row and each target at most once. O((n + m) log m + k log k) for k pairs in the gate.
    """
    if not (isinstance(gate_m, (int, float)) and math.isfinite(gate_m) and gate_m > 0):
        msg = f"gate_m must be a finite distance > 0 m, got {gate_m!r}"
        raise ValueError(msg)
    out = review.copy()
    out["status"] = "unmatched"
    t_lat = pd.to_numeric(targets_df.get("lat"), errors="coerce")
    t_lon = pd.to_numeric(targets_df.get("lon"), errors="coerce")
    t_lat = np.asarray(t_lat, dtype=np.float64).reshape(-1)
    t_lon = np.asarray(t_lon, dtype=np.float64).reshape(-1)
    usable = np.flatnonzero(np.isfinite(t_lat) & np.isfinite(t_lon))
    row_for: dict[int, int] = {}
    if len(out) and len(usable):
        r_lat = out["lat"].to_numpy(dtype=np.float64)
        r_lon = out["lon"].to_numpy(dtype=np.float64)
        crs = survey_crs(np.r_[r_lon, t_lon[usable]], np.r_[r_lat, t_lat[usable]])
        to_xy = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        r_xy = np.column_stack(to_xy.transform(r_lon, r_lat))
        t_xy = np.column_stack(to_xy.transform(t_lon[usable], t_lat[usable]))
        pairs = cKDTree(r_xy).sparse_distance_matrix(cKDTree(t_xy), gate_m, output_type="ndarray")
        order = np.lexsort((pairs["j"], pairs["i"], pairs["v"]))
        taken: set[int] = set()
        for k in order:
            i, j = int(pairs["i"][k]), int(pairs["j"][k])
            if i in row_for or j in taken:
                continue
            row_for[i] = j
            taken.add(j)
    ids = targets_df["target_id"].map(_text).to_numpy() if len(targets_df) else np.array([])
    for i in range(len(out)):
        j = row_for.get(i)
        if j is None:
            out.loc[i, "target_id"] = ""
            continue
        t = usable[j]
        out.loc[i, "target_id"] = ids[t]
        out.loc[i, "lat"] = t_lat[t]
        out.loc[i, "lon"] = t_lon[t]
        out.loc[i, "status"] = "matched"
    return out


def analyst_truth(review: pd.DataFrame, decisions: Mapping[str, str]) -> pd.Series:
    """The analyst's class of each reviewed target, indexed by target id.

    ``accepted`` -> the class accepted (``analyst_class`` when pinned, else the
    tool's current decision), ``rejected`` -> ``clutter``, ``reclassed`` ->
    ``analyst_class``. Rows whose ``target_id`` is empty or not in ``decisions``
    are left out; a target reviewed twice keeps its last row.

    Parameters
    ----------
    review : DataFrame
        A validated review.
    decisions : mapping of str to str
        The tool's decision per target id (``targets.csv``).
    """
    truth: dict[str, str] = {}
    for row in review.itertuples(index=False):
        tid = row.target_id
        if not tid or tid not in decisions:
            continue
        if row.label == "rejected":
            truth[tid] = "clutter"
        elif row.label == "reclassed":
            truth[tid] = row.analyst_class
        else:
            truth[tid] = row.analyst_class or decisions[tid]
    return pd.Series(truth, dtype=object, name="analyst_class")
