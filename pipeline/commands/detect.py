"""``mlo detect FILE --out DIR [--config FILE]``: detect and extract the contacts of one leg.

Reads the leg (:func:`mlo.io.open_leg`), makes it a ground-range leg
(:func:`mlo.preprocess.preprocess`), finds the contacts (:func:`mlo.extract.find_contacts`:
MRF detection, cooperating snakes, false-alarm flags; the chain ``mlo run`` uses) and
writes into DIR:

- ``contacts.csv``: one row per contact (flagged false alarms included, with the reason):
  ``contact_id, leg, side, ping, ground_range_m, object_ground_range_m, row0, range0_m,
  altitude_m, heading_deg, pixel_along_m, pixel_across_m, false_alarm, along_m, shadow_length_m,
  highlight_area_m2, shadow_area_m2, shadow_ratio, highlight_ratio``.
  Numbers have the fixed precision of ``mlo run``'s tables
  (:func:`pipeline.report.csv_rounded`: ``ping`` 2 decimals, metres and degrees 3,
  ratios and areas 6), so that a contact carries the same text in both;
- ``contacts.npz``: per contact ``<id>__snippet``, ``<id>__highlight_mask``,
  ``<id>__shadow_mask``, ``<id>__highlight_contour``, ``<id>__shadow_contour``
  (snippet frame of :mod:`mlo.contact`) and ``<id>__geometry``, the numbers of
  :data:`GEOMETRY_FIELDS` unrounded (``mlo classify`` rebuilds the contact from them,
  as ``mlo run`` classifies it, not from the table's rounded ones);
- ``detect.json``: detection statistics (tiles, tiles skipped by the prescreen, timing),
  the parameters and the software version;
- ``contacts.png``: both sides as one sidescan waterfall, in the picture convention of
  ``mlo quicklook``: ping 0 at the top and time running down, port on the left with
  ground range increasing to the left from the centre line (nadir), starboard on the
  right, axes in metres; every contact's contours (red highlight, cyan shadow; labels
  yellow for kept contacts, magenta for flagged false alarms), with a legend.

The summary line and the picture's title count every contact the files hold:
``17 contacts (9 kept, 8 flagged as false alarms)``. ``--altitude`` defaults to
``recorded``, as ``[preprocess] altitude``, ``mlo quicklook`` and ``mlo run``.

Every file is written to a temporary name and renamed into place, so an interrupted
run leaves either the previous file or none.

Parameters come from ``--config FILE``, the TOML file of ``mlo run``
(:meth:`pipeline.config.PipelineConfig.from_toml`; its ``[io]``, ``[preprocess]``,
``[detect]`` and ``[extract]`` sections), or its defaults without one, so that
``mlo detect`` finds the contacts ``mlo run`` finds on the same leg with the same file
(contacts are named by the file's stem, as ``mlo run`` names a leg whose stem no other
input shares). The options are shortcuts for keys of that file and, when given, win
over it: ``--pixel-size`` is ``[preprocess] pixel_size_m``, ``--altitude`` is
``[preprocess] altitude`` and ``--no-prescreen`` is ``[detect] use_prescreen = false``.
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
    from pipeline.config import PipelineConfig

__all__ = [
    "CONTACT_COLUMNS",
    "GEOMETRY_FIELDS",
    "SIZE_COLUMNS",
    "add_arguments",
    "contacts_figure",
    "contacts_table",
    "geometry_numbers",
    "load_config",
    "run",
    "stage_kwargs",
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
#: The numbers of ``<id>__geometry`` in ``contacts.npz``, in order: a contact's
#: position and geometry at full precision (float64).
GEOMETRY_FIELDS: tuple[str, ...] = (
    "ping",
    "ground_range_m",
    "object_ground_range_m",
    "range0_m",
    "altitude_m",
    "heading_deg",
    "pixel_along_m",
    "pixel_across_m",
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
        "--config",
        type=Path,
        default=None,
        metavar="FILE",
        help="TOML configuration of 'mlo run' ([io], [preprocess], [detect], [extract]); "
        "the options below win over it",
    )
    parser.add_argument(
        "--pixel-size",
        type=float,
        default=None,
        metavar="M",
        help="ground-range pixel size in metres, [preprocess] pixel_size_m (default: the "
        "along-track ping spacing)",
    )
    parser.add_argument(
        "--altitude",
        choices=("recorded", "bottom_track"),
        default=None,
        help="altitude for the water column and ground range, [preprocess] altitude: the "
        "file's (default), or the sonar's own first bottom return",
    )
    parser.add_argument(
        "--no-prescreen",
        action="store_true",
        help="run the MRF on every tile, [detect] use_prescreen = false (default: skip "
        "tiles that hold only seabed)",
    )
    parser.add_argument("--dpi", type=int, default=110, help="resolution of the PNG")


def contacts_table(contacts: list[Contact]) -> Any:
    """A :class:`pandas.DataFrame` with one row per contact (columns as in the module doc).

    Numbers at full precision: ``contacts.csv`` rounds them (:func:`pipeline.report.csv_rounded`).
    """
    import pandas as pd

    rows = []
    for c in contacts:
        sizes = c.info.get("extract", {}).get("sizes", {})
        rows.append(
            {
                "contact_id": c.contact_id,
                "leg": c.leg_id,
                "side": c.side,
                "ping": float(c.ping),
                "ground_range_m": float(c.ground_range_m),
                "object_ground_range_m": float(c.object_ground_range_m),
                "row0": c.row0,
                "range0_m": float(c.geometry.range0_m),
                "altitude_m": float(c.geometry.altitude_m),
                "heading_deg": float(c.geometry.heading_deg),
                "pixel_along_m": c.geometry.pixel_along_m,
                "pixel_across_m": c.geometry.pixel_across_m,
                "false_alarm": c.false_alarm or "",
                **{k: sizes.get(k, np.nan) for k in SIZE_COLUMNS},
            }
        )
    return pd.DataFrame(rows, columns=[*CONTACT_COLUMNS, *SIZE_COLUMNS])


def geometry_numbers(contact: Contact) -> np.ndarray:
    """The contact's :data:`GEOMETRY_FIELDS`, unrounded: float64 array, shape (8,)."""
    g = contact.geometry
    return np.array(
        [
            contact.ping,
            contact.ground_range_m,
            contact.object_ground_range_m,
            g.range0_m,
            g.altitude_m,
            g.heading_deg,
            g.pixel_along_m,
            g.pixel_across_m,
        ],
        dtype=np.float64,
    )


def contacts_figure(gr_leg: xr.Dataset, contacts: list[Contact], *, title: str = "") -> Figure:
    """Both sides of a computed GR leg as one sidescan waterfall, with every contact's contours.

    The picture convention of ``mlo quicklook``
    (:func:`pipeline.commands.quicklook.waterfall_extent`): ping 0 at the top and time
    running down, port on the left with ground range increasing to the left from the
    centre line, starboard on the right; axes in metres. Highlight outlines red,
    shadow outlines cyan, labels yellow (kept) or magenta (flagged false alarm), as
    the legend says.
    """
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from pipeline.commands.quicklook import _waterfall, waterfall_extent

    along = float(gr_leg.attrs["pixel_along_m"])
    across = float(gr_leg.attrs["pixel_across_m"])
    n_ping = gr_leg.sizes["ping"]
    n_gr = gr_leg.sizes["ground_range"]
    height = min(max(6.0, 12.0 * n_ping * along / max(2 * n_gr * across, 1.0)), 30.0)
    fig = Figure(figsize=(12.0, height), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    cmap = matplotlib.colormaps["gray"].with_extremes(bad="midnightblue")
    img = np.asarray(_waterfall(gr_leg), dtype=np.float32)
    finite = img[np.isfinite(img)]
    vmax = float(np.percentile(finite, 99.0)) if finite.size else 1.0
    ax.imshow(
        img,
        cmap=cmap,
        vmin=0.0,
        vmax=vmax,
        origin="upper",
        extent=waterfall_extent(gr_leg),
        aspect="equal",
        interpolation="nearest",
    )
    ax.axvline(0.0, color="tab:orange", lw=0.6, alpha=0.6)
    for c in contacts:
        sign = -1.0 if c.side == "port" else 1.0
        for contour, colour in ((c.highlight_contour, "red"), (c.shadow_contour, "cyan")):
            if len(contour):
                x = sign * (c.geometry.range0_m + contour[:, 1] * across)
                ax.plot(x, (contour[:, 0] + c.row0) * along, color=colour, lw=0.8)
        ax.annotate(
            c.contact_id.rsplit("-", 1)[-1],
            (sign * c.ground_range_m, c.ping * along),
            xytext=(6, -6),
            textcoords="offset points",
            color="magenta" if c.false_alarm else "yellow",
            fontsize=7,
        )
    ax.set_xlabel("ground range (m): port  <-  nadir  ->  starboard")
    ax.set_ylabel(f"along track from ping 0 (m, {along:.3f} m per ping)")
    ax.text(0.02, 0.99, "PORT", transform=ax.transAxes, va="top", color="w")
    ax.text(0.98, 0.99, "STARBOARD", transform=ax.transAxes, va="top", ha="right", color="w")
    handles = [
        Line2D([], [], color="red", lw=1.5, label="highlight outline"),
        Line2D([], [], color="cyan", lw=1.5, label="shadow outline"),
        Line2D([], [], ls="", marker="$1$", color="yellow", label="contact kept"),
        Line2D([], [], ls="", marker="$1$", color="magenta", label="flagged false alarm"),
    ]
    ax.legend(handles=handles, loc="lower right", fontsize="small", facecolor="0.3")
    n_ok = sum(c.false_alarm is None for c in contacts)
    fig.suptitle(f"{title}: {_count_line(len(contacts), n_ok)}")
    return fig


def _count_line(n: int, n_kept: int) -> str:
    """'17 contacts (9 kept, 8 flagged as false alarms)'."""
    word = "contact" if n == 1 else "contacts"
    return f"{n} {word} ({n_kept} kept, {n - n_kept} flagged as false alarms)"


def load_config(path: Path | None) -> PipelineConfig:
    """The configuration of ``--config FILE`` (:meth:`PipelineConfig.from_toml`), or the default.

    Raises
    ------
    ConfigError
        The file cannot be read or holds a bad value (naming the section and key).
    """
    from pipeline.config import PipelineConfig

    return PipelineConfig() if path is None else PipelineConfig.from_toml(path)


#: Options of ``mlo detect`` -> (section, key) of the configuration they set when given.
_OPTION_KEYS: dict[str, tuple[str, str]] = {
    "pixel_size": ("preprocess", "pixel_size_m"),
    "altitude": ("preprocess", "altitude"),
}


def stage_kwargs(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """The keywords of each stage: ``--config`` (or the defaults), then the options given.

    Returns
    -------
    dict
        ``{"io": ..., "preprocess": ..., "detect": ..., "extract": ...}``, the keyword
        arguments of :func:`mlo.io.open_leg`, :func:`mlo.preprocess.preprocess`,
        :func:`mlo.detect.detect` and :func:`mlo.extract.extract`, as ``mlo run``
        passes them.
    """
    config = load_config(args.config)
    kw = {
        name: getattr(config, name).kwargs() for name in ("io", "preprocess", "detect", "extract")
    }
    for option, (section, key) in _OPTION_KEYS.items():
        value = getattr(args, option)
        if value is not None:
            kw[section][key] = value
    if args.no_prescreen:
        kw["detect"]["use_prescreen"] = False
    return kw


def run(args: argparse.Namespace) -> int:
    """Detect and extract the contacts of one leg; write table, snippets, stats and picture."""
    from mlo import __version__
    from mlo.extract import find_contacts
    from mlo.io import open_leg
    from mlo.preprocess import preprocess

    kw = stage_kwargs(args)
    leg = open_leg(args.file, **kw["io"])
    gr_leg = preprocess(leg, **kw["preprocess"]).load()
    contacts, detections = find_contacts(
        gr_leg, detect_params=kw["detect"], return_detections=True, **kw["extract"]
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    table = contacts_table(contacts)
    from pipeline.report import csv_rounded, csv_safe

    # mlo run's fixed precision; text cells escaped against formula injection
    csv = csv_safe(csv_rounded(table)).to_csv(index=False)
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
        arrays[f"{c.contact_id}__geometry"] = geometry_numbers(c)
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
        "preprocess": {k: kw["preprocess"][k] for k in ("pixel_size_m", "altitude")},
    }
    if args.config is not None:
        summary["config"] = str(args.config)
    with atomic_write(out / "detect.json", "w") as f:
        f.write(json.dumps(summary, indent=2, default=float))
    fig = contacts_figure(gr_leg, contacts, title=str(gr_leg.attrs.get("leg_id", "")))
    with atomic_write(out / "contacts.png") as f:
        fig.savefig(f, format="png", dpi=args.dpi)
    n_ok = summary["contacts"] - summary["false_alarms"]
    st = detections.stats
    print(
        f"{args.file}: {_count_line(summary['contacts'], n_ok)}; "
        f"{st['tiles_skipped']} of {st['tiles']} tiles skipped by the prescreen; "
        f"wrote {out}/contacts.csv, contacts.npz, detect.json, contacts.png"
    )
    return 0
