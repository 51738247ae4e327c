"""pipeline.gis: the GeoPackage, GeoJSON and KML outputs, read back as a GIS user would."""

from __future__ import annotations

import hashlib
import json
import sqlite3
import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd
import pyogrio
import pytest

from pipeline import gis
from pipeline.report import DECISION_COLOURS, RunSummary, write_outputs
from tests.conftest import small_survey_spec
from tests.pipeline.test_report import _run_data

GIS_FILES = ("targets.gpkg", "targets.geojson", "targets.kml")
KML = {"k": gis.KML_NAMESPACE}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """The outputs of the fake run of test_report, one contact without a position."""
    targets, contacts, summary = _run_data(tmp_path_factory.mktemp("legs"))
    lost = next(c for c in contacts if c.false_alarm is not None)
    lost.lat = lost.lon = float("nan")
    out = tmp_path_factory.mktemp("out")
    write_outputs(out, targets, contacts, summary)
    return out, targets, contacts, summary


def _csv(out, name):
    return pd.read_csv(out / name, keep_default_na=False, na_values=[""])


# ----------------------------------------------------------------------------- GeoPackage


def test_geopackage_has_a_targets_and_a_contacts_layer_of_every_csv_row(written):
    out, *_ = written
    path = out / "targets.gpkg"
    layers = pyogrio.list_layers(path)
    assert [tuple(layer) for layer in layers] == [("targets", "Point"), ("contacts", "Point")]
    for layer, csv in (("targets", "targets.csv"), ("contacts", "contacts.csv")):
        table = _csv(out, csv)
        frame = pyogrio.read_dataframe(path, layer=layer, fid_as_index=True)
        assert len(frame) == len(table) == pyogrio.read_info(path, layer=layer)["features"]
        # fid 1..n in the CSV's row order
        assert frame.index.tolist() == list(range(1, len(table) + 1))
        id_column = "target_id" if layer == "targets" else "contact_id"
        assert frame[id_column].tolist() == table[id_column].tolist()
        assert frame.crs.to_epsg() == 4326
        assert list(frame.columns[:-1]) == list(table.columns)


def test_geopackage_points_are_the_csv_positions_and_a_lost_contact_has_no_geometry(written):
    out, *_ = written
    for layer, csv in (("targets", "targets.csv"), ("contacts", "contacts.csv")):
        table = _csv(out, csv)
        frame = pyogrio.read_dataframe(out / "targets.gpkg", layer=layer)
        placed = table["lon"].notna().to_numpy()
        assert (frame.geometry.isna().to_numpy() == ~placed).all()
        np.testing.assert_array_equal(frame.geometry[placed].x, table["lon"][placed])
        np.testing.assert_array_equal(frame.geometry[placed].y, table["lat"][placed])
    contacts = pyogrio.read_dataframe(out / "targets.gpkg", layer="contacts")
    assert contacts.geometry.isna().sum() == 1  # kept, with an empty geometry


def test_geopackage_schema_is_typed(written):
    out, *_ = written
    info = pyogrio.read_info(out / "targets.gpkg", layer="targets")
    types = dict(zip(info["fields"], info["ogr_types"], strict=True))
    for name in ("target_id", "decision", "legs", "contact_ids", "joint_fit"):
        assert types[name] == "OFTString", name  # never a time (T0001 -> 00:01) or a date
    assert types["n_views"] in ("OFTInteger", "OFTInteger64")
    for name in ("lat", "lon", "bel_cylinder", "pl_clutter", "conflict"):
        assert types[name] == "OFTReal", name
    # all-null columns keep their numeric type
    frame = pyogrio.read_dataframe(out / "targets.gpkg", layer="targets")
    assert frame["orientation_deg"].isna().all() and types["orientation_deg"] == "OFTReal"
    assert frame["target_id"].map(type).eq(str).all()
    contacts = pyogrio.read_info(out / "targets.gpkg", layer="contacts")
    ctypes = dict(zip(contacts["fields"], contacts["ogr_types"], strict=True))
    for name in ("contact_id", "target_id", "leg", "side", "false_alarm", "cone_skipped"):
        assert ctypes[name] == "OFTString", name
    assert ctypes["ping"] == "OFTReal" and ctypes["bel_clutter"] == "OFTReal"


def test_geopackage_is_byte_identical_on_a_rerun(written, tmp_path):
    out, targets, contacts, summary = written
    again = tmp_path / "again"
    write_outputs(again, targets, contacts, summary)
    for name in (*GIS_FILES, "targets.csv", "contacts.csv"):
        assert (out / name).read_bytes() == (again / name).read_bytes(), name
    with sqlite3.connect(out / "targets.gpkg") as db:
        stamps = {row[0] for row in db.execute("SELECT last_change FROM gpkg_contents")}
    assert stamps == {"1970-01-01T00:00:00.000Z"}  # not the time of writing


# ----------------------------------------------------------------------------- GeoJSON


def test_geojson_is_rfc7946_with_feature_ids(written):
    out, *_ = written
    table = _csv(out, "targets.csv")
    gj = json.loads((out / "targets.geojson").read_text())
    assert gj["type"] == "FeatureCollection" and "crs" not in gj
    assert [f["id"] for f in gj["features"]] == table["target_id"].tolist()
    for feature, (_, row) in zip(gj["features"], table.iterrows(), strict=True):
        assert feature["geometry"]["type"] == "Point"
        assert "crs" not in feature
        assert feature["geometry"]["coordinates"] == pytest.approx([row["lon"], row["lat"]])
        assert list(feature["properties"]) == list(table.columns)
        assert feature["properties"]["target_id"] == row["target_id"]
        assert feature["properties"]["orientation_deg"] is None  # NaN -> null
        # 17 significant digits, less the rounding noise GDAL trims (0.9730000000000001)
        assert feature["properties"]["bel_cylinder"] == pytest.approx(row["bel_cylinder"], 1e-15)


def test_geojson_read_by_gdal_keeps_the_ids_as_text(written):
    out, *_ = written
    path = out / "targets.geojson"
    info = pyogrio.read_info(path)
    types = dict(zip(info["fields"], info["ogr_types"], strict=True))
    assert types["id"] == "OFTString"  # the feature id
    assert info["crs"] == "EPSG:4326"
    # GeoJSON has no schema: GDAL guesses from values unless told not to
    frame = pyogrio.read_dataframe(path, DATE_AS_STRING="YES")
    assert frame["target_id"].tolist() == _csv(out, "targets.csv")["target_id"].tolist()


# ----------------------------------------------------------------------------- KML


def _placemarks(path):
    root = ET.parse(path).getroot()
    assert root.tag == f"{{{gis.KML_NAMESPACE}}}kml"
    return root, root.findall("k:Document/k:Placemark", KML)


def test_kml_has_a_placemark_per_target_at_its_position(written):
    out, *_ = written
    table = _csv(out, "targets.csv")
    _, placemarks = _placemarks(out / "targets.kml")
    assert len(placemarks) == len(table)
    for placemark, (_, row) in zip(placemarks, table.iterrows(), strict=True):
        assert placemark.findtext("k:name", namespaces=KML) == row["target_id"]
        lon, lat = placemark.findtext("k:Point/k:coordinates", namespaces=KML).split(",")
        assert (float(lon), float(lat)) == (row["lon"], row["lat"])
        description = placemark.findtext("k:description", namespaces=KML)
        for name in ("decision", "bel_cylinder", "bel_clutter", "n_views", "legs"):
            assert f"<td>{name}</td>" in description
        assert row["decision"] in description and row["legs"] in description
        data = {
            d.get("name"): d.findtext("k:value", namespaces=KML)
            for d in placemark.findall("k:ExtendedData/k:Data", KML)
        }
        assert data["decision"] == row["decision"]
        assert float(data["bel_sphere"]) == row["bel_sphere"]
        assert int(data["n_views"]) == row["n_views"]


def test_kml_placemarks_are_coloured_by_decision(written):
    out, *_ = written
    root, placemarks = _placemarks(out / "targets.kml")
    colour = {
        "#" + s.get("id"): s.findtext("k:IconStyle/k:color", namespaces=KML)
        for s in root.findall("k:Document/k:Style", KML)
    }
    table = _csv(out, "targets.csv")
    for placemark, decision in zip(placemarks, table["decision"], strict=True):
        kml_colour = colour[placemark.findtext("k:styleUrl", namespaces=KML)]
        rgb = DECISION_COLOURS[decision].lstrip("#").lower()
        assert kml_colour == "ff" + rgb[4:] + rgb[2:4] + rgb[:2]  # KML is aabbggrr


def test_kml_refuses_a_decision_without_a_colour(tmp_path):
    table = pd.DataFrame({"target_id": ["T0"], "lat": [1.0], "lon": [2.0], "decision": ["mine"]})
    with pytest.raises(ValueError, match=r"without a colour.*'clutter'"):
        gis.write_kml(table, tmp_path / "t.kml", colours=DECISION_COLOURS)


# ----------------------------------------------------------------------------- edge cases


def test_an_empty_run_writes_typed_empty_layers(tmp_path):
    write_outputs(tmp_path, [], [], RunSummary())
    for layer in ("targets", "contacts"):
        info = pyogrio.read_info(tmp_path / "targets.gpkg", layer=layer)
        types = dict(zip(info["fields"], info["ogr_types"], strict=True))
        assert info["features"] == 0
        assert types["target_id"] == "OFTString" and types["lat"] == "OFTReal"
    assert json.loads((tmp_path / "targets.geojson").read_text())["features"] == []
    assert _placemarks(tmp_path / "targets.kml")[1] == []


def test_typed_table_types_columns_by_name_then_by_value():
    table = pd.DataFrame(
        {
            "target_id": ["0001", None],
            "n_views": [2.0, 3.0],
            "radius_m": [np.nan, np.nan],
            "evidence_text": ["high", np.nan],
            "evidence_number": [0.5, None],
        }
    )
    typed = gis.typed_table(table)
    assert typed["target_id"].tolist() == ["0001", None]
    assert typed["n_views"].dtype == np.int64
    assert typed["radius_m"].dtype == np.float64
    assert typed["evidence_text"].tolist() == ["high", None]
    assert typed["evidence_number"].dtype == np.float64


@pytest.mark.parametrize("bad", [[1.5, 2.0], [np.nan, 2.0]])
def test_typed_table_refuses_a_fractional_or_missing_count(bad):
    with pytest.raises(ValueError, match="integer column 'n_views'"):
        gis.typed_table(pd.DataFrame({"n_views": bad}))


# ----------------------------------------------------------------------------- end to end


def test_mlo_run_writes_every_gis_layer(tmp_path):
    from mlo.sim.simulate import simulate_survey
    from pipeline.cli import main

    spec = small_survey_spec(legs=1, objects=2, line_length_m=24.0)
    simulate_survey(spec, tmp_path / "legs")
    out = tmp_path / "out"
    args = ["run", str(tmp_path / "legs"), "--out", str(out), "--scheduler", "synchronous"]
    assert main([*args, "--no-progress", "--no-cache"]) == 0
    table = _csv(out, "targets.csv")
    assert len(table) > 0
    summary = json.loads((out / "summary.json").read_text())
    for name in GIS_FILES:
        digest = hashlib.sha256((out / name).read_bytes()).hexdigest()
        assert summary["outputs"][name] == digest
    targets = pyogrio.read_dataframe(out / "targets.gpkg", layer="targets")
    assert targets["target_id"].tolist() == table["target_id"].tolist()
    contacts = pyogrio.read_info(out / "targets.gpkg", layer="contacts")["features"]
    assert contacts == len(_csv(out, "contacts.csv"))
    assert len(json.loads((out / "targets.geojson").read_text())["features"]) == len(table)
    assert len(_placemarks(out / "targets.kml")[1]) == len(table)
