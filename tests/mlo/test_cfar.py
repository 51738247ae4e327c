"""mlo.extract.cfar: thresholds from each leg's own candidates, per seabed class."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import norm

from mlo.contact import Contact, ContactGeometry
from mlo.extract.cfar import apply_cfar, evidence_thresholds, validate_cfar_params

GEOM = ContactGeometry(8.0, 5.0, 0.1, 0.1, 0.0, "port")


def _contact(i: int, llr: float, seabed: str = "", reasons=("evidence",)) -> Contact:
    z = np.zeros((4, 4))
    passed = llr >= -5.5 and set(reasons) <= {"evidence"}
    return Contact(
        contact_id=f"c{i}",
        leg_id="leg",
        side="port",
        ping=float(i),
        ground_range_m=10.0,
        geometry=GEOM,
        snippet=z,
        highlight_mask=z.astype(bool),
        shadow_mask=z.astype(bool),
        false_alarm=None if passed else "flagged",
        info={"extract": {"sizes": {"reasons": [] if passed else list(reasons)}}},
        mine_log_lr=float(llr),
        seabed=seabed,
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_texture_law_lets_through_about_the_rate_asked(seed):
    rng = np.random.default_rng(seed)
    n, area, rate = 4000, 1.0, 100.0  # 4,000 texture candidates on 1 km2, 100 allowed
    x = rng.normal(-2.0, 3.0, n)
    th = evidence_thresholds(x, [""] * n, {"": area}, floor=-5.5, rate_per_km2={"": rate})[""]
    assert th["adaptive"]
    expected = -2.0 + 3.0 * norm.ppf(1 - rate * area / n)
    assert th["threshold"] == pytest.approx(expected, abs=0.35)
    assert 60 <= np.count_nonzero(x >= th["threshold"]) <= 150


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_dense_minefield_does_not_raise_its_own_threshold(seed):
    """A third of the candidates are mines far above the texture: the law is the texture's."""
    rng = np.random.default_rng(seed)
    texture = rng.normal(-12.0, 4.0, 400)
    mines = rng.normal(12.0, 5.0, 200)
    x = np.concatenate([texture, mines])
    th = evidence_thresholds(x, [""] * x.size, {"": 1.0}, floor=-5.5, rate_per_km2={"": 20.0})[""]
    assert th["median"] == pytest.approx(-12.0, abs=1.5)
    assert th["scale"] == pytest.approx(4.0, rel=0.35)
    assert np.mean(mines >= th["threshold"]) > 0.95


def test_plain_seabed_keeps_the_floor():
    x = np.array([-20.0, -15.0, 3.0, 10.0])  # four candidates: too few to fit
    th = evidence_thresholds(x, [""] * 4, {"": 0.01}, floor=-5.5, rate_per_km2={"": 300.0})[""]
    assert not th["adaptive"] and th["threshold"] == -5.5
    many = np.linspace(-30, -10, 50)  # under r * A candidates: none to cut
    th = evidence_thresholds(many, [""] * 50, {"": 1.0}, floor=-5.5, rate_per_km2={"": 300.0})[""]
    assert not th["adaptive"]


def test_each_seabed_class_has_its_own_threshold_and_rate():
    rng = np.random.default_rng(5)
    rough = [_contact(i, v, "rough") for i, v in enumerate(rng.normal(5.0, 4.0, 300))]
    smooth = [_contact(1000 + i, v, "smooth") for i, v in enumerate(rng.normal(-12, 3, 20))]
    smooth.append(_contact(2000, 2.0, "smooth"))  # a faint mine on sand
    record = apply_cfar(
        rough + smooth,
        {"rough": 0.1, "smooth": 0.5},
        floor=-5.5,
        false_alarms_per_km2=300.0,
        false_alarms_by_seabed={"rough": 50.0},
    )
    th = record["thresholds"]
    assert th["rough"]["adaptive"] and th["rough"]["rate_per_km2"] == 50.0
    assert not th["smooth"]["adaptive"]
    assert smooth[-1].false_alarm is None  # plain seabed keeps its faint mine
    passed = [c for c in rough if c.false_alarm is None]
    assert 0 < len(passed) <= 15  # about 50 / km2 x 0.1 km2 = 5 allowed
    assert record["flagged"]["rough"] > 100
    flagged = next(c for c in rough if c.false_alarm and "threshold" in c.false_alarm)
    assert "rough seabed" in flagged.false_alarm
    assert "50 false alarms per km2" in flagged.false_alarm


def test_contacts_flagged_for_size_are_not_the_population():
    big = [_contact(i, 30.0, reasons=("along",)) for i in range(100)]
    record = apply_cfar(big, {"": 0.01}, floor=-5.5)
    assert record["thresholds"] == {} and all(c.false_alarm == "flagged" for c in big)


def test_off_keeps_everything():
    rng = np.random.default_rng(1)
    cs = [_contact(i, v) for i, v in enumerate(rng.normal(0, 4, 500))]
    before = [c.false_alarm for c in cs]
    apply_cfar(cs, {"": 0.001}, floor=-5.5, false_alarms_per_km2=None)
    assert [c.false_alarm for c in cs] == before


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"false_alarms_per_km2": 0.0}, "false_alarms_per_km2"),
        ({"false_alarms_per_km2": "many"}, "false_alarms_per_km2"),
        ({"false_alarms_by_seabed": {"rough": -1}}, "rough"),
        ({"false_alarms_by_seabed": {3: 10.0}}, "seabed class names"),
        ({"cfar_min_population": 2}, "cfar_min_population"),
        ({"cfar_min_population": True}, "cfar_min_population"),
    ],
)
def test_bad_parameters_are_named(kw, match):
    with pytest.raises(ValueError, match=match):
        validate_cfar_params(**kw)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_bound_on_objects_holds_a_heavy_tailed_texture_to_its_rate(seed):
    """Rock texture's log-LRs are heavy tailed: the normal law lets far more through."""
    rng = np.random.default_rng(seed)
    x = -8.0 + 1.5 * rng.standard_t(2.0, 600)  # 600 texture candidates on 0.01 km2
    kw = {"floor": -5.5, "rate_per_km2": {"": 300.0}}
    loose = evidence_thresholds(x, [""] * 600, {"": 0.01}, **kw)[""]
    bound = evidence_thresholds(x, [""] * 600, {"": 0.01}, max_objects_per_km2=500.0, **kw)[""]
    n_loose = np.count_nonzero(x >= loose["threshold"])
    n_bound = np.count_nonzero(x >= bound["threshold"])
    assert n_bound <= 300 * 0.01 + 500 * 0.01 + 1 < n_loose
