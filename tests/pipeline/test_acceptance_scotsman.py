"""Issue #20's acceptance, end to end: ``mlo run`` on the real Scotsman leg, as a user runs it.

One run of the installed command line in a child process (so that stderr is exactly what a
user sees), shared by every test of this module; each output is read back with the library a
user would open it with (rasterio, pyogrio, xarray, the standard library's XML parser).
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pyproj
import pytest

rasterio = pytest.importorskip("rasterio")
pyogrio = pytest.importorskip("pyogrio")

KML = "{http://www.opengis.net/kml/2.2}"


@pytest.fixture(scope="module")
def scotsman_run(tmp_path_factory, scotsman_xtf: Path) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("scotsman") / "out"
    cmd = [sys.executable, "-m", "pipeline.cli", "run", str(scotsman_xtf), "--out", str(out)]
    cmd += ["--scheduler", "synchronous", "--no-progress"]
    done = subprocess.run(
        cmd,
        capture_output=True,
        text=True,
        timeout=600,
        # the user's usual umask: files must then be world-readable (a private temporary
        # file moved into place would not be)
        preexec_fn=lambda: os.umask(0o022),
        env={**os.environ, "PYTHONWARNINGS": ""},
    )
    assert done.returncode == 0, done.stderr
    return out, done


def test_no_python_warning_reaches_stderr(scotsman_run):
    _, done = scotsman_run
    # a Python warning shows its category and source line ("...py:198: SomeWarning: ...")
    lines = done.stderr.splitlines()
    assert not [line for line in lines if "Warning:" in line or ".py:" in line], done.stderr
    # the navigation repair is reported once, as one line, in the summary on stdout
    assert done.stdout.count("navigation missing") == 1, done.stdout


def test_every_output_is_world_readable(scotsman_run):
    out, _ = scotsman_run
    files = [p for p in out.rglob("*") if p.is_file() and ".cache" not in p.parts]
    assert len(files) >= 8
    unreadable = [str(p) for p in files if not p.stat().st_mode & stat.S_IROTH]
    assert not unreadable


def test_the_mosaic_has_its_crs_and_the_wreck_on_its_pixels(scotsman_run, shared_data):
    out, _ = scotsman_run
    points = pd.read_csv(shared_data / "scotsman" / "wreck_reference_points_caris.csv")
    with rasterio.open(out / "mosaic.tif") as ds:
        assert ds.crs is not None and ds.crs.to_epsg() is not None
        assert ds.overviews(1), "a COG has overviews"
        image = ds.read(1, masked=True)
        to_map = pyproj.Transformer.from_crs("EPSG:4326", ds.crs, always_xy=True)
        bright = float(np.percentile(image.compressed(), 95))
        for _, p in points.iterrows():
            x, y = to_map.transform(p["longitude"], p["latitude"])
            row, col = ds.index(x, y)
            radius = int(np.ceil(10.0 / abs(ds.res[0])))
            window = image[
                max(row - radius, 0) : row + radius + 1, max(col - radius, 0) : col + radius + 1
            ]
            # within 10 m of each CARIS point lies a wreck echo (top 5 % of the leg's pixels)
            assert window.count() > 0 and float(window.max()) >= bright, p["name"]


def test_gis_layers_hold_every_target(scotsman_run):
    out, _ = scotsman_run
    table = pd.read_csv(out / "targets.csv", dtype={"target_id": str})
    assert len(table) > 0
    layer = pyogrio.read_dataframe(out / "targets.gpkg", layer="targets")
    assert layer["target_id"].tolist() == table["target_id"].tolist()
    placemarks = ET.parse(out / "targets.kml").getroot().iter(f"{KML}Placemark")
    assert len(list(placemarks)) == len(table)


def test_contacts_nc_is_cf_with_units(scotsman_run):
    xr = pytest.importorskip("xarray")
    out, _ = scotsman_run
    with xr.open_dataset(out / "contacts.nc", decode_times=False) as ds:
        assert "CF-1.8" in ds.attrs["Conventions"]
        assert ds.attrs["featureType"] == "point"
        assert ds["lat"].attrs["units"] == "degrees_north"
        assert ds["lon"].attrs["units"] == "degrees_east"
        assert ds["time"].attrs["units"].startswith("seconds since 1970-01-01")
        assert ds.sizes["contact"] == len(pd.read_csv(out / "contacts.csv"))


def test_the_review_page_has_a_section_and_a_picture_per_target(scotsman_run):
    from html.parser import HTMLParser

    out, _ = scotsman_run
    table = pd.read_csv(out / "targets.csv", dtype={"target_id": str})

    class Page(HTMLParser):
        def __init__(self) -> None:
            super().__init__()
            self.sections: list[str] = []
            self.images = 0

        def handle_starttag(self, tag, attrs):
            attrs = dict(attrs)
            if tag == "section" and attrs.get("id"):
                self.sections.append(attrs["id"])
            if tag == "img":
                assert (attrs.get("src") or "").startswith("data:image/png;base64,")
                self.images += 1

    page = Page()
    page.feed((out / "review.html").read_text(encoding="utf-8"))
    assert len(page.sections) == len(table)
    assert page.images >= table["n_views"].sum()
    assert len(list((out / "snippets").glob("*.png"))) == table["n_views"].sum()
    # every target says in words why it was decided as it was
    assert table["reasons"].fillna("").str.len().gt(0).all()
