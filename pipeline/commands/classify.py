"""``mlo classify DIR``: classify the contacts that ``mlo detect`` wrote into DIR.

Reads ``DIR/contacts.csv`` and ``DIR/contacts.npz`` (the format of
:mod:`pipeline.commands.detect`), rebuilds each :class:`~mlo.contact.Contact`, runs
:func:`mlo.classify.classify_contacts` on those not flagged as false alarms (all of
them with ``--include-false-alarms``) and writes into DIR:

- ``classified.csv``: one row per classified contact: ``contact_id, leg, side, ping,
  ground_range_m, decision, bel_cylinder, bel_sphere, bel_cone, bel_clutter, pl_*``,
  then per class ``<class>_hausdorff_m``, ``<class>_omega_haus``, ``_omega_par``,
  ``_omega_high``, ``_omega_final``, ``_skipped``, the fitted parameters
  (``<class>_radius_m``, ...), the same for each clutter model fitted (``[classify]
  clutter_shapes``: ``torus_hausdorff_m``, ...), and ``time_ms``; numbers with the fixed
  precision of ``mlo run``'s tables (:func:`pipeline.report.csv_rounded`), so that a contact
  carries the same text in both;
- ``classify.json``: parameters, software version, counts per decision, skipped
  classes, evaluations and timing.

Both files are written to a temporary name and renamed into place.

Parameters come from ``--config FILE``, the TOML file of ``mlo run``
(:meth:`pipeline.config.PipelineConfig.from_toml`; its ``[classify]`` and
``[evidence]`` sections), or its defaults without one, so that ``mlo classify`` on the
output of ``mlo detect`` decides what ``mlo run`` decides with the same file. The
options are shortcuts for keys of that file and, when given, win over it:
``--clutter-threshold`` is ``[evidence] clutter_threshold``, ``--cone-model`` is
``[classify] cone_model`` and ``--include-false-alarms`` is ``[classify]
classify_false_alarms = true``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from mlo.atomic import atomic_write
from mlo.errors import MLOError
from pipeline.commands.detect import CONTACT_COLUMNS, GEOMETRY_FIELDS, load_config

__all__ = ["add_arguments", "classified_table", "read_detect_dir", "run"]

_ARRAYS = ("snippet", "highlight_mask", "shadow_mask", "highlight_contour", "shadow_contour")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``mlo classify``."""
    parser.add_argument("dir", type=Path, help="output folder of 'mlo detect'")
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE",
        help="TOML configuration of 'mlo run' ([classify], [evidence]); the options below "
        "win over it",
    )
    parser.add_argument(
        "--clutter-threshold",
        type=float,
        default=None,
        metavar="T",
        help="clutter threshold of the mass function, [evidence] clutter_threshold "
        "(default 0.18, as in the paper)",
    )
    parser.add_argument(
        "--cone-model",
        choices=("paper", "three_parameter"),
        default=None,
        help="truncated cone, [classify] cone_model: the paper's fixed ratios (default) or "
        "three parameters",
    )
    parser.add_argument(
        "--include-false-alarms",
        action="store_true",
        help="also classify contacts that extraction flagged as false alarms, [classify] "
        "classify_false_alarms = true",
    )


#: Options of ``mlo classify`` -> the classifier keyword they set when given.
_OPTION_KEYS: dict[str, str] = {
    "clutter_threshold": "clutter_threshold",
    "cone_model": "cone_model",
}


def read_detect_dir(folder: Path) -> list[Any]:
    """The contacts written by ``mlo detect`` into ``folder``.

    Positions and geometry come from each contact's ``<id>__geometry`` in
    ``contacts.npz`` (unrounded, :data:`~pipeline.commands.detect.GEOMETRY_FIELDS`),
    or, in the folder of an earlier ``mlo detect`` that wrote none, from the table.

    Raises
    ------
    MLOError
        A file is missing or does not hold what ``mlo detect`` writes (naming it).
    """
    import pandas as pd

    from mlo.contact import Contact, ContactGeometry
    from pipeline.report import csv_restore

    table_path, arrays_path = folder / "contacts.csv", folder / "contacts.npz"
    for path in (table_path, arrays_path):
        if not path.is_file():
            msg = "missing: not the output folder of 'mlo detect'"
            raise MLOError(msg, path=path)
    try:
        table = csv_restore(
            pd.read_csv(table_path, keep_default_na=False, dtype={"false_alarm": str})
        )
    except (ValueError, pd.errors.ParserError) as exc:
        msg = f"cannot read the contacts table: {exc}"
        raise MLOError(msg, path=table_path) from exc
    # object_ground_range_m came later: a table of an earlier `mlo detect` has none (the
    # contact's position then falls back to the highlight centroid)
    needed = set(CONTACT_COLUMNS) - {"object_ground_range_m"}
    missing = sorted(needed - set(table.columns))
    if missing:
        msg = f"columns {missing} missing"
        raise MLOError(msg, path=table_path)
    contacts = []
    try:
        with np.load(arrays_path, allow_pickle=False) as arrays:
            for row in table.itertuples(index=False):
                cid = str(row.contact_id)
                keys = [f"{cid}__{name}" for name in _ARRAYS]
                absent = [k for k in keys if k not in arrays.files]
                if absent:
                    msg = f"arrays {absent} missing"
                    raise MLOError(msg, path=arrays_path)
                numbers = _geometry(row, arrays.get(f"{cid}__geometry"))
                geometry = ContactGeometry(
                    altitude_m=numbers["altitude_m"],
                    range0_m=numbers["range0_m"],
                    pixel_along_m=numbers["pixel_along_m"],
                    pixel_across_m=numbers["pixel_across_m"],
                    heading_deg=numbers["heading_deg"],
                    side=str(row.side),
                )
                contacts.append(
                    Contact(
                        contact_id=cid,
                        leg_id=str(row.leg),
                        side=str(row.side),
                        ping=numbers["ping"],
                        ground_range_m=numbers["ground_range_m"],
                        object_ground_range_m=numbers["object_ground_range_m"],
                        geometry=geometry,
                        snippet=arrays[keys[0]],
                        highlight_mask=arrays[keys[1]].astype(bool),
                        shadow_mask=arrays[keys[2]].astype(bool),
                        highlight_contour=arrays[keys[3]],
                        shadow_contour=arrays[keys[4]],
                        row0=int(row.row0),
                        false_alarm=str(row.false_alarm) or None,
                    )
                )
    except (OSError, ValueError) as exc:
        msg = f"cannot read the contact arrays: {exc}"
        raise MLOError(msg, path=arrays_path) from exc
    return contacts


def _geometry(row: Any, saved: np.ndarray | None) -> dict[str, float]:
    """A contact's :data:`GEOMETRY_FIELDS`: from ``contacts.npz`` when saved, else the table.

    Raises
    ------
    ValueError
        A saved array of the wrong shape.
    """
    if saved is not None:
        values = np.asarray(saved, dtype=np.float64)
        if values.shape != (len(GEOMETRY_FIELDS),):
            msg = f"geometry of shape {values.shape}, expected ({len(GEOMETRY_FIELDS)},)"
            raise ValueError(msg)
        return {name: float(v) for name, v in zip(GEOMETRY_FIELDS, values, strict=True)}
    later = "object_ground_range_m"  # a table of an earlier `mlo detect` has none
    numbers = {name: float(getattr(row, name)) for name in GEOMETRY_FIELDS if name != later}
    numbers[later] = float(getattr(row, later, "") or "nan")
    return numbers


def classified_table(contacts: list[Any]) -> Any:
    """A :class:`pandas.DataFrame`, one row per classified contact (module doc columns)."""
    import pandas as pd

    from mlo.contact import CLASSES
    from mlo.evidence import FRAME, belief, decide, plausibility

    rows = []
    for c in contacts:
        bel, pl = belief(c.mass), plausibility(c.mass)
        row: dict[str, Any] = {
            "contact_id": c.contact_id,
            "leg": c.leg_id,
            "side": c.side,
            "ping": c.ping,
            "ground_range_m": c.ground_range_m,
            "decision": decide(c.mass),
        }
        row.update({f"bel_{name}": float(bel[1 << i]) for i, name in enumerate(FRAME)})
        row.update({f"pl_{name}": float(pl[1 << i]) for i, name in enumerate(FRAME)})
        # The mine classes first, then any other shape fitted ([classify] clutter_shapes).
        for cls in [*CLASSES, *(k for k in c.fits if k not in CLASSES)]:
            fit = c.fits[cls]
            row[f"{cls}_hausdorff_m"] = fit.hausdorff_m
            for name in ("omega_haus", "omega_par", "omega_high", "omega_final"):
                row[f"{cls}_{name}"] = getattr(fit, name)
            row[f"{cls}_skipped"] = fit.skipped or ""
            row.update({f"{cls}_{k}": v for k, v in fit.params.items()})
        row["time_ms"] = 1e3 * c.info["classify"]["time_s"]
        rows.append(row)
    return pd.DataFrame(rows)


def run(args: argparse.Namespace) -> int:
    """Classify the contacts of a detect folder; write ``classified.csv`` and ``classify.json``."""
    from mlo import __version__
    from mlo.classify import classify_contacts
    from pipeline.report import csv_rounded, csv_safe

    folder = Path(args.dir)
    config = load_config(args.config)
    kwargs = {**config.classify.kwargs(), **config.evidence.kwargs()}  # as mlo run passes them
    for option, key in _OPTION_KEYS.items():
        if getattr(args, option) is not None:
            kwargs[key] = getattr(args, option)
    include = args.include_false_alarms or config.classify.classify_false_alarms
    contacts = read_detect_dir(folder)
    todo = [c for c in contacts if include or c.false_alarm is None]
    start = time.perf_counter()
    done = classify_contacts(todo, **kwargs)
    elapsed = time.perf_counter() - start
    table = classified_table(done)
    # mlo run's fixed precision; text cells escaped against formula injection
    csv = csv_safe(csv_rounded(table)).to_csv(index=False)
    with atomic_write(folder / "classified.csv") as f:
        f.write(csv.encode())
    decisions = table["decision"].value_counts().to_dict() if len(table) else {}
    summary = {
        "dir": str(folder),
        "software": f"mlo {__version__}",
        "params": kwargs,
        **({} if args.config is None else {"config": str(args.config)}),
        "contacts": len(contacts),
        "classified": len(done),
        "false_alarms_not_classified": len(contacts) - len(done),
        "decisions": {str(k): int(v) for k, v in decisions.items()},
        "skipped_classes": sum(c.info["classify"]["n_skipped"] for c in done),
        "evaluations": sum(sum(c.info["classify"]["n_evaluated"].values()) for c in done),
        "time_s": elapsed,
        "median_ms_per_contact": float(np.median(table["time_ms"])) if len(table) else 0.0,
    }
    with atomic_write(folder / "classify.json", "w") as f:
        f.write(json.dumps(summary, indent=2))
    counts = ", ".join(f"{k} {v}" for k, v in sorted(summary["decisions"].items())) or "none"
    print(
        f"{folder}: classified {len(done)} of {len(contacts)} contacts ({counts}) in "
        f"{elapsed:.2f} s; wrote {folder}/classified.csv, classify.json"
    )
    return 0
