"""``mlo quicklook FILE --out PNG``: ground-range waterfall of both sides with the nav track.

The left panel is the waterfall in the sidescan convention that ``mlo detect``'s
picture shares (:func:`waterfall_extent`): ping 0 at the top and time running down,
port on the left with ground range increasing to the left from the centre line
(nadir), starboard on the right with range increasing to the right; both axes in
metres (across track: ground range, port negative; along track: distance from
ping 0, ``ping * pixel_along_m``), so the ground-range pixels show at their true
aspect. Intensity is the normalised ground-range image
(:func:`mlo.preprocess.preprocess`, by default with the file's recorded altitude,
``--altitude recorded``, the default of ``[preprocess] altitude`` and of ``mlo
detect`` and ``mlo run``) in dB with a percentile contrast stretch (no-data pixels
in dark blue). The right panel is the towfish track in
the survey's UTM CRS (:class:`mlo.geo.Georeferencer`) with both swath edges.
With ``--seabed`` the waterfall is overlaid with the seabed class of every tile
(:func:`mlo.seabed.seabed_map`, texture statistics only, without MRF labels, so that
the quicklook stays quick): semi-transparent colours per class, no colour where there
is too little data, and a legend with each class's share of the imaged area.
Drawn with :class:`matplotlib.figure.Figure` and the Agg canvas: no pyplot, no
global rcParams changes.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import xarray as xr
    from matplotlib.figure import Figure

__all__ = ["SEABED_COLOURS", "add_arguments", "quicklook_figure", "run", "waterfall_extent"]

#: Overlay colour of each seabed class (:data:`mlo.seabed.SEABED_CLASSES`); None: not drawn.
SEABED_COLOURS: dict[str, str | None] = {
    "none": None,
    "smooth": "tab:green",
    "rippled": "tab:cyan",
    "rough": "tab:red",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``mlo quicklook``."""
    parser.add_argument("file", type=Path, help="XTF file")
    parser.add_argument("--out", type=Path, required=True, help="PNG file to write")
    parser.add_argument(
        "--pixel-size",
        type=float,
        default=None,
        metavar="M",
        help="ground-range pixel size in metres (default: the along-track ping spacing)",
    )
    parser.add_argument(
        "--percentiles",
        type=float,
        nargs=2,
        default=(1.0, 99.5),
        metavar=("LO", "HI"),
        help="contrast stretch between these percentiles of the dB image (default 1 99.5)",
    )
    parser.add_argument(
        "--altitude",
        choices=("recorded", "bottom_track"),
        default="recorded",
        help="altitude for the water column and ground range, as [preprocess] altitude: "
        "the file's (default, as in 'mlo detect' and 'mlo run'), or the sonar's own first "
        "bottom return",
    )
    parser.add_argument(
        "--layback", type=float, default=0.0, metavar="M", help="towfish layback in metres"
    )
    parser.add_argument("--dpi", type=int, default=120, help="resolution of the PNG (default 120)")
    parser.add_argument(
        "--seabed",
        action="store_true",
        help="overlay the seabed class of every tile (mlo.seabed.seabed_map: smooth, "
        "rippled, rough; texture only, no MRF labels)",
    )
    parser.add_argument(
        "--seabed-tile",
        type=float,
        default=10.0,
        metavar="M",
        help="seabed tile size in metres, with --seabed (default 10)",
    )


def _waterfall(gr_leg: xr.Dataset) -> np.ndarray:
    """(ping, 2 x n_ground) image: port mirrored (far range first), then starboard."""
    values = np.asarray(gr_leg["intensity"].transpose("side", "ping", "ground_range").values)
    return np.concatenate([values[0][:, ::-1], values[1]], axis=1)


def waterfall_extent(gr_leg: xr.Dataset) -> tuple[float, float, float, float]:
    """The ``imshow`` extent (left, right, bottom, top) in metres of :func:`_waterfall`.

    Across track: -edge (port, far range) to +edge (starboard, far range), nadir at 0;
    along track: ping 0 at the top (``top = -pixel_along_m / 2``), the last ping at the
    bottom, so that time runs down the picture. Used by ``mlo quicklook`` and
    ``mlo detect`` alike.
    """
    ground = np.asarray(gr_leg["ground_range"].values)
    pixel = float(gr_leg.attrs["pixel_across_m"])
    along = float(gr_leg.attrs["pixel_along_m"])
    edge = float(ground[-1] + 0.5 * pixel)
    n_ping = gr_leg.sizes["ping"]
    return (-edge, edge, (n_ping - 0.5) * along, -0.5 * along)


def quicklook_figure(
    gr_leg: xr.Dataset,
    *,
    percentiles: tuple[float, float] = (1.0, 99.5),
    layback_m: float = 0.0,
    title: str | None = None,
    seabed: xr.Dataset | None = None,
    seabed_alpha: float = 0.3,
) -> Figure:
    """The quicklook figure of a computed (numpy-backed) GR leg.

    Parameters
    ----------
    gr_leg : xarray.Dataset
        A ground-range leg (see :func:`mlo.preprocess.to_ground_range`).
    percentiles : (float, float), default (1.0, 99.5)
        Contrast stretch limits, percentiles of the finite dB values, 0 <= lo < hi <= 100.
    layback_m : float, default 0.0
        Passed to :class:`mlo.geo.Georeferencer` for the track panel.
    title : str, optional
        Figure title; default the leg id with its size.
    seabed : xarray.Dataset, optional
        A seabed map of this leg (:func:`mlo.seabed.seabed_map`), drawn over the
        waterfall in :data:`SEABED_COLOURS` with a legend.
    seabed_alpha : float, default 0.3
        Opacity of the seabed overlay, in (0, 1].

    Returns
    -------
    matplotlib.figure.Figure
        With an Agg canvas attached (``fig.savefig`` writes PNG).
    """
    # Imported here, not at module level: pipeline.cli imports every command module
    # to build its parser, and `mlo --help` must not pay for matplotlib.
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from mlo.geo import Georeferencer

    if not 0.0 < seabed_alpha <= 1.0:
        msg = f"seabed_alpha must be in (0, 1], got {seabed_alpha}"
        raise ValueError(msg)
    lo_pct, hi_pct = (float(p) for p in percentiles)
    if not 0.0 <= lo_pct < hi_pct <= 100.0:
        msg = f"percentiles must satisfy 0 <= lo < hi <= 100, got {percentiles}"
        raise ValueError(msg)
    image = _waterfall(gr_leg)
    positive = np.isfinite(image) & (image > 0)
    db = np.full(image.shape, np.nan, dtype=np.float32)
    db[positive] = 10.0 * np.log10(image[positive])
    if positive.any():
        vmin, vmax = np.percentile(db[positive], [lo_pct, hi_pct])
    else:
        vmin, vmax = -10.0, 10.0
    ground = np.asarray(gr_leg["ground_range"].values)
    pixel = float(gr_leg.attrs["pixel_across_m"])
    along = float(gr_leg.attrs["pixel_along_m"])
    edge = float(ground[-1] + 0.5 * pixel)
    n_ping = gr_leg.sizes["ping"]

    fig = Figure(figsize=(13.0, 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax_img, ax_nav = fig.subplots(1, 2, width_ratios=[1.6, 1.0])
    cmap = matplotlib.colormaps["gray"].with_extremes(bad="midnightblue")
    shown = ax_img.imshow(
        db,
        cmap=cmap,
        vmin=vmin,
        vmax=vmax,
        origin="upper",
        interpolation="antialiased",
        extent=waterfall_extent(gr_leg),
        aspect="equal",
    )
    ax_img.axvline(0.0, color="tab:orange", lw=0.6, alpha=0.6)
    ax_img.set_xlabel("ground range (m): port  <-  nadir  ->  starboard")
    ax_img.set_ylabel(f"along track from ping 0 (m, {along:.3f} m per ping)")
    ax_img.text(0.02, 0.98, "PORT", transform=ax_img.transAxes, va="top", color="w")
    ax_img.text(
        0.98, 0.98, "STARBOARD", transform=ax_img.transAxes, va="top", ha="right", color="w"
    )
    fig.colorbar(shown, ax=ax_img, shrink=0.6, label="normalised intensity (dB)")
    if seabed is not None:
        _draw_seabed(ax_img, seabed, along_m=along, alpha=seabed_alpha)

    geo = Georeferencer(gr_leg, layback_m=layback_m)
    x0, y0 = geo.x[0], geo.y[0]
    pings = np.arange(n_ping, dtype=np.float64)
    ax_nav.plot(geo.x - x0, geo.y - y0, color="k", lw=1.2, label="towfish track")
    for side, colour in (("port", "tab:red"), ("starboard", "tab:green")):
        ex, ey = geo.pixel_to_xy(np.full(n_ping, side), pings, np.full(n_ping, edge))
        ax_nav.plot(ex - x0, ey - y0, color=colour, lw=0.8, label=f"{side} swath edge")
    ax_nav.plot(0.0, 0.0, "o", color="tab:blue", label="first ping")
    ax_nav.plot(geo.x[-1] - x0, geo.y[-1] - y0, "s", color="tab:blue", label="last ping")
    ax_nav.set_aspect("equal", adjustable="datalim")
    ax_nav.set_xlabel(f"easting - {x0:.1f} (m)")
    ax_nav.set_ylabel(f"northing - {y0:.1f} (m)")
    ax_nav.set_title(f"navigation ({geo.crs.name})", fontsize="medium")
    ax_nav.grid(True, lw=0.3)
    ax_nav.legend(fontsize="small", loc="best")

    if title is None:
        title = (
            f"{gr_leg.attrs.get('leg_id', '')}: {n_ping} pings, ground range 0-{edge:.1f} m, "
            f"pixels {along:.3f} m x {pixel:.3f} m, altitude: {_altitude_source(gr_leg)}"
        )
    fig.suptitle(title)
    return fig


def _draw_seabed(ax: Any, smap: xr.Dataset, *, along_m: float, alpha: float) -> None:
    """Seabed classes per tile over the waterfall (port mirrored), with a legend."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    from mlo.seabed import SEABED_CLASSES, class_area_km2

    colours = [SEABED_COLOURS[c] or (0.0, 0.0, 0.0, 0.0) for c in SEABED_CLASSES]
    cmap = ListedColormap(colours)
    y_edges = np.append(smap["ping_start"].values, smap["ping_stop"].values[-1]) * along_m
    y_edges = y_edges - 0.5 * along_m
    g_edges = np.append(smap["ground_range_start"].values, smap["ground_range_stop"].values[-1])
    for side, sign in (("port", -1.0), ("starboard", 1.0)):
        codes = np.asarray(smap["seabed"].sel(side=side).transpose("tile_ping", "tile_col"))
        ax.pcolormesh(
            sign * g_edges,
            y_edges,
            codes,
            cmap=cmap,
            vmin=-0.5,
            vmax=len(SEABED_CLASSES) - 0.5,
            alpha=alpha,
            edgecolors="face",
            linewidth=0,
        )
    area = class_area_km2(smap).sel(side="total")
    total = float(area.sum())
    handles = [
        Patch(
            facecolor=SEABED_COLOURS[c],
            alpha=min(1.0, 2 * alpha),
            label=f"{c} {100 * float(area.sel(seabed=c)) / total:.0f} %" if total else c,
        )
        for c in SEABED_CLASSES
        if SEABED_COLOURS[c] is not None
    ]
    ax.legend(
        handles=handles,
        title=f"seabed ({smap.attrs['tile_m']:g} m tiles, share of the imaged area)",
        # below the axis label, off the image: the legend must hide no tile
        loc="upper center",
        bbox_to_anchor=(0.5, -0.09),
        ncols=len(handles),
        fontsize="small",
        title_fontsize="small",
    )


def _altitude_source(gr_leg: xr.Dataset) -> str:
    """'bottom track' when the leg's altitude came from mlo.preprocess.track_bottom."""
    return "bottom track" if "altitude_recorded" in gr_leg.coords else "recorded"


def run(args: argparse.Namespace) -> int:
    """Read the file, preprocess it, draw the quicklook and write the PNG."""
    from mlo.io import open_leg
    from mlo.preprocess import preprocess

    leg = open_leg(args.file)
    gr_leg = preprocess(leg, pixel_size_m=args.pixel_size, altitude=args.altitude).load()
    smap = None
    if args.seabed:
        from mlo.seabed import seabed_map

        smap = seabed_map(gr_leg, tile_m=args.seabed_tile)
    fig = quicklook_figure(
        gr_leg, percentiles=tuple(args.percentiles), layback_m=args.layback, seabed=smap
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format="png", dpi=args.dpi)
    summary: dict[str, Any] = {
        "pings": gr_leg.sizes["ping"],
        "ground_range_max_m": round(float(gr_leg.attrs["ground_range_max_m"]), 2),
        "pixel_along_m": round(float(gr_leg.attrs["pixel_along_m"]), 4),
        "pixel_across_m": round(float(gr_leg.attrs["pixel_across_m"]), 4),
        "altitude": args.altitude,
    }
    if smap is not None:
        from mlo.seabed import class_area_km2

        area = class_area_km2(smap).sel(side="total")
        total = float(area.sum()) or 1.0
        summary["seabed"] = " ".join(
            f"{c}={100 * float(area.sel(seabed=c)) / total:.0f}%" for c in area["seabed"].values
        )
    details = ", ".join(f"{k} {v}" for k, v in summary.items())
    print(f"wrote {out} ({details})")
    return 0
