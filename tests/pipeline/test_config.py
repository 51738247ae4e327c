"""PipelineConfig: defaults, TOML reading, validation messages, hashes."""

from __future__ import annotations

import dataclasses
import tomllib

import pytest

from mlo.errors import ConfigError, MLOError
from pipeline.config import SECTIONS, STAGE_DEPENDS, PipelineConfig


def test_defaults_are_valid_and_every_section_is_present():
    config = PipelineConfig()
    d = config.to_dict()
    assert list(d) == list(SECTIONS)
    for name in (
        "io",
        "preprocess",
        "detect",
        "extract",
        "classify",
        "evidence",
        "associate",
        "fuse",
        "report",
    ):
        assert name in d
    assert d["evidence"]["clutter_threshold"] == 0.18
    assert d["fuse"]["rule"] == "dempster"


def test_from_toml_reads_values(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(
        '[preprocess]\npixel_size_m = 0.1\n[fuse]\nrule = "yager"\n'
        "[classify]\nbatches_per_leg = 3\n"
    )
    config = PipelineConfig.from_toml(path)
    assert config.preprocess.pixel_size_m == 0.1
    assert config.fuse.rule == "yager"
    assert config.classify.batches_per_leg == 3
    # untouched keys keep their defaults
    assert config.io.block_pings == 1000


def test_int_is_accepted_where_a_float_is_expected(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[associate]\ngate_m = 4\n")
    assert PipelineConfig.from_toml(path).associate.gate_m == 4


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[detector]\nx = 1\n", "valid sections: ['io', 'preprocess'"),
        ("[fuse]\nrul = 'x'\n", "valid keys: ['rule', 'discounting', 'alpha_min'"),
        ("[fuse]\ndiscounting = 'weight'\n", "valid: None, ['fit', 'grazing', 'range']"),
        ("[fuse]\nrule = 'average'\n", "valid: ['dempster', 'yager', 'dubois_prade']"),
        ("[io]\nblock_pings = 1.5\n", "must be an integer"),
        ("[io]\nblock_pings = true\n", "must be an integer"),
        ("[io]\nblock_pings = 0\n", "must be >= 1"),
        ("[associate]\ngate_m = 'far'\n", "must be a number"),
        ("[associate]\ngate_m = -1.0\n", "must be > 0.0"),
        ("[associate]\ngate_m = nan\n", "must be finite"),
        ("[cache]\nenabled = 1\n", "must be a boolean"),
        ("io = 3\n", "[io] must be a table"),
        ("[io\n", "not valid TOML"),
    ],
)
def test_bad_files_are_refused_with_a_helpful_message(tmp_path, text, expected):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        PipelineConfig.from_toml(path)
    assert expected in str(info.value)
    assert str(path) in str(info.value)
    assert isinstance(info.value, MLOError)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        PipelineConfig.from_toml(tmp_path / "absent.toml")


def test_python_construction_is_validated_too():
    with pytest.raises(ConfigError, match="clutter_threshold"):
        SECTIONS["evidence"](clutter_threshold=1.5)
    with pytest.raises(ConfigError, match="must be a FuseConfig"):
        PipelineConfig(fuse={"rule": "dempster"})


def test_to_toml_round_trips():
    config = PipelineConfig().replace(
        fuse={"rule": "dubois_prade"}, preprocess={"pixel_size_m": 0.2}
    )
    again = PipelineConfig.from_dict(tomllib.loads(config.to_toml()))
    assert again == config


def test_to_toml_prints_every_key_nulls_as_comments():
    text = PipelineConfig().to_toml()
    for name, values in PipelineConfig().to_dict().items():
        section = text.split(f"[{name}]\n", 1)[1].split("\n\n", 1)[0]
        for key, value in values.items():
            if value is None:
                assert f'# {key} = "none"  (none: the stage\'s own default)' in section
            else:
                assert f"\n{key} = " in f"\n{section}"
    assert PipelineConfig.from_dict(tomllib.loads(text)) == PipelineConfig()


def test_none_turns_off_a_key_with_a_default(tmp_path):
    # TOML has no null: "none" is None for a key that admits None, and to_toml writes it.
    path = tmp_path / "c.toml"
    path.write_text('[fuse]\ndiscounting = "none"\nnadir_cot = "none"\nmin_height_m = "none"\n')
    config = PipelineConfig.from_toml(path)
    assert config.fuse.discounting is None and config.fuse.nadir_cot is None
    assert config.fuse.min_height_m is None
    assert PipelineConfig().fuse.discounting == "grazing"
    text = config.to_toml()
    assert 'discounting = "none"' in text and 'nadir_cot = "none"' in text
    assert PipelineConfig.from_dict(tomllib.loads(text)) == config
    # a key whose default is None is a comment in the text; "none" is refused where not valid
    default_text = PipelineConfig().to_toml()
    assert "coverage_max_range_m" not in tomllib.loads(default_text)["fuse"]
    assert '# coverage_max_range_m = "none"  (none: ' in default_text
    path.write_text('[fuse]\nrule = "none"\n')
    with pytest.raises(ConfigError, match="unknown combination rule 'none'"):
        PipelineConfig.from_toml(path)


def test_kwargs_leave_out_pipeline_only_fields():
    config = PipelineConfig()
    assert "batches_per_leg" not in config.classify.kwargs()
    assert "batches_per_leg" in config.classify.to_dict()
    assert config.evidence.kwargs() == {"clutter_threshold": 0.18}


def test_section_hash_is_stable_and_changes_with_values():
    a, b = PipelineConfig(), PipelineConfig()
    for name in SECTIONS:
        assert a.section_hash(name) == b.section_hash(name)
        assert len(a.section_hash(name)) == 16
    changed = a.replace(classify={"classify_false_alarms": True})
    assert changed.section_hash("classify") != a.section_hash("classify")
    assert changed.section_hash("detect") == a.section_hash("detect")
    # how the work is spread is not part of the hash
    spread = a.replace(classify={"batches_per_leg": 1})
    assert spread.section_hash("classify") == a.section_hash("classify")


def test_stage_hash_changes_exactly_for_dependent_stages():
    base = PipelineConfig()
    # a classification change keeps the detections and the georeferencing
    c = base.replace(evidence={"clutter_threshold": 0.3})
    assert c.stage_hash("contacts") == base.stage_hash("contacts")
    assert c.stage_hash("georef") == base.stage_hash("georef")
    assert c.stage_hash("classify") != base.stage_hash("classify")
    # a preprocessing change invalidates every cached stage
    p = base.replace(preprocess={"pixel_size_m": 0.25})
    for stage in STAGE_DEPENDS:
        assert p.stage_hash(stage) != base.stage_hash(stage)
    # a fusion change invalidates none of them (fusion is not cached)
    f = base.replace(fuse={"rule": "yager"})
    for stage in STAGE_DEPENDS:
        assert f.stage_hash(stage) == base.stage_hash(stage)


def test_unknown_stage_and_section_names():
    with pytest.raises(ConfigError, match="valid stages"):
        PipelineConfig().stage_hash("fuse")
    with pytest.raises(ConfigError, match="valid sections"):
        PipelineConfig().section_hash("nope")
    with pytest.raises(ConfigError, match="valid sections"):
        PipelineConfig().replace(nope={})


def test_sections_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        PipelineConfig().fuse.rule = "yager"  # type: ignore[misc]


def _stage_functions():
    from mlo.classify import classify_contact
    from mlo.detect import detect
    from mlo.extract import extract
    from mlo.extract.cfar import apply_cfar
    from mlo.geo import Georeferencer
    from mlo.io import open_xtf
    from mlo.preprocess import preprocess
    from pipeline.associate import association_gate
    from pipeline.fuse import fuse_targets

    return {
        "io": [open_xtf],
        "preprocess": [preprocess],
        "detect": [detect, apply_cfar],  # find_contacts passes the CFAR keys to apply_cfar
        "extract": [extract],
        "classify": [classify_contact],
        "evidence": [classify_contact],
        "geo": [Georeferencer.__init__],
        "associate": [association_gate],
        "fuse": [fuse_targets],
    }


#: Config keys that are not a keyword of the stage function but of the pipeline's
#: own call of it (converted or combined there).
_PIPELINE_KEYS = {("associate", "gate_m")}


def test_section_defaults_are_the_stage_functions_own():
    """Every stage keyword in the config exists in its function, with the same default."""
    import inspect

    config = PipelineConfig()
    for name, functions in _stage_functions().items():
        params = {}
        for fn in functions:
            params.update(inspect.signature(fn).parameters)
        section = getattr(config, name)
        passed = section.kwargs()
        for f in dataclasses.fields(section):
            key = f.name
            if f.metadata.get("pipeline", False) or (name, key) in _PIPELINE_KEYS:
                continue
            assert key in params, f"[{name}] {key} is not a keyword of {functions}"
            assert params[key].kind is inspect.Parameter.KEYWORD_ONLY, f"[{name}] {key}"
            if f.metadata.get("omit_none", False):
                assert key not in passed  # unset: the function's own default applies
            else:
                value = passed[key]
                assert params[key].default == value, f"[{name}] {key}: {value} != default"


def test_overrides_are_passed_only_when_set():
    from mlo.classify import FLAT_CAP_DIMENSIONS

    table = {c: {k: list(v) for k, v in d.items()} for c, d in FLAT_CAP_DIMENSIONS.items()}
    config = PipelineConfig().replace(classify={"max_steps": 6, "dimensions": table})
    assert config.classify.kwargs() == {"max_steps": 6, "dimensions": table}
    assert "haus_sigma_m" not in config.classify.kwargs()
    assert "haus_sigma_m" not in tomllib.loads(PipelineConfig().to_toml())["classify"]
