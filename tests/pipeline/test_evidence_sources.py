"""Evidence sources of fusion: one class each, built from [fuse], one table to extend."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from types import MappingProxyType
from typing import ClassVar

import numpy as np
import pandas as pd
import pytest

import tests.pipeline._fake_stages as fk
from mlo import evidence as ev
from mlo.errors import ConfigError
from pipeline import fuse
from pipeline.config import PipelineConfig
from pipeline.fuse import (
    EVIDENCE_SOURCES,
    EvidenceSource,
    FusionError,
    TargetViews,
    evidence_sources,
    fuse_targets,
)
from pipeline.graph import run_survey
from pipeline.report import targets_table
from tests.pipeline.test_fuse import make_contact


@dataclass(frozen=True)
class OneViewClutter(EvidenceSource):
    """Toy source: a constant support for clutter of every target seen by one view."""

    name: ClassVar[str] = "one_view_clutter"
    options: ClassVar = MappingProxyType({"one_view_weight": "weight"})
    weight: float = 0.3

    def __post_init__(self) -> None:
        if not 0.0 <= self.weight < 1.0:
            msg = f"one_view_weight must be in [0, 1), got {self.weight!r}"
            raise FusionError(msg)

    def target_mass(self, target: TargetViews) -> np.ndarray | None:
        if len(target.contacts) != 1:
            return None
        return ev.mass_from_dict({"clutter": self.weight, "Theta": 1.0 - self.weight})

    def report(self, mass: np.ndarray) -> float:
        return float(mass[ev.bit("clutter")])


@pytest.fixture
def with_toy(monkeypatch):
    """The toy source added to the table of sources, and nowhere else."""
    table = MappingProxyType({**EVIDENCE_SOURCES, OneViewClutter.name: OneViewClutter})
    monkeypatch.setattr(fuse, "EVIDENCE_SOURCES", table)


def _views():
    single = make_contact("a-1", "a", (0.9, 0.0, 0.0), lat=56.0)
    pair = [
        make_contact("a-2", "a", (0.9, 0.0, 0.0), lat=56.1),
        make_contact("b-2", "b", (0.8, 0.0, 0.0), lat=56.1),
    ]
    return [single, *pair], [0, 1, 1], np.array([0.0, 500.0, 500.5]), np.zeros(3)


def test_a_source_added_to_the_table_reaches_the_masses_and_targets_csv(monkeypatch):
    contacts, labels, x, y = _views()
    plain = fuse_targets(contacts, labels, x, y)  # the default sources, made by fuse.py itself
    table = MappingProxyType({**EVIDENCE_SOURCES, OneViewClutter.name: OneViewClutter})
    monkeypatch.setattr(fuse, "EVIDENCE_SOURCES", table)
    kwargs = PipelineConfig().fuse.kwargs()
    assert isinstance(kwargs["sources"][-1], OneViewClutter)
    single, pair = fuse_targets(contacts, labels, x, y, **kwargs)
    toy = ev.mass_from_dict({"clutter": 0.3, "Theta": 0.7})
    expected, _ = ev.combine(plain[0].mass, toy)
    np.testing.assert_allclose(single.mass, expected, atol=1e-12)
    assert single.beliefs["clutter"] > plain[0].beliefs["clutter"]
    np.testing.assert_array_equal(pair.mass, plain[1].mass)  # two views: no such evidence
    assert single.info["evidence"] == {"one_view_clutter": 0.3}
    assert "evidence" not in pair.info
    assert single.provenance[-1]["params"]["one_view_weight"] == 0.3
    table = targets_table([single, pair])
    assert list(table.columns[-4:]) == [
        "evidence_one_view_clutter",
        "reasons",
        "first_seen",
        "last_seen",
    ]
    assert table["evidence_one_view_clutter"][0] == 0.3
    assert np.isnan(table["evidence_one_view_clutter"][1])
    assert "evidence_one_view_clutter" not in targets_table(plain).columns


def test_the_toy_source_in_a_whole_run(tmp_path, monkeypatch):
    paths = fk.survey(tmp_path, n_legs=1)  # every target seen once
    config = PipelineConfig().replace(cache={"enabled": False})
    run_survey(paths, tmp_path / "plain", config, stages=fk.FAKE_LEG_STAGES)
    table = MappingProxyType({**EVIDENCE_SOURCES, OneViewClutter.name: OneViewClutter})
    monkeypatch.setattr(fuse, "EVIDENCE_SOURCES", table)
    run_survey(paths, tmp_path / "toy", config, stages=fk.FAKE_LEG_STAGES)
    plain = pd.read_csv(tmp_path / "plain" / "targets.csv")
    toy = pd.read_csv(tmp_path / "toy" / "targets.csv")
    assert "evidence_one_view_clutter" not in plain.columns
    assert (toy["evidence_one_view_clutter"] == 0.3).all()
    assert (toy["bel_clutter"] > plain["bel_clutter"]).all()
    pd.testing.assert_frame_equal(toy[plain.columns[:3]], plain[plain.columns[:3]])  # ids, place


def test_a_bad_option_of_a_new_source_is_refused_by_its_own_check(with_toy):
    with pytest.raises(FusionError, match="one_view_weight must be in"):
        evidence_sources(one_view_weight=1.0)


def test_the_config_defaults_are_the_sources_own():
    config = PipelineConfig().fuse
    keys = set(config.valid_keys())
    for cls in EVIDENCE_SOURCES.values():
        defaults = {f.name: f.default for f in dataclasses.fields(cls)}
        for key, attr in cls.options.items():
            if key in keys:
                assert getattr(config, key) == defaults[attr], f"[fuse] {key}"
    assert config.sources() == evidence_sources()
    assert set(config.kwargs()) == {"rule", "view_sigma_m", "sources"}


def test_sources_record_what_fusion_recorded_before_they_existed():
    record = {k: v for s in evidence_sources() for k, v in s.record().items()}
    assert record == {
        "discounting": "grazing",
        "alpha_min": 0.5,
        "p_detect": 0.5,
        "false_alarm_weight": 0.7,
        "min_height_m": 0.3,
        "height_ramp_m": 0.05,
        "height_weight": 0.999,
        "seabed_weight": None,
        "view_accuracy": None,
        "truncation_ramp": [0.4, 0.7],
        "nadir_cot": 1.0,
        "truncation_floor": 0.2,
        "joint_weight": 0.9,
        "joint_ramp_m": [0.04, 0.10],
        "joint_min_span_deg": 30.0,
        "joint_round_weight": 0.9,
        "consistency": [],
        "consistency_sigma": {"cylinder": [11.8, 180.0 / np.sqrt(12.0)], "sphere": [0.224, 0.26]},
        # Added with the clutter models (vacuous without their fits: what fusion did before).
        "clutter_fit_weight": 0.99,
        "clutter_fit_ramps_m": {"torus": [-0.05, 0.0]},
    }
    (t,) = fuse_targets([make_contact("a-1", "a", (0.9, 0, 0))], [0], [0.0], [0.0])
    assert t.provenance[-1]["params"] == {
        "rule": "dempster",
        "view_sigma_m": 1.6,
        "missed_views": False,
        **record,
    }


@pytest.mark.parametrize(
    ("cls", "kwargs", "match"),
    [
        (fuse.ViewDiscount, {"discounting": "angle"}, "valid: None, \\['fit', 'grazing'"),
        (fuse.ViewDiscount, {"alpha_min": 1.5}, "alpha_min must be in"),
        (fuse.FalseAlarmViews, {"weight": 1.0}, "false_alarm_weight must be in"),
        (fuse.SeabedContext, {"weight": 1.0}, "seabed_weight must be in"),
        (fuse.GeometryAccuracy, {"table": ((1.0, 0.0), (0.9, 0.9))}, "increasing knots"),
        (fuse.Truncation, {"floor": 1.5}, "floor in"),
        (fuse.Nadir, {"cot": 0.0}, "nadir_cot must be positive"),
        (fuse.MissedViews, {"p_detect": 1.0}, "p_detect must be in"),
        (fuse.LowHeight, {"weight": 1.5}, "height_weight must be in"),
        (fuse.Consistency, {"checks": ("cone",)}, "unknown consistency check"),
        (fuse.JointFits, {"min_span_deg": 120.0}, "heading span"),
        (fuse.JointFits, {"round_weight": 1.0}, "0 <= weight < 1"),
    ],
)
def test_each_source_checks_itself(cls, kwargs, match):
    with pytest.raises(FusionError, match=match):
        cls(**kwargs)


def test_switched_off_sources_need_no_valid_parameters():
    fuse.LowHeight(min_height_m=None, weight=1.5)
    fuse.Truncation(ramp=None, floor=1.5)
    fuse.JointFits(weight=None, min_span_deg=120.0)


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"\[fuse\] nadir_cot = 0.0: nadir_cot must be positive"):
        PipelineConfig().replace(fuse={"nadir_cot": 0.0})
    with pytest.raises(ConfigError, match=r"\[fuse\] height_weight = 1.5"):
        PipelineConfig().replace(fuse={"height_weight": 1.5})


def test_unknown_options_and_non_sources_are_refused():
    with pytest.raises(FusionError, match=r"unknown fusion option.*valid: \['discounting'"):
        evidence_sources(nadir=1.0)
    c = make_contact("a-1", "a", (0.9, 0, 0))
    with pytest.raises(FusionError, match="EvidenceSource objects"):
        fuse_targets([c], [0], [0.0], [0.0], sources=[{"nadir_cot": 1.0}])


def test_no_sources_is_the_views_combined():
    a = make_contact("a-1", "a", (0.9, 0, 0))
    b = make_contact("b-1", "b", (0.0, 0.7, 0))
    (t,) = fuse_targets([a, b], [0, 0], [0.0, 0.5], [0.0, 0.0], sources=())
    expected, k = ev.combine(a.mass, b.mass)
    np.testing.assert_allclose(t.mass, expected, atol=1e-12)
    assert t.conflict == pytest.approx(k)
    assert t.provenance[-1]["params"] == {
        "rule": "dempster",
        "view_sigma_m": 1.6,
        "missed_views": False,
    }
    assert "joint_fit" not in t.info
    flagged = make_contact("c-1", "c", (0.9, 0, 0))
    flagged.mass, flagged.false_alarm = None, "too long"
    with pytest.raises(FusionError, match="no evidence source gives one"):
        fuse_targets([flagged], [0], [0.0], [0.0], sources=())


def test_public_tables_are_read_only():
    with pytest.raises(TypeError):
        fuse.DISCOUNTING["angle"] = fuse.DISCOUNTING["range"]  # type: ignore[index]
    with pytest.raises(TypeError):
        fuse.CONSISTENCY_SIGMA["sphere"] = (1.0, 2.0)  # type: ignore[index]
    with pytest.raises(TypeError):
        fuse.EVIDENCE_SOURCES["toy"] = OneViewClutter  # type: ignore[index]
    with pytest.raises(dataclasses.FrozenInstanceError):
        fuse.Nadir().cot = 2.0  # type: ignore[misc]


def _seabed_target(complexity):
    views = [make_contact(f"{leg}-1", leg, (0.8, 0.1, 0.1)) for leg in ("a", "b", "c")]
    for v in views:
        v.seabed = "rough" if complexity > 0 else "smooth"
        v.seabed_complexity = complexity
    (t,) = fuse_targets(views, [0, 0, 0], [0.0] * 3, [0.0] * 3, sources=_WITH_SEABED)
    return t


_WITH_SEABED = evidence_sources(seabed_weight=0.5)


def test_seabed_context_weakens_mine_calls_on_complex_seabed_only():
    """Three legs that see a cylinder on a rock field agree less than three on sand."""
    plain = _seabed_target(0.0)
    rough = _seabed_target(0.9)
    unknown = _seabed_target(float("nan"))
    b = {name: ev.singleton_beliefs(t.mass) for name, t in [("p", plain), ("r", rough)]}
    cyl, clutter = ev.FRAME.index("cylinder"), ev.FRAME.index("clutter")
    assert b["r"][cyl] < b["p"][cyl] and b["r"][clutter] > b["p"][clutter]
    np.testing.assert_allclose(unknown.mass, plain.mass, atol=1e-12)
    mass = fuse.seabed_context_mass(0.9, weight=0.5)
    assert mass[1 << clutter] == pytest.approx(0.45) and mass[ev.THETA] == pytest.approx(0.55)
    off = evidence_sources(seabed_weight=None)
    views = [make_contact("a-1", "a", (0.8, 0.1, 0.1))]
    views[0].seabed_complexity = 1.0
    (t,) = fuse_targets(views, [0], [0.0], [0.0], sources=off)
    (u,) = fuse_targets([make_contact("a-1", "a", (0.8, 0.1, 0.1))], [0], [0.0], [0.0])
    np.testing.assert_allclose(t.mass, u.mass, atol=1e-12)
    assert evidence_sources() == off  # off by default
