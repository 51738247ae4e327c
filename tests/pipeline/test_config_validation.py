"""PipelineConfig refuses, when it is made, what a stage would refuse (or choke on) later.

Each bad value used to pass the configuration and fail per contact or per leg, or
run away with memory or time (review finding 6); each is now a ConfigError naming
the section and the key, and ``mlo run --config bad.toml`` exits 2 before any work.
"""

from __future__ import annotations

import hashlib
import json
import tomllib

import pytest

from mlo import __version__
from mlo.errors import ConfigError
from pipeline.cli import main
from pipeline.config import SECTIONS, PipelineConfig


def _refused(section: str, values: dict, *expected: str) -> str:
    with pytest.raises(ConfigError) as info:
        PipelineConfig.from_dict({section: values}, path="bad.toml")
    text = str(info.value)
    key = next(iter(values))
    assert text.startswith(f"bad.toml: [{section}] {key} = "), text
    for part in expected:
        assert part in text, text
    return text


def test_clutter_threshold_zero_is_refused_by_the_mass_assignment_rule():
    # mass_from_memberships refuses it; the config used to pass it, and every
    # classification then raised MassError (its contacts shown as 'clutter').
    _refused("evidence", {"clutter_threshold": 0}, "clutter_threshold must be in (0, 1]")
    _refused("evidence", {"clutter_threshold": 1.5}, "(0, 1]")


def test_classify_dimensions_of_the_wrong_type_are_refused():
    # used to be an AttributeError per leg ('str' object has no attribute 'items')
    _refused(
        "classify", {"dimensions": {"cylinder": "x"}}, "dimensions['cylinder'] must be a table"
    )


@pytest.mark.parametrize(
    ("section", "values", "expected"),
    [
        ("classify", {"dimensions": {"cylindre": {}}}, "valid: ['cylinder', 'sphere', 'cone']"),
        (
            "classify",
            {"dimensions": {"cylinder": {"radius_m": [0.2, "x", 0.1]}}},
            "must be (low, high, ramp)",
        ),
        ("classify", {"elongation_table": {"cylinder": "x"}}, "elongation_table['cylinder']"),
        ("classify", {"cone_model": "round"}, "one of ['paper', 'three_parameter']"),
        ("detect", {"limits": {"max_long_m": 3.0}}, "valid keys: ['min_along_m'"),
        ("detect", {"limits": {"max_along_m": "3"}}, "SizeLimits.max_along_m must be a number"),
        ("detect", {"segment_params": {"n_iterr": 3}}, "valid keys: ['data_window', 'n_iter'"),
        ("detect", {"segment_params": {"n_iter": "3"}}, "n_iter must be an integer"),
        ("detect", {"segment_params": {"data_window": [3, 2]}}, "data_window must be"),
        ("detect", {"segment_params": {"n_iter": 10**6}}, "n_iter must be an integer in [1, 100]"),
        ("detect", {"prescreen_params": {"windw": 5}}, "valid keys: ['window', 'p'"),
        ("detect", {"prescreen_params": {"window": 4.5}}, "window must be an integer"),
        ("extract", {"snake_params": {"smoth": 1.0}}, "valid: ['beamwidth_deg'"),
        ("extract", {"snake_params": {"max_iter": 1.5}}, "max_iter must be an integer"),
        ("extract", {"snake_params": {"smooth": "x"}}, "smooth must be a finite number"),
    ],
)
def test_nested_tables_unknown_keys_and_bad_types_are_refused(section, values, expected):
    _refused(section, values, expected)


@pytest.mark.parametrize(
    ("section", "values", "expected"),
    [
        ("classify", {"pad_px": 10**8}, "must be <= 256"),
        ("preprocess", {"pixel_size_m": 1e-6}, "must be >= 0.005"),
        ("preprocess", {"pixel_size_m": 50.0}, "must be <= 5.0"),
        ("classify", {"batches_per_leg": 100_000}, "must be <= 64"),
        ("associate", {"nav_sigma_m": 1e300}, "must be <= 1000.0"),
        ("geo", {"layback_m": 1e30}, "must be <= 1000.0"),
        ("geo", {"layback_m": -1e30}, "must be >= -1000.0"),
        ("io", {"block_pings": 10**9}, "must be <= 10000"),
        ("detect", {"tile_pings": 10**6}, "must be <= 4096"),
        ("classify", {"max_steps": 10**4}, "must be <= 50"),
    ],
)
def test_unbounded_sizes_and_distances_are_refused(section, values, expected):
    _refused(section, values, expected)


def test_an_all_zero_error_model_is_refused_when_the_gate_is_derived():
    with pytest.raises(ConfigError, match=r"\[associate\] gate_m = None: .*gate would be 0 m"):
        PipelineConfig().replace(
            associate={"nav_sigma_m": 0, "detection_sigma_m": 0, "heading_sigma_deg": 0}
        )
    # with a gate given, the error terms are not used to derive one
    PipelineConfig().replace(
        associate={"gate_m": 5.0, "nav_sigma_m": 0, "detection_sigma_m": 0, "heading_sigma_deg": 0}
    )


def test_python_construction_runs_the_stage_checks_too():
    with pytest.raises(ConfigError, match=r"\[evidence\] clutter_threshold = 0"):
        SECTIONS["evidence"](clutter_threshold=0)
    with pytest.raises(ConfigError, match=r"\[fuse\] rule = 'average'"):
        SECTIONS["fuse"](rule="average")


@pytest.mark.parametrize(
    ("section", "values"),
    [
        ("evidence", {"clutter_threshold": 1.0}),
        ("evidence", {"clutter_threshold": 0.01}),
        ("classify", {"cone_model": "three_parameter", "pad_px": 0, "max_steps": 1}),
        ("classify", {"pad_px": 256, "batches_per_leg": 64, "radius_margin": 10.0}),
        ("detect", {"limits": {"max_along_m": 3.0, "min_overlap": 1.0}}),
        ("detect", {"segment_params": {"data_window": [3, 1], "n_iter": 5, "beta": 2}}),
        ("detect", {"segment_params": {"class_prior": [0.1, 0.8, 0.1]}}),
        ("detect", {"prescreen_params": {"window": 7, "p": 1e-6}}),
        ("extract", {"snake_params": {"max_iter": 10, "highlight_support": False}}),
        ("preprocess", {"pixel_size_m": 0.005, "altitude": "bottom_track"}),
        ("preprocess", {"pixel_size_m": 5.0, "max_ground_range_m": 2000.0}),
        ("associate", {"nav_sigma_m": 1000.0, "p_gate": 0.5}),
        ("geo", {"layback_m": -1000.0, "heading_offset_deg": 180.0}),
        ("fuse", {"rule": "dubois_prade", "discounting": "fit", "joint_min_span_deg": 90.0}),
        ("io", {"nonfinite": "mask", "block_pings": 10_000}),
    ],
)
def test_values_the_stages_accept_are_accepted(section, values):
    config = PipelineConfig.from_dict({section: values})
    for key, value in values.items():
        assert getattr(getattr(config, section), key) == value


def test_the_stages_accept_the_tables_the_config_accepts():
    """The config's tables go to the stages' own parameter objects unchanged."""
    from mlo.classify import FLAT_CAP_DIMENSIONS, validate_classify_parameters
    from mlo.detect import SizeLimits
    from mlo.extract import SnakeParams

    table = {c: {k: list(v) for k, v in d.items()} for c, d in FLAT_CAP_DIMENSIONS.items()}
    config = PipelineConfig().replace(
        classify={"dimensions": table},
        detect={"limits": {"gap_m": 2.0}},
        extract={"snake_params": {"max_iter": 5}},
    )
    validate_classify_parameters(**config.classify.kwargs())
    assert SizeLimits(**config.detect.limits).gap_m == 2.0
    assert SnakeParams(**config.extract.snake_params)["max_iter"] == 5


def test_io_nonfinite_is_passed_to_open_xtf_and_hashed_only_when_set():
    import inspect

    from mlo.io import open_xtf

    default = PipelineConfig()
    assert inspect.signature(open_xtf).parameters["nonfinite"].default == "error"
    assert default.io.kwargs()["nonfinite"] == "error"
    masked = default.replace(io={"nonfinite": "mask"})
    assert masked.io.kwargs()["nonfinite"] == "mask"
    assert masked.section_hash("io") != default.section_hash("io")
    # at its default the new key is left out of the hash: results cached before it
    # existed are still found
    # (max_leg_bytes is never hashed: it decides whether a leg is read, not the result)
    values = {
        k: v for k, v in default.io.to_dict().items() if k not in ("nonfinite", "max_leg_bytes")
    }
    payload = json.dumps(
        {"section": "io", "values": values, "version": __version__}, sort_keys=True
    )
    assert hashlib.sha256(payload.encode()).hexdigest()[:16] == default.section_hash("io")


def test_print_config_round_trips_and_the_default_validates(capsys, tmp_path):
    assert main(["run", str(tmp_path), "--out", str(tmp_path / "o"), "--print-config"]) == 0
    text = capsys.readouterr().out
    assert PipelineConfig.from_dict(tomllib.loads(text)) == PipelineConfig()
    path = tmp_path / "printed.toml"
    path.write_text(text)
    assert PipelineConfig.from_toml(path) == PipelineConfig()


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[evidence]\nclutter_threshold = 0\n", "[evidence] clutter_threshold = 0"),
        ('[classify]\ndimensions = {cylinder = "x"}\n', "[classify] dimensions = "),
        ("[classify]\npad_px = 100000000\n", "[classify] pad_px = 100000000"),
        ("[geo]\nlayback_m = 1e30\n", "[geo] layback_m = 1e+30"),
    ],
)
def test_mlo_run_with_a_bad_config_exits_2_before_any_work(capsys, tmp_path, text, key):
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    leg = tmp_path / "legs" / "leg.xtf"  # an input that exists (never read: no work is done)
    leg.parent.mkdir()
    leg.write_bytes(b"not read")
    out = tmp_path / "out"
    code = main(["run", str(leg.parent), "--out", str(out), "--config", str(bad)])
    assert code == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"mlo run: error: {bad}: {key}"), lines[0]
    assert "Traceback" not in captured.err + captured.out
    assert not (out / "summary.json").exists()


def test_the_leg_memory_limit_is_the_readers_and_reaches_it():
    from mlo.io.budget import DEFAULT_MAX_LEG_BYTES

    assert PipelineConfig().io.max_leg_bytes == DEFAULT_MAX_LEG_BYTES
    assert PipelineConfig().io.kwargs()["max_leg_bytes"] == DEFAULT_MAX_LEG_BYTES
    config = PipelineConfig.from_dict({"io": {"max_leg_bytes": "none"}})
    assert config.io.kwargs()["max_leg_bytes"] is None
    assert config.section_hash("io") == PipelineConfig().section_hash("io")  # not a result
    with pytest.raises(ConfigError, match=r"\[io\] max_leg_bytes = 5: must be >= 1048576"):
        PipelineConfig.from_dict({"io": {"max_leg_bytes": 5}})
