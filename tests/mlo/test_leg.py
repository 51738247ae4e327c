import numpy as np
import pytest

from mlo.errors import LegValidationError
from mlo.leg import PING_COORDS, make_leg, validate_leg
from mlo.provenance import read_provenance, stamp


def _leg(n_pings=5, n_samples=8):
    nav = {k: np.full(n_pings, 1.0) for k in PING_COORDS}
    nav["time"] = np.arange(n_pings).astype("datetime64[s]")
    attrs = {
        "frequency_hz": 600e3,
        "sound_speed_m_s": 1500.0,
        "slant_range_max_m": 30.0,
        "sonar": "test",
        "source": "unit test",
        "leg_id": "L0",
    }
    return make_leg(
        np.ones((2, n_pings, n_samples)),
        slant_range=np.linspace(0.5, 30, n_samples),
        nav=nav,
        attrs=attrs,
    )


def test_make_leg_validates():
    ds = validate_leg(_leg())
    assert ds["intensity"].dtype == np.float32
    assert ds.sizes == {"side": 2, "ping": 5, "sample": 8}


def test_validate_lists_every_problem():
    ds = _leg().drop_vars("heading")
    ds["lat"] = ds["lat"].copy(data=np.full(5, 200.0))
    del ds.attrs["leg_id"]
    with pytest.raises(LegValidationError) as err:
        validate_leg(ds, path="x.xtf")
    message = str(err.value)
    assert message.startswith("x.xtf: ")
    assert "'heading' is missing" in message
    assert "'lat' spans" in message
    assert "'leg_id' is missing" in message
    assert len(err.value.problems) == 3


def test_stamp_records_stage_and_version():
    ds = stamp(_leg(), "unit", {"a": np.float64(1.5)})
    (record,) = read_provenance(ds.attrs)
    assert record["stage"] == "unit"
    assert record["params"] == {"a": 1.5}
    assert ds.attrs["software_version"].startswith("mlo ")


def test_provenance_is_strict_json():
    from pathlib import Path

    ds = stamp(_leg(), "unit", {"nan": float("nan"), "path": Path("/x/y.xtf"), "a": np.arange(2)})
    (record,) = read_provenance(ds.attrs)
    assert record["params"] == {"nan": None, "path": "/x/y.xtf", "a": [0, 1]}
    assert "NaN" not in ds.attrs["provenance"]
