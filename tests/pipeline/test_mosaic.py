"""Georeferenced mosaics (pipeline.mosaic): COG structure, truth objects and the Scotsman wreck."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pyproj
import pytest

rasterio = pytest.importorskip("rasterio")

from pipeline.config import PipelineConfig  # noqa: E402
from pipeline.graph import run_survey  # noqa: E402
from pipeline.mosaic import MOSAIC_FILE, Grid, leg_file_name, write_mosaics  # noqa: E402
from tests.conftest import SHARED_DATA, small_survey_spec  # noqa: E402

# ../shared/data beside the checkout, wherever the checkout is (CI clones elsewhere)
SCOTSMAN = SHARED_DATA / "scotsman" / "scotsman-iver2.xtf"
CARIS = SHARED_DATA / "scotsman" / "wreck_reference_points_caris.csv"


@pytest.fixture(scope="module")
def simulated_run(tmp_path_factory):
    from mlo.sim.simulate import simulate_survey

    folder = tmp_path_factory.mktemp("mosaic")
    spec = small_survey_spec()
    result = simulate_survey(spec, folder / "legs")
    summary = run_survey(result.paths, folder / "out", scheduler="synchronous")
    return folder / "out", summary, result.truth


def _value_near(ds, a, x, y, radius_m):
    """Largest finite pixel of ``a`` (band 1 of ``ds``) within ``radius_m`` of (x, y)."""
    t = ds.transform
    row, col = int(np.floor((y - t.f) / t.e)), int(np.floor((x - t.c) / t.a))
    n = int(np.ceil(radius_m / t.a))
    rr, cc = np.mgrid[-n : n + 1, -n : n + 1]
    keep = (rr**2 + cc**2) * t.a**2 <= radius_m**2
    rr, cc = rr[keep] + row, cc[keep] + col
    inside = (rr >= 0) & (rr < a.shape[0]) & (cc >= 0) & (cc < a.shape[1])
    v = a[rr[inside], cc[inside]]
    return float(np.nanmax(v)) if np.isfinite(v).any() else np.nan


def test_leg_file_names_are_safe_and_distinct():
    names = {leg_file_name(i) for i in ("a/b", "a_b", "../x", "a b", "leg_00")}
    assert len(names) == 5
    assert all("/" not in n and not n.startswith(".") and n.endswith(".tif") for n in names)
    assert leg_file_name("leg_00") == "leg_00.tif"


def test_grids_are_aligned():
    a = Grid.covering(0.05, 0.05, 10.0, 5.0, 0.2)
    b = Grid.covering(3.3, -2.0, 12.1, 1.0, 0.2)
    u = a.union(b)
    for g in (a, b):
        r, c = u.offset_of(g)
        assert r >= 0 and c >= 0 and r + g.height <= u.height and c + g.width <= u.width
        assert u.transform @ (c, r) == pytest.approx(g.transform @ (0, 0))


def test_mosaic_files_are_georeferenced_cogs(simulated_run):
    out, summary, truth = simulated_run
    names = sorted(n for n in summary.outputs if n.startswith("mosaic"))
    assert names == ["mosaic.tif", "mosaic/leg_00.tif", "mosaic/leg_01.tif"]
    on_disk = json.loads((out / "summary.json").read_text())
    assert "mosaic" in on_disk["stage_seconds"]
    for name in names:
        assert on_disk["outputs"][name] == hashlib.sha256((out / name).read_bytes()).hexdigest()
        with rasterio.open(out / name) as ds:
            assert pyproj.CRS.from_wkt(ds.crs.to_wkt()) == pyproj.CRS.from_user_input(summary.crs)
            assert ds.overviews(1), "no overviews"
            assert ds.nodata is not None and np.isnan(ds.nodata)
            assert ds.profile["tiled"] and ds.dtypes == ("float32",)
            t = ds.transform
            assert t.a == pytest.approx(0.2) and t.e == pytest.approx(-0.2) and t.b == t.d == 0
            a = ds.read(1)
            assert 0.2 < np.isfinite(a).mean() < 1.0
            assert 0.5 < np.nanmedian(a) < 2.0  # normalised: seabed ~1
    assert summary.crs == f"EPSG:{truth['crs']}" or pyproj.CRS(summary.crs) == pyproj.CRS(
        truth["crs"]
    )


def test_truth_objects_fall_on_bright_pixels(simulated_run):
    out, summary, truth = simulated_run
    tr = pyproj.Transformer.from_crs("EPSG:4326", summary.crs, always_xy=True)
    with rasterio.open(out / MOSAIC_FILE) as ds:
        a = ds.read(1)
        median = float(np.nanmedian(a))
        for obj in truth["objects"]:
            x, y = tr.transform(obj["lon"], obj["lat"])
            peak = _value_near(ds, a, x, y, 2.0)
            assert peak > 3.0 * median, (obj["id"], peak, median)


def test_mosaic_switch_off(tmp_path, simulated_run):
    from mlo.sim.simulate import simulate_survey, survey_spec

    spec = dataclasses.replace(survey_spec(seed=2, legs=1, objects=1), line_length_m=20.0)
    legs = simulate_survey(spec, tmp_path / "legs").paths
    config = PipelineConfig.from_dict({"report": {"mosaic": False}})
    summary = run_survey(legs, tmp_path / "out", config, scheduler="synchronous")
    assert not any(n.startswith("mosaic") for n in summary.outputs)
    assert not (tmp_path / "out" / MOSAIC_FILE).exists()


def test_a_leg_that_fails_is_a_warning(tmp_path, simulated_run):
    _, summary, _ = simulated_run
    bad = tmp_path / "bad.xtf"
    bad.write_bytes(b"not a sonar file")
    good = str(Path(summary.legs[0]["path"]))
    result = write_mosaics(
        tmp_path, [("leg_00", good), ("bad", str(bad))], PipelineConfig(), summary.crs
    )
    assert set(result.warnings) == {"bad"}
    assert sorted(result.outputs) == ["mosaic.tif", "mosaic/leg_00.tif"]


@pytest.mark.skipif(
    not SCOTSMAN.is_file(),
    reason=f"real data not available: {SCOTSMAN} is absent (see ../shared/data/README.md)",
)
def test_scotsman_wreck_points_on_the_wreck(tmp_path):
    from mlo.geo import survey_crs
    from mlo.io import open_leg

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # navigation repaired: not what this test is about
        leg = open_leg(SCOTSMAN)
    crs = survey_crs(leg["lon"].values, leg["lat"].values)
    # The peak memory in a process of its own, its own address space's (VmHWM,
    # benchmarks._rss): this process's high-water mark holds whatever the tests before it
    # in this worker used, and ru_maxrss keeps the parent's across exec.
    child = (
        "import sys, warnings; warnings.simplefilter('ignore')\n"
        "from benchmarks._rss import peak_rss_mb\n"
        "from pipeline.config import PipelineConfig\n"
        "from pipeline.mosaic import write_mosaics\n"
        "r = write_mosaics(sys.argv[1], [('scotsman/iver2', sys.argv[2])], PipelineConfig(),"
        " sys.argv[3])\n"
        "print(len(r.warnings), round(peak_rss_mb()))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", child, str(tmp_path), str(SCOTSMAN), crs.to_string()],
        capture_output=True,
        text=True,
        check=True,
        cwd=Path(__file__).resolve().parents[2],
    )
    n_warnings, peak_mb = (int(v) for v in done.stdout.split()[-2:])
    assert n_warnings == 0
    assert peak_mb < 1500  # measured ~310 MB (interpreter and libraries)
    points = np.genfromtxt(CARIS, delimiter=",", names=True, dtype=None, encoding="utf-8")
    tr = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    with rasterio.open(tmp_path / MOSAIC_FILE) as ds:
        a = ds.read(1)
        # Measured: the nearest top-2 % pixel is 6.5 .. 12.2 m from the five points (V: 12.2 m),
        # the brightest pixel within 10 m of each is in the top 3 %.
        top5 = float(np.nanpercentile(a, 95))
        for p in points:
            x, y = tr.transform(float(p["longitude"]), float(p["latitude"]))
            peak = _value_near(ds, a, x, y, 10.0)
            assert peak >= top5, (p["name"], peak, top5)


def test_a_rerun_reuses_the_leg_mosaics_that_are_up_to_date(tmp_path):
    """A cached re-run reads no leg again for the mosaic; a changed pixel size does."""
    from tests.pipeline import _fake_stages as fk

    paths = fk.survey(tmp_path, n_legs=2)
    out = tmp_path / "out"
    run_survey(paths, out, stages=fk.FAKE_LEG_STAGES)
    fk.CALLS.clear()
    summary = run_survey(paths, out, stages=fk.FAKE_LEG_STAGES)
    assert fk.CALLS["open"] == 0 and fk.CALLS["preprocess"] == 0
    assert summary.skipped["leg mosaics reused"] == 2
    fk.CALLS.clear()
    config = PipelineConfig().replace(report={"mosaic_pixel_m": 0.4})
    summary = run_survey(paths, out, config, stages=fk.FAKE_LEG_STAGES)
    assert fk.CALLS["open"] == 2 and "leg mosaics reused" not in summary.skipped


def test_mosaics_of_an_earlier_run_go_when_the_mosaic_is_switched_off(tmp_path):
    """An output folder holds only its run's outputs: no stale mosaic under new targets."""
    from tests.pipeline import _fake_stages as fk

    paths = fk.survey(tmp_path, n_legs=2)
    out = tmp_path / "out"
    run_survey(paths, out, stages=fk.FAKE_LEG_STAGES)
    assert (out / MOSAIC_FILE).is_file() and len(list((out / "mosaic").glob("*.tif"))) == 2
    (out / "mosaic" / "notes.txt").write_text("the analyst's own file")
    config = PipelineConfig().replace(report={"mosaic": False})
    summary = run_survey(paths, out, config, stages=fk.FAKE_LEG_STAGES)
    assert not any(n.startswith("mosaic") for n in summary.outputs)
    assert not (out / MOSAIC_FILE).exists() and not list((out / "mosaic").glob("*.tif"))
    assert (out / "mosaic" / "notes.txt").read_text() == "the analyst's own file"
