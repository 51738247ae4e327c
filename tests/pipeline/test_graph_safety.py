"""What an adversarial tryout of the graph broke: leg identity, files changed during a
run, a leg that kills its worker, positions lost in georeferencing (issue #23).

Stand-in stages (tests/pipeline/_fake_stages.py) as in test_graph.py.
"""

from __future__ import annotations

import json

import pandas as pd
import pytest

from pipeline.config import PipelineConfig
from pipeline.graph import leg_ids, run_survey
from tests.pipeline import _fake_stages as fk


def _no_cache():
    return PipelineConfig().replace(cache={"enabled": False})


# ----------------------------------------------------------------------------- leg identity


def test_a_stem_with_a_suffix_like_the_disambiguation_replaces_no_leg(tmp_path):
    """x/leg_00, y/leg_00 and z/leg_00-2: three legs, every contact kept, ids unique.

    0.4.2 named them leg_00, leg_00-2, leg_00-2: y's contacts were replaced by z's.
    """
    for d in "xyz":
        (tmp_path / d).mkdir()
    legs = [
        fk.write_leg(tmp_path / "x" / "leg_00.xtf", [[0.0, 0.0, "sphere"]]),
        fk.write_leg(tmp_path / "y" / "leg_00.xtf", [[0.0, 0.0, "sphere"], [40, 0, "cone"]]),
        fk.write_leg(tmp_path / "z" / "leg_00-2.xtf", [[0.0, 40.0, "cylinder"]] * 1),
    ]
    summary = run_survey(legs, tmp_path / "out", _no_cache(), stages=fk.FAKE_LEG_STAGES)
    assert [leg["leg_id"] for leg in summary.legs] == ["x/leg_00", "y/leg_00", "leg_00-2"]
    assert [leg["path"] for leg in summary.legs] == [str(p.resolve()) for p in legs]
    assert [leg["n_contacts"] for leg in summary.legs] == [1, 2, 1]
    c = pd.read_csv(tmp_path / "out" / "contacts.csv")
    assert len(c) == 4 and c["contact_id"].is_unique
    assert sorted(c["leg"]) == ["leg_00-2", "x/leg_00", "y/leg_00", "y/leg_00"]


@pytest.mark.parametrize(
    "names",
    [
        ["a/leg.xtf", "b/leg.xtf", "leg-2.xtf", "leg-3.xtf"],
        ["a/leg.xtf", "a/leg.XTF", "b/c/leg.xtf"],
        ["a/leg.xtf", "a/leg.XTF", "c/leg.xtf.xtf", "d/leg.xtf"],
        ["deep/x/y/leg.xtf", "deep/x/z/leg.xtf", "other/leg.xtf"],
    ],
)
def test_leg_ids_are_unique_and_do_not_depend_on_input_order(tmp_path, names):
    paths = [tmp_path / n for n in names]
    ids = leg_ids(paths)
    assert len(set(ids)) == len(ids)
    reordered = leg_ids(paths[::-1])[::-1]
    assert reordered == ids


def test_a_unique_stem_is_the_leg_id(tmp_path):
    assert leg_ids([tmp_path / "a" / "leg_00.xtf", tmp_path / "leg_01.xtf"]) == [
        "leg_00",
        "leg_01",
    ]
    with pytest.raises(ValueError, match="twice"):
        leg_ids([tmp_path / "a.xtf", tmp_path / "." / "a.xtf"])


# ----------------------------------------------------------------------------- files changing


def test_a_file_replaced_during_the_run_is_not_cached_under_the_planned_key(tmp_path):
    """The file is hashed when the run is planned; replaced before it is read, the leg
    gives no result, and the next run does not reuse another file's results."""
    folder = tmp_path / "legs"
    folder.mkdir()
    path = fk.write_leg(folder / "leg_00.xtf", [[0.0, 0.0, "sphere"]])
    original = path.read_bytes()
    other = json.loads(original)
    other["objects"] = [[0.0, 0.0, "cone"], [40.0, 0.0, "cone"], [0.0, 40.0, "cone"]]
    replaced = json.dumps(other).encode()

    def open_after_a_swap(p, **kw):
        p.write_bytes(replaced)  # after planning, before reading
        return fk.fake_open(p, **kw)

    out = tmp_path / "out"
    summary = run_survey([path], out, stages={**fk.FAKE_LEG_STAGES, "open": open_after_a_swap})
    assert summary.n_failed == 1
    (failure,) = summary.failures
    assert failure["stage"] == "verify file" and "changed" in failure["message"]
    assert str(path) in failure["message"]
    # the original file again: recomputed (nothing was cached under its key), one sphere
    path.write_bytes(original)
    fk.CALLS.clear()
    summary = run_survey([path], out, stages=fk.FAKE_LEG_STAGES)
    assert summary.n_failed == 0 and fk.CALLS["find_contacts"] == 1
    assert summary.legs[0]["n_contacts"] == 1
    assert pd.read_csv(out / "targets.csv")["decision"].tolist() == ["sphere"]


def test_a_file_changed_after_planning_a_cached_leg_is_refused(tmp_path, monkeypatch):
    folder = tmp_path / "legs"
    folder.mkdir()
    path = fk.write_leg(folder / "leg_00.xtf", [[0.0, 0.0, "sphere"]])
    out = tmp_path / "out"
    assert run_survey([path], out, stages=fk.FAKE_LEG_STAGES).n_failed == 0
    from pipeline import graph

    real_load = graph._task_load

    def load_after_a_change(state, *args):
        path.write_bytes(path.read_bytes() + b" ")
        return real_load(state, *args)

    monkeypatch.setattr(graph, "_task_load", load_after_a_change)
    summary = run_survey([path], out, stages=fk.FAKE_LEG_STAGES)
    assert summary.n_failed == 1 and "changed" in summary.failures[0]["message"]


# ----------------------------------------------------------------------------- positions


def test_contacts_without_a_finite_position_are_counted_and_warned(tmp_path):
    paths = fk.survey(tmp_path, n_legs=2)
    odd = fk.write_leg(tmp_path / "legs" / "leg_zz.xtf", [[0, 0, "cylinder"], [None, None, "cone"]])
    summary = run_survey([*paths, odd], tmp_path / "out", _no_cache(), stages=fk.FAKE_LEG_STAGES)
    assert summary.n_failed == 0
    assert summary.skipped["contacts without a finite position (not fused)"] == 1
    (warning,) = [w for w in summary.warnings if w["leg_id"] == "leg_zz"]
    assert "1 of 2 contacts have no finite position" in warning["message"]


def test_a_leg_whose_every_position_is_lost_fails(tmp_path):
    """Not 'no targets, exit 0': a leg that gives no position at all is a failed leg."""
    paths = fk.survey(tmp_path, n_legs=2)
    lost = fk.write_leg(tmp_path / "legs" / "leg_zz.xtf", [[None, None, "cone"]] * 2)
    summary = run_survey([*paths, lost], tmp_path / "out", _no_cache(), stages=fk.FAKE_LEG_STAGES)
    assert summary.n_failed == 1
    (failure,) = summary.failures
    assert failure["leg_id"] == "leg_zz" and failure["stage"] == "georeference"
    assert "no finite position" in failure["message"]


# ----------------------------------------------------------------------------- dying workers


@pytest.mark.slow
def test_a_leg_that_kills_its_worker_fails_alone(tmp_path):
    """A leg whose worker dies (as one over its memory limit is killed) is retried once,
    then reported failed; the others complete and the outputs are written."""
    paths = fk.survey(tmp_path, n_legs=2)
    log = tmp_path / "calls.log"
    bomb = fk.write_leg(tmp_path / "legs" / "leg_zz.xtf", [[0, 0, "cone"]], fail="die", log=log)
    out = tmp_path / "out"
    summary = run_survey([*paths, bomb], out, _no_cache(), workers=2, stages=fk.FAKE_LEG_STAGES)
    assert summary.n_failed == 1
    (failure,) = summary.failures
    assert failure["leg_id"] == "leg_zz" and failure["type"] == "KilledWorker"
    assert "once more, alone" in failure["message"]
    # tried twice: once, and once more on another worker
    assert len(log.read_text().splitlines()) == 2
    assert summary.n_targets == 4
    t = pd.read_csv(out / "targets.csv")
    assert sorted(t["decision"]) == ["clutter", "clutter", "cylinder", "sphere"]
    assert (out / "summary.json").exists()


def test_a_stage_that_reuses_another_legs_contact_ids_fails_that_leg(tmp_path):
    paths = fk.survey(tmp_path, n_legs=2)

    def same_ids(gr_leg, **kw):
        contacts, skipped = fk.fake_find_contacts(gr_leg, **kw)
        for i, c in enumerate(contacts):
            c.contact_id = f"c{i}"
        return contacts, skipped

    stages = {**fk.FAKE_LEG_STAGES, "find_contacts": same_ids}
    summary = run_survey(paths, tmp_path / "out", _no_cache(), stages=stages)
    assert summary.n_failed == 1
    (failure,) = summary.failures
    assert failure["leg_id"] == "leg_01" and "leg_00" in failure["message"]
    assert pd.read_csv(tmp_path / "out" / "contacts.csv")["contact_id"].is_unique
