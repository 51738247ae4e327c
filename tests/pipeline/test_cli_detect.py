"""``mlo detect`` and ``mlo classify`` with ``--config``: what ``mlo run`` gives for the leg.

One simulated leg (mlo.sim, as in test_cli_run), one configuration file with
non-default detection, extraction, classification and evidence keys; ``mlo run``
and ``mlo detect`` + ``mlo classify`` on it must find the same contacts (ids,
positions, false-alarm flags) and decide the same for each.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import warnings

import numpy as np
import pandas as pd
import pytest

from mlo.contact import SKIP_REASONS
from mlo.errors import ConfigError, NavigationRepairWarning
from pipeline.cli import main
from pipeline.commands import classify as classify_command
from pipeline.commands import detect as detect_command

CONFIG = """
[detect]
limits = { max_along_m = 4.5 }

[extract]
snippet_after_m = 8.5

[classify]
max_steps = 6
cone_model = "three_parameter"

[evidence]
clutter_threshold = 0.25

[cache]
enabled = false
"""


@pytest.fixture(scope="module")
def one_leg(tmp_path_factory):
    from mlo.sim.simulate import simulate_survey, survey_spec

    spec = dataclasses.replace(
        survey_spec(legs=1, objects=3),
        line_length_m=30.0,
        object_area_m=(10.0, 10.0),
        min_separation_m=6.0,
    )
    folder = tmp_path_factory.mktemp("leg")
    result = simulate_survey(spec, folder)
    config = folder / "c.toml"
    config.write_text(CONFIG)
    return result.paths[0], config


@pytest.fixture(scope="module")
def both_ways(one_leg, tmp_path_factory):
    leg, config = one_leg
    out_run = tmp_path_factory.mktemp("run")
    out_detect = tmp_path_factory.mktemp("detect")
    common = ["--config", str(config)]
    argv = ["run", str(leg), "--out", str(out_run), "--scheduler", "synchronous", "--no-progress"]
    assert main([*argv, *common]) == 0
    assert main(["detect", str(leg), "--out", str(out_detect), *common]) == 0
    assert main(["classify", str(out_detect), *common]) == 0
    return out_run, out_detect


def test_detect_with_the_config_finds_the_contacts_of_run(both_ways):
    out_run, out_detect = both_ways
    run = pd.read_csv(out_run / "contacts.csv", keep_default_na=False).set_index("contact_id")
    det = pd.read_csv(out_detect / "contacts.csv", keep_default_na=False).set_index("contact_id")
    assert len(det) > 0 and (det["false_alarm"] != "").any() and (det["false_alarm"] == "").any()
    assert sorted(run.index) == sorted(det.index)
    run = run.loc[det.index]
    assert list(run["side"]) == list(det["side"])
    assert list(run["false_alarm"]) == list(det["false_alarm"])
    # mlo detect's table rounds ping to 0.01 and ground range to 1 mm
    np.testing.assert_allclose(run["ping"], det["ping"], atol=0.005 + 1e-9)
    np.testing.assert_allclose(run["ground_range_m"], det["ground_range_m"], atol=5e-4 + 1e-9)
    stats = json.loads((out_detect / "detect.json").read_text())
    assert stats["detect_params"]["limits"]["max_along_m"] == 4.5
    assert stats["config"].endswith("c.toml")


def test_classify_with_the_config_decides_as_run(both_ways):
    out_run, out_detect = both_ways
    run = pd.read_csv(out_run / "contacts.csv", keep_default_na=False).set_index("contact_id")
    done = pd.read_csv(out_detect / "classified.csv").set_index("contact_id")
    classified = run.index[run["false_alarm"] == ""]
    assert len(done) > 0 and sorted(done.index) == sorted(classified)
    assert list(done["decision"]) == list(run.loc[done.index, "decision"])
    for name in ("bel_cylinder", "bel_sphere", "bel_cone", "bel_clutter"):
        # the same up to mlo detect's rounding of the contacts' geometry
        np.testing.assert_allclose(done[name], run.loc[done.index, name].astype(float), atol=1e-4)
    params = json.loads((out_detect / "classify.json").read_text())["params"]
    assert params == {"max_steps": 6, "cone_model": "three_parameter", "clutter_threshold": 0.25}


def _detect_args(**kw):
    parser = argparse.ArgumentParser()
    detect_command.add_arguments(parser)
    argv = ["leg.xtf", "--out", "o"]
    for key, value in kw.items():
        flag = "--" + key.replace("_", "-")
        argv += [flag] if value is True else [flag, str(value)]
    return parser.parse_args(argv)


def test_the_options_of_detect_win_over_the_config(tmp_path):
    config = tmp_path / "c.toml"
    config.write_text('[preprocess]\npixel_size_m = 0.05\naltitude = "bottom_track"\n')
    kw = detect_command.stage_kwargs(_detect_args(config=config))
    assert kw["preprocess"]["pixel_size_m"] == 0.05
    assert kw["preprocess"]["altitude"] == "bottom_track"
    assert kw["detect"]["use_prescreen"] is True
    kw = detect_command.stage_kwargs(
        _detect_args(config=config, pixel_size=0.04, altitude="recorded", no_prescreen=True)
    )
    assert kw["preprocess"]["pixel_size_m"] == 0.04
    assert kw["preprocess"]["altitude"] == "recorded"
    assert kw["detect"]["use_prescreen"] is False


def test_without_a_config_detect_uses_the_defaults_of_run():
    from pipeline.config import PipelineConfig

    kw = detect_command.stage_kwargs(_detect_args())
    default = PipelineConfig()
    assert kw["preprocess"]["altitude"] == "recorded"  # as mlo run's default
    for name in ("io", "preprocess", "detect", "extract"):
        assert kw[name] == getattr(default, name).kwargs()


def test_a_bad_config_is_refused_before_any_work(tmp_path):
    config = tmp_path / "c.toml"
    config.write_text("[detect]\ntile_pings = 3\n")
    with pytest.raises(ConfigError, match=r"\[detect\] tile_pings"):
        detect_command.stage_kwargs(_detect_args(config=config))
    assert classify_command.load_config(None).evidence.clutter_threshold == 0.18


def _decimals_of(text: str) -> int:
    """Decimals of a number as written (``243.16`` -> 2, ``1e-07`` -> 7, ``12`` -> 0)."""
    mantissa, _, exponent = text.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return max(decimals - int(exponent or 0), 0)


def _allowed_decimals(column: str) -> int:
    from pipeline.report import CSV_DECIMALS, CSV_DEFAULT_DECIMALS

    if column in CSV_DECIMALS:
        return CSV_DECIMALS[column]
    ending = next((e for e in ("_m", "_deg") if column.endswith(e)), None)
    return CSV_DECIMALS[ending] if ending else CSV_DEFAULT_DECIMALS


def _check_precision(table: pd.DataFrame, where: str) -> None:
    """No number of the table has more decimals than pipeline.report documents."""
    for column in table.columns:
        numeric = pd.to_numeric(table[column], errors="coerce")
        if numeric.isna().all():
            continue  # a text column
        cells = table[column][numeric.notna()]
        worst = max(_decimals_of(v) for v in cells)
        assert worst <= _allowed_decimals(column), (where, column, worst, list(cells[:3]))


def _same_text(run_dir, detect_dir):
    """The shared columns of mlo run's contacts.csv and mlo detect's / classify's tables."""
    read = {"dtype": str, "keep_default_na": False}
    run = pd.read_csv(run_dir / "contacts.csv", **read).set_index("contact_id")
    det = pd.read_csv(detect_dir / "contacts.csv", **read).set_index("contact_id")
    done = pd.read_csv(detect_dir / "classified.csv", **read).set_index("contact_id")
    assert len(det) > 0 and len(done) > 0 and set(done.index) <= set(det.index)
    for name, table in (("contacts.csv", det), ("classified.csv", done)):
        shared = [c for c in table.columns if c in run.columns]
        assert {"ping", "ground_range_m"} <= set(shared)
        if name == "classified.csv":
            assert {"bel_cylinder", "pl_clutter", "cone_hausdorff_m", "decision"} <= set(shared)
        pd.testing.assert_frame_equal(table[shared], run.loc[table.index, shared], obj=name)
        _check_precision(table.reset_index(), name)
    _check_precision(run.reset_index(), "run contacts.csv")


def test_detect_classify_and_run_write_a_contact_s_numbers_alike(both_ways):
    """Same text in every shared column (ping 243.16 in all three, not 243.16010165184244)."""
    out_run, out_detect = both_ways
    _same_text(out_run, out_detect)
    # mlo classify rebuilt the contacts from the unrounded geometry mlo detect saved
    with np.load(out_detect / "contacts.npz") as arrays:
        names = [n for n in arrays.files if n.endswith("__geometry")]
        assert names and all(arrays[n].shape == (8,) for n in names)


def test_an_earlier_detect_folder_without_saved_geometry_still_classifies(
    one_leg, both_ways, tmp_path
):
    """Contacts from the table's numbers: the same decisions, beliefs within 1e-4.

    An earlier ``mlo detect`` wrote the pixel sizes unrounded (rounded to 1 mm they
    change decisions: the reason the geometry is now saved unrounded in the npz).
    """
    _, config = one_leg
    _, out_detect = both_ways
    folder = tmp_path / "old"
    folder.mkdir()
    table = pd.read_csv(out_detect / "contacts.csv", keep_default_na=False)
    with np.load(out_detect / "contacts.npz") as arrays:
        kept = {n: arrays[n] for n in arrays.files if not n.endswith("__geometry")}
        geometry = np.stack([arrays[f"{cid}__geometry"] for cid in table["contact_id"]])
    table["pixel_along_m"] = geometry[:, 6]
    table["pixel_across_m"] = geometry[:, 7]
    table.to_csv(folder / "contacts.csv", index=False)
    np.savez_compressed(folder / "contacts.npz", **kept)
    assert main(["classify", str(folder), "--config", str(config)]) == 0
    old = pd.read_csv(folder / "classified.csv").set_index("contact_id")
    new = pd.read_csv(out_detect / "classified.csv").set_index("contact_id").loc[old.index]
    assert list(old["decision"]) == list(new["decision"])
    for name in ("bel_cylinder", "bel_sphere", "bel_cone", "bel_clutter"):
        np.testing.assert_allclose(old[name], new[name], atol=1e-4)


@pytest.mark.slow
@pytest.mark.realdata
def test_scotsman_detect_classify_and_run_write_the_same_numbers(scotsman_xtf, tmp_path, capsys):
    out_run, out_detect = tmp_path / "run", tmp_path / "detect"
    argv = ["run", str(scotsman_xtf), "--out", str(out_run), "--scheduler", "synchronous"]
    assert main([*argv, "--no-progress", "--no-cache"]) == 0
    with warnings.catch_warnings():  # its first ping has no navigation: printed by mlo detect
        warnings.simplefilter("always", NavigationRepairWarning)
        assert main(["detect", str(scotsman_xtf), "--out", str(out_detect)]) == 0
    assert "mlo detect: warning: " in capsys.readouterr().err
    assert main(["classify", str(out_detect)]) == 0
    _same_text(out_run, out_detect)


def test_scotsman_clutter_models_written_alike_by_classify_and_run(scotsman_xtf, tmp_path):
    """[classify] clutter_shapes: mlo classify writes each clutter model's columns as mlo run."""
    config = tmp_path / "torus.toml"
    config.write_text('[classify]\nclutter_shapes = ["torus"]\n')
    out_run, out_detect = tmp_path / "run", tmp_path / "detect"
    argv = ["run", str(scotsman_xtf), "--out", str(out_run), "--config", str(config)]
    assert main([*argv, "--scheduler", "synchronous", "--no-progress", "--no-cache"]) == 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NavigationRepairWarning)
        assert main(["detect", str(scotsman_xtf), "--out", str(out_detect)]) == 0
    assert main(["classify", str(out_detect), "--config", str(config)]) == 0
    _same_text(out_run, out_detect)
    done = pd.read_csv(out_detect / "classified.csv", dtype={"torus_skipped": str})
    assert {"torus_hausdorff_m", "torus_tube_radius_m", "torus_skipped"} <= set(done.columns)
    # Fitted only where the mine shapes decided a mine class: a view skipped so is clutter.
    skipped = done["torus_skipped"].eq(SKIP_REASONS["mines_decided_clutter"])
    assert skipped.any() and done.loc[skipped, "decision"].eq("clutter").all()
    fitted = done["torus_skipped"].isna()
    assert fitted.any() and done.loc[fitted, "torus_hausdorff_m"].notna().all()
