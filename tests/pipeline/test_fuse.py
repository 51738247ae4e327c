"""Tests of pipeline.fuse: fused masses, conflict, discounting, position, parameters."""

from __future__ import annotations

import numpy as np
import pytest

from mlo import evidence as ev
from mlo.contact import ClassFit, Contact, ContactGeometry
from pipeline.fuse import (
    FusionError,
    false_alarm_view_mass,
    fuse_position,
    fuse_targets,
    low_height_mass,
    missed_view_mass,
    swath_coverage,
    target_visible_height,
    view_reliability,
)


def make_contact(
    cid: str,
    leg: str,
    omegas=(0.0, 0.0, 0.0),
    *,
    mass=None,
    lat=56.0,
    lon=-3.0,
    side="starboard",
    heading=0.0,
    ground_range=25.0,
    altitude=10.0,
    params=None,
) -> Contact:
    geometry = ContactGeometry(
        altitude_m=altitude,
        range0_m=ground_range - 5.0,
        pixel_along_m=0.1,
        pixel_across_m=0.1,
        heading_deg=heading,
        side=side,
    )
    fits = {}
    for cls, w in zip(("cylinder", "sphere", "cone"), omegas, strict=True):
        fits[cls] = ClassFit(
            hausdorff_m=0.2,
            params=dict((params or {}).get(cls, {"radius_m": 0.5})),
            omega_haus=w,
            omega_par=1.0,
            omega_high=1.0,
            omega_final=w,
        )
    z = np.zeros((8, 8), dtype=bool)
    return Contact(
        contact_id=cid,
        leg_id=leg,
        side=side,
        ping=100.0,
        ground_range_m=ground_range,
        geometry=geometry,
        snippet=np.ones((8, 8), dtype=np.float32),
        highlight_mask=z,
        shadow_mask=z,
        lat=lat,
        lon=lon,
        fits=fits,
        mass=ev.mass_from_memberships(*omegas) if mass is None else mass,
    )


def test_single_view_target_keeps_its_mass():
    c = make_contact("a-1", "a", (0.9, 0.0, 0.0))
    (t,) = fuse_targets([c], [0], [10.0], [20.0])
    np.testing.assert_array_equal(t.mass, c.mass)
    assert t.conflict == 0.0
    assert t.decision == "cylinder"
    assert t.target_id == "T0001"
    assert t.contact_ids == ["a-1"]
    assert t.legs == ["a"]
    assert (t.x, t.y) == (10.0, 20.0)
    assert t.position_sigma_m == pytest.approx(np.sqrt(2) * 1.6)
    assert t.n_views == 1
    assert t.provenance[0]["stage"] == "fuse"


def test_fused_mass_is_combination_of_views():
    omegas = [(0.0, 0.9, 0.0), (0.0, 0.7, 0.2), (0.3, 0.8, 0.0)]
    cs = [make_contact(f"{leg}-1", leg, w) for leg, w in zip("abc", omegas, strict=True)]
    for rule in ev.RULES:
        (t,) = fuse_targets(cs, [0, 0, 0], [0.0, 1.0, 2.0], [0.0, 0.0, 0.0], rule=rule)
        mass, conflict = ev.combine_many([c.mass for c in cs], rule=rule)
        np.testing.assert_allclose(t.mass, mass, atol=1e-12)
        assert t.conflict == pytest.approx(conflict, abs=1e-12)
        assert t.rule == rule
        assert set(t.beliefs) == set(ev.FRAME)
        assert t.beliefs["sphere"] == pytest.approx(ev.belief(mass)[2])
        assert t.plausibilities["sphere"] == pytest.approx(ev.plausibility(mass)[2])
    (t,) = fuse_targets(cs, [0, 0, 0], [0.0, 1.0, 2.0], [0.0, 0.0, 0.0])
    assert t.decision == "sphere"
    # Agreeing views: fused belief higher than any single view's.
    assert t.beliefs["sphere"] > max(ev.singleton_beliefs(c.mass)[1] for c in cs)
    assert t.conflict > 0


def test_second_view_resolves_sphere_cone():
    cs = [make_contact("a-1", "a", (0, 1, 1)), make_contact("b-1", "b", (0, 0.4, 0.9))]
    (t,) = fuse_targets(cs, [0, 0], [0.0, 0.5], [0.0, 0.0])
    assert t.decision == "cone"
    assert t.beliefs["cone"] > ev.singleton_beliefs(cs[0].mass)[2]


def test_groups_and_ids_follow_labels():
    cs = [make_contact(f"c{i}", leg, (0.9, 0, 0)) for i, leg in enumerate("abab")]
    targets = fuse_targets(cs, [1, 0, 0, 1], [0.0, 50.0, 51.0, 1.0], [0.0, 0.0, 0.0, 0.0])
    assert [t.target_id for t in targets] == ["T0001", "T0002"]
    assert targets[0].contact_ids == ["c1", "c2"]
    assert targets[1].contact_ids == ["c0", "c3"]
    assert targets[0].x == pytest.approx(50.5)


def test_position_and_uncertainty():
    x = np.array([0.0, 2.0, 1.0, 1.0])
    y = np.array([0.0, 0.0, 1.0, -1.0])
    lat = np.array([56.0, 56.00002, 56.00001, 56.00001])
    lon = np.array([-3.0, -3.0, -3.00001, -2.99999])
    fx, fy, flat, flon, sigma = fuse_position(x, y, lat, lon, view_sigma_m=1.0)
    assert (fx, fy) == (1.0, 0.0)
    assert flat == pytest.approx(56.00001)
    assert flon == pytest.approx(-3.0)
    sample_var = 0.5 * (np.var(x, ddof=1) + np.var(y, ddof=1))
    s2 = (3 * sample_var + 1.0) / 4
    assert sigma == pytest.approx(np.sqrt(2 * s2 / 4))
    # Across the antimeridian the mean longitude is not 0.
    _, _, _, flon, _ = fuse_position(x[:2], y[:2], lat[:2], np.array([179.9999, -179.9999]))
    assert abs(abs(flon) - 180.0) < 1e-6


def test_parameters_weighted_by_belief_in_decided_class():
    strong = make_contact("a-1", "a", (0.95, 0, 0), params={"cylinder": {"radius_m": 0.5}})
    weak = make_contact("b-1", "b", (0.5, 0, 0), params={"cylinder": {"radius_m": 1.0}})
    (t,) = fuse_targets([strong, weak], [0, 0], [0.0, 0.5], [0.0, 0.0])
    assert t.decision == "cylinder"
    w = np.array([ev.singleton_beliefs(strong.mass)[0], ev.singleton_beliefs(weak.mass)[0]])
    assert t.params["radius_m"] == pytest.approx(np.average([0.5, 1.0], weights=w))
    np.testing.assert_allclose(t.info["param_weights"], w)
    assert 0.5 < t.params["radius_m"] < 0.75


def test_orientation_is_a_circular_mean_of_true_bearings():
    # Starboard on heading 0: bearing = orientation; port on heading 180:
    # bearing = 180 - orientation. Bearings 170 and 10 average to 0, not 90.
    p1 = {"cylinder": {"radius_m": 0.3, "orientation_deg": 170.0, "length_m": 2.0}}
    p2 = {"cylinder": {"radius_m": 0.3, "orientation_deg": 170.0, "length_m": 2.2}}
    a = make_contact("a-1", "a", (0.9, 0, 0), params=p1, side="starboard", heading=0.0)
    b = make_contact("b-1", "b", (0.9, 0, 0), params=p2, side="port", heading=180.0)
    (t,) = fuse_targets([a, b], [0, 0], [0.0, 0.5], [0.0, 0.0])
    assert min(t.params["orientation_deg"], 180 - t.params["orientation_deg"]) < 1e-9
    assert t.params["length_m"] == pytest.approx(2.1)


def test_clutter_target_has_no_parameters():
    cs = [make_contact("a-1", "a", (0.1, 0, 0)), make_contact("b-1", "b", (0.0, 0.05, 0))]
    (t,) = fuse_targets(cs, [0, 0], [0.0, 0.5], [0.0, 0.0])
    assert t.decision == "clutter"
    assert t.params == {}


def test_discounting_by_range():
    near = make_contact("a-1", "a", (0.9, 0, 0), ground_range=20.0)
    far = make_contact("b-1", "b", (0, 0.9, 0), ground_range=60.0)
    assert view_reliability(near, "range") == 1.0
    assert view_reliability(far, "range") == 0.5
    assert view_reliability(far, "range", alpha_min=0.2) == pytest.approx(0.2)
    (t,) = fuse_targets([near, far], [0, 0], [0.0, 0.5], [0.0, 0.0], discounting="range")
    expected, k = ev.combine(near.mass, ev.discount(far.mass, 0.5))
    np.testing.assert_allclose(t.mass, expected, atol=1e-12)
    assert t.conflict == pytest.approx(k)
    assert t.decision == "cylinder"
    assert t.info["reliability"] == [1.0, 0.5]


def test_discounting_by_grazing_fit_and_callable():
    steep = make_contact("a-1", "a", (0.9, 0, 0), ground_range=5.0, altitude=10.0)
    shallow = make_contact("b-1", "b", (0.9, 0, 0), ground_range=40.0, altitude=10.0)
    assert view_reliability(steep, "grazing") == pytest.approx(0.5)
    assert view_reliability(shallow, "grazing") == 1.0
    assert view_reliability(shallow, "fit") == pytest.approx(0.5 + 0.5 * 0.9)
    (t,) = fuse_targets([steep, shallow], [0, 0], [0.0, 0.5], [0.0, 0.0], discounting=lambda c: 0.3)
    expected, _ = ev.combine(ev.discount(steep.mass, 0.3), ev.discount(shallow.mass, 0.3))
    np.testing.assert_allclose(t.mass, expected, atol=1e-12)
    with pytest.raises(FusionError, match="not in"):
        fuse_targets([steep], [0], [0.0], [0.0], discounting=lambda c: 1.5)


def test_total_conflict_never_nan():
    a = make_contact("a-1", "a", mass=ev.mass_from_dict({"cylinder": 1.0}))
    b = make_contact("b-1", "b", mass=ev.mass_from_dict({"clutter": 1.0}))
    (t,) = fuse_targets([a, b], [0, 0], [0.0, 0.5], [0.0, 0.0])
    assert t.conflict == 1.0
    assert np.all(np.isfinite(t.mass))
    assert abs(t.mass.sum() - 1) < 1e-12
    (t,) = fuse_targets([a, b], [0, 0], [0.0, 0.5], [0.0, 0.0], rule="yager")
    np.testing.assert_array_equal(t.mass, ev.vacuous())


def test_bad_input():
    c = make_contact("a-1", "a", (0.9, 0, 0))
    with pytest.raises(FusionError, match="valid"):
        fuse_targets([c], [0], [0.0], [0.0], rule="mean")
    with pytest.raises(FusionError, match="grazing"):
        fuse_targets([c], [0], [0.0], [0.0], discounting="angle")
    with pytest.raises(FusionError, match="one entry per contact"):
        fuse_targets([c], [0, 1], [0.0], [0.0])
    c.mass = None
    with pytest.raises(FusionError, match="no mass"):
        fuse_targets([c], [0], [0.0], [0.0])
    d = make_contact("b-1", "b", (0.9, 0, 0), lat=np.nan)
    with pytest.raises(FusionError, match="georeferenced"):
        fuse_targets([d], [0], [0.0], [0.0])
    assert fuse_targets([], [], [], []) == []


def test_swath_coverage():
    # A leg running north along x = 0 from y = 0 to 100 m.
    track_y = np.linspace(0.0, 100.0, 201)
    cover = swath_coverage(
        {"a": (np.zeros_like(track_y), track_y)}, min_range_m=5.0, max_range_m=40.0
    )
    got = cover(np.array([20.0, -30.0, 2.0, 45.0, 20.0]), np.array([50.0, 10.0, 50.0, 50.0, 120.0]))
    # abeam at 20 m, abeam at 30 m port, nadir gap, beyond range, beyond the leg's end
    assert got == [{"a"}, {"a"}, set(), set(), set()]
    with pytest.raises(FusionError, match="min_range_m"):
        swath_coverage({}, min_range_m=10.0, max_range_m=5.0)


def test_missed_views_add_clutter_evidence():
    c = make_contact("a-1", "a", (0.0, 0.0, 0.8))

    def covering(x, y):
        return [{"a", "b", "c"} for _ in np.atleast_1d(x)]

    (plain,) = fuse_targets([c], [0], [0.0], [0.0])
    (t,) = fuse_targets([c], [0], [0.0], [0.0], covering_legs=covering, p_detect=0.7)
    assert plain.decision == "cone"
    assert t.info["missed_legs"] == ["b", "c"]
    expected, _ = ev.combine_many([c.mass, missed_view_mass(0.7), missed_view_mass(0.7)])
    np.testing.assert_allclose(t.mass, expected, atol=1e-12)
    assert t.decision == "clutter"
    # Seen by every covering leg: nothing added.
    d = make_contact("b-1", "b", (0.0, 0.0, 0.8))
    e = make_contact("c-1", "c", (0.0, 0.0, 0.8))
    (t,) = fuse_targets([c, d, e], [0, 0, 0], [0.0] * 3, [0.0] * 3, covering_legs=covering)
    assert t.info["missed_legs"] == []
    assert t.decision == "cone"
    np.testing.assert_allclose(missed_view_mass(0.7)[[8, 15]], [0.7, 0.3])
    with pytest.raises(FusionError, match="p_detect"):
        fuse_targets([c], [0], [0.0], [0.0], covering_legs=covering, p_detect=1.0)


def test_false_alarm_views_are_clutter_evidence():
    mine_like = make_contact("a-1", "a", (0.0, 0.0, 0.6))
    rejected = make_contact("b-1", "b", mass=None)
    rejected.mass = None
    rejected.false_alarm = "shadow larger than a mine"
    rejected.fits = {}
    (t,) = fuse_targets([mine_like, rejected], [0, 0], [0.0, 0.5], [0.0, 0.0])
    expected, _ = ev.combine(mine_like.mass, false_alarm_view_mass(0.7))
    np.testing.assert_allclose(t.mass, expected, atol=1e-12)
    assert t.decision == "clutter"
    assert t.info["view_decisions"] == ["cone", "clutter"]
    (t,) = fuse_targets(
        [mine_like, rejected], [0, 0], [0.0, 0.5], [0.0, 0.0], false_alarm_weight=0.2
    )
    assert t.decision == "cone"
    assert t.params["radius_m"] == 0.5  # parameters from the classified view only
    assert view_reliability(rejected, "fit") == 0.5
    with pytest.raises(FusionError, match="false_alarm_weight"):
        fuse_targets([rejected], [0], [0.0], [0.0], false_alarm_weight=1.0)


def _with_height(c: Contact, height_m: float) -> Contact:
    c.info = {"classify": {"initial": {"height_m": height_m}}}
    return c


def test_low_height_mass_trapezoid():
    kw = {"min_height_m": 0.3, "ramp_m": 0.1, "weight": 0.9}
    np.testing.assert_array_equal(low_height_mass(0.35, **kw), ev.vacuous())
    np.testing.assert_array_equal(low_height_mass(np.nan, **kw), ev.vacuous())
    m = low_height_mass(0.25, **kw)  # half-way down the ramp: half the weight
    assert m[ev.bit("clutter")] == pytest.approx(0.45) and m[ev.THETA] == pytest.approx(0.55)
    m = low_height_mass(0.1, **kw)
    assert m[ev.bit("clutter")] == pytest.approx(0.9) and m.sum() == pytest.approx(1.0)
    with pytest.raises(FusionError, match="height_weight"):
        low_height_mass(0.1, min_height_m=0.3, ramp_m=0.1, weight=1.0)
    with pytest.raises(FusionError, match="height_ramp_m"):
        low_height_mass(0.1, min_height_m=0.3, ramp_m=0.0, weight=0.5)


def test_target_visible_height_second_largest_of_classified_views():
    views = [_with_height(make_contact(f"v{i}", f"l{i}"), h) for i, h in enumerate((0.2, 0.6, 0.5))]
    assert target_visible_height(views) == 0.5  # one overlong shadow does not count
    assert target_visible_height(views[:1]) == 0.2
    flagged = _with_height(make_contact("f", "lf"), 2.0)
    flagged.mass, flagged.false_alarm = None, "shadow too long"
    assert target_visible_height([*views[:1], flagged]) == 0.2
    assert np.isnan(target_visible_height([make_contact("x", "lx")]))


def test_low_target_becomes_clutter_and_tall_one_keeps_its_class():
    cone = (0.0, 0.9, 0.95)
    low = [_with_height(make_contact(f"a{i}", f"l{i}", cone), 0.15) for i in range(3)]
    tall = [_with_height(make_contact(f"b{i}", f"l{i}", cone), 0.6) for i in range(3)]
    x = np.zeros(6)
    t_low, t_tall = fuse_targets([*low, *tall], [0, 0, 0, 1, 1, 1], x, x)
    assert t_low.decision == "clutter" and t_low.info["visible_height_m"] == 0.15
    assert t_tall.decision == "cone"
    (paper,) = fuse_targets(low, [0, 0, 0], x[:3], x[:3], min_height_m=None)
    assert paper.decision == "cone"
    with pytest.raises(FusionError, match="height_weight"):
        fuse_targets(low, [0, 0, 0], x[:3], x[:3], height_weight=1.5)
