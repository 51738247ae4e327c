"""``mlo run`` and ``mlo demo`` through pipeline.cli.main, with the real stages on small data.

The legs are a small simulated survey written as XTF by mlo.sim (two 40 m lines
over four objects), so every stage runs for real: XTF reading, preprocessing,
detection, extraction, classification, georeferencing, association, fusion,
outputs, and scoring against the simulator's truth.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import tomllib

import pandas as pd
import pytest

from pipeline.cli import main
from pipeline.report import OUTPUT_FILES


@pytest.fixture(scope="module")
def small_survey(tmp_path_factory):
    from mlo.sim.simulate import simulate_survey, survey_spec

    spec = dataclasses.replace(
        survey_spec(legs=2, objects=4),
        line_length_m=40.0,
        line_spacing_m=20.0,
        object_area_m=(12.0, 12.0),
        min_separation_m=6.0,
    )
    folder = tmp_path_factory.mktemp("survey")
    result = simulate_survey(spec, folder)
    return folder, result


def _summary(out):
    return json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def first_run(small_survey, tmp_path_factory):
    """``mlo run`` as a user types it: the default local cluster (here of 2 workers)."""
    folder, _ = small_survey
    out = tmp_path_factory.mktemp("run")
    code = main(["run", str(folder), "--out", str(out), "--workers", "2", "--no-progress"])
    return code, out


def test_run_writes_every_output(first_run, small_survey):
    code, out = first_run
    _, result = small_survey
    assert code == 0
    assert _summary(out)["provenance"]["scheduler"] == "LocalCluster(2 workers)"
    for name in OUTPUT_FILES:
        assert (out / name).is_file(), name
    summary = _summary(out)
    assert summary["n_legs"] == 2 and summary["n_failed"] == 0
    assert summary["n_contacts"] > 0 and summary["n_targets"] > 0
    assert summary["crs"] == result.truth["crs"]  # the survey's UTM zone
    targets = pd.read_csv(out / "targets.csv")
    assert len(targets) == summary["n_targets"]
    assert targets["decision"].isin(["cylinder", "sphere", "cone", "clutter"]).all()
    contacts = pd.read_csv(out / "contacts.csv")
    assert len(contacts) == summary["n_contacts"]
    assert contacts["lat"].notna().all() and contacts["lon"].notna().all()


def test_the_summary_counts_the_work_skipped(first_run):
    _, out = first_run
    skipped = _summary(out)["skipped"]
    # Early abandonment always fires on a real search; each count says why.
    assert skipped["candidate shadows abandoned early"] > 0
    assert all(isinstance(n, int) and n > 0 for n in skipped.values())


def test_the_run_scores_against_the_truth(first_run, small_survey):
    """Each true object that was found lies within a few metres of a fused target."""
    from pipeline.evaluate import score_run

    _, out = first_run
    _, result = small_survey
    score = score_run(result.truth, out)
    fused = score["fused"]
    assert fused["n_found"] > 0
    assert fused["mine_detection_rate"] > 0.5
    assert fused["localisation_median_m"] < 2.5


def test_second_run_reuses_the_cache_and_says_so(first_run, small_survey, capsys):
    _, out = first_run
    folder, _ = small_survey
    before = pd.read_csv(out / "targets.csv")
    capsys.readouterr()
    code = main(["run", str(folder), "--out", str(out), "--scheduler", "threads", "--no-progress"])
    printed = capsys.readouterr().out
    assert code == 0
    assert "reused from cache: leg_00 (classify, georef); leg_01 (classify, georef)" in printed
    assert all(leg["reused"] == ["classify", "georef"] for leg in _summary(out)["legs"])
    pd.testing.assert_frame_equal(pd.read_csv(out / "targets.csv"), before)


def test_a_classification_change_reuses_the_detections(first_run, small_survey, tmp_path, capsys):
    _, out = first_run
    folder, _ = small_survey
    config = tmp_path / "c.toml"
    config.write_text("[evidence]\nclutter_threshold = 0.3\n")
    capsys.readouterr()
    code = main(
        ["run", str(folder), "--out", str(out), "--config", str(config), "--scheduler", "threads"]
    )
    printed = capsys.readouterr().out
    summary = _summary(out)
    assert code == 0, printed
    notes = [w for leg in summary["legs"] for w in leg["warnings"]]
    assert "leg_00 (contacts, georef)" in printed, notes  # a cache miss says why in a note
    assert summary["provenance"]["config"]["evidence"]["clutter_threshold"] == 0.3
    assert "find_contacts" not in summary["stage_seconds"]
    assert summary["stage_seconds"]["classify"] > 0


def test_a_corrupt_xtf_among_good_ones(small_survey, tmp_path, capsys):
    folder, _ = small_survey
    legs = tmp_path / "legs"
    shutil.copytree(folder, legs)
    (legs / "garbage.xtf").write_bytes(b"this is not sonar data" * 100)
    good = (legs / "leg_00.xtf").read_bytes()
    (legs / "truncated.xtf").write_bytes(good[:1500])
    out = tmp_path / "out"
    code = main(["run", str(legs), "--out", str(out), "--scheduler", "threads", "--no-progress"])
    printed = capsys.readouterr().out
    assert code == 1  # completed, but some legs failed
    summary = _summary(out)
    assert summary["n_legs"] == 4 and summary["n_failed"] == 2
    failed = {f["leg_id"]: f for f in summary["failures"]}
    assert set(failed) == {"garbage", "truncated"}
    for leg_id, failure in failed.items():
        assert failure["stage"] == "open"
        assert f"{leg_id}.xtf" in failure["message"]  # the error names the file
        assert failure["type"].endswith("Error")
        assert f"FAILED {leg_id} at open" in printed
    ok = [leg for leg in summary["legs"] if leg["status"] == "ok"]
    assert {leg["leg_id"] for leg in ok} == {"leg_00", "leg_01"}
    assert summary["n_targets"] > 0


def test_print_config_is_valid_toml(tmp_path, capsys):
    config = tmp_path / "c.toml"
    config.write_text('[fuse]\nrule = "yager"\n')
    code = main(["run", "x.xtf", "--out", str(tmp_path), "--config", str(config), "--print-config"])
    assert code == 0
    printed = tomllib.loads(capsys.readouterr().out)
    assert printed["fuse"]["rule"] == "yager"
    assert printed["evidence"]["clutter_threshold"] == 0.18


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--config", "{bad}"], "[fuse] unknown key(s) ['rul']"),
        (["--scheduler", "quantum"], "scheduler must be one of"),
        (["--workers", "0"], "--workers must be >= 1"),
    ],
)
def test_bad_options_exit_2_with_a_message(small_survey, tmp_path, capsys, args, message):
    folder, _ = small_survey
    bad = tmp_path / "bad.toml"
    bad.write_text("[fuse]\nrul = 'x'\n")
    args = [a.replace("{bad}", str(bad)) for a in args]
    code = main(["run", str(folder), "--out", str(tmp_path / "o"), *args])
    assert code == 2
    assert message in capsys.readouterr().err


def test_missing_input_exits_2(tmp_path, capsys):
    code = main(["run", str(tmp_path / "absent.xtf"), "--out", str(tmp_path / "o")])
    assert code == 2
    assert "absent.xtf: no such file or folder" in capsys.readouterr().err


@pytest.mark.slow
def test_demo_simulates_runs_and_scores(tmp_path, capsys):
    out = tmp_path / "demo"
    code = main(
        ["demo", "--out", str(out), "--legs", "1", "--scheduler", "threads", "--no-progress"]
    )
    printed = capsys.readouterr().out
    assert code == 0
    assert "simulated 1 legs" in printed
    assert "fused  single view" in printed  # the score table
    assert "quality bars:" in printed
    score = json.loads((out / "score.json").read_text())
    assert {"fused", "single_view"} <= set(score)
    assert (out / "legs" / "truth.json").is_file() and (out / "targets.csv").is_file()
    # a second demo reuses both the simulated survey and the cached leg results
    code = main(
        ["demo", "--out", str(out), "--legs", "1", "--scheduler", "threads", "--no-progress"]
    )
    printed = capsys.readouterr().out
    assert code == 0
    assert "reusing the simulated survey" in printed
    assert "reused from cache: leg_00 (classify, georef)" in printed


@pytest.mark.realdata
# ping 0 of the real file has all-zero navigation: the reader drops it and says so
@pytest.mark.filterwarnings("default::mlo.io.NavigationRepairWarning")
def test_run_on_the_real_scotsman_leg_reports_the_wreck_as_not_a_mine(
    scotsman_xtf, shared_data, tmp_path, capsys
):
    """The starboard wreck: a non-mine target within 30 m of the CARIS reference points."""
    import numpy as np

    out = tmp_path / "out"
    code = main(["run", str(scotsman_xtf), "--out", str(out), "--scheduler", "synchronous"])
    assert code == 0
    captured = capsys.readouterr()
    # printed once, by the summary
    assert (captured.out + captured.err).count("1 dropped at the ends") == 1
    summary = _summary(out)
    assert summary["n_failed"] == 0
    # the first ping has no navigation: said on the terminal and kept in the summary
    (warning,) = summary["warnings"]
    assert warning["leg_id"] == "scotsman-iver2"
    assert "1 of 461 pings: 0 interpolated" in warning["message"]
    ref = pd.read_csv(shared_data / "scotsman" / "wreck_reference_points_caris.csv")
    ref.columns = [c.strip() for c in ref.columns]
    targets = pd.read_csv(out / "targets.csv")
    contacts = pd.read_csv(out / "contacts.csv").set_index("contact_id")
    lat0 = float(ref["latitude"].mean())
    m_lon = 111_320.0 * np.cos(np.radians(lat0))
    best = None
    for _, t in targets.iterrows():
        sides = {contacts.loc[cid, "side"] for cid in t["contact_ids"].split(";")}
        if "starboard" not in sides:  # the wreck is on the starboard channel
            continue
        d = np.hypot(
            (ref["latitude"] - t["lat"]) * 111_320.0, (ref["longitude"] - t["lon"]) * m_lon
        ).min()
        if best is None or d < best[0]:
            best = (d, t)
    assert best is not None, "no starboard target at all"
    distance, wreck = best
    assert distance <= 30.0
    assert wreck["decision"] == "clutter"
