"""Survey simulation: XTF round trip, truth on the highlights, nav error, every kind."""

from __future__ import annotations

from collections import Counter
from dataclasses import replace

import numpy as np
import pytest
from scipy import ndimage

from mlo.io import open_xtf
from mlo.leg import validate_leg
from mlo.sim import default_survey, simulate_survey
from mlo.sim.scene import CLUTTER_SUBTYPES, SeabedSpec
from mlo.sim.simulate import place_objects, survey_spec
from mlo.sim.survey import LocalGrid, lawnmower_plan


def small_spec(seed: int):
    """Three short legs (two lines, one cross line) over five objects."""
    base = default_survey()
    seabed = base.seabed
    seabed = SeabedSpec(
        **{
            **{k: getattr(seabed, k) for k in seabed.__dataclass_fields__},
            "extent_m": (-65.0, 65.0, -65.0, 65.0),
        }
    )
    return replace(
        base,
        seed=seed,
        n_lines=2,
        n_cross_lines=1,
        line_spacing_m=30.0,
        line_length_m=30.0,
        n_objects=5,
        object_area_m=(12.0, 12.0),
        min_separation_m=3.0,
        seabed=seabed,
        sonar=replace(base.sonar, slant_range_max_m=35.0, n_samples=700),
    )


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    return simulate_survey(small_spec(11), out), out


def test_xtf_round_trip_exact(written):
    result, out = written
    assert [p.name for p in result.paths] == ["leg_00.xtf", "leg_01.xtf", "leg_02.xtf"]
    assert (out / "truth.json").exists()
    for path, leg in zip(result.paths, result.legs, strict=True):
        validate_leg(leg)
        back = open_xtf(path).load()
        np.testing.assert_array_equal(back.intensity.values, leg.intensity.values)
        np.testing.assert_array_equal(back.slant_range.values, leg.slant_range.values)
        np.testing.assert_allclose(back.lat.values, leg.lat.values, atol=1e-9)
        np.testing.assert_allclose(back.lon.values, leg.lon.values, atol=1e-9)
        for name in ("heading", "altitude", "depth", "pitch", "roll"):
            np.testing.assert_allclose(back[name].values, leg[name].values, atol=1e-4)
        np.testing.assert_allclose(back.speed.values, leg.speed.values, rtol=1e-5)
        assert (back.time.values == leg.time.values).all()
        # intensity is integer-valued, in the uint16 range
        a = leg.intensity.values
        assert np.array_equal(a, np.rint(a)) and a.min() >= 0 and a.max() <= 65535


def test_truth_schema(written):
    result, _ = written
    t = result.truth
    assert t["crs"].startswith("EPSG:326")
    assert t["area_km2"] > 0
    assert [leg["file"] for leg in t["legs"]] == ["leg_00.xtf", "leg_01.xtf", "leg_02.xtf"]
    grid = LocalGrid(t["origin"]["lat"], t["origin"]["lon"])
    for o in t["objects"]:
        assert o["class"] in ("cylinder", "sphere", "cone", "clutter")
        assert len(o["views"]) == 3
        lon, lat = grid.to_lonlat(o["easting"] - grid.e0, o["northing"] - grid.n0)
        assert abs(lon - o["lon"]) < 1e-9 and abs(lat - o["lat"]) < 1e-9
        for v in o["views"]:
            assert set(v) >= {"leg_id", "in_swath", "side", "ping", "ground_range_m"}
            assert v["side"] in ("port", "starboard")


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_truth_lands_on_highlight(seed, written):
    """Projected truth (true track) falls on a bright return in every leg that sees it."""
    if seed == 11:
        result = written[0]
    else:  # two legs (opposite directions) are enough for the other seeds
        result = simulate_survey(replace(small_spec(seed), n_cross_lines=0), None, write=False)
    checked = 0
    for leg, leg_truth in zip(result.legs, result.truth["legs"], strict=True):
        for o in result.truth["objects"]:
            (v,) = [v for v in o["views"] if v["leg_id"] == leg_truth["leg_id"]]
            if not v["in_swath"] or v["ground_range_m"] < 4.0:
                continue
            a = leg.intensity.sel(side=v["side"]).values
            p, s = round(v["ping"]), round(v["sample"])
            # layover puts the object's returns at or before its centre's slant range
            window = a[max(p - 4, 0) : p + 5, max(s - 30, 0) : s + 6]
            background = np.median(a[:, max(s - 30, 0) : s + 6])
            peak = np.sort(window.ravel())[-5:].mean()
            assert peak > 3.0 * background, (o["id"], o["subtype"], v)
            checked += 1
    assert checked >= 5


def test_object_masks_on_the_objects():
    """The true object masks: same legs, highlight and shadow at each view, nothing elsewhere."""
    spec = replace(small_spec(12), n_cross_lines=0)
    plain = simulate_survey(spec, None, write=False)
    result = simulate_survey(spec, None, write=False, object_masks=True)
    assert plain.object_masks == []
    assert len(result.object_masks) == len(result.legs)
    for leg, same, mask, leg_truth in zip(
        result.legs, plain.legs, result.object_masks, result.truth["legs"], strict=True
    ):
        np.testing.assert_array_equal(leg.intensity.values, same.intensity.values)
        assert mask.dtype == np.int8 and mask.shape == (2, leg.sizes["ping"], leg.sizes["sample"])
        assert set(np.unique(mask)) <= {0, 1, 2}
        near = np.zeros(mask.shape, dtype=bool)
        for o in result.truth["objects"]:
            (v,) = [v for v in o["views"] if v["leg_id"] == leg_truth["leg_id"]]
            if not v["in_swath"] or v["ground_range_m"] < 4.0:
                continue
            k = ("port", "starboard").index(v["side"])
            p, s = round(v["ping"]), round(v["sample"])
            # highlight at or before the centre's slant range (layover), shadow behind it
            win = (k, slice(max(p - 15, 0), p + 16), slice(max(s - 40, 0), s + 120))
            assert (mask[win] == 1).any() and (mask[win] == 2).any(), (o["id"], v)
            near[win] = True
        # the masks are the objects', not the seabed's: every piece touches an object
        pieces, n = ndimage.label(mask > 0, structure=np.ones((3, 3, 3), dtype=bool))
        assert n > 0
        assert set(np.unique(pieces[near])) >= set(range(1, n + 1))


def test_nav_error_in_files_not_in_truth(written):
    result, _ = written
    grid = LocalGrid(result.truth["origin"]["lat"], result.truth["origin"]["lon"])
    for leg, track in zip(result.legs, result.tracks, strict=True):
        lon, lat = grid.to_lonlat(track.xy[:, 0], track.xy[:, 1])
        # metres between recorded and true positions
        de = (leg.lon.values - lon) * 111_320 * np.cos(np.deg2rad(lat))
        dn = (leg.lat.values - lat) * 110_540
        err = np.hypot(de, dn)
        assert 0.05 < np.median(err) < 10.0
        assert np.std(np.diff(err)) > 0  # jitter, not only an offset


def test_deterministic():
    spec = replace(small_spec(3), n_lines=1, n_cross_lines=0, line_length_m=12.0)
    a = simulate_survey(spec, None, write=False)
    b = simulate_survey(spec, None, write=False)
    np.testing.assert_array_equal(a.legs[0].intensity.values, b.legs[0].intensity.values)
    # identical apart from the provenance record's time stamp
    assert {k: v for k, v in a.truth.items() if k != "provenance"} == {
        k: v for k, v in b.truth.items() if k != "provenance"
    }
    assert a.truth["provenance"][0]["params"] == b.truth["provenance"][0]["params"]


def test_default_survey_has_every_kind():
    spec = default_survey()
    assert spec.n_lines + spec.n_cross_lines >= 6 and spec.n_objects >= 20
    objects = place_objects(spec, np.random.default_rng(0))
    kinds = Counter((o["class"], o["subtype"]) for o in objects)
    for cls in ("cylinder", "sphere", "cone"):
        assert kinds[(cls, "mine")] >= 1
    for sub in CLUTTER_SUBTYPES:
        assert kinds[("clutter", sub)] >= 1
    plans = lawnmower_plan(spec)
    headings = sorted({round(p.heading_deg) % 360 for p in plans})
    assert headings == [0, 90, 180, 270]  # alternating lines and cross lines


def test_survey_spec_bad_input():
    with pytest.raises(ValueError, match="legs"):
        survey_spec(legs=0)
    with pytest.raises(ValueError, match="out_dir"):
        simulate_survey(small_spec(1), None, write=True)


def test_cli(tmp_path, monkeypatch, capsys):
    import argparse

    from pipeline.commands import simulate as cmd

    monkeypatch.setattr(
        cmd,
        "survey_spec",
        lambda **kw: replace(small_spec(kw["seed"]), n_cross_lines=0, line_length_m=10.0),
    )
    parser = argparse.ArgumentParser()
    cmd.add_arguments(parser)
    assert cmd.run(parser.parse_args(["--out", str(tmp_path), "--seed", "4"])) == 0
    assert (tmp_path / "truth.json").exists() and (tmp_path / "leg_01.xtf").exists()
    assert "simulated 2 legs" in capsys.readouterr().out
    assert cmd.run(parser.parse_args(["--out", str(tmp_path), "--legs", "0"])) == 2


def test_view_aspect_consistent_with_true_bearing(written):
    """aspect_deg of a view converts back to the object's true axis bearing."""
    from mlo.contact import orientation_to_bearing

    result, _ = written
    n = 0
    for o in result.truth["objects"]:
        if "orientation_deg" not in o["params"] or o["class"] == "sphere":
            continue
        for v in o["views"]:
            bearing = orientation_to_bearing(v["aspect_deg"], v["heading_deg"], v["side"])
            diff = (bearing - o["params"]["orientation_deg"] + 90.0) % 180.0 - 90.0
            assert abs(diff) < 0.5
            n += 1
    assert n > 0
