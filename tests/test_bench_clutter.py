"""benchmarks.clutter: its AUC, truth kinds, margins and tables on known answers (no runs)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyproj
import pytest

from benchmarks import clutter

CRS = "EPSG:32619"


def test_rank_auc_known_answers():
    assert clutter.rank_auc([3.0, 4.0], [1.0, 2.0]) == 1.0
    assert clutter.rank_auc([1.0, 2.0], [3.0, 4.0]) == 0.0
    assert clutter.rank_auc([1.0], [1.0]) == 0.5  # a tie counts half
    # pairs (1,2) lost, (2,2) tied, (3,2) won: (0 + 0.5 + 1) / 3
    assert clutter.rank_auc([1.0, 2.0, 3.0], [2.0]) == pytest.approx(0.5)
    # non-finite values are left out
    assert clutter.rank_auc([3.0, np.nan, np.inf], [1.0]) == 1.0
    assert np.isnan(clutter.rank_auc([], [1.0]))
    assert np.isnan(clutter.rank_auc([np.nan], [1.0]))


def test_rank_auc_is_the_pair_count():
    rng = np.random.default_rng(0)
    a, b = rng.integers(0, 5, 40).astype(float), rng.integers(0, 5, 30).astype(float)
    pairs = (a[:, None] > b[None, :]) + 0.5 * (a[:, None] == b[None, :])
    assert clutter.rank_auc(a, b) == pytest.approx(pairs.mean())


def test_truth_kinds_nearest_object_within_the_gate():
    objects = [
        {"class": "cone", "easting": 500_000.0, "northing": 5_000_000.0},
        {"class": "clutter", "subtype": "tyre", "easting": 500_006.0, "northing": 5_000_000.0},
    ]
    to_lonlat = pyproj.Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    # 1 m from the cone, 2 m from the tyre (4 m from the cone), 20 m from both
    lon, lat = to_lonlat.transform(
        [500_001.0, 500_004.0, 500_020.0], [5_000_000.0, 5_000_000.0, 5_000_000.0]
    )
    kinds = clutter.truth_kinds({"crs": CRS, "objects": objects}, lon, lat)
    assert list(kinds) == ["cone", "clutter/tyre", "none"]
    assert list(clutter.truth_kinds({"crs": CRS, "objects": []}, lon, lat)) == ["none"] * 3


def test_view_margins():
    contacts = pd.DataFrame(
        {
            "cylinder_hausdorff_m": [0.5, np.inf, np.nan, 0.4],
            "sphere_hausdorff_m": [0.3, 0.6, np.nan, np.inf],
            "cone_hausdorff_m": [0.4, 0.7, np.nan, 0.8],
            "cuboid_hausdorff_m": [0.2, 0.9, 0.1, np.inf],
            "rock_hausdorff_m": [0.35, 0.5, 0.1, np.inf],
        }
    )
    kinds = ["sphere", "clutter/rock", "none", "cylinder"]
    out = clutter.view_margins(contacts, kinds, ["cuboid", "rock"])
    # the third view has no finite mine distance (not classified): left out
    assert list(out["kind"]) == ["sphere", "clutter/rock", "cylinder"]
    np.testing.assert_allclose(out["margin_cuboid"], [-0.1, 0.3, np.nan])
    np.testing.assert_allclose(out["margin_rock"], [0.05, -0.1, np.nan])
    np.testing.assert_allclose(out["margin_any"], [-0.1, -0.1, np.nan])
    with pytest.raises(ValueError, match="torus"):
        clutter.view_margins(contacts, kinds, ["torus"])


def test_kind_table_counts_quantiles_and_auc():
    df = pd.DataFrame(
        {
            "kind": [
                "cone",
                "cone",
                "sphere",
                "clutter/rock",
                "clutter/rock",
                "clutter/box",
                "none",
            ],
            "value": [1.0, 2.0, 3.0, 0.0, 0.5, 4.0, np.nan],
        }
    )
    rows = {r["kind"]: r for r in clutter.kind_table(df, "value", (50,), clutter_larger=False)}
    assert list(rows) == ["sphere", "cone", "clutter/rock", "clutter/box", "none", "all clutter"]
    assert rows["cone"]["n"] == 2 and rows["cone"]["q50"] == 1.5
    assert rows["none"]["n"] == 0 and np.isnan(rows["none"]["q50"])
    assert np.isnan(rows["cone"]["auc"]) and np.isnan(rows["none"]["auc"])
    # clutter smaller than the mines: the rocks always, the box never
    assert rows["clutter/rock"]["auc"] == 1.0 and rows["clutter/box"]["auc"] == 0.0
    assert rows["all clutter"]["n"] == 3
    assert rows["all clutter"]["auc"] == pytest.approx(2 / 3)
    larger = clutter.kind_table(df, "value", (50,), clutter_larger=True)
    assert next(r for r in larger if r["kind"] == "clutter/box")["auc"] == 1.0


def _score(called: int, right: int, rejected: int, false_mine: int) -> dict:
    metrics = {
        "n_truth_mines": 4,
        "n_mine_views_in_swath": 4,
        "mine_call_rate": called / 4,
        "mine_correct_class_rate_all": right / 4,
        "false_mine_targets_per_km2": false_mine / 0.5,
        "by_subtype": {
            "clutter/rock": {"n": 2, "correct": rejected},
            "clutter/tyre": {"n": 1, "correct": 0},
            "cone/mine": {"n": 4, "correct": right},
        },
    }
    return {"area_km2": 0.5, "fused": metrics, "single_view": metrics}


def test_counts_and_the_printed_sections(capsys):
    counts = clutter._counts(_score(3, 2, 1, 3), "fused")
    assert (counts["mines"], counts["called"], counts["right"]) == (4, 3, 2)
    assert (counts["clutter"], counts["rejected"], counts["false_mine"]) == (3, 1, 3)

    def run(*args):
        c = {level: clutter._counts(_score(*args), level) for level, _ in clutter.LEVELS}
        return {**c, "classify_s": 10.0, "run_s": 1.0, "failed": 0}

    rows = [{"seed": 1, "A": run(3, 2, 1, 3), "B": run(3, 2, 2, 1), "consistency_s": 0.0}]
    for r in rows:
        clutter._print_survey(r, ("A", "B"))
    figures = clutter.print_figures(rows, ("A", "B"))
    margins = pd.DataFrame(
        {"kind": ["cone", "clutter/rock"], "margin_rock": [0.2, -0.1], "margin_any": [0.2, -0.1]}
    )
    margin_aucs = clutter.print_margins(margins, ["rock"])
    table = pd.DataFrame(
        {"kind": ["cone", "clutter/rock"], "sharing_cost_m": [0.1, 0.3], "cross_ratio": [1.0, 2.0]}
    )
    consistency_aucs = clutter.print_consistency(table)
    clutter._says(figures, margin_aucs, consistency_aucs)
    out = capsys.readouterr().out
    assert "rejected 1/3 | 2/3" in out
    assert "B / A = 1.00x (bar: at most 1.25x: met)" in out
    assert margin_aucs == {"rock": 1.0, "any": 1.0}
    assert consistency_aucs == {"sharing_cost_m": 1.0, "cross_ratio": 1.0}
    said = " ".join(out.split("what this says")[1].split())  # the paragraph, unwrapped
    assert "rock, any exceed(s) 0.75" in said
    assert "from 0.333 to 0.667 (+1 of 3 objects)" in said


def test_the_closing_paragraph_follows_the_numbers(capsys):
    figures = {"pooled": {}, "times": {"A": 1.0}}
    clutter._says(figures, {"rock": 0.6}, {"sharing_cost_m": 0.389, "cross_ratio": 0.47})
    said = " ".join(capsys.readouterr().out.split())
    assert "Run B was not made" in said
    assert "no margin's AUC exceeds 0.75" in said
    assert "sharing cost's AUC is 0.389 and is below 0.5: the clutter targets are" in said
    assert "crossing width ratio's AUC is 0.470 and is near 0.5: no cue" in said
