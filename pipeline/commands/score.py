"""``mlo score TRUTH RUN_DIR``: score a run against a simulated survey's truth.

``mlo score --review review.csv RUN_DIR`` (no truth): score the run's targets
against the analyst's review instead (:func:`pipeline.evaluate.score_review`),
printed and written as ``RUN_DIR/score_review.json`` (or ``--json FILE``).

When the run's targets and the truth do not overlap (no target within
:data:`OVERLAP_M` metres, or within the gate if it is larger, of any truth object)
the scores are meaningless, and a one-line :class:`~mlo.errors.MLOWarning` says so
(:func:`overlap_warning`): most likely the truth of another survey.
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np

from mlo.errors import ConfigError, MLOWarning

__all__ = ["OVERLAP_M", "add_arguments", "overlap_warning", "run"]

#: Distance in metres beyond which a target cannot be a detection of any truth object.
OVERLAP_M = 300.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``mlo score``."""
    parser.add_argument(
        "truth",
        type=Path,
        nargs="?",
        help="truth.json written by 'mlo simulate' (not with --review)",
    )
    parser.add_argument(
        "run_dir",
        type=Path,
        nargs="?",
        help="output folder of 'mlo run' or 'mlo demo' (targets.csv, ...)",
    )
    parser.add_argument(
        "--review",
        type=Path,
        default=None,
        metavar="FILE",
        help="score against the analyst's review.csv instead of a truth "
        "('mlo score --review review.csv RUN_DIR'); writes RUN_DIR/score_review.json",
    )
    parser.add_argument(
        "--gate-m",
        type=float,
        default=5.0,
        help="largest distance between a target and the object it is matched to (default 5 m)",
    )
    parser.add_argument(
        "--json", type=Path, default=None, metavar="FILE", help="also write the full score as JSON"
    )


def overlap_warning(
    truth_lonlat: np.ndarray, target_lonlat: np.ndarray, *, gate_m: float
) -> str | None:
    """Why the targets and the truth do not overlap, or None when they do (or one is empty).

    Parameters
    ----------
    truth_lonlat, target_lonlat : ndarray, shape (n, 2) and (m, 2)
        Longitude and latitude in degrees (WGS 84).
    gate_m : float
        The matching gate of the score, metres.

    Returns
    -------
    str or None
        A one-line message when no target lies within ``max(gate_m, OVERLAP_M)`` metres
        of any truth object. Distances on a sphere of radius 6 371 km, O(n m).
    """
    a = np.radians(np.asarray(truth_lonlat, dtype=np.float64).reshape(-1, 2))
    b = np.radians(np.asarray(target_lonlat, dtype=np.float64).reshape(-1, 2))
    b = b[np.all(np.isfinite(b), axis=1)]
    if not len(a) or not len(b):
        return None
    dlon = a[:, None, 0] - b[None, :, 0]
    dlat = a[:, None, 1] - b[None, :, 1]
    cos_lat = np.cos(a[:, None, 1]) * np.cos(b[None, :, 1])
    h = np.sin(dlat / 2) ** 2 + cos_lat * np.sin(dlon / 2) ** 2
    nearest = float(2.0 * 6_371_000.0 * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0))).min())
    limit = max(float(gate_m), OVERLAP_M)
    if nearest <= limit:
        return None
    far = f"{nearest / 1000:.1f} km" if nearest >= 1000 else f"{nearest:.0f} m"
    return (
        f"the targets and the truth do not overlap: the nearest target is {far} from any "
        f"truth object (more than {limit:g} m); is the truth that of this survey?"
    )


def _check_overlap(truth_path: Path, run_dir: Path, gate_m: float) -> None:
    import pandas as pd

    from pipeline.evaluate import load_truth

    objects = load_truth(truth_path)["objects"]
    truth = np.array([[o["lon"], o["lat"]] for o in objects], dtype=np.float64)
    targets = pd.read_csv(run_dir / "targets.csv")
    found = targets[["lon", "lat"]].apply(pd.to_numeric, errors="coerce").to_numpy()
    message = overlap_warning(truth, found, gate_m=gate_m)
    if message is not None:
        warnings.warn(message, MLOWarning, stacklevel=2)


def _write_json(path: Path, payload: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=2, allow_nan=True))
    tmp.replace(path)


def _run_review(args: argparse.Namespace) -> int:
    """``mlo score --review FILE RUN_DIR``: the tool against the analyst."""
    from pipeline.evaluate import format_review_score, score_review

    given = [p for p in (args.truth, args.run_dir) if p is not None]
    if len(given) != 1:
        msg = "with --review, give only the run folder: 'mlo score --review FILE RUN_DIR'"
        raise ConfigError(msg)
    run_dir = given[0]
    score = score_review(args.review, run_dir)
    print(format_review_score(score))
    out = run_dir / "score_review.json" if args.json is None else args.json
    _write_json(out, score)
    print(f"score written to {out}")
    return 0


def run(args: argparse.Namespace) -> int:
    """Print the score table (fused against single view); optionally write it as JSON."""
    from pipeline.evaluate import format_score, score_run

    if args.review is not None:
        return _run_review(args)
    if args.truth is None or args.run_dir is None:
        msg = "give a truth and a run folder: 'mlo score TRUTH RUN_DIR' (or --review FILE RUN_DIR)"
        raise ConfigError(msg)
    score = score_run(args.truth, args.run_dir, gate_m=args.gate_m)
    _check_overlap(Path(args.truth), Path(args.run_dir), args.gate_m)
    print(format_score(score))
    if args.json is not None:
        _write_json(args.json, score)
    return 0
