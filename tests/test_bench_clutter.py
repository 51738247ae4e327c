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

    def run(*args, classify_s=10.0):
        c = {level: clutter._counts(_score(*args), level) for level, _ in clutter.LEVELS}
        return {**c, "classify_s": classify_s, "run_s": 1.0, "failed": 0}

    rows = [
        {
            "seed": 1,
            "A": run(3, 2, 1, 3),
            "B": run(3, 2, 2, 1, classify_s=12.0),
            "C": run(2, 2, 2, 2, classify_s=40.0),
            "consistency_s": 0.0,
        }
    ]
    variants = ("A", "B", "C")
    for r in rows:
        clutter._print_survey(r, variants)
    figures = clutter.print_figures(rows, variants)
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
    assert "rejected 1/3 | 2/3 | 2/3" in out
    assert "classify s 10.0 | 12.0 | 40.0 (B 1.20x, C 4.00x)" in out
    assert "B / A = 1.20x (bar: at most 1.25x: met)" in out
    assert "C / A = 4.00x (bar: at most 1.25x: NOT met)" in out
    assert "2. view-level margins (run C)" in out
    # the pooled rows end with B - A and C - A
    called = next(line for line in out.splitlines() if "fused  mines called a mine" in line)
    assert called.split()[-2:] == ["+0", "-1"]
    assert margin_aucs == {"rock": 1.0, "any": 1.0}
    assert consistency_aucs == {"sharing_cost_m": 1.0, "cross_ratio": 1.0}
    said = " ".join(out.split("what this says")[1].split())  # the paragraph, unwrapped
    assert "rock, any exceed(s) 0.75" in said
    assert "the torus alone (B) changed fused clutter rejection from 0.333 to 0.667" in said
    assert "every clutter model (C) changed fused clutter rejection from 0.333 to 0.667" in said
    assert "B 1.20x (within the bar), C 4.00x (over the bar)" in said


def test_the_closing_paragraph_follows_the_numbers(capsys):
    figures = {"pooled": {}, "times": {"A": 1.0}}
    clutter._says(figures, {"rock": 0.6}, {"sharing_cost_m": 0.389, "cross_ratio": 0.47})
    said = " ".join(capsys.readouterr().out.split())
    assert "Runs B and C were not made" in said
    assert "no margin's AUC exceeds 0.75" in said
    assert "sharing cost's AUC is 0.389 and is below 0.5: the clutter targets are" in said
    assert "crossing width ratio's AUC is 0.470 and is near 0.5: no cue" in said


def test_rotated_puts_each_variant_first_in_turn():
    assert [clutter.rotated("ABC", k)[0] for k in range(6)] == list("ABCABC")
    assert clutter.rotated(["A"], 3) == ["A"]


def test_subtype_aucs_per_model_and_subtype():
    margins = pd.DataFrame(
        {
            "kind": ["cone", "sphere", "clutter/tyre", "clutter/tyre", "clutter/box", "none"],
            "margin_torus": [0.2, 0.1, -0.1, 0.15, np.nan, -1.0],
            "margin_cuboid": [0.0, 0.0, 0.0, 0.0, -0.2, -1.0],
        }
    )
    table = clutter.subtype_aucs(margins, ["torus", "cuboid"])
    assert list(table.columns) == ["model", "kind", "n", "auc"]
    assert list(table["kind"][table["model"] == "torus"]) == [
        "mines",
        *clutter.SUBTYPES,
        "all clutter",
    ]
    cell = table.set_index(["model", "kind"])
    assert cell.loc[("torus", "mines"), "n"] == 2 and np.isnan(cell.loc[("torus", "mines"), "auc"])
    # tyre margins -0.1 (below both mines) and 0.15 (between them): (1 + 0.5) / 2
    assert cell.loc[("torus", "tyre"), "n"] == 2
    assert cell.loc[("torus", "tyre"), "auc"] == pytest.approx(0.75)
    # the box has no finite torus margin; "none" is neither a mine nor clutter
    assert cell.loc[("torus", "box"), "n"] == 0 and np.isnan(cell.loc[("torus", "box"), "auc"])
    assert cell.loc[("torus", "all clutter"), "n"] == 2
    assert cell.loc[("cuboid", "box"), "auc"] == 1.0
    assert cell.loc[("cuboid", "tyre"), "auc"] == 0.5  # ties count half
    assert cell.loc[("cuboid", "all clutter"), "auc"] == pytest.approx(4 / 6)
    assert np.isnan(cell.loc[("cuboid", "rock"), "auc"])


def _view_rows(masks: str, tyre_torus: float) -> list[dict]:
    """Four views of one mask kind: two mines, a tyre and a rock."""
    common = {"masks": masks, "sphere_hausdorff_m": 1.0, "cone_hausdorff_m": 1.0}
    return [
        {**common, "kind": "cylinder", "decision": "cylinder", "decision_clutter": "clutter",
         "cylinder_hausdorff_m": 0.2, "torus_hausdorff_m": 0.5},
        {**common, "kind": "cone", "decision": "cone", "decision_clutter": "cone",
         "cylinder_hausdorff_m": 0.3, "torus_hausdorff_m": 0.6},
        {**common, "kind": "clutter/tyre", "decision": "sphere", "decision_clutter": "clutter",
         "cylinder_hausdorff_m": 0.3, "torus_hausdorff_m": tyre_torus},
        {**common, "kind": "clutter/rock", "decision": "clutter", "decision_clutter": "clutter",
         "cylinder_hausdorff_m": 0.3, "torus_hausdorff_m": np.inf},
    ]  # fmt: skip


def test_view_decisions_counts_without_and_with():
    d = clutter.view_decisions(pd.DataFrame(_view_rows("true", 0.1)))
    assert (d["mines"], d["clutter"]) == (2, 2)
    assert (d["called"], d["called_clutter"]) == (2, 1)
    assert (d["rejected"], d["rejected_clutter"]) == (1, 2)
    assert d["by_subtype"] == {"rock": (1, 1, 1), "tyre": (0, 1, 1)}


def test_single_view_tables_and_their_sentences(capsys):
    # the tyre's torus margin: -0.2 on true masks (below both mines'), +0.6 on extracted
    rows = pd.DataFrame([*_view_rows("true", 0.1), *_view_rows("extracted", 0.9)])
    views = clutter.print_single_views(rows, {"true": 0, "extracted": 3}, ["torus"])
    out = capsys.readouterr().out
    assert "true masks: 4 views (2 mines, 2 clutter; 0 left out: no true shadow)" in out
    assert "3 left out: no extracted shadow or highlight" in out
    assert "mines called a mine 1.000 -> 0.500 (2 -> 1 of 2)" in out
    assert "tyre 0 -> 1 of 1" in out
    torus = next(line for line in out.splitlines() if line.strip().startswith("torus"))
    # mines, rock, boulder, box, tyre, log, pipe, all clutter (the rock has no torus distance)
    expected = "torus (2) (0) (0) (0) 1.00 (1) (0) (0) 1.00 (1)"
    assert torus.split() == expected.split()
    assert clutter._auc_of(views["true"]["aucs"], "torus", "tyre") == 1.0
    assert clutter._auc_of(views["extracted"]["aucs"], "torus", "tyre") == 0.0
    said = " ".join(clutter._single_view_lines(views))
    assert "torus against tyre 1.00 -> 0.00 (kept: none)" in said
    assert "The separation of torus is there on the true masks (AUC above 0.75) and lost" in said
    assert (
        "true masks mines called a mine 1.000 -> 0.500 and clutter rejected 0.500 -> 1.000" in said
    )
    assert clutter._kept(0.9, 0.7) == "50%" and clutter._kept(0.5, 0.7) == "-"
    assert "too few views" in clutter._single_view_lines({"true": views["true"]})[0]
    # no tyre with a torus distance on either mask kind
    rows.loc[rows["kind"] == "clutter/tyre", "torus_hausdorff_m"] = np.inf
    capsys.readouterr()
    views = clutter.print_single_views(rows, {}, ["torus"])
    said = " ".join(clutter._single_view_lines(views))
    assert "torus against tyre nan -> nan (kept: -)" in said
    assert "For torus (tyre) no view of the subtype, or no mine view, has the" in said
