"""The review loop: review.csv read back, carried over to re-runs, scored (issue #20 item 6)."""

from __future__ import annotations

import functools
import json

import numpy as np
import pandas as pd
import pytest

import pipeline.graph
from pipeline.cli import main
from pipeline.evaluate import score_review
from pipeline.review import (
    COLUMNS,
    ReviewError,
    carry_over,
    read_review,
    validate_review,
    write_review,
)
from tests.pipeline import _fake_stages as fk

M_PER_DEG = fk.M_PER_DEG

OBJECTS = [
    [0.0, 0.0, "cylinder"],
    [40.0, 0.0, "sphere"],
    [0.0, 40.0, "clutter"],
    [80.0, 80.0, "false_alarm"],
]


@pytest.fixture
def fake_pipeline(monkeypatch):
    """``mlo run`` on fake legs (stand-in per-leg stages, real association and fusion)."""
    monkeypatch.setattr(
        pipeline.graph,
        "run_survey",
        functools.partial(pipeline.graph.run_survey, stages=fk.FAKE_LEG_STAGES),
    )


def _legs(folder, objects, name="legs"):
    legs = folder / name
    legs.mkdir()
    return [fk.write_leg(legs / f"leg_{i:02d}.xtf", objects) for i in range(2)]


def _run(legs, out, *extra):
    argv = ["run", *map(str, legs), "--out", str(out), "--scheduler", "synchronous"]
    return main([*argv, "--no-cache", "--no-progress", *extra])


def _targets(out):
    return pd.read_csv(out / "targets.csv", dtype={"target_id": str})


def _review_row(target, label, analyst_class="", note=""):
    return {
        "target_id": target.target_id,
        "lat": target.lat,
        "lon": target.lon,
        "label": label,
        "analyst_class": analyst_class,
        "note": note,
        "reviewed_at": "2024-05-01T10:00:00Z",
    }


def _mark(out):
    """The analyst's review of the first run: by the tool's decision and position."""
    targets = _targets(out)
    by_decision = {d: t for d, t in targets.groupby("decision")}
    cylinder = next(by_decision["cylinder"].itertuples())
    sphere = next(by_decision["sphere"].itertuples())
    clutter = sorted(by_decision["clutter"].itertuples(), key=lambda t: t.lat + t.lon)
    rows = [
        _review_row(cylinder, "accepted", note="=HYPERLINK(bad)"),
        _review_row(sphere, "reclassed", "cone", note="a cone, seen from above"),
        _review_row(clutter[0], "accepted"),
        _review_row(clutter[1], "rejected", note="rock"),
    ]
    write_review(pd.DataFrame(rows), out / "review.csv")
    return rows


def _shifted(dnorth, deast, objects=OBJECTS):
    """The objects in reverse order (the target ids change), moved by (dnorth, deast) m."""
    return [[n + dnorth, e + deast, c] for n, e, c in reversed(objects)]


def test_labels_persist_across_a_rerun_and_are_scored(tmp_path, fake_pipeline, capsys):
    out = tmp_path / "out"
    assert _run(_legs(tmp_path, OBJECTS), out) == 0
    first = _targets(out)
    marked = _mark(out)
    capsys.readouterr()

    # the re-run: the targets renumbered, each moved by 0.64 m
    assert _run(_legs(tmp_path, _shifted(0.5, 0.4), "legs2"), out) == 0
    printed = capsys.readouterr().out
    assert "review: 4 labels carried over, 0 unmatched" in printed
    second = _targets(out)
    assert set(second["target_id"]) == set(first["target_id"])
    review = read_review(out / "review.csv")
    assert list(review.columns[: len(COLUMNS)]) == list(COLUMNS)
    assert (review["status"] == "matched").all()
    assert review["note"].tolist() == [row["note"] for row in marked]  # escaped and restored
    new = second.set_index("target_id")
    for row, was in zip(review.itertuples(), marked, strict=True):
        target = new.loc[row.target_id]
        assert (row.lat, row.lon) == pytest.approx((target.lat, target.lon))
        moved = np.hypot((row.lat - was["lat"]) * M_PER_DEG, (row.lon - was["lon"]) * 74_500)
        assert moved < 1.0
    renumbered = [
        r.target_id != m["target_id"] for r, m in zip(review.itertuples(), marked, strict=True)
    ]
    assert any(renumbered)
    # the accepted cylinder keeps meaning 'cylinder', whatever a later run decides
    assert review.loc[0, "analyst_class"] == "cylinder"

    assert main(["score", "--review", str(out / "review.csv"), str(out)]) == 0
    printed = capsys.readouterr().out
    assert "confusion (rows analyst, columns tool decision):" in printed
    assert "mines called a mine (any class)" in printed
    score = json.loads((out / "score_review.json").read_text())
    assert score["n_reviewed"] == 4 and score["n_not_scored"] == 0
    assert score["labels"] == {"accepted": 2, "rejected": 1, "reclassed": 1}
    assert score["confusion"]["cylinder"]["cylinder"] == 1
    assert score["confusion"]["cone"]["sphere"] == 1
    assert score["confusion"]["clutter"]["clutter"] == 2
    assert sum(sum(r.values()) for r in score["confusion"].values()) == 4
    assert score["mine_call_rate"] == 1.0
    assert score["mine_correct_class_rate"] == 0.5
    assert score["clutter_rejection"] == 1.0
    assert score["correct_class_rate"] == 0.75


def test_an_unmatched_label_is_kept_and_not_scored(tmp_path, fake_pipeline, capsys):
    out = tmp_path / "out"
    assert _run(_legs(tmp_path, OBJECTS), out) == 0
    marked = _mark(out)
    review_file = tmp_path / "my_review.csv"
    (out / "review.csv").rename(review_file)
    capsys.readouterr()

    # the rock is gone from the re-run; the review comes from --review
    assert (
        _run(
            _legs(tmp_path, _shifted(-0.3, 0.2, OBJECTS[:3]), "legs2"),
            out,
            "--review",
            str(review_file),
        )
        == 0
    )
    assert "review: 3 labels carried over, 1 unmatched" in capsys.readouterr().out
    review = read_review(out / "review.csv")
    rock = review[review["note"] == "rock"].iloc[0]
    assert rock["status"] == "unmatched" and rock["target_id"] == ""
    assert rock["label"] == "rejected"
    assert (rock["lat"], rock["lon"]) == pytest.approx((marked[3]["lat"], marked[3]["lon"]))

    # a third run in the folder: OUT/review.csv carried over again, the rock still kept
    assert _run(_legs(tmp_path, OBJECTS[:3], "legs3"), out) == 0
    assert "review: 3 labels carried over, 1 unmatched" in capsys.readouterr().out
    score = score_review(out / "review.csv", out)
    assert score["n_reviewed"] == 3 and score["n_not_scored"] == 1
    assert score["n_analyst_clutter"] == 1


def _table(**change):
    row = {"target_id": "T0001", "lat": 48.0, "lon": -4.5, "label": "accepted"}
    rows = [dict(row), {**row, "target_id": "T0002", "lat": 48.001, **change}]
    return pd.DataFrame(rows)


@pytest.mark.parametrize(
    ("change", "problem"),
    [
        (
            {"label": "acepted"},
            "unknown label 'acepted'; valid: ['accepted', 'rejected', 'reclassed']",
        ),
        ({"label": "reclassed"}, "label 'reclassed' needs an analyst_class"),
        ({"label": "reclassed", "analyst_class": "mine"}, "unknown analyst_class 'mine'"),
        ({"label": "rejected", "analyst_class": "cone"}, "label 'rejected' means clutter"),
        ({"lat": float("nan")}, "no finite position"),
        ({"lon": "inf"}, "no finite position"),
        ({"lat": "north"}, "no finite position"),
    ],
)
def test_bad_review_files_are_refused_with_the_row_named(tmp_path, change, problem, capsys):
    path = tmp_path / "review.csv"
    _table(**change).to_csv(path, index=False)
    with pytest.raises(ReviewError) as info:
        read_review(path)
    message = str(info.value)
    assert message.startswith(f"{path}: row 2 (target T0002): ")
    assert problem in message
    # through the CLI: exit status 2, the same message
    assert main(["score", "--review", str(path), str(tmp_path)]) == 2
    assert problem in capsys.readouterr().err


def test_a_review_without_a_required_column_is_refused(tmp_path):
    path = tmp_path / "review.csv"
    _table().drop(columns="label").to_csv(path, index=False)
    with pytest.raises(ReviewError, match=r"missing column\(s\) \['label'\]"):
        read_review(path)
    with pytest.raises(ReviewError, match="no such review file"):
        read_review(tmp_path / "absent.csv")


def test_a_bad_review_is_refused_before_the_run(tmp_path, fake_pipeline, capsys):
    path = tmp_path / "review.csv"
    _table(label="maybe").to_csv(path, index=False)
    out = tmp_path / "out"
    assert _run(_legs(tmp_path, OBJECTS), out, "--review", str(path)) == 2
    assert "row 2 (target T0002): unknown label 'maybe'" in capsys.readouterr().err
    assert not (out / "targets.csv").exists()


def test_carry_over_is_one_to_one_nearest_first():
    review = validate_review(
        pd.DataFrame(
            {
                "target_id": ["A", "B", "C"],
                "lat": [48.0, 48.0 + 1.0 / M_PER_DEG, 48.0 + 100.0 / M_PER_DEG],
                "lon": [-4.5, -4.5, -4.5],
                "label": ["accepted", "rejected", "reclassed"],
                "analyst_class": ["", "", "sphere"],
            }
        )
    )
    # one target 0.8 m from B and 1.8 m from A; one 2 m from C only inside a 5 m gate
    targets = pd.DataFrame(
        {
            "target_id": ["T9", "T8"],
            "lat": [48.0 + 1.8 / M_PER_DEG, 48.0 + 102.0 / M_PER_DEG],
            "lon": [-4.5, -4.5],
            "decision": ["cylinder", "cone"],
        }
    )
    carried = carry_over(review, targets, gate_m=3.0)
    assert carried["target_id"].tolist() == ["", "T9", "T8"]
    assert carried["status"].tolist() == ["unmatched", "matched", "matched"]
    assert carried.loc[0, "lat"] == 48.0  # an unmatched row keeps its position
    assert carried["label"].tolist() == ["accepted", "rejected", "reclassed"]
    narrow = carry_over(review, targets, gate_m=1.0)
    assert narrow["status"].tolist() == ["unmatched", "matched", "unmatched"]
    empty = carry_over(review, targets.iloc[:0], gate_m=3.0)
    assert (empty["status"] == "unmatched").all() and (empty["target_id"] == "").all()
    with pytest.raises(ValueError, match="gate_m must be a finite distance > 0 m"):
        carry_over(review, targets, gate_m=0.0)


def test_score_without_truth_or_run_dir_is_refused(tmp_path, capsys):
    assert main(["score", str(tmp_path)]) == 2
    assert "give a truth and a run folder" in capsys.readouterr().err
