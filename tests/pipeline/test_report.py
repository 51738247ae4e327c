"""pipeline.report: every output's content, and atomic writing (crash, interrupt, kill)."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from mlo.evidence import FRAME, belief, decide
from pipeline import report
from pipeline.report import (
    OUTPUT_FILES,
    RunSummary,
    Track,
    iter_snippets,
    read_snippets,
    write_outputs,
)
from tests.pipeline import _fake_stages as fk

ROOT = Path(__file__).resolve().parents[2]


def _run_data(tmp_path):
    """Three legs of fake contacts, classified and georeferenced, fused by the fake fuser."""
    contacts = []
    tracks = []
    for path in fk.survey(tmp_path, n_legs=3):
        leg = fk.fake_open(path, leg_id=path.stem)
        gr = fk.fake_preprocess(leg)
        found, _ = fk.fake_find_contacts(gr, detect={}, extract={})
        good = fk.fake_classify([c for c in found if c.false_alarm is None])
        flagged = [c for c in found if c.false_alarm is not None]
        lon, lat = fk.fake_georeference(leg, good + flagged)
        for c, lo, la in zip(good + flagged, lon, lat, strict=True):
            c.lon, c.lat = float(lo), float(la)
        contacts.extend(good + flagged)
        tracks.append(Track.from_leg(gr, swath_m=48.0))
    fusable = [c for c in contacts if c.mass is not None]
    x = np.array([c.lon for c in fusable]) * 1e5
    y = np.array([c.lat for c in fusable]) * 1e5
    labels = fk.fake_associate(x, y, None, gate_m=None, max_range_m=48.0)
    targets = fk.fake_fuse(fusable, labels, x, y, rule="dempster", discounting=None)
    summary = RunSummary(
        legs=[
            {
                "leg_id": t.leg_id,
                "path": "x",
                "status": "ok",
                "reused": [],
                "seconds": {},
                "skipped": {},
                "error": None,
            }
            for t in tracks
        ],
        n_contacts=len(contacts),
        n_targets=len(targets),
        stage_seconds={"classify": 0.5},
        failures=[],
        provenance={"version": "test", "config": {"fuse": {"rule": "dempster"}}},
        tracks=tracks,
    )
    return targets, contacts, summary


@pytest.fixture
def run_data(tmp_path):
    return _run_data(tmp_path)


def _digests(folder: Path) -> dict[str, str]:
    """SHA-256 of every output file, by path relative to ``folder`` (snippets/ included)."""
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and not any(part.startswith(".") for part in p.relative_to(folder).parts)
    }


#: What write_outputs leaves in the output folder: its files and the snippets' folder.
TOP_LEVEL = sorted([*OUTPUT_FILES, "snippets"])


def test_every_output_is_written_with_its_content(tmp_path, run_data):
    targets, contacts, summary = run_data
    out = tmp_path / "out"
    paths = write_outputs(out, targets, contacts, summary)
    assert sorted(n for n in paths if not n.startswith("snippets/")) == sorted(OUTPUT_FILES)
    assert sorted(p.name for p in out.iterdir()) == TOP_LEVEL  # no temporaries

    t = pd.read_csv(out / "targets.csv")
    assert list(t.columns[:9]) == [
        "target_id",
        "lat",
        "lon",
        "decision",
        "bel_cylinder",
        "bel_sphere",
        "bel_cone",
        "bel_clutter",
        "n_views",
    ]
    for col in ("pl_cylinder", "conflict", "radius_m", "length_m", "orientation_deg", "burial_m"):
        assert col in t.columns
    assert len(t) == 3
    assert sorted(t["decision"]) == ["clutter", "cylinder", "sphere"]
    assert (t["n_views"] == 3).all()
    for target in targets:
        row = t[t["target_id"] == target.target_id].iloc[0]
        bel = belief(target.mass)
        assert row["bel_cylinder"] == pytest.approx(bel[1])
        assert row["bel_clutter"] == pytest.approx(bel[8])
        assert row["decision"] == decide(target.mass)
        assert set(row["legs"].split(";")) == {"leg_00", "leg_01", "leg_02"}

    c = pd.read_csv(out / "contacts.csv", keep_default_na=False, na_values=[""])
    assert list(c.columns[:10]) == [
        "contact_id",
        "target_id",
        "leg",
        "lat",
        "lon",
        "decision",
        "bel_cylinder",
        "bel_sphere",
        "bel_cone",
        "bel_clutter",
    ]
    assert len(c) == len(contacts) == 12
    flagged = c[c["false_alarm"].notna()]
    assert len(flagged) == 3
    assert flagged["target_id"].isna().all()  # false alarms are in no target
    assert (flagged["decision"] == "clutter").all()
    assert flagged["bel_clutter"].isna().all()  # no mass was computed for them
    good = c[c["false_alarm"].isna()]
    assert good["target_id"].notna().all()
    assert "cylinder_hausdorff_m" in c.columns and "cylinder_length_m" in c.columns
    assert "sphere_omega_final" in c.columns and "cone_skipped" in c.columns
    cyl = good[good["decision"] == "cylinder"]
    assert (cyl["cylinder_hausdorff_m"] == 0.2).all()
    assert (cyl["sphere_skipped"] == "cheap factors zero").all()


def test_geojson_is_rfc7946(tmp_path, run_data):
    targets, contacts, summary = run_data
    write_outputs(tmp_path, targets, contacts, summary)
    text = (tmp_path / "targets.geojson").read_text()
    gj = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert gj["type"] == "FeatureCollection"
    assert len(gj["features"]) == 3
    t = pd.read_csv(tmp_path / "targets.csv")
    for feature in gj["features"]:
        assert feature["type"] == "Feature"
        assert feature["geometry"]["type"] == "Point"
        lon, lat = feature["geometry"]["coordinates"]
        row = t[t["target_id"] == feature["properties"]["target_id"]].iloc[0]
        # RFC 7946: longitude first
        assert lon == pytest.approx(row["lon"], abs=1e-7)
        assert lat == pytest.approx(row["lat"], abs=1e-7)
        assert set(feature["properties"]) == set(t.columns)
        assert feature["properties"]["orientation_deg"] is None  # NaN -> null


def test_contacts_nc_holds_snippets_masks_and_masses(tmp_path, run_data):
    targets, contacts, summary = run_data
    write_outputs(tmp_path, targets, contacts, summary)
    with xr.open_dataset(tmp_path / "contacts.nc", engine="h5netcdf") as ds:
        ds = ds.load()
    assert ds.sizes["contact"] == len(contacts)
    assert ds.sizes["subset"] == 16
    assert ds.attrs["frame"] == ",".join(FRAME)
    # contiguous ragged array: no padding, every pixel is a contact's
    assert ds.sizes["pixel"] == sum(c.snippet.size for c in contacts)
    assert ds["pixel_count"].attrs["sample_dimension"] == "pixel"
    every = list(iter_snippets(ds))
    assert len(every) == len(contacts)
    for a, b in zip(every, iter_snippets(ds, block=2), strict=True):  # across block edges
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
    for i, c in enumerate(contacts):
        r, k = int(ds["n_rows"][i]), int(ds["n_cols"][i])
        assert (r, k) == c.snippet.shape
        snippet, highlight, shadow = read_snippets(ds, i)
        for a, b in zip(every[i], (snippet, highlight, shadow), strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(snippet, c.snippet.astype(np.float32))
        np.testing.assert_array_equal(highlight, c.highlight_mask)
        np.testing.assert_array_equal(shadow, c.shadow_mask)
        assert str(ds["contact_id"][i].values) == c.contact_id
        if c.mass is None:
            assert np.isnan(ds["mass"][i].values).all()
        else:
            np.testing.assert_allclose(ds["mass"][i].values, c.mass)
    np.testing.assert_allclose(ds["target_mass"].values, np.stack([t.mass for t in targets]))


def test_summary_json_lists_hashes_of_the_other_outputs(tmp_path, run_data):
    targets, contacts, summary = run_data
    write_outputs(tmp_path, targets, contacts, summary)
    data = json.loads((tmp_path / "summary.json").read_text())
    assert data["n_contacts"] == 12 and data["n_targets"] == 3 and data["n_legs"] == 3
    assert data["provenance"]["config"]["fuse"]["rule"] == "dempster"
    digests = _digests(tmp_path)
    snippets = {n for n in data["outputs"] if n.startswith("snippets/")}
    assert snippets and set(data["outputs"]) - snippets == set(OUTPUT_FILES) - {"summary.json"}
    for name, digest in data["outputs"].items():
        assert digests[name] == digest


def test_survey_png_uses_no_pyplot_state(tmp_path, run_data):
    targets, contacts, summary = run_data
    write_outputs(tmp_path, targets, contacts, summary)
    assert (tmp_path / "survey.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    if "matplotlib.pyplot" in sys.modules:
        assert sys.modules["matplotlib.pyplot"].get_fignums() == []


def test_an_empty_run_writes_valid_empty_outputs(tmp_path):
    summary = RunSummary(failures=[{"leg_id": "a", "stage": "open", "type": "X", "message": "m"}])
    write_outputs(tmp_path, [], [], summary)
    assert len(pd.read_csv(tmp_path / "targets.csv")) == 0
    assert "bel_clutter" in pd.read_csv(tmp_path / "contacts.csv").columns
    assert json.loads((tmp_path / "targets.geojson").read_text())["features"] == []
    with xr.open_dataset(tmp_path / "contacts.nc", engine="h5netcdf") as ds:
        assert ds.sizes["contact"] == 0
    assert json.loads((tmp_path / "summary.json").read_text())["failures"][0]["leg_id"] == "a"


@pytest.mark.parametrize("error", [RuntimeError("disk full"), KeyboardInterrupt()])
def test_a_writer_failing_midway_leaves_the_previous_outputs(
    tmp_path, run_data, monkeypatch, error
):
    targets, contacts, summary = run_data
    out = tmp_path / "out"
    write_outputs(out, targets, contacts, summary)
    before = _digests(out)

    def half_then_fail(run, path):
        path.write_bytes(b"\x89PNG half a picture")
        raise error

    monkeypatch.setitem(report.WRITERS, "survey.png", half_then_fail)
    # a different run: fewer targets, so any file it replaced would differ
    with pytest.raises(type(error)):
        write_outputs(out, targets[:1], contacts[:2], summary)
    assert _digests(out) == before
    assert sorted(p.name for p in out.iterdir()) == TOP_LEVEL


def test_first_run_failing_leaves_no_outputs(tmp_path, run_data, monkeypatch):
    targets, contacts, summary = run_data

    def fail(run, path):
        path.write_text("partial")
        raise OSError("no space left on device")

    monkeypatch.setitem(report.WRITERS, "contacts.nc", fail)
    with pytest.raises(OSError, match="no space"):
        write_outputs(tmp_path / "out", targets, contacts, summary)
    assert list((tmp_path / "out").iterdir()) == []


_KILLED_WRITER = """
import sys, time
from pathlib import Path
sys.path.insert(0, {root!r})
from tests.pipeline.test_report import _run_data
from pipeline import report

tmp = Path({tmp!r})
targets, contacts, summary = _run_data(tmp / "data")

def slow(run, path):
    path.write_bytes(b"CDF half")
    (tmp / "writing").touch()
    time.sleep(60)

report.WRITERS["contacts.nc"] = slow
report.write_outputs(tmp / "out", targets[:1], contacts[:1], summary)
"""


def test_a_run_killed_while_writing_leaves_the_previous_outputs(tmp_path, run_data):
    targets, contacts, summary = run_data
    out = tmp_path / "out"
    write_outputs(out, targets, contacts, summary)
    before = _digests(out)
    (tmp_path / "data").mkdir()
    script = _KILLED_WRITER.format(root=str(ROOT), tmp=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)])
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "writing").exists():
            assert proc.poll() is None, "the writer process ended before writing"
            assert time.monotonic() < deadline, "the writer never started writing"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert _digests(out) == before  # previous outputs untouched, no half file in place
    leftovers = [p for p in out.iterdir() if p.is_dir() and p.name != "snippets"]
    assert len(leftovers) == 1 and leftovers[0].name.startswith(".mlo-tmp-")
    # the next run removes the dead run's temporary folder
    write_outputs(out, targets, contacts, summary)
    assert sorted(p.name for p in out.iterdir()) == TOP_LEVEL


def test_run_summary_format_mentions_reuse_skips_and_failures():
    summary = RunSummary(
        legs=[
            {"leg_id": "a", "reused": ["classify"]},
            {"leg_id": "b", "reused": []},
        ],
        skipped={"empty tiles (prescreen)": 4},
        failures=[{"leg_id": "b", "stage": "open", "type": "XTFFormatError", "message": "bad"}],
        stage_seconds={"classify": 1.25},
    )
    text = summary.format()
    assert "reused from cache: a (classify)" in text
    assert "empty tiles (prescreen): 4" in text
    assert "FAILED b at open: XTFFormatError: bad" in text
    assert "classify 1.25" in text


def test_a_missing_netcdf_backend_is_reported_before_any_work(monkeypatch):
    import importlib.util

    from mlo.errors import MLOError

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "h5py" else real(name, *a)
    )
    with pytest.raises(MLOError, match=r"not installed: \['h5py'\]"):
        report.check_output_backends()


EVIL = '=HYPERLINK("http://x")'


def test_csv_text_cells_are_escaped_against_formula_injection(tmp_path, run_data):
    """A leg named like a formula (input file ``=HYPERLINK(...).xtf``) is written as text
    ('=...) in both CSV files, as are the other formula starts; numbers, negative ones
    included, stay numbers; csv_unescape gives the names back."""
    import csv

    targets, contacts, summary = run_data
    names = {"leg_00": EVIL, "leg_01": "+1+1", "leg_02": "@SUM(A1)"}

    def rename(text):
        for old, new in names.items():
            text = text.replace(old, new)
        return text

    for c in contacts:
        c.leg_id = rename(c.leg_id)
        c.contact_id = rename(c.contact_id)
        c.lon = -abs(c.lon) - 68.0  # west longitudes: negative numbers
    for t in targets:
        t.legs = [rename(leg) for leg in t.legs]
        t.contact_ids = [rename(cid) for cid in t.contact_ids]
        t.lon = -abs(t.lon) - 68.0
    flagged = next(c for c in contacts if c.false_alarm is not None)
    flagged.false_alarm = "-2+3\ttab"
    write_outputs(tmp_path, targets, contacts, summary)

    with (tmp_path / "contacts.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["leg"] for r in rows} == {"'" + v for v in names.values()}
    assert any(r["leg"] == "'" + EVIL for r in rows)
    for r in rows:
        assert r["contact_id"].startswith(("'=", "'+", "'@"))
        assert r["target_id"] == "" or not r["target_id"].startswith("'")
        assert float(r["lon"]) < -68.0 and r["lon"].startswith("-")  # a number
        assert report.csv_unescape(r["leg"]) in names.values()
    assert [r["false_alarm"] for r in rows if r["false_alarm"].startswith("'-")] == ["'-2+3\ttab"]
    with (tmp_path / "targets.csv").open(newline="") as fh:
        trows = list(csv.DictReader(fh))
    assert len(trows) == len(targets)
    for r, t in zip(
        sorted(trows, key=lambda r: r["target_id"]),
        sorted(targets, key=lambda t: t.target_id),
        strict=True,
    ):
        assert r["legs"].split(";") == ["'" + leg for leg in t.legs]
        assert all(cid.startswith("'") for cid in r["contact_ids"].split(";"))
        assert report.csv_unescape(r["legs"], items=True) == ";".join(t.legs)
        assert report.csv_unescape(r["contact_ids"], items=True) == ";".join(t.contact_ids)
        assert float(r["lon"]) == pytest.approx(t.lon) and float(r["lon"]) < 0
    # pandas reads the numeric columns as numbers.
    t_df = pd.read_csv(tmp_path / "targets.csv")
    assert t_df["lon"].dtype == np.float64 and (t_df["lon"] < -68.0).all()
    # The other outputs hold the names as they are.
    geo = json.loads((tmp_path / "targets.geojson").read_text())
    assert any(EVIL in f["properties"]["legs"] for f in geo["features"])


@pytest.mark.parametrize(
    ("text", "escaped"),
    [
        ("=1+1", "'=1+1"),
        ("+1", "'+1"),
        ("-1", "'-1"),
        ("@x", "'@x"),
        ("\tx", "'\tx"),
        ("\rx", "'\rx"),
        ("'=x", "''=x"),  # a leading quote too, so unescaping is exact
        ("'plain", "''plain"),
        ("leg_00", "leg_00"),
        ("a=b", "a=b"),
        ("", ""),
    ],
)
def test_csv_escape_round_trip(text, escaped):
    assert report.csv_escape(text) == escaped
    assert report.csv_unescape(escaped) == text


def test_csv_safe_changes_only_text_cells():
    df = pd.DataFrame(
        {
            "lon": [-68.8, 1.0],
            "n": [-1, 2],
            "leg": ["-a", "b"],
            "legs": ["a;=b", "-c;d"],
            "mixed": [np.nan, "=x"],
        }
    )
    safe = report.csv_safe(df)
    assert safe["lon"].tolist() == [-68.8, 1.0] and safe["n"].tolist() == [-1, 2]
    assert safe["leg"].tolist() == ["'-a", "b"]
    assert safe["legs"].tolist() == ["a;'=b", "'-c;d"]
    assert np.isnan(safe["mixed"][0]) and safe["mixed"][1] == "'=x"
    assert df["leg"].tolist() == ["-a", "b"]  # a copy


def test_read_snippets_refuses_an_index_beyond_the_contacts(tmp_path, run_data):
    targets, contacts, summary = run_data
    write_outputs(tmp_path, targets, contacts, summary)
    with (
        xr.open_dataset(tmp_path / "contacts.nc", engine="h5netcdf") as ds,
        pytest.raises(IndexError, match=f"out of range for {len(contacts)} contacts"),
    ):
        read_snippets(ds, len(contacts))
