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

import numpy as np
import pandas as pd
import pytest

from mlo.errors import ConfigError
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
