"""``mlo detect FILE --out DIR``: detect and extract the contacts of one leg.

Reads the XTF leg (:func:`mlo.io.open_xtf`), makes it a ground-range leg
(:func:`mlo.preprocess.preprocess`), finds the contacts (:func:`mlo.extract.find_contacts`:
MRF detection, cooperating snakes, false-alarm flags) and writes into DIR:

- ``contacts.csv``: one row per contact (flagged false alarms included, with the reason):
  ``contact_id, leg, side, ping, ground_range_m, object_ground_range_m, row0, range0_m,
  altitude_m, heading_deg, pixel_along_m, pixel_across_m, false_alarm, along_m, shadow_length_m,
  highlight_area_m2, shadow_area_m2, shadow_ratio, highlight_ratio``;
- ``contacts.npz``: per contact ``<id>__snippet``, ``<id>__highlight_mask``,
  ``<id>__shadow_mask``, ``<id>__highlight_contour``, ``<id>__shadow_contour``
  (snippet frame of :mod:`mlo.contact`);
- ``detect.json``: detection statistics (tiles, tiles skipped by the prescreen, timing),
  the parameters and the software version;
- ``contacts.png``: both sides with every contact's contours (red highlight, cyan
  shadow; labels yellow for contacts, magenta for flagged false alarms).

Every file is written to a temporary name and renamed into place, so an interrupted
run leaves either the previous file or none.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mlo.atomic import atomic_write

if TYPE_CHECKING:
    import xarray as xr
    from matplotlib.figure import Figure

    from mlo.contact import Contact

__all__ = [
    "CONTACT_COLUMNS",
    "SIZE_COLUMNS",
    "add_arguments",
    "contacts_figure",
    "contacts_table",
    "run",
]

#: Columns of ``contacts.csv`` that rebuild a Contact (``mlo classify`` reads them).
CONTACT_COLUMNS: tuple[str, ...] = (
    "contact_id",
    "leg",
    "side",
    "ping",
    "ground_range_m",
    "object_ground_range_m",
    "row0",
    "range0_m",
    "altitude_m",
    "heading_deg",
    "pixel_along_m",
    "pixel_across_m",
    "false_alarm",
)
#: Size measurements of each contact, for review.
SIZE_COLUMNS: tuple[str, ...] = (
    "along_m",
    "shadow_length_m",
    "highlight_area_m2",
    "shadow_area_m2",
    "shadow_ratio",
    "highlight_ratio",
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``mlo detect``."""
    parser.add_argument("file", type=Path, help="XTF file")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument(
        "--pixel-size",
        type=float,
        default=None,
        metavar="M",
        help="ground-range pixel size in metres (default: the along-track ping spacing)",
    )
    parser.add_argument(
        "--altitude",
        choices=("recorded", "bottom_track"),
        default="recorded",
        help="altitude for the water column and ground range: the file's (default), or "
        "the sonar's own first bottom return",
    )
    parser.add_argument(
        "--no-prescreen",
        action="store_true",
        help="run the MRF on every tile (default: skip tiles that hold only seabed)",
    )
    parser.add_argument("--dpi", type=int, default=110, help="resolution of the PNG")


def contacts_table(contacts: list[Contact]) -> Any:
    """A :class:`pandas.DataFrame` with one row per contact (columns as in the module doc)."""
    import pandas as pd

    rows = []
    for c in contacts:
        sizes = c.info.get("extract", {}).get("sizes", {})
        rows.append(
            {
                "contact_id": c.contact_id,
                "leg": c.leg_id,
                "side": c.side,
                "ping": round(c.ping, 2),
                "ground_range_m": round(c.ground_range_m, 3),
                "object_ground_range_m": round(c.object_ground_range_m, 3),
                "row0": c.row0,
                "range0_m": round(c.geometry.range0_m, 3),
                "altitude_m": round(c.geometry.altitude_m, 3),
                "heading_deg": round(c.geometry.heading_deg, 2),
                "pixel_along_m": c.geometry.pixel_along_m,
                "pixel_across_m": c.geometry.pixel_across_m,
                "false_alarm": c.false_alarm or "",
                **{k: sizes.get(k, np.nan) for k in SIZE_COLUMNS},
            }
        )
    return pd.DataFrame(rows, columns=[*CONTACT_COLUMNS, *SIZE_COLUMNS])


def contacts_figure(gr_leg: xr.Dataset, contacts: list[Contact], *, title: str = "") -> Figure:
    """Both sides of a computed GR leg (pings down, range away from nadir) with contours."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from mlo.leg import SIDES

    along = float(gr_leg.attrs["pixel_along_m"])
    across = float(gr_leg.attrs["pixel_across_m"])
    gr0 = float(gr_leg["ground_range"].values[0])
    n_ping = gr_leg.sizes["ping"]
    n_gr = gr_leg.sizes["ground_range"]
    height = min(max(6.0, 12.0 * n_ping * along / max(n_gr * across, 1.0) / 2), 30.0)
    fig = Figure(figsize=(12.0, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    cmap = matplotlib.colormaps["gray"].with_extremes(bad="midnightblue")
    for ax, side in zip(axes, SIDES, strict=True):
        img = np.asarray(gr_leg["intensity"].sel(side=side).values, dtype=np.float32)
        finite = img[np.isfinite(img)]
        vmax = float(np.percentile(finite, 99.0)) if finite.size else 1.0
        ax.imshow(
            img, cmap=cmap, vmin=0.0, vmax=vmax, aspect=along / across, interpolation="nearest"
        )
        for c in contacts:
            if c.side != side:
                continue
            col0 = (c.geometry.range0_m - gr0) / across
            for contour, colour in ((c.highlight_contour, "red"), (c.shadow_contour, "cyan")):
                if len(contour):
                    ax.plot(contour[:, 1] + col0, contour[:, 0] + c.row0, color=colour, lw=0.8)
            ax.annotate(
                c.contact_id.rsplit("-", 1)[-1],
                ((c.ground_range_m - gr0) / across, c.ping),
                xytext=(6, -6),
                textcoords="offset points",
                color="magenta" if c.false_alarm else "yellow",
                fontsize=7,
            )
        ax.set_title(side)
        ax.set_xlabel(f"ground range bin ({across:.3f} m)")
        ax.set_ylabel(f"ping ({along:.3f} m)")
    n_ok = sum(c.false_alarm is None for c in contacts)
    fig.suptitle(f"{title}: {n_ok} contacts, {len(contacts) - n_ok} flagged false alarms")
    return fig


def run(args: argparse.Namespace) -> int:
    """Detect and extract the contacts of one leg; write table, snippets, stats and picture."""
    from mlo import __version__
    from mlo.detect import detect
    from mlo.extract import extract
    from mlo.io import open_xtf
    from mlo.preprocess import preprocess

    leg = open_xtf(args.file)
    gr_leg = preprocess(leg, pixel_size_m=args.pixel_size, altitude=args.altitude).load()
    detections = detect(gr_leg, use_prescreen=not args.no_prescreen)
    contacts = extract(gr_leg, detections)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    table = contacts_table(contacts)
    from pipeline.report import csv_safe  # text cells escaped against formula injection

    csv = csv_safe(table).to_csv(index=False)
    with atomic_write(out / "contacts.csv") as f:
        f.write(csv.encode())
    arrays: dict[str, np.ndarray] = {}
    for c in contacts:
        for name in (
            "snippet",
            "highlight_mask",
            "shadow_mask",
            "highlight_contour",
            "shadow_contour",
        ):
            arrays[f"{c.contact_id}__{name}"] = np.asarray(getattr(c, name))
    with atomic_write(out / "contacts.npz") as f:
        np.savez_compressed(f, **arrays)
    summary = {
        "file": str(args.file),
        "leg_id": str(gr_leg.attrs.get("leg_id", "")),
        "software": f"mlo {__version__}",
        "contacts": len(contacts),
        "false_alarms": sum(c.false_alarm is not None for c in contacts),
        "stats": detections.stats,
        "detect_params": detections.params,
        "preprocess": {"pixel_size_m": args.pixel_size, "altitude": args.altitude},
    }
    with atomic_write(out / "detect.json", "w") as f:
        f.write(json.dumps(summary, indent=2, default=float))
    fig = contacts_figure(gr_leg, contacts, title=str(gr_leg.attrs.get("leg_id", "")))
    with atomic_write(out / "contacts.png") as f:
        fig.savefig(f, format="png", dpi=args.dpi)
    n_ok = summary["contacts"] - summary["false_alarms"]
    st = detections.stats
    print(
        f"{args.file}: {n_ok} contacts, {summary['false_alarms']} flagged false alarms; "
        f"{st['tiles_skipped']} of {st['tiles']} tiles skipped by the prescreen; "
        f"wrote {out}/contacts.csv, contacts.npz, detect.json, contacts.png"
    )
    return 0
