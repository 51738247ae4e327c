"""The throughput benchmark's recorded time and its per-seabed-class share of seconds."""

from __future__ import annotations

import dataclasses

import pytest

from benchmarks.throughput import apportion_seconds, per_class, recorded_seconds


@pytest.fixture(scope="module")
def tiny_survey(tmp_path_factory):
    from mlo.sim.simulate import simulate_survey, survey_spec

    spec = dataclasses.replace(survey_spec(seed=5, legs=1, objects=1), line_length_m=20.0)
    result = simulate_survey(spec, tmp_path_factory.mktemp("throughput") / "legs")
    return spec, result


def test_recorded_seconds_is_pings_times_interval(tiny_survey):
    from mlo.io import open_leg

    spec, result = tiny_survey
    n_pings = open_leg(result.paths[0]).sizes["ping"]
    expected = (n_pings - 1) / spec.ping_rate_hz
    # the simulator rounds ping times to 10 ms
    assert recorded_seconds(result.paths) == pytest.approx(expected, abs=0.011)
    assert recorded_seconds(list(result.paths) * 2) == pytest.approx(2 * expected, abs=0.022)


@pytest.mark.parametrize(
    ("seconds", "counts", "expected"),
    [
        (10.0, {"rock": 3, "sand": 1}, {"rock": 7.5, "sand": 2.5}),
        (6.0, {"rock": 2, "sand": 0, "mud": 1}, {"rock": 4.0, "mud": 2.0}),
        (4.0, {}, {"no contacts": 4.0}),
        (4.0, {"sand": 0}, {"no contacts": 4.0}),
        (0.0, {"rock": 5}, {"rock": 0.0}),
    ],
)
def test_apportion_seconds(seconds, counts, expected):
    got = apportion_seconds(seconds, counts)
    assert got == pytest.approx(expected)
    assert sum(got.values()) == pytest.approx(seconds)


@pytest.mark.parametrize(("seconds", "counts"), [(-1.0, {"rock": 1}), (1.0, {"rock": -1})])
def test_apportion_seconds_refuses_negative(seconds, counts):
    with pytest.raises(ValueError, match=">= 0"):
        apportion_seconds(seconds, counts)


def test_per_class_sums_over_legs():
    legs = [
        {
            "seconds": {"find_contacts": 8.0, "classify": 3.0},
            "detection": {
                "contacts_by_seabed": {"rock": 3, "sand": 1},
                "seabed_km2": {"rock": 0.01, "sand": 0.02},
            },
        },
        {
            "seconds": {"find_contacts": 2.0},
            "detection": {"contacts_by_seabed": {"sand": 2}, "seabed_km2": {"sand": 0.03}},
        },
        {"seconds": {}, "status": "failed"},
    ]
    got = per_class(legs)
    assert got["rock"] == pytest.approx({"contacts": 3, "km2": 0.01, "seconds": 6.0})
    assert got["sand"] == pytest.approx({"contacts": 3, "km2": 0.05, "seconds": 4.0})
