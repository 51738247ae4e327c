"""The analyst's review page of a run: ``review.html`` and its snippet pictures.

Written by :func:`pipeline.report.write_outputs` (staged with the other outputs):

``review.html``
    One self-contained HTML file (no server, no external address: every picture is
    an inline ``data:image/png;base64`` URI, styles inline), from the jinja2 template
    ``pipeline/templates/review.html.j2`` (package data, read with
    :mod:`importlib.resources`). A header of run facts and the legend of decision
    colours (:data:`pipeline.report.DECISION_COLOURS`); the survey overview (the
    mosaic ``mosaic.tif`` read decimated to at most :data:`OVERVIEW_MAX_PX` pixels on
    its long side, or the legs' tracks when there is no mosaic) with a marker per
    target coloured by decision, labelled and linked to its section; then one section
    per target, by mine belief (:func:`mine_belief`) from the highest, at most
    ``max_targets`` of them: beliefs and plausibilities, decision, fused dimensions,
    legs, first and last seen, the reasons of the decision in words
    (:func:`decision_reasons`) and a picture of each view (:func:`snippet_rgb`).
``snippets/<target>_<contact>.png``
    The same picture of each view of the targets on the page
    (:func:`snippet_file_name`): the view's ground-range snippet (pings down, ground
    range increasing to the right, away from the sonar; equal metres on both axes to
    the nearest whole pixel), with the outlines of the extracted highlight (yellow),
    the extracted shadow (cyan) and the best-fitting synthetic shadow (magenta,
    :func:`synthetic_shadow`) of the view's decided class (or, when it decided
    clutter, of its class of largest ``omega_final``).

Cost: O(views on the page x snippet pixels) for the pictures, one decimated read of
the mosaic; :func:`decision_reasons` is O(views) per target.
"""

from __future__ import annotations

import base64
import datetime
import hashlib
import inspect
import io
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mlo.contact import Contact
from mlo.evidence import FRAME, decide

__all__ = [
    "MINE_CLASSES",
    "NO_DATA_RGB",
    "OUTLINE_COLOURS",
    "OVERVIEW_MAX_PX",
    "REVIEW_FILE",
    "SNIPPET_DIR",
    "ReviewPlan",
    "decision_reasons",
    "decision_reasons_of",
    "mine_belief",
    "overlay_class",
    "plan_review",
    "png_bytes",
    "render_review",
    "snippet_file_name",
    "snippet_rgb",
    "synthetic_shadow",
    "write_review",
]

#: The page's file name in the output folder.
REVIEW_FILE = "review.html"
#: The folder of the per-view snippet pictures in the output folder.
SNIPPET_DIR = "snippets"
#: Longest side, pixels, of the mosaic picture on the page.
OVERVIEW_MAX_PX = 1600
#: The mine classes of the frame (every class but clutter).
MINE_CLASSES: tuple[str, ...] = tuple(c for c in FRAME if c != "clutter")
#: RGB of each outline drawn on a snippet.
OUTLINE_COLOURS: Mapping[str, tuple[int, int, int]] = {
    "highlight": (255, 215, 0),
    "shadow": (0, 210, 255),
    "synthetic": (255, 40, 255),
}
#: A snippet picture's shorter side is enlarged (whole-pixel repeats) to about this.
SNIPPET_MIN_PX = 160
#: The page shows each snippet this many times its PNG's size (pixelated).
PAGE_ZOOM = 1.5
#: RGB of snippet pixels without data (NaN: beyond the swath or the leg's ends).
NO_DATA_RGB = (38, 52, 74)
_MAX_REPEAT = 8
_TEMPLATE = "review.html.j2"
_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


# ----------------------------------------------------------------------------- ordering


def mine_belief(row: Mapping[str, Any]) -> float:
    """A target's belief that it is a mine: the sum of its mine classes' beliefs.

    ``bel_cylinder + bel_sphere + bel_cone`` of a targets-table row: the belief of
    the mine classes one by one (a lower bound of the belief of "some mine", which
    also counts mass on sets of mine classes); missing values count 0.
    """
    total = 0.0
    for cls in MINE_CLASSES:
        value = _number(row.get(f"bel_{cls}"))
        total += value if math.isfinite(value) else 0.0
    return total


def _review_order(targets: pd.DataFrame) -> list[int]:
    """Row positions of ``targets`` by mine belief, highest first (then table order)."""
    keys = [(-mine_belief(row), i) for i, row in enumerate(targets.to_dict(orient="records"))]
    return [i for _, i in sorted(keys)]


def _safe(text: str, default: str) -> str:
    safe = _SAFE.sub("_", text).lstrip(".") or default
    if safe != text:
        safe = f"{safe}-{hashlib.sha1(text.encode()).hexdigest()[:8]}"
    return safe


def snippet_file_name(target_id: str, contact_id: str) -> str:
    """A safe file name ``<target>_<contact>.png`` for one view of one target.

    Each id is made safe like :func:`pipeline.mosaic.leg_file_name`: runs of
    characters other than letters, digits, ``.``, ``_`` and ``-`` become ``_``,
    leading dots are dropped, and when that changed the id the first 8 hex digits of
    its SHA-1 are appended, so distinct ids never share a file.

    Examples
    --------
    >>> snippet_file_name("T0001", "leg_01-p0003")
    'T0001_leg_01-p0003.png'
    >>> snippet_file_name("T0001", "day1/leg 01-p0003")
    'T0001_day1_leg_01-p0003-2bee3697.png'
    """
    return f"{_safe(target_id, 'target')}_{_safe(contact_id, 'contact')}.png"


# ----------------------------------------------------------------------------- snippets

#: Height map of each mine class from fitted parameters (:mod:`mlo.shapes`).
_HEIGHT_MAPS: Mapping[str, Callable[..., np.ndarray]] = {}


def _height_maps() -> Mapping[str, Callable[..., np.ndarray]]:
    if not _HEIGHT_MAPS:
        from mlo.shapes import cone_height, cylinder_height, sphere_height

        _HEIGHT_MAPS.update(cylinder=cylinder_height, sphere=sphere_height, cone=cone_height)
    return _HEIGHT_MAPS


def overlay_class(contact: Contact) -> str | None:
    """The class whose synthetic shadow is drawn on a view's picture.

    The view's decided class when it is a mine class that was fitted, else the
    fitted class of largest ``omega_final`` (ties: the smaller Hausdorff distance);
    None when no class was fitted (a false alarm, a refused or empty-shadow view).
    """
    fitted = {
        cls: fit
        for cls, fit in contact.fits.items()
        if fit.params and fit.skipped is None and math.isfinite(fit.hausdorff_m)
    }
    if not fitted:
        return None
    if contact.mass is not None:
        decided = str(decide(np.asarray(contact.mass, dtype=np.float64)))
        if decided in fitted:
            return decided
    return min(fitted, key=lambda c: (-fitted[c].omega_final, fitted[c].hausdorff_m))


def synthetic_shadow(contact: Contact, cls: str) -> np.ndarray | None:
    """The shadow that class ``cls``'s fitted object casts on the view's snippet.

    The height map of the fit (:func:`mlo.shapes.cylinder_height`, ``sphere_height``
    or ``cone_height`` with the fit's parameters at the centre the classifier placed
    it, ``contact.info["classify"]["center_rc"]``) seen along the view's ping lines
    from its altitude (:func:`mlo.shadow.line_of_sight_shadow` over
    :meth:`mlo.contact.ContactGeometry.ground_range`), as in notebook 03.

    Parameters
    ----------
    contact : Contact
        A classified view.
    cls : str
        One of its fitted classes.

    Returns
    -------
    ndarray of bool, shape of ``contact.snippet``, or None
        None when the class was not fitted, has no height map here (a shape model
        other than the three mine classes) or its centre was not recorded.
    """
    from mlo.shadow import line_of_sight_shadow

    fit = contact.fits.get(cls)
    maker = _height_maps().get(cls)
    centre = ((contact.info.get("classify") or {}).get("center_rc") or {}).get(cls)
    if fit is None or maker is None or centre is None or not fit.params:
        return None
    accepted = set(inspect.signature(maker).parameters)
    params = {k: float(v) for k, v in fit.params.items() if k in accepted}
    geom = contact.geometry
    shape = tuple(np.asarray(contact.snippet).shape)
    heights = maker(
        shape,
        geom.pixel_along_m,
        geom.pixel_across_m,
        center_rc=(float(centre[0]), float(centre[1])),
        **params,
    )
    return line_of_sight_shadow(heights, geom.ground_range(shape[1]), geom.altitude_m)


def _repeats(contact: Contact, shape: tuple[int, int]) -> tuple[int, int]:
    """Whole-pixel repeats (rows, columns): equal metres on both axes, a readable size."""
    along = float(contact.geometry.pixel_along_m)
    across = float(contact.geometry.pixel_across_m)
    if not (math.isfinite(along) and math.isfinite(across) and along > 0 and across > 0):
        along = across = 1.0
    fine = min(along, across)
    fr = max(1, min(_MAX_REPEAT, round(along / fine)))
    fc = max(1, min(_MAX_REPEAT, round(across / fine)))
    small = max(1, min(shape[0] * fr, shape[1] * fc))
    k = max(1, min(_MAX_REPEAT, math.ceil(SNIPPET_MIN_PX / small)))
    return fr * k, fc * k


def _edge(mask: np.ndarray, *, outer: bool) -> np.ndarray:
    """Pixels of ``mask`` with a 4-neighbour outside it (``outer``: outside pixels with a
    4-neighbour inside). O(pixels), four shifted comparisons."""
    grown = mask.copy()
    grown[1:] |= mask[:-1]
    grown[:-1] |= mask[1:]
    grown[:, 1:] |= mask[:, :-1]
    grown[:, :-1] |= mask[:, 1:]
    if outer:
        return grown & ~mask
    inside = ~mask
    shrunk = inside.copy()
    shrunk[1:] |= inside[:-1]
    shrunk[:-1] |= inside[1:]
    shrunk[:, 1:] |= inside[:, :-1]
    shrunk[:, :-1] |= inside[:, 1:]
    return mask & shrunk


def snippet_rgb(contact: Contact, *, synthetic: np.ndarray | None = None) -> np.ndarray:
    """A view's picture: its snippet in grey with its outlines, as RGB.

    Grey from 0 to the snippet's 99.5th percentile of intensity (NaN in
    :data:`NO_DATA_RGB`); each
    pixel repeated so that both axes have about equal metres and the shorter side
    about :data:`SNIPPET_MIN_PX`; then the boundaries (4-neighbour, like
    :func:`skimage.segmentation.find_boundaries` with ``connectivity=1``, two pixels
    wide on enlarged pictures) of the extracted shadow, of the
    ``synthetic`` shadow (drawn just outside it) and of the highlight, in
    :data:`OUTLINE_COLOURS`. O(pixels).

    Parameters
    ----------
    contact : Contact
    synthetic : ndarray of bool, shape of ``contact.snippet``, optional
        The synthetic shadow (:func:`synthetic_shadow`); not drawn when None.

    Returns
    -------
    ndarray of uint8, shape (rows, cols, 3)
    """
    snippet = np.asarray(contact.snippet, dtype=np.float64)
    finite = np.isfinite(snippet)
    top = float(np.percentile(snippet[finite], 99.5)) if finite.any() else 1.0
    top = top if top > 0 else 1.0
    grey = np.where(finite, np.clip(snippet / top, 0.0, 1.0), 0.0)
    fr, fc = _repeats(contact, snippet.shape)

    def up(a: np.ndarray) -> np.ndarray:
        return np.repeat(np.repeat(a, fr, axis=0), fc, axis=1)

    # Grey levels rounded before enlarging (the same values: rounding commutes with
    # repeating), so only bytes are repeated.
    rgb = np.repeat(up((grey * 255.0).round().astype(np.uint8))[..., None], 3, axis=2)
    if not finite.all():
        rgb[~up(finite)] = NO_DATA_RGB
    layers: list[tuple[str, np.ndarray | None, bool]] = [
        ("shadow", contact.shadow_mask, False),
        ("synthetic", synthetic, True),
        ("highlight", contact.highlight_mask, False),
    ]
    for name, mask, outer in layers:
        if mask is None:
            continue
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != snippet.shape or not mask.any():
            continue
        # Only the mask's box and one snippet pixel around it can hold its outline (and
        # the second pixel of a wide one: at most one enlarged pixel further, and the
        # margin is at least three when the outline is doubled): enlarged and outlined there.
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        r0, r1 = max(rows[0] - 1, 0), min(rows[-1] + 2, mask.shape[0])
        c0, c1 = max(cols[0] - 1, 0), min(cols[-1] + 2, mask.shape[1])
        edge = _edge(up(mask[r0:r1, c0:c1]), outer=outer)
        if min(fr, fc) > 2:  # two pixels wide on enlarged pictures
            edge[1:] |= edge[:-1].copy()
            edge[:, 1:] |= edge[:, :-1].copy()
        rgb[r0 * fr : r1 * fr, c0 * fc : c1 * fc][edge] = OUTLINE_COLOURS[name]
    return rgb


def png_bytes(rgb: np.ndarray) -> bytes:
    """PNG of an RGB uint8 array (Pillow, which matplotlib requires). Deterministic."""
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), mode="RGB").save(
        buffer, format="PNG", compress_level=3
    )
    return buffer.getvalue()


def _picture(contact: Contact) -> tuple[str | None, int, bytes]:
    """One view's overlay class, picture width (pixels) and PNG."""
    cls = overlay_class(contact)
    synthetic = synthetic_shadow(contact, cls) if cls is not None else None
    rgb = snippet_rgb(contact, synthetic=synthetic)
    return cls, int(rgb.shape[1]), png_bytes(rgb)


def _pictures(contacts: Sequence[Contact]) -> list[tuple[str | None, int, bytes]]:
    """:func:`_picture` of each view, in order, on a thread per core.

    Threads, not processes: the PNG encoder (zlib) and numpy release the GIL, so two
    threads draw the rock-outcrop survey's 1,400 pictures in about half the time, with
    nothing to send to another process; the output is the same whatever the order.
    """
    from concurrent.futures import ThreadPoolExecutor

    if len(contacts) < 8:
        return [_picture(c) for c in contacts]
    from pipeline.cores import cpu_cores

    with ThreadPoolExecutor(max_workers=min(cpu_cores(), 8)) as pool:
        return list(pool.map(_picture, contacts))


def _data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


# ----------------------------------------------------------------------------- reasons


def _number(value: Any) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        return float("nan")
    return out


def _text(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return str(value)


def _counts(values: Sequence[str]) -> str:
    """``"2 cone, 1 clutter"``: each value with its count, most frequent first."""
    counted: dict[str, int] = {}
    for value in values:
        counted[value] = counted.get(value, 0) + 1
    return ", ".join(f"{n} {v}" for v, n in sorted(counted.items(), key=lambda kv: -kv[1]))


def _fit_sentence(rows: Sequence[Mapping[str, Any]], classes: Sequence[str]) -> str | None:
    """The classes' shape fits over the classified views: best class and its margin."""
    scores = {}
    for cls in classes:
        values = [_number(r.get(f"{cls}_omega_final")) for r in rows]
        values = [v for v in values if math.isfinite(v)]
        if values:
            scores[cls] = float(np.mean(values))
    if not scores:
        return None
    ranked = sorted(scores, key=lambda c: -scores[c])
    n = len(rows)
    over = f"over {n} classified views" if n > 1 else "of its classified view"
    if scores[ranked[0]] <= 0.0:
        return f"no mine shape fits the shadow (omega_final 0 for every class, {over})"
    best = ranked[0]
    haus = [_number(r.get(f"{best}_hausdorff_m")) for r in rows]
    haus = [h for h in haus if math.isfinite(h)]
    h_text = f", Hausdorff {np.mean(haus):.2f} m" if haus else ""
    text = f"best shape fit {best} (omega_final {scores[best]:.2f}{h_text}, {over})"
    if len(ranked) > 1:
        nxt = ranked[1]
        text += f", ahead of {nxt} ({scores[nxt]:.2f}) by {scores[best] - scores[nxt]:.2f}"
    return text


def decision_reasons(
    target_row: Mapping[str, Any],
    contact_rows: Sequence[Mapping[str, Any]],
    *,
    min_height_m: float | None = 0.3,
    height_ramp_m: float = 0.05,
    truncation_ramp: Sequence[float] | None = (0.4, 0.7),
) -> list[str]:
    """The reasons of a target's decision in short sentences, from the tables.

    Pure: reads only a row of the targets table and the rows of the contacts table
    of its views (:func:`pipeline.report.targets_table`,
    :func:`pipeline.report.contacts_table`; missing columns are skipped). In order:
    the decision and its belief; the number of views and legs and the views' own
    decisions; views flagged as false alarms by extraction (and why) or refused by
    the classifier; the shape fits (the class of largest mean ``omega_final`` over
    the classified views and its margin over the next); the visible height against
    ``[fuse] min_height_m`` (the low-height evidence, :class:`pipeline.fuse.LowHeight`;
    says when it overturned the views' mine call); views whose shadow was truncated
    (:func:`pipeline.fuse.truncation_reliability`); the joint multi-view fit; the
    seabed; conflict; every ``evidence_<name>`` a source reported. O(views).

    Parameters
    ----------
    target_row : mapping
        A targets-table row (``decision``, ``bel_*``, ``visible_height_m``,
        ``joint_fit``, ...).
    contact_rows : sequence of mapping
        The contacts-table rows of its views.
    min_height_m : float or None, keyword-only, default 0.3
        The run's ``[fuse] min_height_m``; None when that evidence was off.
    height_ramp_m : float, keyword-only, default 0.05
        The run's ``[fuse] height_ramp_m``.
    truncation_ramp : (float, float) or None, keyword-only, default (0.4, 0.7)
        The run's ``[fuse] truncation_ramp``; None when that discount was off.

    Returns
    -------
    list of str
        Sentences without a final full stop, none holding ``;``.

    Examples
    --------
    >>> row = {"decision": "clutter", "bel_clutter": 0.99, "bel_cone": 0.0,
    ...        "visible_height_m": 0.12}
    >>> views = [{"contact_id": "a", "decision": "cone", "cone_omega_final": 0.8}]
    >>> for reason in decision_reasons(row, views):
    ...     print(reason)  # doctest: +NORMALIZE_WHITESPACE
    decided clutter with belief 0.990 (mine classes' belief 0.000)
    1 view from one leg, the views' own decisions: 1 cone
    best shape fit cone (omega_final 0.80, of its classified view)
    visible height 0.12 m is below [fuse] min_height_m 0.30 m: the low-height evidence
    fully supports clutter and turned the views' mine call (1 cone) into clutter
    """
    decision = _text(target_row.get("decision")) or "clutter"
    reasons = []
    bel = _number(target_row.get(f"bel_{decision}"))
    mines = mine_belief(target_row)
    head = f"decided {decision}"
    if math.isfinite(bel):
        head += f" with belief {bel:.3f}"
    if decision == "clutter":
        head += f" (mine classes' belief {mines:.3f})"
    reasons.append(head)

    n = len(contact_rows)
    legs = sorted({_text(r.get("leg")) for r in contact_rows} - {""})
    if n:
        view_decisions = [_text(r.get("decision")) or "clutter" for r in contact_rows]
        where = f"{len(legs)} legs" if len(legs) > 1 else "one leg"
        reasons.append(
            f"{n} view{'s' if n > 1 else ''} from {where}; the views' own decisions: "
            + _counts(view_decisions)
        )
    else:
        view_decisions = []

    flagged = [r for r in contact_rows if _text(r.get("false_alarm"))]
    if flagged:
        why = _text(flagged[0].get("false_alarm")).replace(";", ",")
        which = "its only view was" if n == 1 else f"{len(flagged)} of {n} views were"
        reasons.append(
            f"{which} flagged as a false alarm by extraction and not classified, "
            f"which supports clutter ({why})"
        )
    refused = [r for r in contact_rows if _text(r.get("error"))]
    if refused:
        why = _text(refused[0].get("error")).replace(";", ",")
        reasons.append(f"{len(refused)} view(s) refused by the classifier ({why})")

    classified = [r for r in contact_rows if not _text(r.get("false_alarm"))]
    classified = [r for r in classified if not _text(r.get("error"))]
    fit = _fit_sentence(classified, MINE_CLASSES)
    if fit:
        reasons.append(fit)
    skipped = {
        cls: _text(classified[0].get(f"{cls}_skipped"))
        for cls in MINE_CLASSES
        if classified and all(_text(r.get(f"{cls}_skipped")) for r in classified)
    }
    for cls, why in skipped.items():
        reasons.append(f"{cls} not searched ({why.replace(';', ',')})")

    height = _number(target_row.get("visible_height_m"))
    mine_views = [d for d in view_decisions if d in MINE_CLASSES]
    if math.isfinite(height) and min_height_m is not None:
        if height < min_height_m:
            full = min_height_m - height_ramp_m
            strength = "fully" if height <= full else "partly"
            text = (
                f"visible height {height:.2f} m is below [fuse] min_height_m "
                f"{min_height_m:.2f} m: the low-height evidence {strength} supports clutter"
            )
            if decision == "clutter" and mine_views:
                text += f" and turned the views' mine call ({_counts(mine_views)}) into clutter"
            reasons.append(text)
        else:
            reasons.append(
                f"visible height {height:.2f} m is at or above [fuse] min_height_m "
                f"{min_height_m:.2f} m: no low-height evidence"
            )
    elif math.isfinite(height):
        reasons.append(f"visible height {height:.2f} m ([fuse] min_height_m off)")

    if truncation_ramp is not None and math.isfinite(height) and height > 0 and n > 1:
        ratios = [_number(r.get("shadow_height_m")) / height for r in classified]
        short = [q for q in ratios if math.isfinite(q) and q < float(truncation_ramp[1])]
        if short:
            reasons.append(
                f"{len(short)} view(s) saw a truncated shadow (height down to "
                f"{min(short):.0%} of the target's): their say on which mine discounted"
            )

    joint = _text(target_row.get("joint_fit"))
    if joint == "fitted":
        cyl = _number(target_row.get("joint_cylinder_margin_m"))
        rnd = _number(target_row.get("joint_round_margin_m"))
        parts = []
        if math.isfinite(cyl):
            parts.append(f"cylinder margin {cyl:+.3f} m")
        if math.isfinite(rnd):
            parts.append(f"round margin {rnd:+.3f} m")
        reasons.append("joint multi-view fit done" + (f" ({', '.join(parts)})" if parts else ""))
    elif joint.startswith("skipped"):
        why = joint.partition(":")[2].strip()
        # "decision clutter: it only tells a cylinder from a sphere or cone" says why the
        # fit did not apply, not what moved the decision: no reason to an analyst
        if not why.startswith("decision "):
            reasons.append(f"joint fit skipped ({why})")
    elif joint.startswith("error"):
        reasons.append("joint fit failed (" + joint.partition(":")[2].strip() + ")")

    seabeds = [_text(r.get("seabed")) for r in contact_rows if _text(r.get("seabed"))]
    if seabeds:
        complexity = [_number(r.get("seabed_complexity")) for r in contact_rows]
        complexity = [c for c in complexity if math.isfinite(c)]
        text = "seabed " + (seabeds[0] if len(set(seabeds)) == 1 else _counts(seabeds))
        if complexity:
            text += f" (complexity {np.median(complexity):.2f})"
        reasons.append(text)

    conflict = _number(target_row.get("conflict"))
    if math.isfinite(conflict) and conflict >= 0.2:
        what = "the views and the other evidence" if n > 1 else "its view and the other evidence"
        reasons.append(f"{what} disagree (conflict {conflict:.2f} in their combination)")

    for key, value in target_row.items():
        if str(key).startswith("evidence_") and _text(value):
            number = _number(value)
            shown = f"{number:.3f}" if math.isfinite(number) else _text(value)
            reasons.append(f"{str(key)[len('evidence_') :]} evidence: {shown}")
    return [r.replace(";", ",") for r in reasons]


# ----------------------------------------------------------------------------- overview


@dataclass
class _Overview:
    """The survey picture: an optional background image and SVG marks in its pixels."""

    width: float
    height: float
    image: str | None = None
    crs: str = ""
    tracks: list[str] = field(default_factory=list)
    markers: list[dict[str, Any]] = field(default_factory=list)
    note: str = ""


def _mosaic_overview(
    path: Path, targets: pd.DataFrame, *, max_px: int
) -> tuple[_Overview, Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]]:
    """The mosaic read decimated (overviews) and the lon/lat -> picture pixel function."""
    import rasterio
    from pyproj import Transformer
    from rasterio.enums import Resampling

    with rasterio.open(path) as src:
        factor = max(1, math.ceil(max(src.width, src.height) / max_px))
        out_h = max(1, math.ceil(src.height / factor))
        out_w = max(1, math.ceil(src.width / factor))
        band = src.read(1, out_shape=(out_h, out_w), resampling=Resampling.average, masked=True)
        sx, sy = src.width / out_w, src.height / out_h
        inverse = ~src.transform
        crs = src.crs
    values = np.ma.filled(band.astype(np.float64), np.nan)
    finite = np.isfinite(values)
    top = float(np.percentile(values[finite], 99.0)) if finite.any() else 1.0
    top = top if top > 0 else 1.0
    grey = (np.clip(np.nan_to_num(values / top), 0.0, 1.0) * 255.0).round().astype(np.uint8)
    rgb = np.repeat(grey[..., None], 3, axis=2)
    rgb[~finite] = (236, 240, 245)
    to_crs = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    a, b, c, d, e, f = (inverse.a, inverse.b, inverse.c, inverse.d, inverse.e, inverse.f)

    def project(lon: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, y = (np.asarray(v, dtype=np.float64) for v in to_crs.transform(lon, lat))
        # full-resolution pixel (col, row) of the inverse geotransform, then decimated
        return (a * x + b * y + c) / sx, (d * x + e * y + f) / sy

    note = f"mosaic.tif decimated {factor}x" if factor > 1 else "mosaic.tif"
    overview = _Overview(out_w, out_h, _data_uri(png_bytes(rgb)), str(crs), note=note)
    return overview, project


def _track_overview(
    tracks: Sequence[Any], targets: pd.DataFrame
) -> tuple[_Overview, Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]]:
    """No mosaic: a local metric frame (1 unit = 1 m, north up) of the tracks and targets."""
    lon = [np.asarray(t.lon, dtype=np.float64) for t in tracks]
    lat = [np.asarray(t.lat, dtype=np.float64) for t in tracks]
    lon.append(targets["lon"].to_numpy(dtype=np.float64) if len(targets) else np.array([]))
    lat.append(targets["lat"].to_numpy(dtype=np.float64) if len(targets) else np.array([]))
    all_lon, all_lat = np.concatenate(lon), np.concatenate(lat)
    good = np.isfinite(all_lon) & np.isfinite(all_lat)
    lon0 = float(np.mean(all_lon[good])) if good.any() else 0.0
    lat0 = float(np.mean(all_lat[good])) if good.any() else 0.0
    kx, ky = 111_320.0 * math.cos(math.radians(lat0)), 110_540.0

    def local(lo: np.ndarray, la: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (np.asarray(lo) - lon0) * kx, -(np.asarray(la) - lat0) * ky

    x, y = local(all_lon[good], all_lat[good])
    margin = 10.0
    x0 = float(x.min()) - margin if x.size else -50.0
    y0 = float(y.min()) - margin if y.size else -50.0
    width = (float(x.max()) + margin - x0) if x.size else 100.0
    height = (float(y.max()) + margin - y0) if y.size else 100.0
    scale = OVERVIEW_MAX_PX / max(width, height, 1.0)

    def project(lo: np.ndarray, la: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        px, py = local(lo, la)
        return (px - x0) * scale, (py - y0) * scale

    overview = _Overview(width * scale, height * scale, note="tracks (no mosaic)")
    for t in tracks:
        px, py = project(np.asarray(t.lon), np.asarray(t.lat))
        ok = np.isfinite(px) & np.isfinite(py)
        if ok.sum() > 1:
            overview.tracks.append(
                " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(px[ok], py[ok], strict=True))
            )
    return overview, project


# ----------------------------------------------------------------------------- the page


@dataclass
class ReviewPlan:
    """Which targets the page shows and the snippet file of each of their views.

    Attributes
    ----------
    order : list of int
        Row positions in the targets table of the targets on the page, by mine belief.
    n_left_out : int
        Targets not on the page (beyond ``max_targets``).
    views : dict of str to list of str
        Target id -> contact ids of its views (table order).
    files : dict of (str, str) to str
        (target id, contact id) -> snippet path relative to the output folder
        (``snippets/<name>.png``).
    best : dict of str to str
        Target id -> relative path of its best view's snippet: the view of largest
        belief in the target's decision (first in table order on ties).
    """

    order: list[int]
    n_left_out: int
    views: dict[str, list[str]]
    files: dict[tuple[str, str], str]
    best: dict[str, str]


def plan_review(
    targets: pd.DataFrame, contacts: pd.DataFrame, *, max_targets: int = 500
) -> ReviewPlan:
    """The targets on the page (at most ``max_targets``, by mine belief) and their files.

    O(targets log targets + contacts).
    """
    if max_targets < 0:
        msg = f"max_targets must be >= 0, got {max_targets!r}"
        raise ValueError(msg)
    order = _review_order(targets)
    shown, left = order[:max_targets], max(0, len(order) - max_targets)
    rows_of: dict[str, list[dict[str, Any]]] = {}
    if len(contacts) and "target_id" in contacts.columns:
        for row in contacts.to_dict(orient="records"):
            tid = _text(row.get("target_id"))
            if tid:
                rows_of.setdefault(tid, []).append(row)
    views, files, best = {}, {}, {}
    records = targets.to_dict(orient="records")
    for i in shown:
        target = records[i]
        tid = str(target["target_id"])
        rows = rows_of.get(tid, [])
        views[tid] = [str(r["contact_id"]) for r in rows]
        for cid in views[tid]:
            files[(tid, cid)] = f"{SNIPPET_DIR}/{snippet_file_name(tid, cid)}"
        if rows:
            key = f"bel_{target['decision']}"
            scores = [_number(r.get(key)) for r in rows]
            scores = [s if math.isfinite(s) else -1.0 for s in scores]
            best[tid] = files[(tid, views[tid][int(np.argmax(scores))])]
    return ReviewPlan(shown, left, views, files, best)


def _template() -> Any:
    import jinja2

    source = resources.files("pipeline").joinpath("templates", _TEMPLATE).read_text("utf-8")
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined)
    return env.from_string(source)


def _fmt(value: Any, digits: int = 3) -> str:
    number = _number(value)
    if isinstance(value, str) and not math.isfinite(number):
        return value
    if not math.isfinite(number):
        return ""
    return f"{number:.{digits}f}"


def _view_context(
    row: Mapping[str, Any], uri: str, overlay: str | None, width: int
) -> dict[str, Any]:
    fits = [
        {
            "cls": cls,
            "omega": _fmt(row.get(f"{cls}_omega_final")),
            "haus": _fmt(row.get(f"{cls}_hausdorff_m"), 2),
        }
        for cls in MINE_CLASSES
        if f"{cls}_omega_final" in row
    ]
    return {
        "contact_id": _text(row.get("contact_id")),
        "leg": _text(row.get("leg")),
        "side": _text(row.get("side")),
        "file_ping": _fmt(row.get("file_ping"), 1),
        "time": _text(row.get("time")),
        "decision": _text(row.get("decision")),
        "mine_log_lr": _fmt(row.get("mine_log_lr"), 2),
        "seabed": _text(row.get("seabed")),
        "false_alarm": _text(row.get("false_alarm")),
        "fits": fits,
        "overlay": overlay or "",
        "uri": uri,
        "width": width,
    }


def render_review(
    targets: pd.DataFrame,
    contacts: pd.DataFrame,
    contact_objects: Mapping[str, Contact],
    plan: ReviewPlan,
    *,
    summary: Any,
    colours: Mapping[str, str],
    reasons: Mapping[str, Sequence[str]],
    mosaic: Path | None = None,
    max_targets: int = 500,
) -> tuple[str, dict[str, bytes]]:
    """The page's HTML and the PNG bytes of every snippet (relative path -> bytes).

    Parameters
    ----------
    targets, contacts : DataFrame
        The tables of ``targets.csv`` and ``contacts.csv``.
    contact_objects : mapping of str to Contact
        Contact id -> the view (its snippet and masks).
    plan : ReviewPlan
        From :func:`plan_review`.
    summary : pipeline.report.RunSummary, keyword-only
    colours : mapping of str to str, keyword-only
        Decision -> ``#rrggbb``.
    reasons : mapping of str to list of str, keyword-only
        Target id -> :func:`decision_reasons`.
    mosaic : Path, optional, keyword-only
        ``mosaic.tif`` for the overview; None or missing: the tracks instead.
    max_targets : int, keyword-only
        The cap the plan was made with (shown on the page).
    """
    from mlo import __version__

    records = targets.to_dict(orient="records")
    rows_by_id = (
        {str(r["contact_id"]): r for r in contacts.to_dict(orient="records")}
        if len(contacts)
        else {}
    )
    if mosaic is not None and mosaic.is_file():
        overview, project = _mosaic_overview(mosaic, targets, max_px=OVERVIEW_MAX_PX)
    else:
        overview, project = _track_overview(summary.tracks, targets)
    on_page = {str(records[i]["target_id"]) for i in plan.order}
    if len(targets):
        px, py = project(
            targets["lon"].to_numpy(dtype=np.float64), targets["lat"].to_numpy(dtype=np.float64)
        )
        for row, x, y in zip(records, px, py, strict=True):
            if math.isfinite(x) and math.isfinite(y):
                tid = str(row["target_id"])
                overview.markers.append(
                    {
                        "id": tid,
                        "x": f"{x:.1f}",
                        "y": f"{y:.1f}",
                        "colour": colours.get(str(row["decision"]), "#000000"),
                        "decision": str(row["decision"]),
                        "linked": tid in on_page,
                    }
                )
    snippets: dict[str, bytes] = {}
    sections = []
    jobs = [
        (str(records[i]["target_id"]), cid, contact_objects[cid])
        for i in plan.order
        for cid in plan.views.get(str(records[i]["target_id"]), [])
        if cid in contact_objects
    ]
    pictures = dict(zip(((t, c) for t, c, _ in jobs), _pictures([j[2] for j in jobs]), strict=True))
    for i in plan.order:
        row = records[i]
        tid = str(row["target_id"])
        views = []
        for cid in plan.views.get(tid, []):
            if (tid, cid) not in pictures:
                continue
            cls, cols, png = pictures[tid, cid]
            snippets[plan.files[(tid, cid)]] = png
            row_of = rows_by_id.get(cid, {"contact_id": cid})
            width = round(cols * PAGE_ZOOM)
            views.append(_view_context(row_of, _data_uri(png), cls, width))
        beliefs = [
            {"cls": c, "bel": _fmt(row.get(f"bel_{c}")), "pl": _fmt(row.get(f"pl_{c}"))}
            for c in FRAME
        ]
        dims = [
            (name, _fmt(row.get(name)))
            for name in ("radius_m", "length_m", "orientation_deg", "burial_m", "visible_height_m")
            if _fmt(row.get(name))
        ]
        sections.append(
            {
                "id": tid,
                "decision": str(row["decision"]),
                "colour": colours.get(str(row["decision"]), "#000000"),
                "mine_belief": f"{mine_belief(row):.3f}",
                "conflict": _fmt(row.get("conflict")),
                "beliefs": beliefs,
                "dims": dims,
                "legs": _text(row.get("legs")).replace(";", ", "),
                "first_seen": _text(row.get("first_seen")),
                "last_seen": _text(row.get("last_seen")),
                "lat": _fmt(row.get("lat"), 6),
                "lon": _fmt(row.get("lon"), 6),
                "sigma": _fmt(row.get("position_sigma_m"), 1),
                "joint_fit": _text(row.get("joint_fit")),
                "reasons": list(reasons.get(tid, ())),
                "views": views,
            }
        )
    decisions = targets["decision"].value_counts().to_dict() if len(targets) else {}
    facts = [
        ("legs", f"{summary.n_legs} ({summary.n_failed} failed)"),
        ("contacts", str(summary.n_contacts)),
        ("targets", ", ".join([str(len(targets))] + [f"{n} {d}" for d, n in decisions.items()])),
        ("software", f"mlo {summary.provenance.get('version') or __version__}"),
        ("run started", _text(summary.provenance.get("started"))),
        (
            "written",
            datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M:%SZ"),
        ),
        ("scheduler", _text(summary.provenance.get("scheduler"))),
        ("CRS", _text(summary.crs)),
    ]
    page = _template().render(
        title=f"mlo review: {summary.n_targets} targets",
        facts=[(k, v) for k, v in facts if v],
        legs=[_text(leg.get("leg_id")) for leg in summary.legs],
        legend=list(colours.items()),
        outlines=[(k, "#{:02x}{:02x}{:02x}".format(*v)) for k, v in OUTLINE_COLOURS.items()],
        overview=overview,
        sections=sections,
        n_left_out=plan.n_left_out,
        max_targets=max_targets,
    )
    return page, snippets


def write_review(
    folder: str | Path,
    targets: pd.DataFrame,
    contacts: pd.DataFrame,
    contact_objects: Sequence[Contact],
    *,
    summary: Any,
    colours: Mapping[str, str],
    reasons: Mapping[str, Sequence[str]],
    plan: ReviewPlan,
    mosaic: Path | None = None,
    max_targets: int = 500,
) -> list[Path]:
    """Write ``review.html`` and ``snippets/*.png`` into ``folder`` (the staging folder).

    Returns the snippet files written (the page is ``folder / REVIEW_FILE``). Files
    are created with mode 0666 less the umask, like every output (0644 under 022).
    See :func:`render_review` for the parameters.
    """
    folder = Path(folder)
    objects = {c.contact_id: c for c in contact_objects}
    page, snippets = render_review(
        targets,
        contacts,
        objects,
        plan,
        summary=summary,
        colours=colours,
        reasons=reasons,
        mosaic=mosaic,
        max_targets=max_targets,
    )
    (folder / REVIEW_FILE).write_text(page, encoding="utf-8")
    written = []
    if snippets:
        (folder / SNIPPET_DIR).mkdir(exist_ok=True)
    for relative, png in snippets.items():
        path = folder / relative
        path.write_bytes(png)
        written.append(path)
    return written


def decision_reasons_of(targets: pd.DataFrame) -> dict[str, list[str]]:
    """Target id -> its reasons, from the ``reasons`` column (``;``-joined) of a targets table."""
    if not len(targets) or "reasons" not in targets.columns:
        return {}
    return {
        str(tid): [r for r in _text(text).split(";") if r]
        for tid, text in zip(targets["target_id"], targets["reasons"], strict=True)
    }
