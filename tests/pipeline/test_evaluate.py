"""Tests of pipeline.evaluate and ``mlo score`` on constructed runs with known scores."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pandas as pd
import pyproj
import pytest

from pipeline.commands import score as score_cmd
from pipeline.evaluate import ScoreError, format_score, match_positions, score_run, score_table

CRS = "EPSG:32630"
E0, N0 = 500_000.0, 6_200_000.0
TO_LL = pyproj.Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
LEGS = [
    {"leg_id": "leg_00", "file": "leg_00.xtf", "heading_deg": 0.0},
    {"leg_id": "leg_01", "file": "leg_01.xtf", "heading_deg": 180.0},
]
#: (id, class, east offset m, north offset m, params)
OBJECTS = [
    ("O001", "cylinder", 0.0, 0.0, {"radius_m": 0.3, "length_m": 2.0, "orientation_deg": 30.0}),
    ("O002", "sphere", 40.0, 0.0, {"radius_m": 0.5, "burial_m": 0.1}),
    ("O003", "cone", 0.0, 40.0, {"radius_m": 0.6, "burial_m": 0.0}),
    ("O004", "clutter", 40.0, 40.0, {}),
    ("O005", "cylinder", 80.0, 0.0, {"radius_m": 0.25, "length_m": 1.5, "orientation_deg": 170.0}),
    ("O006", "clutter", 80.0, 40.0, {}),
]


def lonlat(de: float, dn: float) -> tuple[float, float]:
    lon, lat = TO_LL.transform(E0 + de, N0 + dn)
    return float(lon), float(lat)


def make_truth() -> dict:
    objects = []
    for oid, cls, de, dn, params in OBJECTS:
        lon, lat = lonlat(de, dn)
        objects.append(
            {
                "id": oid,
                "class": cls,
                "subtype": "mine" if cls != "clutter" else "rock",
                "lat": lat,
                "lon": lon,
                "easting": E0 + de,
                "northing": N0 + dn,
                "params": params,
                "views": [
                    {
                        "leg_id": leg["leg_id"],
                        "in_swath": True,
                        "side": "port",
                        "ping": 0.0,
                        "ground_range_m": 20.0,
                    }
                    for leg in LEGS
                ],
            }
        )
    return {"seed": 1, "crs": CRS, "area_km2": 0.5, "legs": LEGS, "objects": objects}


def target_rows(shift=(0.0, 0.0), decisions=None, params=None, drop=(), extra=()):
    rows = []
    for k, (oid, cls, de, dn, p) in enumerate(OBJECTS):
        if oid in drop:
            continue
        lon, lat = lonlat(de + shift[0], dn + shift[1])
        row = {
            "target_id": f"T{k + 1:04d}",
            "lat": lat,
            "lon": lon,
            "decision": (decisions or {}).get(oid, cls),
            "n_views": 2,
        }
        for key in ("radius_m", "length_m", "orientation_deg", "burial_m"):
            row[key] = (params or {}).get(oid, p).get(key, np.nan)
        rows.append(row)
    for j, (de, dn, decision) in enumerate(extra):
        lon, lat = lonlat(de, dn)
        rows.append(
            {"target_id": f"X{j:03d}", "lat": lat, "lon": lon, "decision": decision, "n_views": 1}
        )
    return pd.DataFrame(rows)


def contact_rows(decisions=None, drop=()):
    """Views of every object on both legs; starboard on leg_00 (heading 0) so the
    snippet orientation equals the bearing, port on leg_01 (heading 180): 180 - o."""
    rows = []
    for oid, cls, de, dn, p in OBJECTS:
        for leg, side in (("leg_00", "starboard"), ("leg_01", "port")):
            if (oid, leg) in drop:
                continue
            lon, lat = lonlat(de + 0.5, dn)
            decision = (decisions or {}).get((oid, leg), cls)
            row = {
                "contact_id": f"{leg}-{oid}",
                "target_id": "",
                "leg": leg,
                "lat": lat,
                "lon": lon,
                "decision": decision,
                "side": side,
            }
            if cls != "clutter":
                for key, value in p.items():
                    if key == "orientation_deg" and side == "port":
                        value = (180.0 - value) % 180.0
                    row[f"{cls}_{key}"] = value
            rows.append(row)
    return pd.DataFrame(rows)


def write_run(tmp_path, targets: pd.DataFrame, contacts: pd.DataFrame | None = None):
    run = tmp_path / "run"
    run.mkdir(exist_ok=True)
    targets.to_csv(run / "targets.csv", index=False)
    (contacts if contacts is not None else contact_rows()).to_csv(run / "contacts.csv", index=False)
    return run


HEADLINE = (
    "mine_detection_rate",
    "mine_correct_class_rate",
    "mine_correct_class_rate_all",
    "mine_call_rate",
    "mine_not_mine_accuracy",
    "clutter_rejection",
)


def test_perfect_run_scores_one(tmp_path):
    run = write_run(tmp_path, target_rows())
    score = score_run(make_truth(), run)
    for part in ("fused", "single_view"):
        for key in HEADLINE:
            assert score[part][key] == 1.0, (part, key)
        assert score[part]["false_targets_per_km2"] == 0.0
    assert score["fused"]["localisation_median_m"] == pytest.approx(0.0, abs=1e-6)
    assert score["single_view"]["localisation_median_m"] == pytest.approx(0.5, abs=1e-6)
    errors = score["fused"]["param_errors"]
    assert errors["radius_m"] == {
        "n": 4,
        "median_abs_error": pytest.approx(0, abs=1e-12),
        "bias": pytest.approx(0, abs=1e-12),
    }
    assert errors["orientation_deg"]["n"] == 2
    # Single-view orientations pass through orientation_to_bearing with the leg heading.
    assert score["single_view"]["param_errors"]["orientation_deg"]["n"] == 4
    assert score["single_view"]["param_errors"]["orientation_deg"]["median_abs_error"] < 1e-9
    assert score["fused"]["confusion"]["cone"] == {
        "cylinder": 0,
        "sphere": 0,
        "cone": 1,
        "clutter": 0,
        "missed": 0,
    }
    assert score["crs"].endswith("32630")


def test_offset_targets(tmp_path):
    run = write_run(tmp_path, target_rows(shift=(3.0, 4.0)))  # 5 m... within a 6 m gate
    score = score_run(make_truth(), run, gate_m=6.0)
    assert score["fused"]["mine_detection_rate"] == 1.0
    assert score["fused"]["localisation_median_m"] == pytest.approx(5.0, abs=1e-3)
    assert score["fused"]["localisation_p90_m"] == pytest.approx(5.0, abs=1e-3)
    # Beyond the gate: every object missed and every target false.
    score = score_run(make_truth(), run, gate_m=4.0)
    assert score["fused"]["mine_detection_rate"] == 0.0
    assert score["fused"]["n_false"] == 6
    assert score["fused"]["false_targets_per_km2"] == pytest.approx(12.0)
    assert score["fused"]["false_mine_targets_per_km2"] == pytest.approx(8.0)
    assert np.isnan(score["fused"]["mine_correct_class_rate"])
    assert score["fused"]["confusion"]["cylinder"]["missed"] == 2


def test_missing_and_extra_targets(tmp_path):
    targets = target_rows(
        drop=("O002",), extra=[(300.0, 300.0, "sphere"), (-200.0, 0.0, "clutter")]
    )
    score = score_run(make_truth(), write_run(tmp_path, targets))
    fused = score["fused"]
    assert fused["mine_detection_rate"] == pytest.approx(3 / 4)
    assert fused["mine_correct_class_rate"] == 1.0
    assert fused["mine_correct_class_rate_all"] == pytest.approx(3 / 4)
    assert fused["mine_call_rate"] == pytest.approx(3 / 4)  # a missed mine is not called
    assert fused["n_false"] == 2
    assert fused["false_targets_per_km2"] == pytest.approx(4.0)
    assert fused["false_mine_targets_per_km2"] == pytest.approx(2.0)
    assert fused["confusion"]["sphere"]["missed"] == 1
    assert fused["clutter_rejection"] == 1.0


def test_wrong_decisions(tmp_path):
    decisions = {"O001": "sphere", "O003": "clutter", "O004": "cylinder"}
    score = score_run(make_truth(), write_run(tmp_path, target_rows(decisions=decisions)))
    fused = score["fused"]
    assert fused["mine_detection_rate"] == 1.0
    assert fused["mine_correct_class_rate"] == pytest.approx(2 / 4)
    # O003 (mine called clutter) and O004 (clutter called mine) are wrong of 6.
    assert fused["mine_not_mine_accuracy"] == pytest.approx(4 / 6)
    # O001 called sphere is still called a mine; O003 called clutter is not.
    assert fused["mine_call_rate"] == pytest.approx(3 / 4)
    assert fused["clutter_rejection"] == pytest.approx(1 / 2)
    assert fused["confusion"]["cylinder"]["sphere"] == 1
    # Parameter errors only over mines with the correct class (O002, O005).
    assert fused["param_errors"]["radius_m"]["n"] == 2
    assert fused["by_subtype"]["cylinder/mine"] == {"n": 2, "correct": 1}
    assert fused["by_subtype"]["clutter/rock"] == {"n": 2, "correct": 1}


def test_single_view_scores_leg_by_leg(tmp_path):
    contacts = contact_rows(
        decisions={("O001", "leg_00"): "clutter", ("O006", "leg_01"): "sphere"},
        drop=(("O002", "leg_01"),),
    )
    score = score_run(make_truth(), write_run(tmp_path, target_rows(), contacts))
    single = score["single_view"]
    assert single["n_mine_views_in_swath"] == 8
    assert single["mine_detection_rate"] == pytest.approx(7 / 8)
    assert single["mine_correct_class_rate"] == pytest.approx(6 / 7)
    assert single["mine_not_mine_accuracy"] == pytest.approx(9 / 11)
    assert single["clutter_rejection"] == pytest.approx(3 / 4)
    assert single["confusion"]["sphere"]["missed"] == 1


def test_parameter_errors(tmp_path):
    params = {
        "O001": {"radius_m": 0.4, "length_m": 2.5, "orientation_deg": 28.0},
        "O005": {"radius_m": 0.25, "length_m": 1.5, "orientation_deg": 2.0},  # truth 170: 12 deg
    }
    score = score_run(make_truth(), write_run(tmp_path, target_rows(params=params)))
    errors = score["fused"]["param_errors"]
    assert errors["orientation_deg"]["median_abs_error"] == pytest.approx(7.0)
    assert errors["length_m"]["median_abs_error"] == pytest.approx(0.25)
    assert errors["length_m"]["bias"] == pytest.approx(0.25)
    assert errors["radius_m"]["n"] == 4


def test_min_cost_assignment_beats_greedy():
    truth = np.array([[0.0, 0.0], [4.0, 0.0]])
    # Greedy nearest-first would pair found 0 (at 2.1) with truth 1 and leave truth 0 beyond
    # the gate; the minimum total assignment pairs both.
    found = np.array([[2.1, 0.0], [7.0, 0.0]])
    ti, fi, d = match_positions(truth, found, gate_m=3.5)
    assert sorted(zip(ti.tolist(), fi.tolist(), strict=True)) == [(0, 0), (1, 1)]
    np.testing.assert_allclose(sorted(d), [2.1, 3.0])
    ti, fi, d = match_positions(truth, np.zeros((0, 2)), gate_m=3.0)
    assert ti.size == fi.size == d.size == 0


def test_format_and_table(tmp_path):
    score = score_run(make_truth(), write_run(tmp_path, target_rows()))
    text = format_score(score)
    assert "mine detection rate" in text
    assert "single view" in text
    table = score_table(score)
    assert set(table.columns) == {"metric", "fused", "single_view"}
    json.dumps(score)  # serialisable


def _score_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mlo score")
    score_cmd.add_arguments(parser)
    return parser


def test_score_command(tmp_path, capsys):
    truth_path = tmp_path / "truth.json"
    truth_path.write_text(json.dumps(make_truth()))
    run = write_run(tmp_path, target_rows(drop=("O001",)))
    out_json = tmp_path / "score.json"
    args = _score_parser().parse_args([str(truth_path), str(run), "--json", str(out_json)])
    assert score_cmd.run(args) == 0
    printed = capsys.readouterr().out
    assert "mine detection rate" in printed
    assert json.loads(out_json.read_text())["fused"]["mine_detection_rate"] == pytest.approx(0.75)
    args = _score_parser().parse_args([str(truth_path), str(tmp_path / "nowhere")])
    with pytest.raises(ScoreError, match=r"targets\.csv"):
        score_cmd.run(args)


def test_cli_score(tmp_path, capsys):
    from pipeline.cli import main

    truth_path = tmp_path / "truth.json"
    truth_path.write_text(json.dumps(make_truth()))
    run = write_run(tmp_path, target_rows())
    assert main(["score", str(truth_path), str(run)]) == 0
    assert "mine detection rate" in capsys.readouterr().out
    # A missing run folder: a clear error naming the file, exit status 2.
    assert main(["score", str(truth_path), str(tmp_path / "nowhere")]) == 2
    assert "targets.csv" in capsys.readouterr().err


def test_bad_inputs(tmp_path):
    truth = make_truth()
    truth["objects"][0]["class"] = "mine"
    run = write_run(tmp_path, target_rows())
    with pytest.raises(ScoreError, match="valid"):
        score_run(truth, run)
    bad = target_rows()
    bad.loc[0, "decision"] = "mine"
    with pytest.raises(ScoreError, match="decision"):
        score_run(make_truth(), write_run(tmp_path, bad))
    with pytest.raises(ScoreError, match="missing column"):
        score_run(make_truth(), write_run(tmp_path, target_rows().drop(columns=["decision"])))
    with pytest.raises(ScoreError, match="cannot read truth"):
        score_run(tmp_path / "absent.json", run)
    truth = make_truth()
    truth["crs"] = "EPSG:not-a-code"
    with pytest.raises(ScoreError, match="crs"):
        score_run(truth, write_run(tmp_path, target_rows()))
    with pytest.raises(ScoreError, match="gate_m"):
        score_run(make_truth(), run, gate_m=-1.0)


def test_empty_run_scores_zero_detection(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "targets.csv").write_text("target_id,lat,lon,decision,n_views\n")
    (run / "contacts.csv").write_text("contact_id,target_id,leg,lat,lon,decision\n")
    score = score_run(make_truth(), run)
    for part in ("fused", "single_view"):
        assert score[part]["mine_detection_rate"] == 0.0
        assert score[part]["n_false"] == 0
        assert np.isnan(score[part]["mine_not_mine_accuracy"])
    assert "mine detection rate" in format_score(score)


def test_a_view_the_truth_puts_outside_the_swath_is_a_match_but_no_opportunity(tmp_path):
    """Rates stay within [0, 1]: a mine seen by a leg whose swath the truth says missed it
    (nadir gap, navigation error) is neither a false contact nor a detected opportunity."""
    truth = make_truth()
    for obj in truth["objects"]:
        if obj["id"] in ("O001", "O002"):
            obj["views"][1]["in_swath"] = False  # leg_01 did not cover them
    run = write_run(tmp_path, target_rows())
    single = score_run(truth, run)["single_view"]
    assert single["n_mine_views_in_swath"] == 6  # 4 mines x 2 legs, less 2
    assert single["n_views_matched_outside_swath"] == 2
    assert single["mine_detection_rate"] == 1.0 and single["mine_call_rate"] == 1.0
    assert single["false_targets_per_km2"] == 0.0
    assert single["clutter_rejection"] == 1.0
