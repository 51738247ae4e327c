"""contacts.nc as CF-1.8 / ACDD-1.3 point data; time and file ping in the CSV files (#20 3-4)."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import xarray as xr

import mlo
from mlo.contact import Contact
from mlo.errors import NavigationRepairWarning
from pipeline import report
from pipeline.graph import _ping_times
from pipeline.report import write_outputs
from tests.pipeline.test_report import _run_data

T0 = np.datetime64("2013-09-10T15:21:03.250", "ns")


def _timed(contacts: list[Contact]) -> list[Contact]:
    for i, c in enumerate(contacts):
        c.time = T0 + np.timedelta64(1500 * i, "ms")
        c.file_ping = float(c.ping) + 1.0
    return contacts


@pytest.fixture
def written(tmp_path):
    targets, contacts, summary = _run_data(tmp_path)
    _timed(contacts)
    out = tmp_path / "out"
    write_outputs(out, targets, contacts, summary)
    return out, targets, contacts


def test_contacts_nc_is_cf_point_data_with_acdd_attributes(written):
    out, _, contacts = written
    with xr.open_dataset(out / "contacts.nc", engine="h5netcdf") as ds:
        ds = ds.load()
    assert ds.attrs["Conventions"] == "CF-1.8, ACDD-1.3"
    assert ds.attrs["featureType"] == "point"
    for key in ("title", "summary", "history", "source", "date_created"):
        assert isinstance(ds.attrs[key], str) and ds.attrs[key]
    assert ds.attrs["software_version"] == mlo.__version__
    assert json.loads(ds.attrs["config"]) == {"fuse": {"rule": "dempster"}}
    lat = np.array([c.lat for c in contacts])
    lon = np.array([c.lon for c in contacts])
    assert ds.attrs["geospatial_lat_min"] == pytest.approx(np.nanmin(lat))
    assert ds.attrs["geospatial_lon_max"] == pytest.approx(np.nanmax(lon))
    assert ds.attrs["time_coverage_start"] == "2013-09-10T15:21:03.250Z"
    assert ds["lat"].attrs["units"] == "degrees_north"
    assert ds["lon"].attrs["units"] == "degrees_east"
    assert ds["lat"].attrs["standard_name"] == "latitude"
    assert ds["lon"].attrs["standard_name"] == "longitude"
    assert ds["time"].dtype.kind == "M"  # decoded to datetime64
    assert ds["time"].encoding["units"] == report.NC_TIME_UNITS
    error = ds["time"].values - np.array([c.time for c in contacts])
    assert np.abs(error.astype(np.int64)).max() < 1000  # float64 seconds: better than 1 us
    np.testing.assert_allclose(ds["file_ping"].values, [c.file_ping for c in contacts])
    assert ds["heading_deg"].attrs["units"] == "degree"
    missing = [name for name in ds.variables if not ds[name].attrs.get("long_name")]
    assert missing == []


def test_contacts_nc_of_contacts_without_times_has_nat(tmp_path):
    targets, contacts, summary = _run_data(tmp_path)
    write_outputs(tmp_path / "out", targets, contacts, summary)
    with xr.open_dataset(tmp_path / "out" / "contacts.nc", engine="h5netcdf") as ds:
        assert np.isnat(ds["time"].values).all()
        assert "time_coverage_start" not in ds.attrs


def test_ogr_reads_the_contacts_as_points(written):
    pyogrio = pytest.importorskip("pyogrio")
    if "netCDF" not in pyogrio.list_drivers():
        pytest.skip("GDAL of pyogrio has no netCDF driver: OGR reading not checked")
    out, _, contacts = written
    frame = pyogrio.read_dataframe(out / "contacts.nc")
    assert len(frame) == len(contacts)
    assert set(frame.geometry.geom_type.dropna()) == {"Point"}


def test_csv_files_carry_utc_times_file_pings_and_fixed_decimals(written):
    out, _, contacts = written
    table = pd.read_csv(out / "contacts.csv")
    assert list(table.columns[-2:]) == ["time", "file_ping"]
    assert table["time"].iloc[0] == "2013-09-10T15:21:03.250Z"
    parsed = pd.to_datetime(table["time"], utc=True, format="ISO8601")
    assert str(parsed.dt.tz) == "UTC"
    np.testing.assert_allclose(table["file_ping"], [round(c.file_ping, 2) for c in contacts])
    text = (out / "contacts.csv").read_text().splitlines()
    header = text[0].split(",")
    for line in text[1:]:
        cells = dict(zip(header, line.split(","), strict=False))
        for name, decimals in (("lat", 8), ("lon", 8), ("ping", 2), ("ground_range_m", 3)):
            assert len(cells[name].partition(".")[2]) <= decimals, (name, cells[name])
    t = pd.read_csv(out / "targets.csv")
    assert list(t.columns[-2:]) == ["first_seen", "last_seen"]
    time_of = {c.contact_id: c.time for c in contacts}
    for _, row in t.iterrows():
        seen = [time_of[cid] for cid in row["contact_ids"].split(";")]
        assert row["first_seen"] == report._iso_utc(min(seen))
        assert row["last_seen"] == report._iso_utc(max(seen))


def test_iso_utc_rounds_to_the_millisecond():
    assert report._iso_utc(np.datetime64("2013-09-10T15:21:03.2496", "ns")) == (
        "2013-09-10T15:21:03.250Z"
    )
    assert report._iso_utc(np.datetime64("NaT", "ns")) is None


def test_ping_times_interpolate_time_and_file_ping():
    n = 5
    leg = xr.Dataset(
        coords={
            "time": ("ping", T0 + np.arange(n) * np.timedelta64(200, "ms")),
            "file_ping": ("ping", np.array([1, 2, 3, 5, 6])),
        }
    )
    times, file_ping = _ping_times(leg, np.array([0.0, 2.5, 4.0, -1.0, np.nan]))
    expected = T0 + np.array([0, 500, 800], dtype="timedelta64[ms]")
    np.testing.assert_array_equal(times[:3], expected)
    assert np.isnat(times[3:]).all()
    np.testing.assert_allclose(file_ping, [1.0, 4.0, 6.0, np.nan, np.nan])
    bare = xr.Dataset(coords={"ping": np.arange(n)})
    times, file_ping = _ping_times(bare, np.array([1.0]))
    assert np.isnat(times).all() and np.isnan(file_ping).all()


@pytest.mark.realdata
def test_scotsman_contact_at_the_opensidescan_pick_has_its_file_ping_and_time(
    scotsman_xtf, tmp_path
):
    from mlo.io.xtf import open_xtf
    from pipeline.graph import run_survey

    channel, sample, file_ping = map(int, scotsman_xtf.with_suffix(".xtf.hits").read_text().split())
    assert (channel, sample, file_ping) == (1, 138, 281)  # channel 1: starboard
    out = tmp_path / "out"
    with pytest.warns(NavigationRepairWarning):  # its first ping has no navigation
        summary = run_survey([scotsman_xtf], out, scheduler="synchronous")
    assert summary.n_failed == 0, summary.failures
    table = pd.read_csv(out / "contacts.csv")
    starboard = table[table["side"] == "starboard"]
    assert len(starboard)
    nearest = starboard.iloc[int(np.argmin(np.abs(starboard["file_ping"] - file_ping)))]
    # The pick is the wreck's first return; the contact's ping is its highlight's centroid,
    # some 16 m of highlight along track (~95 pings): the centroid lies ~15 pings from it.
    assert abs(nearest["file_ping"] - file_ping) <= 25
    assert nearest["ground_range_m"] < 10.0  # the wreck lies under the track (pick < 3 m)
    assert nearest["file_ping"] == pytest.approx(nearest["ping"] + 1, abs=0.011)
    with pytest.warns(NavigationRepairWarning):
        leg = open_xtf(scotsman_xtf)
    times = pd.to_datetime(table["time"], utc=True, format="ISO8601")
    assert times.notna().all() and str(times.dt.tz) == "UTC"
    start, end = (pd.Timestamp(t, tz="UTC") for t in leg["time"].values[[0, -1]])
    assert (times >= start).all() and (times <= end).all()
