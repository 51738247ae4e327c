"""GIS layers of a survey's targets and contacts: GeoPackage, GeoJSON and KML.

Written from the tables of ``targets.csv`` and ``contacts.csv``
(:func:`pipeline.report.targets_table`, :func:`pipeline.report.contacts_table`) by
:mod:`pipeline.report`, which stages them with its other outputs:

``targets.gpkg`` (:func:`write_geopackage`)
    OGC GeoPackage, two point layers in WGS84 (EPSG:4326): ``targets`` and ``contacts``,
    one feature per CSV row in the CSV's order (feature ids ``fid`` 1..n). A typed
    schema (:func:`typed_table`): ids and other text are GeoPackage ``TEXT`` (so GDAL
    never guesses a time from ``T0001``), numbers ``REAL`` (``INTEGER`` for counts),
    NaN is NULL, and a column with no value keeps its type. A row without a finite
    position (a contact the georeferencing could not place) keeps its attributes
    with an empty (NULL) geometry, so the layer has every CSV row. The ``last_change``
    of ``gpkg_contents`` is the Unix epoch, not the time of writing, so re-runs are
    byte-identical (the run's time is in ``summary.json``).
``targets.geojson`` (:func:`write_geojson`)
    RFC 7946 FeatureCollection of Points (``[lon, lat]``, WGS84, no ``crs`` member),
    written by GDAL's GeoJSON driver; each feature's ``id`` is its target id,
    properties as in ``targets.csv``, NaN as ``null``. GeoJSON has no schema: GDAL's
    reader guesses types from values (``T0001`` in ``target_id`` becomes a time unless
    opened with ``DATE_AS_STRING=YES``; the feature ``id`` stays a string): the
    GeoPackage is the typed layer.
``targets.kml`` (:func:`write_kml`)
    KML 2.2 for Google Earth: one placemark per target, named by its id, coloured by
    its decision, with the decision, beliefs, number of views, legs and the reasons of
    the decision in its balloon, and its best snippet picture when it has one (an
    ``<img>`` whose ``src`` is relative to the KML file, ``snippets/<name>.png``).
"""

from __future__ import annotations

import contextlib
import math
import xml.etree.ElementTree as ET
from collections.abc import Collection, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

if TYPE_CHECKING:
    import geopandas as gpd

__all__ = [
    "CONTACT_INTEGERS",
    "CONTACT_STRINGS",
    "KML_NAMESPACE",
    "TARGET_INTEGERS",
    "TARGET_STRINGS",
    "points",
    "typed_table",
    "write_geojson",
    "write_geopackage",
    "write_kml",
]

#: Text columns of the targets table (written as strings whatever their values look like).
TARGET_STRINGS: frozenset[str] = frozenset(
    {
        "target_id",
        "decision",
        "joint_fit",
        "legs",
        "contact_ids",
        "reasons",
        "first_seen",
        "last_seen",
    }
)
#: Integer columns of the targets table.
TARGET_INTEGERS: frozenset[str] = frozenset({"n_views"})
#: Text columns of the contacts table; ``<class>_skipped`` columns are text too.
CONTACT_STRINGS: frozenset[str] = frozenset(
    {"contact_id", "target_id", "leg", "decision", "side", "false_alarm", "error", "time"}
)
#: Integer columns of the contacts table (none: ``ping`` is fractional).
CONTACT_INTEGERS: frozenset[str] = frozenset()

#: The KML 2.2 namespace (OGC 07-147r2).
KML_NAMESPACE = "http://www.opengis.net/kml/2.2"

_CRS = "EPSG:4326"
#: gpkg_contents.last_change of every GeoPackage written (reproducible files).
_GPKG_DATE = "1970-01-01T00:00:00.000Z"
#: Hidden column whose values become the GeoJSON features' ``id`` (GDAL's ID_FIELD).
_ID_COLUMN = "__feature_id"


def _is_text_column(name: str, strings: Collection[str]) -> bool:
    return name in strings or name.endswith("_skipped")


def _as_text(value: Any) -> str | None:
    """A cell as text; None (NULL) for a missing value."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    return str(value)


def typed_table(
    table: pd.DataFrame,
    *,
    strings: Collection[str] = TARGET_STRINGS,
    integers: Collection[str] = TARGET_INTEGERS,
) -> pd.DataFrame:
    """A copy of ``table`` with one definite type per column, for a GIS schema.

    Columns named in ``strings`` (and ``<class>_skipped``) become text (object dtype
    of ``str``, NaN as None), those in ``integers`` int64, the others float64. A
    column not named whose values are not all numbers (an evidence source's text
    report) becomes text. An empty or all-missing column keeps the type its name
    gives, so a GIS layer never types it as text by default. O(cells).

    Parameters
    ----------
    table : DataFrame
        A targets or contacts table (:func:`pipeline.report.targets_table`,
        :func:`pipeline.report.contacts_table`).
    strings, integers : collection of str, keyword-only
        The text and integer columns (:data:`TARGET_STRINGS`, :data:`CONTACT_STRINGS`...).

    Returns
    -------
    DataFrame
        Same columns and rows, a default RangeIndex.

    Raises
    ------
    ValueError
        When an integer column holds a missing or fractional value.
    """
    out = pd.DataFrame(index=pd.RangeIndex(len(table)))
    for name in table.columns:
        values = table[name].reset_index(drop=True)
        if name in integers:
            numbers = pd.to_numeric(values, errors="raise").astype("float64")
            if not np.all(np.isfinite(numbers)) or not np.all(numbers == np.round(numbers)):
                msg = f"integer column {name!r} holds a missing or fractional value"
                raise ValueError(msg)
            out[name] = numbers.astype("int64")
            continue
        if not _is_text_column(name, strings):
            numbers = pd.to_numeric(values, errors="coerce").astype("float64")
            # numeric unless a present value is not a number (then it is text)
            if not (numbers.isna() & values.notna()).any():
                out[name] = numbers
                continue
        out[name] = pd.Series([_as_text(v) for v in values], dtype=object)
    return out


def points(table: pd.DataFrame) -> gpd.GeoDataFrame:
    """A GeoDataFrame of ``table``'s rows as WGS84 points from its ``lon``/``lat``.

    A row without a finite ``lon`` and ``lat`` gets an empty (None) geometry. O(rows).
    """
    import geopandas as gpd
    import shapely

    lon = table["lon"].to_numpy(dtype=np.float64)
    lat = table["lat"].to_numpy(dtype=np.float64)
    geometry = shapely.points(lon, lat)
    geometry[~(np.isfinite(lon) & np.isfinite(lat))] = None
    return gpd.GeoDataFrame(table, geometry=geometry, crs=_CRS)


@contextlib.contextmanager
def _gdal_config(options: Mapping[str, str]) -> Iterator[None]:
    """GDAL configuration options set for the duration of a block, then restored."""
    import pyogrio

    previous = {key: pyogrio.get_gdal_config_option(key) for key in options}
    pyogrio.set_gdal_config_options(dict(options))
    try:
        yield
    finally:
        pyogrio.set_gdal_config_options(previous)


def write_geopackage(targets: pd.DataFrame, contacts: pd.DataFrame, path: str | Path) -> None:
    """Write the ``targets`` and ``contacts`` layers of a GeoPackage (see the module docstring).

    Parameters
    ----------
    targets, contacts : DataFrame
        The targets and contacts tables, as written to the CSVs.
    path : str or Path
        The ``.gpkg`` file; must not exist.

    Notes
    -----
    O(rows x columns). Feature ids are assigned 1..n in row order by GDAL.
    """
    import pyogrio

    layers = (
        ("targets", targets, TARGET_STRINGS, TARGET_INTEGERS),
        ("contacts", contacts, CONTACT_STRINGS, CONTACT_INTEGERS),
    )
    # OGR_CURRENT_DATE: the GeoPackage driver stamps gpkg_contents.last_change with it
    # instead of the time of writing, which would make every re-run's bytes differ.
    with _gdal_config({"OGR_CURRENT_DATE": _GPKG_DATE}):
        for layer, table, strings, integers in layers:
            frame = points(typed_table(table, strings=strings, integers=integers))
            pyogrio.write_dataframe(
                frame,
                path,
                layer=layer,
                driver="GPKG",
                geometry_type="Point",
                promote_to_multi=False,
            )


def write_geojson(targets: pd.DataFrame, path: str | Path) -> None:
    """Write the targets as an RFC 7946 GeoJSON FeatureCollection (see the module docstring).

    Coordinates have 8 decimals (about a millimetre), other numbers 17 significant
    digits less the rounding noise GDAL trims (``0.9730000000000001`` is written
    ``0.973``). O(rows x columns).

    Parameters
    ----------
    targets : DataFrame
        The targets table, as written to ``targets.csv``.
    path : str or Path
        The ``.geojson`` file; must not exist.
    """
    import pyogrio

    table = typed_table(targets)
    table[_ID_COLUMN] = table["target_id"]
    pyogrio.write_dataframe(
        points(table),
        path,
        driver="GeoJSON",
        geometry_type="Point",
        promote_to_multi=False,
        layer_options={
            "RFC7946": "YES",
            "ID_FIELD": _ID_COLUMN,
            "ID_TYPE": "String",
            "WRITE_NAME": "NO",
            "COORDINATE_PRECISION": "8",
            "SIGNIFICANT_FIGURES": "17",
        },
    )


def _kml_colour(hex_rgb: str) -> str:
    """``#rrggbb`` as KML's ``aabbggrr`` (opaque)."""
    rgb = hex_rgb.lstrip("#")
    if len(rgb) != 6:
        msg = f"colour {hex_rgb!r} is not #rrggbb"
        raise ValueError(msg)
    return "ff" + rgb[4:6] + rgb[2:4] + rgb[0:2]


def _text(value: Any, *, digits: int | None = None) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if digits is not None and isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _balloon(row: Mapping[str, Any], beliefs: list[str], snippet: str | None = None) -> str:
    """The HTML of a placemark's balloon: its snippet, decision, beliefs, views, legs, reasons."""
    cells = [("decision", _text(row["decision"]))]
    cells += [(name, _text(row[name], digits=3)) for name in beliefs]
    cells += [("n_views", _text(row["n_views"])), ("legs", _text(row["legs"]))]
    if _text(row.get("reasons")):
        cells.append(("reasons", _text(row["reasons"]).replace(";", "; ")))
    div = ET.Element("div")
    if snippet:
        img = ET.SubElement(div, "img")
        img.set("src", snippet)
        img.set("alt", f"snippet of {_text(row['target_id'])}")
        img.set("width", "300")
    table = ET.SubElement(div, "table")
    for key, value in cells:
        tr = ET.SubElement(table, "tr")
        ET.SubElement(tr, "td").text = key
        ET.SubElement(tr, "td").text = value
    return ET.tostring(div, encoding="unicode", method="html")


def write_kml(
    targets: pd.DataFrame,
    path: str | Path,
    *,
    colours: Mapping[str, str],
    snippets: Mapping[str, str] | None = None,
) -> None:
    """Write the targets as KML 2.2 placemarks coloured by decision.

    One shared ``<Style>`` per decision (icon and label in its colour), one
    ``<Placemark>`` per row in row order: ``<name>`` the target id, ``<description>``
    the target's snippet (``<img src=...>``, when ``snippets`` has one) over an HTML
    table of the decision, the beliefs (``bel_*``), ``n_views``, ``legs`` and
    ``reasons`` (when the table has them), the same values in ``<ExtendedData>``
    (with ``snippet``, the picture's path), and a ``<Point>`` at ``lon,lat`` (left
    out when the position is not finite). O(rows).

    Written with xml.etree, not GDAL: GDAL's KML driver writes no styles (a
    feature's ``OGR_STYLE`` becomes plain data) and its LIBKML driver, which would,
    crashes the interpreter (segmentation fault) in the GDAL 3.12 of pyogrio's wheels.

    Parameters
    ----------
    targets : DataFrame
        The targets table, as written to ``targets.csv``.
    path : str or Path
    colours : mapping of str to str, keyword-only
        Decision -> ``#rrggbb`` (:data:`pipeline.report.DECISION_COLOURS`).
    snippets : mapping of str to str, optional, keyword-only
        Target id -> its picture's path relative to the KML file (Google Earth
        resolves a relative ``src`` against the KML file's folder), e.g.
        ``snippets/T0001_leg-p0001.png`` (:attr:`pipeline.review_page.ReviewPlan.best`).

    Raises
    ------
    ValueError
        When a row's decision has no colour.
    """
    unknown = sorted(set(targets["decision"]) - set(colours))
    if unknown:
        msg = f"decisions without a colour: {unknown}; coloured are {sorted(colours)}"
        raise ValueError(msg)
    ET.register_namespace("", KML_NAMESPACE)

    def el(parent: ET.Element, tag: str, text: str | None = None) -> ET.Element:
        child = ET.SubElement(parent, f"{{{KML_NAMESPACE}}}{tag}")
        if text is not None:
            child.text = text
        return child

    root = ET.Element(f"{{{KML_NAMESPACE}}}kml")
    doc = el(root, "Document")
    el(doc, "name", "mlo targets")
    for decision, hex_rgb in colours.items():
        style = el(doc, "Style")
        style.set("id", f"decision-{decision}")
        icon_style = el(style, "IconStyle")
        el(icon_style, "color", _kml_colour(hex_rgb))
        el(
            el(icon_style, "Icon"),
            "href",
            "https://maps.google.com/mapfiles/kml/paddle/wht-blank.png",
        )
        el(el(style, "LabelStyle"), "color", _kml_colour(hex_rgb))
    beliefs = [name for name in targets.columns if name.startswith("bel_")]
    extra = [name for name in ("reasons",) if name in targets.columns]
    snippets = snippets or {}
    for row in targets.to_dict(orient="records"):
        snippet = snippets.get(str(row["target_id"]))
        placemark = el(doc, "Placemark")
        el(placemark, "name", _text(row["target_id"]))
        el(placemark, "description", _balloon(row, beliefs, snippet))
        el(placemark, "styleUrl", f"#decision-{row['decision']}")
        data = el(placemark, "ExtendedData")
        values = {name: row[name] for name in ("target_id", "decision", *beliefs)}
        values.update({"n_views": row["n_views"], "legs": row["legs"]})
        values.update({name: row[name] for name in extra})
        if snippet:
            values["snippet"] = snippet
        for name, value in values.items():
            item = el(data, "Data")
            item.set("name", name)
            el(item, "value", _text(value))
        lon, lat = float(row["lon"]), float(row["lat"])
        if math.isfinite(lon) and math.isfinite(lat):
            el(el(placemark, "Point"), "coordinates", f"{lon!r},{lat!r}")
    ET.indent(root, space=" ")
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)
