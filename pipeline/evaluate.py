"""Scoring a run against a simulated survey's ground truth (``mlo score TRUTH RUN_DIR``).

Matching
--------
Positions are projected into the truth's CRS (``truth["crs"]``, else the UTM
zone of the objects from :func:`mlo.geo.survey_crs`) with one pyproj
Transformer. Fused targets (``targets.csv``) are matched one-to-one to truth
objects by minimum total distance (:func:`scipy.optimize.linear_sum_assignment`)
among pairs closer than the gate; single views (``contacts.csv``) likewise, leg
by leg (an object is seen at most once per leg).

Metrics (fused targets and single views alike)
----------------------------------------------
Mines are truth objects of class cylinder, sphere or cone; the rest is clutter.

``mine_detection_rate``
    Detected mines / mines (single views: detected mine views / mine views in a
    swath, from the truth's ``views[].in_swath``).
``mine_correct_class_rate``
    Detected mines whose decision is their true class / detected mines.
    ``mine_correct_class_rate_all`` divides by all mines (a miss counts wrong).
``mine_call_rate``
    Mines decided as any mine class (right or wrong class) / mines (a miss
    counts as not called): the paper's "mines correctly labelled as simply
    mine" (its section 4: "around 95 %"), the mine side of mine / not-mine.
``mine_not_mine_accuracy``
    Matched objects (mines and clutter) whose decision is on the right side of
    mine / not-mine (decision ``clutter`` = not mine) / matched objects. Unlike
    ``mine_call_rate`` it counts clutter too, so it moves with
    ``clutter_rejection`` and the survey's share of clutter.
``clutter_rejection``
    Matched clutter objects decided ``clutter`` / matched clutter objects.
``false_targets_per_km2``
    Targets matched to no object, per km2 of the truth's ``area_km2``;
    ``false_mine_targets_per_km2`` counts only those decided as a mine class.
``localisation_median_m``, ``localisation_p90_m``
    Distance of matched pairs (median and 90th percentile).
``param_errors``
    For mines detected with the correct class: per parameter the median absolute
    error, the mean signed error (bias) and the count. ``orientation_deg`` is an
    axis error in [0, 90] degrees between true bearings (single views: the
    snippet-frame orientation converted with the truth leg's planned heading,
    :func:`mlo.contact.orientation_to_bearing`).
``confusion``
    Counts per true class (rows, ``clutter`` included) and decision (columns, plus
    ``missed``).
``by_subtype``
    Per ``class/subtype`` (e.g. ``clutter/tyre``) of matched objects: ``n`` and
    ``correct`` (true class for a mine, ``clutter`` for clutter).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyproj
from scipy.optimize import linear_sum_assignment

from mlo.contact import CLASSES, axis_difference_deg, orientation_to_bearing
from mlo.errors import MLOError
from mlo.evidence import FRAME
from pipeline.report import csv_restore

__all__ = [
    "PARAMS",
    "ScoreError",
    "format_review_score",
    "format_score",
    "load_truth",
    "match_positions",
    "score_review",
    "score_run",
    "score_table",
]

#: Parameters compared with the truth (``targets.csv`` columns, truth ``params`` keys).
PARAMS: tuple[str, ...] = ("radius_m", "length_m", "orientation_deg", "burial_m")
_TARGET_COLUMNS = ("target_id", "lat", "lon", "decision")
_CONTACT_COLUMNS = ("contact_id", "leg", "lat", "lon", "decision")


class ScoreError(MLOError):
    """The truth or a run's tables are missing, unreadable or lack required fields."""


# ----------------------------------------------------------------------- inputs


def load_truth(truth: Mapping[str, Any] | str | Path) -> dict[str, Any]:
    """Read and check a truth dict (or ``truth.json`` path) as written by ``mlo simulate``.

    Raises
    ------
    ScoreError
        Unreadable file, no ``objects`` list, or an object without a valid
        ``class``, ``lat`` and ``lon``.
    """
    path = None
    if not isinstance(truth, Mapping):
        path = Path(truth)
        try:
            truth = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            msg = f"cannot read truth: {exc}"
            raise ScoreError(msg, path=path) from exc
    objects = truth.get("objects") if isinstance(truth, Mapping) else None
    if not isinstance(objects, list):
        msg = "truth has no 'objects' list"
        raise ScoreError(msg, path=path)
    for i, obj in enumerate(objects):
        cls = obj.get("class")
        if cls not in FRAME:
            msg = f"truth object {i} ({obj.get('id')}) has class {cls!r}; valid: {list(FRAME)}"
            raise ScoreError(msg, path=path)
        for key in ("lat", "lon"):
            value = obj.get(key)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                msg = f"truth object {i} ({obj.get('id')}) has no finite {key!r}"
                raise ScoreError(msg, path=path)
    return dict(truth)


def _read_table(path: Path, required: tuple[str, ...]) -> pd.DataFrame:
    if not path.is_file():
        msg = "no such file (not a run directory?)"
        raise ScoreError(msg, path=path)
    try:
        df = pd.read_csv(path, dtype={"target_id": str, "contact_id": str, "leg": str})
        df = csv_restore(df)  # the ids as they are, not as escaped for spreadsheets
    except pd.errors.EmptyDataError:
        return pd.DataFrame(columns=list(required))
    except (OSError, ValueError) as exc:
        msg = f"cannot read CSV: {exc}"
        raise ScoreError(msg, path=path) from exc
    missing = [c for c in required if c not in df.columns]
    if missing:
        msg = f"missing column(s) {missing}"
        raise ScoreError(msg, path=path)
    bad = ~df["decision"].isin(FRAME)
    if bad.any():
        msg = (
            f"{int(bad.sum())} row(s) have a decision outside {list(FRAME)} "
            f"(first {df.loc[bad, 'decision'].iloc[0]!r})"
        )
        raise ScoreError(msg, path=path)
    if len(df) and not (np.isfinite(df["lat"]).all() and np.isfinite(df["lon"]).all()):
        msg = "rows with NaN lat/lon"
        raise ScoreError(msg, path=path)
    return df


# --------------------------------------------------------------------- matching


def match_positions(
    truth_xy: np.ndarray, found_xy: np.ndarray, *, gate_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One-to-one matching of found positions to truth positions within a gate.

    Parameters
    ----------
    truth_xy : ndarray, shape (n, 2)
    found_xy : ndarray, shape (m, 2)
        Projected positions, metres.
    gate_m : float
        Pairs farther apart are never matched.

    Returns
    -------
    truth_idx, found_idx : ndarray of int, shape (k,)
        Matched pairs.
    dist : ndarray, shape (k,)
        Their distances, metres.

    Notes
    -----
    Minimum total distance over the pairs within the gate
    (``linear_sum_assignment`` on a dense n x m cost matrix in which pairs
    beyond the gate cost more than any feasible matching, so they are only
    chosen where nothing feasible is left, and are then dropped). O(n m) memory,
    O((n + m)^3) time: fine for survey-sized truth.
    """
    if len(truth_xy) == 0 or len(found_xy) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros(0)
    dist = np.hypot(
        truth_xy[:, None, 0] - found_xy[None, :, 0], truth_xy[:, None, 1] - found_xy[None, :, 1]
    )
    big = gate_m * (min(dist.shape) + 1) + 1.0
    cost = np.where(dist <= gate_m, dist, big)
    rows, cols = linear_sum_assignment(cost)
    keep = dist[rows, cols] <= gate_m
    return rows[keep], cols[keep], dist[rows, cols][keep]


# ---------------------------------------------------------------------- metrics


def _axis_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(axis_difference_deg(a, b))


def _ratio(num: float, den: float) -> float:
    return float(num) / float(den) if den else float("nan")


def _param_errors(estimates: dict[str, np.ndarray], truths: dict[str, np.ndarray]) -> dict:
    out = {}
    for key in PARAMS:
        est, tru = estimates[key], truths[key]
        ok = np.isfinite(est) & np.isfinite(tru)
        if key == "orientation_deg":
            err = _axis_error(est[ok], tru[ok])
            signed = err
        else:
            signed = est[ok] - tru[ok]
            err = np.abs(signed)
        out[key] = {
            "n": int(ok.sum()),
            "median_abs_error": float(np.median(err)) if ok.any() else float("nan"),
            "bias": float(np.mean(signed)) if ok.any() else float("nan"),
        }
    return out


def _metrics(
    truth_cls: np.ndarray,
    matched_truth: np.ndarray,
    matched_decision: np.ndarray,
    dist: np.ndarray,
    n_found: int,
    unmatched_decisions: np.ndarray,
    area_km2: float,
    n_mine_opportunities: int,
    estimates: dict[str, np.ndarray],
    truth_params: dict[str, np.ndarray],
    opportunity: np.ndarray | None = None,
) -> dict[str, Any]:
    """Metrics from matched pairs (indices into the truth objects, decisions).

    ``opportunity`` (per matched pair, default all true): whether the pair is one of the
    ``n_mine_opportunities`` the mine rates divide by. A single view matched to an object
    the truth puts outside that leg's swath (the nadir gap, a leg's edge moved by its
    navigation error) is a match, not a false contact, but no opportunity: counting it
    would lift the rates above 1.
    """
    is_mine = np.isin(truth_cls, CLASSES)
    m_cls = truth_cls[matched_truth]
    if opportunity is None:
        opportunity = np.ones(len(matched_truth), dtype=bool)
    m_is_mine = is_mine[matched_truth]
    m_mine = m_is_mine & opportunity  # the mines that count toward the mine rates
    n_mine_det = int(m_mine.sum())
    correct = m_mine & (matched_decision == m_cls)
    mine_call = matched_decision != "clutter"
    clutter_ok = (~m_is_mine) & (~mine_call)
    confusion: dict[str, dict[str, int]] = {}
    for cls in FRAME:
        # "missed" is added by the caller (it depends on what counts as an opportunity).
        confusion[cls] = {d: int(np.sum((m_cls == cls) & (matched_decision == d))) for d in FRAME}
    return {
        "n_truth_mines": int(is_mine.sum()),
        "n_truth_clutter": int((~is_mine).sum()),
        "n_found": int(n_found),
        "n_matched": len(matched_truth),
        "n_mines_detected": n_mine_det,
        "mine_detection_rate": _ratio(n_mine_det, n_mine_opportunities),
        "mine_correct_class_rate": _ratio(correct.sum(), n_mine_det),
        "mine_correct_class_rate_all": _ratio(correct.sum(), n_mine_opportunities),
        "mine_call_rate": _ratio(np.sum(m_mine & mine_call), n_mine_opportunities),
        "mine_not_mine_accuracy": _ratio(np.sum(mine_call == m_is_mine), len(matched_truth)),
        "clutter_rejection": _ratio(clutter_ok.sum(), np.sum(~m_is_mine)),
        "n_false": len(unmatched_decisions),
        "false_targets_per_km2": _ratio(len(unmatched_decisions), area_km2),
        "false_mine_targets_per_km2": _ratio(np.sum(unmatched_decisions != "clutter"), area_km2),
        "localisation_median_m": float(np.median(dist)) if len(dist) else float("nan"),
        "localisation_p90_m": float(np.percentile(dist, 90)) if len(dist) else float("nan"),
        "param_errors": _param_errors(
            {k: v[correct] for k, v in estimates.items()},
            {k: v[matched_truth][correct] for k, v in truth_params.items()},
        ),
        "confusion": confusion,
    }


def _by_subtype(
    objects: list[dict[str, Any]], matched_truth: np.ndarray, matched_decision: np.ndarray
) -> dict[str, dict[str, int]]:
    """Per ``class/subtype`` of matched objects: count and correct decisions.

    Correct is the true class for a mine, ``clutter`` for clutter.
    """
    out: dict[str, dict[str, int]] = {}
    for i, decision in zip(matched_truth, matched_decision, strict=True):
        obj = objects[int(i)]
        key = f"{obj['class']}/{obj.get('subtype', '')}"
        entry = out.setdefault(key, {"n": 0, "correct": 0})
        entry["n"] += 1
        entry["correct"] += int(decision == obj["class"])
    return dict(sorted(out.items()))


def _project(transformer: pyproj.Transformer, lon: Any, lat: Any) -> np.ndarray:
    x, y = transformer.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
    return np.column_stack([np.atleast_1d(x), np.atleast_1d(y)]).astype(np.float64)


def _column(df: pd.DataFrame, name: str) -> np.ndarray:
    if name in df.columns:
        return pd.to_numeric(df[name], errors="coerce").to_numpy(dtype=np.float64)
    return np.full(len(df), np.nan)


def score_run(
    truth: Mapping[str, Any] | str | Path,
    run_dir: str | Path,
    *,
    gate_m: float = 5.0,
) -> dict[str, Any]:
    """Score a run directory's ``targets.csv`` and ``contacts.csv`` against the truth.

    Parameters
    ----------
    truth : dict or path
        The survey truth (``truth.json`` schema, see the project contracts).
    run_dir : path
        Output folder of ``mlo run`` / ``mlo demo``.
    gate_m : float, default 5.0
        Largest distance between a found target (or view) and the object it is
        matched to, metres.

    Returns
    -------
    dict
        ``{"gate_m", "crs", "area_km2", "fused": metrics, "single_view": metrics}``
        with the metrics of the module docstring.

    Raises
    ------
    ScoreError
        Missing or malformed truth or tables.
    """
    if not (np.isfinite(gate_m) and gate_m > 0):
        msg = f"gate_m must be a positive distance in metres, got {gate_m!r}"
        raise ScoreError(msg)
    truth = load_truth(truth)
    run_dir = Path(run_dir)
    targets = _read_table(run_dir / "targets.csv", _TARGET_COLUMNS)
    contacts = _read_table(run_dir / "contacts.csv", _CONTACT_COLUMNS)
    objects = truth["objects"]
    truth_lon = np.array([o["lon"] for o in objects], dtype=np.float64)
    truth_lat = np.array([o["lat"] for o in objects], dtype=np.float64)
    if truth.get("crs"):
        try:
            crs = pyproj.CRS.from_user_input(truth["crs"])
        except pyproj.exceptions.CRSError as exc:
            msg = f"truth 'crs' {truth['crs']!r} is not a CRS pyproj knows: {exc}"
            raise ScoreError(msg) from exc
    elif objects:
        from mlo.geo import survey_crs

        crs = survey_crs(truth_lon, truth_lat)
    else:
        msg = "truth has no objects and no 'crs': nothing to project onto"
        raise ScoreError(msg)
    transformer = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    area = float(truth.get("area_km2", float("nan")))
    truth_xy = _project(transformer, truth_lon, truth_lat)
    truth_cls = np.array([o["class"] for o in objects], dtype=object).astype(str)
    truth_params = {
        k: np.array([float(o.get("params", {}).get(k, np.nan)) for o in objects]) for k in PARAMS
    }
    is_mine = np.isin(truth_cls, CLASSES)

    # Fused targets.
    t_xy = _project(transformer, targets["lon"], targets["lat"])
    ti, fi, d = match_positions(truth_xy, t_xy, gate_m=gate_m)
    decisions = targets["decision"].to_numpy(dtype=str)
    unmatched = np.setdiff1d(np.arange(len(targets)), fi)
    est = {k: _column(targets, k)[fi] for k in PARAMS}
    fused = _metrics(
        truth_cls,
        ti,
        decisions[fi],
        d,
        len(targets),
        decisions[unmatched],
        area,
        int(is_mine.sum()),
        est,
        truth_params,
    )
    fused["by_subtype"] = _by_subtype(objects, ti, decisions[fi])
    missed = np.setdiff1d(np.arange(len(objects)), ti)
    for cls in FRAME:
        fused["confusion"][cls]["missed"] = int(np.sum(truth_cls[missed] == cls))
    fused["matches"] = [
        {
            "object": objects[a].get("id", str(a)),
            "target": str(targets["target_id"].iloc[b]),
            "distance_m": float(dd),
        }
        for a, b, dd in zip(ti, fi, d, strict=True)
    ]

    # Single views, leg by leg.
    single = _score_views(
        contacts, transformer, truth, truth_xy, truth_cls, truth_params, area, gate_m=gate_m
    )
    return {
        "gate_m": float(gate_m),
        "crs": crs.to_string(),
        "area_km2": area,
        "fused": fused,
        "single_view": single,
    }


def _score_views(
    contacts: pd.DataFrame,
    transformer: pyproj.Transformer,
    truth: Mapping[str, Any],
    truth_xy: np.ndarray,
    truth_cls: np.ndarray,
    truth_params: dict[str, np.ndarray],
    area: float,
    *,
    gate_m: float,
) -> dict[str, Any]:
    objects = truth["objects"]
    heading = {
        str(leg.get("leg_id")): float(leg.get("heading_deg", np.nan))
        for leg in truth.get("legs", [])
    }
    in_swath = {
        (i, str(v.get("leg_id")))
        for i, o in enumerate(objects)
        for v in o.get("views", [])
        if v.get("in_swath")
    }
    is_mine = np.isin(truth_cls, CLASSES)
    c_xy = _project(transformer, contacts["lon"], contacts["lat"])
    legs = contacts["leg"].astype(str).to_numpy()
    decisions = contacts["decision"].to_numpy(dtype=str)
    all_ti, all_ci, all_d = [], [], []
    for leg in np.unique(legs):
        sel = np.flatnonzero(legs == leg)
        ti, ci, d = match_positions(truth_xy, c_xy[sel], gate_m=gate_m)
        all_ti.append(ti)
        all_ci.append(sel[ci])
        all_d.append(d)
    ti = np.concatenate(all_ti) if all_ti else np.zeros(0, dtype=np.int64)
    ci = np.concatenate(all_ci) if all_ci else np.zeros(0, dtype=np.int64)
    d = np.concatenate(all_d) if all_d else np.zeros(0)
    # Single-view parameters are those of the view's own decision.
    est = {k: np.full(len(ci), np.nan) for k in PARAMS}
    for j, c in enumerate(ci):
        cls = decisions[c]
        if cls not in CLASSES:
            continue
        for k in PARAMS:
            est[k][j] = _column(contacts.iloc[[c]], f"{cls}_{k}")[0]
        if np.isfinite(est["orientation_deg"][j]):
            side = contacts["side"].iloc[c] if "side" in contacts.columns else None
            hd = heading.get(legs[c], np.nan)
            if side in ("port", "starboard") and np.isfinite(hd):
                est["orientation_deg"][j] = orientation_to_bearing(
                    est["orientation_deg"][j], hd, side
                )
            else:
                est["orientation_deg"][j] = np.nan
    n_mine_views = sum(1 for i, _ in in_swath if is_mine[i])
    unmatched = np.setdiff1d(np.arange(len(contacts)), ci)
    counted = np.array([(int(i), str(legs[c])) in in_swath for i, c in zip(ti, ci, strict=True)])
    metrics = _metrics(
        truth_cls,
        ti,
        decisions[ci],
        d,
        len(contacts),
        decisions[unmatched],
        area,
        n_mine_views,
        est,
        truth_params,
        opportunity=counted.astype(bool) if len(counted) else np.zeros(0, dtype=bool),
    )
    metrics["n_views_matched_outside_swath"] = int(np.sum(~counted)) if len(counted) else 0
    seen = {(int(i), str(legs[c])) for i, c in zip(ti, ci, strict=True)}
    for cls in FRAME:
        metrics["confusion"][cls]["missed"] = sum(
            1 for i, leg in in_swath if truth_cls[i] == cls and (i, leg) not in seen
        )
    metrics["n_mine_views_in_swath"] = n_mine_views
    metrics["by_subtype"] = _by_subtype(objects, ti, decisions[ci])
    return metrics


# ---------------------------------------------------------------------- report


_ROWS: tuple[tuple[str, str, str], ...] = (
    ("mine_detection_rate", "mine detection rate", "{:.3f}"),
    ("mine_correct_class_rate", "mine correct class (of detected)", "{:.3f}"),
    ("mine_correct_class_rate_all", "mine correct class (of all)", "{:.3f}"),
    ("mine_call_rate", "mines called a mine (of all)", "{:.3f}"),
    ("mine_not_mine_accuracy", "mine/not-mine accuracy", "{:.3f}"),
    ("clutter_rejection", "clutter rejection", "{:.3f}"),
    ("false_targets_per_km2", "false targets per km2", "{:.2f}"),
    ("false_mine_targets_per_km2", "false mine calls per km2", "{:.2f}"),
    ("localisation_median_m", "localisation median (m)", "{:.2f}"),
    ("localisation_p90_m", "localisation p90 (m)", "{:.2f}"),
)


def score_table(score: Mapping[str, Any]) -> pd.DataFrame:
    """The headline metrics, fused against single view, as a DataFrame."""
    rows = []
    for key, label, _ in _ROWS:
        rows.append(
            {
                "metric": label,
                "fused": score["fused"][key],
                "single_view": score["single_view"][key],
            }
        )
    for key in PARAMS:
        label = f"{key} median abs error"
        rows.append(
            {
                "metric": label,
                "fused": score["fused"]["param_errors"][key]["median_abs_error"],
                "single_view": score["single_view"]["param_errors"][key]["median_abs_error"],
            }
        )
    return pd.DataFrame(rows)


def _fmt(fmt: str, value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return fmt.format(value)


def format_score(score: Mapping[str, Any]) -> str:
    """Plain-text table of a :func:`score_run` result: fused against single view."""
    fused, single = score["fused"], score["single_view"]
    lines = [
        f"gate {score['gate_m']:.1f} m, CRS {score['crs']}, area {score['area_km2']:.3f} km2",
        f"truth: {fused['n_truth_mines']} mines, {fused['n_truth_clutter']} clutter; "
        f"{fused['n_found']} targets, {single['n_found']} views "
        f"({single['n_mine_views_in_swath']} mine views in swath)",
        f"{'metric':34s} {'fused':>9s} {'single view':>12s}",
    ]
    for key, label, fmt in _ROWS:
        lines.append(f"{label:34s} {_fmt(fmt, fused[key]):>9s} {_fmt(fmt, single[key]):>12s}")
    for key in PARAMS:
        f_err = fused["param_errors"][key]
        s_err = single["param_errors"][key]
        label = f"{key} median |error| (n)"
        lines.append(
            f"{label:34s} {_fmt('{:.3f}', f_err['median_abs_error']):>5s} ({f_err['n']:2d})"
            f" {_fmt('{:.3f}', s_err['median_abs_error']):>7s} ({s_err['n']:3d})"
        )
    lines.append("confusion (fused; rows truth, columns decision):")
    header = "".join(f"{c:>10s}" for c in (*FRAME, "missed"))
    lines.append(f"{'':10s}{header}")
    for cls in FRAME:
        row = fused["confusion"][cls]
        cells = "".join(f"{_fmt('{:d}', row.get(c)):>10s}" for c in (*FRAME, "missed"))
        lines.append(f"{cls:10s}{cells}")
    lines.append("correct decisions by subtype (fused | single view):")
    keys = sorted(set(fused["by_subtype"]) | set(single["by_subtype"]))
    for key in keys:
        f_sub = fused["by_subtype"].get(key, {"n": 0, "correct": 0})
        s_sub = single["by_subtype"].get(key, {"n": 0, "correct": 0})
        fused_cell = f"{f_sub['correct']:3d}/{f_sub['n']:<3d}"
        single_cell = f"{s_sub['correct']:3d}/{s_sub['n']:<3d}"
        lines.append(f"  {key:24s} {fused_cell} | {single_cell}")
    return "\n".join(lines)


# ------------------------------------------------------------- analyst review


def score_review(review: str | Path | pd.DataFrame, run_dir: str | Path) -> dict[str, Any]:
    """Score a run's targets against the analyst's review (``mlo score --review``).

    The analyst's class of a reviewed target (:func:`pipeline.review.analyst_truth`:
    ``accepted`` -> the decision accepted, ``rejected`` -> ``clutter``,
    ``reclassed`` -> ``analyst_class``) is its truth; rows of the review whose
    ``target_id`` is not in the run's ``targets.csv`` (unmatched) are counted,
    not scored.

    Parameters
    ----------
    review : path-like or DataFrame
        ``review.csv`` (:mod:`pipeline.review`) or a validated review table.
    run_dir : path-like
        Output folder of ``mlo run`` (``targets.csv``).

    Returns
    -------
    dict
        ``n_review_rows``, ``n_reviewed`` (scored targets), ``n_not_scored``,
        ``labels`` (counts per label of the scored rows), ``n_analyst_mines``,
        ``n_analyst_clutter``, ``mine_call_rate`` (analyst mines decided as any
        mine class / analyst mines), ``mine_correct_class_rate`` (analyst mines
        decided as their class / analyst mines), ``clutter_rejection`` (analyst
        clutter decided ``clutter`` / analyst clutter), ``correct_class_rate``
        (decision = analyst class / reviewed), and ``confusion``: counts per
        analyst class (rows) and tool decision (columns). Rates are NaN without
        a denominator.
    """
    from pipeline.review import analyst_truth, read_review, validate_review

    table = (
        validate_review(review) if isinstance(review, pd.DataFrame) else read_review(Path(review))
    )
    targets = _read_table(Path(run_dir) / "targets.csv", _TARGET_COLUMNS)
    decisions = dict(zip(targets["target_id"].astype(str), targets["decision"], strict=True))
    truth = analyst_truth(table, decisions)
    decided = np.array([decisions[t] for t in truth.index], dtype=object)
    analyst = truth.to_numpy(dtype=object)
    mines = analyst != "clutter"
    called = decided != "clutter"
    confusion = {a: {d: int(np.sum((analyst == a) & (decided == d))) for d in FRAME} for a in FRAME}
    last = table[table["target_id"].isin(truth.index)].drop_duplicates("target_id", keep="last")
    n_mines, n_clutter = int(mines.sum()), int((~mines).sum())
    return {
        "review": None if isinstance(review, pd.DataFrame) else str(review),
        "n_review_rows": len(table),
        "n_reviewed": len(truth),
        "n_not_scored": int((~table["target_id"].isin(truth.index)).sum()),
        "labels": {
            lab: int((last["label"] == lab).sum()) for lab in ("accepted", "rejected", "reclassed")
        },
        "n_analyst_mines": n_mines,
        "n_analyst_clutter": n_clutter,
        "mine_call_rate": _ratio(float(np.sum(mines & called)), n_mines),
        "mine_correct_class_rate": _ratio(float(np.sum(mines & (decided == analyst))), n_mines),
        "clutter_rejection": _ratio(float(np.sum(~mines & ~called)), n_clutter),
        "correct_class_rate": _ratio(float(np.sum(decided == analyst)), len(truth)),
        "confusion": confusion,
    }


_REVIEW_ROWS = (
    ("mine_call_rate", "mines called a mine (any class)"),
    ("mine_correct_class_rate", "mines of the right class"),
    ("clutter_rejection", "clutter called clutter"),
    ("correct_class_rate", "correct class (all reviewed)"),
)


def format_review_score(score: Mapping[str, Any]) -> str:
    """Plain-text table of a :func:`score_review` result."""
    labels = score["labels"]
    lines = [
        f"review: {score['n_reviewed']} reviewed targets scored "
        f"({labels['accepted']} accepted, {labels['rejected']} rejected, "
        f"{labels['reclassed']} reclassed), {score['n_not_scored']} review row(s) "
        "matching no target not scored",
        f"analyst: {score['n_analyst_mines']} mines, {score['n_analyst_clutter']} clutter",
        f"{'metric':34s} {'tool':>9s}",
    ]
    for key, label in _REVIEW_ROWS:
        lines.append(f"{label:34s} {_fmt('{:.3f}', score[key]):>9s}")
    lines.append("confusion (rows analyst, columns tool decision):")
    lines.append(f"{'':10s}" + "".join(f"{c:>10s}" for c in FRAME))
    for cls in FRAME:
        row = score["confusion"][cls]
        lines.append(f"{cls:10s}" + "".join(f"{row[c]:>10d}" for c in FRAME))
    return "\n".join(lines)
