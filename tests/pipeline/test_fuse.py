"""Tests of pipeline.fuse: fused masses, conflict, discounting, position, parameters."""

from __future__ import annotations

import numpy as np
import pytest

from mlo import evidence as ev
from mlo.contact import ClassFit, Contact, ContactGeometry
from pipeline.fuse import (
    CONSISTENCY_SIGMA,
    VIEW_ACCURACY_BY_COT,
    FusionError,
    consistency_mass,
    discount_mine_class,
    evidence_sources,
    false_alarm_view_mass,
    fuse_position,
    fuse_targets,
    geometry_reliability,
    low_height_mass,
    missed_view_mass,
    swath_coverage,
    target_visible_height,
    truncation_reliability,
    view_reliability,
)


def fuse(
    contacts, labels, x, y, *, rule="dempster", view_sigma_m=1.6, covering_legs=None, **options
):
    """:func:`fuse_targets` with the evidence sources of ``options`` (:func:`evidence_sources`)."""
    return fuse_targets(
        contacts,
        labels,
        x,
        y,
        sources=evidence_sources(**options),
        rule=rule,
        view_sigma_m=view_sigma_m,
        covering_legs=covering_legs,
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
    ground_range=30.0,  # cot(grazing) 3: grazing reliability 1 (the default discounting)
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
    (t,) = fuse([c], [0], [10.0], [20.0])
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
        (t,) = fuse(cs, [0, 0, 0], [0.0, 1.0, 2.0], [0.0, 0.0, 0.0], rule=rule)
        mass, conflict = ev.combine_many([c.mass for c in cs], rule=rule)
        np.testing.assert_allclose(t.mass, mass, atol=1e-12)
        assert t.conflict == pytest.approx(conflict, abs=1e-12)
        assert t.rule == rule
        assert set(t.beliefs) == set(ev.FRAME)
        assert t.beliefs["sphere"] == pytest.approx(ev.belief(mass)[2])
        assert t.plausibilities["sphere"] == pytest.approx(ev.plausibility(mass)[2])
    (t,) = fuse(cs, [0, 0, 0], [0.0, 1.0, 2.0], [0.0, 0.0, 0.0])
    assert t.decision == "sphere"
    # Agreeing views: fused belief higher than any single view's.
    assert t.beliefs["sphere"] > max(ev.singleton_beliefs(c.mass)[1] for c in cs)
    assert t.conflict > 0


def test_second_view_resolves_sphere_cone():
    cs = [make_contact("a-1", "a", (0, 1, 1)), make_contact("b-1", "b", (0, 0.4, 0.9))]
    (t,) = fuse(cs, [0, 0], [0.0, 0.5], [0.0, 0.0])
    assert t.decision == "cone"
    assert t.beliefs["cone"] > ev.singleton_beliefs(cs[0].mass)[2]


def test_groups_and_ids_follow_labels():
    cs = [make_contact(f"c{i}", leg, (0.9, 0, 0)) for i, leg in enumerate("abab")]
    targets = fuse(cs, [1, 0, 0, 1], [0.0, 50.0, 51.0, 1.0], [0.0, 0.0, 0.0, 0.0])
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
    (t,) = fuse([strong, weak], [0, 0], [0.0, 0.5], [0.0, 0.0])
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
    (t,) = fuse([a, b], [0, 0], [0.0, 0.5], [0.0, 0.0])
    assert min(t.params["orientation_deg"], 180 - t.params["orientation_deg"]) < 1e-9
    assert t.params["length_m"] == pytest.approx(2.1)


def test_clutter_target_has_no_parameters():
    cs = [make_contact("a-1", "a", (0.1, 0, 0)), make_contact("b-1", "b", (0.0, 0.05, 0))]
    (t,) = fuse(cs, [0, 0], [0.0, 0.5], [0.0, 0.0])
    assert t.decision == "clutter"
    assert t.params == {}


def test_discounting_by_range():
    near = make_contact("a-1", "a", (0.9, 0, 0), ground_range=20.0)
    far = make_contact("b-1", "b", (0, 0.9, 0), ground_range=60.0)
    assert view_reliability(near, "range") == 1.0
    assert view_reliability(far, "range") == 0.5
    assert view_reliability(far, "range", alpha_min=0.2) == pytest.approx(0.2)
    (t,) = fuse(
        [near, far], [0, 0], [0.0, 0.5], [0.0, 0.0], discounting="range", view_accuracy=None
    )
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
    (t,) = fuse(
        [steep, shallow],
        [0, 0],
        [0.0, 0.5],
        [0.0, 0.0],
        discounting=lambda c: 0.3,
        view_accuracy=None,
        nadir_cot=None,
    )
    expected, _ = ev.combine(ev.discount(steep.mass, 0.3), ev.discount(shallow.mass, 0.3))
    np.testing.assert_allclose(t.mass, expected, atol=1e-12)
    with pytest.raises(FusionError, match="not in"):
        fuse([steep], [0], [0.0], [0.0], discounting=lambda c: 1.5)


def test_total_conflict_never_nan():
    a = make_contact("a-1", "a", mass=ev.mass_from_dict({"cylinder": 1.0}))
    b = make_contact("b-1", "b", mass=ev.mass_from_dict({"clutter": 1.0}))
    (t,) = fuse([a, b], [0, 0], [0.0, 0.5], [0.0, 0.0])
    assert t.conflict == 1.0
    assert np.all(np.isfinite(t.mass))
    assert abs(t.mass.sum() - 1) < 1e-12
    (t,) = fuse([a, b], [0, 0], [0.0, 0.5], [0.0, 0.0], rule="yager")
    np.testing.assert_array_equal(t.mass, ev.vacuous())


def test_bad_input():
    c = make_contact("a-1", "a", (0.9, 0, 0))
    with pytest.raises(FusionError, match="valid"):
        fuse([c], [0], [0.0], [0.0], rule="mean")
    with pytest.raises(FusionError, match="grazing"):
        fuse([c], [0], [0.0], [0.0], discounting="angle")
    with pytest.raises(FusionError, match="one entry per contact"):
        fuse([c], [0, 1], [0.0], [0.0])
    c.mass = None
    with pytest.raises(FusionError, match="no mass"):
        fuse([c], [0], [0.0], [0.0])
    d = make_contact("b-1", "b", (0.9, 0, 0), lat=np.nan)
    with pytest.raises(FusionError, match="georeferenced"):
        fuse([d], [0], [0.0], [0.0])
    assert fuse([], [], [], []) == []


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

    (plain,) = fuse([c], [0], [0.0], [0.0])
    (t,) = fuse([c], [0], [0.0], [0.0], covering_legs=covering, p_detect=0.7)
    assert plain.decision == "cone"
    assert t.info["missed_legs"] == ["b", "c"]
    expected, _ = ev.combine_many([c.mass, missed_view_mass(0.7), missed_view_mass(0.7)])
    np.testing.assert_allclose(t.mass, expected, atol=1e-12)
    assert t.decision == "clutter"
    # Seen by every covering leg: nothing added.
    d = make_contact("b-1", "b", (0.0, 0.0, 0.8))
    e = make_contact("c-1", "c", (0.0, 0.0, 0.8))
    (t,) = fuse([c, d, e], [0, 0, 0], [0.0] * 3, [0.0] * 3, covering_legs=covering)
    assert t.info["missed_legs"] == []
    assert t.decision == "cone"
    np.testing.assert_allclose(missed_view_mass(0.7)[[8, 15]], [0.7, 0.3])
    with pytest.raises(FusionError, match="p_detect"):
        fuse([c], [0], [0.0], [0.0], covering_legs=covering, p_detect=1.0)


def test_false_alarm_views_are_clutter_evidence():
    mine_like = make_contact("a-1", "a", (0.0, 0.0, 0.6))
    rejected = make_contact("b-1", "b", mass=None)
    rejected.mass = None
    rejected.false_alarm = "shadow larger than a mine"
    rejected.fits = {}
    (t,) = fuse([mine_like, rejected], [0, 0], [0.0, 0.5], [0.0, 0.0])
    expected, _ = ev.combine(mine_like.mass, false_alarm_view_mass(0.7))
    np.testing.assert_allclose(t.mass, expected, atol=1e-12)
    assert t.decision == "clutter"
    assert t.info["view_decisions"] == ["cone", "clutter"]
    (t,) = fuse([mine_like, rejected], [0, 0], [0.0, 0.5], [0.0, 0.0], false_alarm_weight=0.2)
    assert t.decision == "cone"
    assert t.params["radius_m"] == 0.5  # parameters from the classified view only
    assert view_reliability(rejected, "fit") == 0.5
    with pytest.raises(FusionError, match="false_alarm_weight"):
        fuse([rejected], [0], [0.0], [0.0], false_alarm_weight=1.0)


def _with_height(c: Contact, height_m: float) -> Contact:
    from mlo.classify import InitialEstimates

    nan = float("nan")
    c.estimates = InitialEstimates(nan, nan, nan, nan, nan, nan, nan, height_m, nan, nan)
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
    t_low, t_tall = fuse([*low, *tall], [0, 0, 0, 1, 1, 1], x, x)
    assert t_low.decision == "clutter" and t_low.info["visible_height_m"] == 0.15
    assert t_tall.decision == "cone"
    (paper,) = fuse(low, [0, 0, 0], x[:3], x[:3], min_height_m=None)
    assert paper.decision == "cone"
    with pytest.raises(FusionError, match="height_weight"):
        fuse(low, [0, 0, 0], x[:3], x[:3], height_weight=1.5)


# ------------------------------------------------ geometry reliability and consistency


def test_geometry_reliability_from_measured_accuracy():
    # alpha = (3 a - 1) / (3 a_best - 1) with a interpolated in cot = range / altitude
    best = make_contact("a", "a", ground_range=26.25, altitude=10.0)
    assert geometry_reliability(best) == pytest.approx(1.0)
    far = make_contact("b", "b", ground_range=70.0, altitude=10.0)
    assert geometry_reliability(far) == pytest.approx((3 * 0.45 - 1) / (3 * 0.9 - 1))
    beyond = make_contact("c", "c", ground_range=95.0, altitude=10.0)
    assert geometry_reliability(beyond) == geometry_reliability(far)  # constant past the end
    mid = make_contact("d", "d", ground_range=8.125, altitude=10.0)  # cot halfway 0.5 .. 1.125
    a = 0.5 * (0.53 + 0.75)
    assert geometry_reliability(mid) == pytest.approx((3 * a - 1) / 1.7)
    # two classes: a guess is right half the time
    # two classes: a guess is right half the time, so a = 0.45 means no reliability
    assert geometry_reliability(far, n_classes=2) == 0.0  # clipped, not negative
    for bad in (((1.0, 0.5), (0.8, 0.9)), ((1.0, 2.0), (0.8, 1.2)), ((1.0,), (0.8, 0.9))):
        with pytest.raises(FusionError, match="accuracy must be"):
            geometry_reliability(best, bad)
    assert VIEW_ACCURACY_BY_COT[1][3] == max(VIEW_ACCURACY_BY_COT[1])


def test_views_are_discounted_by_their_geometry():
    near = make_contact("a-1", "a", (0.9, 0, 0), ground_range=26.25)
    far = make_contact("b-1", "b", (0, 0.9, 0), ground_range=70.0)
    alpha = geometry_reliability(far)
    table = VIEW_ACCURACY_BY_COT
    (t,) = fuse([near, far], [0, 0], [0.0, 0.5], [0.0, 0.0], discounting=None, view_accuracy=table)
    expected, _ = ev.combine(near.mass, ev.discount(far.mass, alpha))
    np.testing.assert_allclose(t.mass, expected, atol=1e-12)
    assert t.info["reliability"] == pytest.approx([1.0, alpha])
    # on top of a named discounting; a flagged view keeps its own evidence
    flagged = make_contact("c-1", "c", ground_range=70.0)
    flagged.mass, flagged.false_alarm = None, "shadow too long"
    (t,) = fuse(
        [far, flagged], [0, 0], [0.0, 0.5], [0.0, 0.0], discounting="range", view_accuracy=table
    )
    assert t.info["reliability"] == pytest.approx([0.5 * alpha, 0.5])
    # off by default (the default grazing discount trusts both views fully)
    (t,) = fuse([near, far], [0, 0], [0.0, 0.5], [0.0, 0.0], discounting=None)
    np.testing.assert_allclose(t.mass, ev.combine(near.mass, far.mass)[0], atol=1e-12)
    with pytest.raises(FusionError, match="accuracy must be"):
        fuse([near], [0], [0.0], [0.0], view_accuracy=((1.0, 0.0), (0.9, 0.9)))


def _sphere_radius(contact, radius):
    contact.fits["sphere"].params["radius_m"] = radius
    return contact


def test_sphere_radius_disagreement_is_evidence_against_sphere():
    s_in, s_out = CONSISTENCY_SIGMA["sphere"]
    views = [_sphere_radius(make_contact(f"v{i}", f"l{i}"), r) for i, r in enumerate((0.3, 1.0))]
    m = consistency_mass(views, ["sphere", "cone"])
    # deviations +-0.35 about the mean, one degree of freedom
    log_ratio = np.log(s_out / s_in) - 0.5 * 2 * 0.35**2 * (s_in**-2 - s_out**-2)
    against = 1 - np.exp(log_ratio)
    assert against == pytest.approx(0.3814, abs=1e-4)
    expected = ev.mass_from_dict({("cylinder", "cone", "clutter"): against, "Theta": 1 - against})
    np.testing.assert_allclose(m, expected, atol=1e-12)
    # agreeing radii, a single view, or views calling cylinder/clutter: no evidence
    same = [_sphere_radius(make_contact(f"w{i}", f"l{i}"), r) for i, r in enumerate((0.5, 0.52))]
    np.testing.assert_array_equal(consistency_mass(same, ["sphere", "sphere"]), ev.vacuous())
    np.testing.assert_array_equal(consistency_mass(views[:1], ["sphere"]), ev.vacuous())
    np.testing.assert_array_equal(consistency_mass(views, ["cylinder", "clutter"]), ev.vacuous())


def test_cylinder_axis_check_uses_true_bearings():
    # headings 0 and 90 deg, both starboard, same snippet orientation: axes 90 deg apart
    a = make_contact("a-1", "a", heading=0.0, params={"cylinder": {"orientation_deg": 0.0}})
    b = make_contact("b-1", "b", heading=90.0, params={"cylinder": {"orientation_deg": 0.0}})
    m = consistency_mass([a, b], ["cylinder", "cylinder"], checks=("cylinder",))
    assert m[ev.THETA - ev.bit("cylinder")] > 0.99
    # axes 179 and 1 deg agree (axial wrap-around): no evidence
    c = make_contact("c-1", "c", heading=0.0, params={"cylinder": {"orientation_deg": 0.0}})
    d = make_contact("d-1", "d", heading=2.0, params={"cylinder": {"orientation_deg": 0.0}})
    e = make_contact("e-1", "e", heading=358.0, params={"cylinder": {"orientation_deg": 0.0}})
    m = consistency_mass([d, e, c], ["cylinder"] * 3, checks=("cylinder",))
    np.testing.assert_array_equal(m, ev.vacuous())
    # the default checks only the sphere radius
    np.testing.assert_array_equal(consistency_mass([a, b], ["cylinder", "cylinder"]), ev.vacuous())
    with pytest.raises(FusionError, match="unknown consistency check"):
        consistency_mass([a, b], ["cylinder", "cylinder"], checks=("box",))
    with pytest.raises(FusionError, match="two positive numbers"):
        consistency_mass([a, b], ["cone", "cone"], sigma={"sphere": (0.2, -1.0)})


def test_inconsistent_sphere_fits_make_a_round_target_a_cone():
    omegas = (0.0, 0.9, 0.6)  # each view: sphere, with a fair cone fit
    views = [
        _sphere_radius(make_contact(f"v{i}", f"l{i}", omegas), r)
        for i, r in enumerate((0.3, 1.2, 0.75))
    ]
    agreeing = [
        _sphere_radius(make_contact(f"w{i}", f"l{i}", omegas), r)
        for i, r in enumerate((0.5, 0.55, 0.52))
    ]
    x = np.zeros(3)
    check = ("sphere",)
    (sphere,) = fuse(agreeing, [0, 0, 0], x, x, consistency=check)
    assert sphere.decision == "sphere"
    assert all(ev.decide(v.mass) == "sphere" for v in views)
    (plain,) = fuse(views, [0, 0, 0], x, x)  # off by default
    (checked,) = fuse(views, [0, 0, 0], x, x, consistency=check)
    assert plain.decision == "sphere"
    assert checked.decision == "cone"
    agreement = consistency_mass(views, ["sphere"] * 3)
    expected, _ = ev.combine_many([*(v.mass for v in views), agreement])
    np.testing.assert_allclose(checked.mass, expected, atol=1e-12)
    assert checked.provenance[0]["params"]["consistency"] == ["sphere"]


def test_truncation_reliability_from_height_ratio():
    # object height = second largest view height = 0.9 m
    heights = (1.0, 0.9, 0.2, 0.495)
    views = [_with_height(make_contact(f"v{i}", f"l{i}"), h) for i, h in enumerate(heights)]
    alpha = truncation_reliability(views)
    # ratios 1.11, 1, 0.22 (below the ramp), 0.55 (halfway up 0.4 .. 0.7)
    np.testing.assert_allclose(alpha, [1.0, 1.0, 0.2, 0.2 + 0.8 * 0.5])
    np.testing.assert_allclose(truncation_reliability(views, floor=0.0), [1, 1, 0, 0.5])
    flagged = _with_height(make_contact("f", "lf"), 0.1)
    flagged.mass, flagged.false_alarm = None, "shadow too long"
    assert truncation_reliability([*views[:2], flagged])[2] == 1.0  # no estimate of its own
    assert np.all(truncation_reliability([make_contact("x", "lx")]) == 1.0)
    with pytest.raises(FusionError, match="ramp"):
        truncation_reliability(views, ramp=(0.7, 0.4))
    with pytest.raises(FusionError, match="floor"):
        fuse(views, [0] * 4, np.zeros(4), np.zeros(4), truncation_floor=1.5)


def test_truncated_far_view_no_longer_outvotes_full_ones():
    # two views of a sphere with full shadows, one far view with a truncated
    # shadow that fits a cylinder strongly and rules the sphere out: their
    # conflict leaves clutter on top unless the truncated view is discounted
    full = [_with_height(make_contact(f"s{i}", f"l{i}", (0.0, 0.5, 0.0)), 0.8) for i in range(2)]
    cut = _with_height(make_contact("c", "lc", (0.95, 0.0, 0.0), ground_range=45.0), 0.15)
    views = [*full, cut]
    x = np.zeros(3)
    (plain,) = fuse(views, [0, 0, 0], x, x, truncation_ramp=None)
    (t,) = fuse(views, [0, 0, 0], x, x)
    assert plain.decision == "clutter"
    assert t.decision == "sphere"
    assert t.info["class_reliability"] == pytest.approx([1.0, 1.0, 0.2])
    assert t.info["reliability"] == [1.0, 1.0, 1.0]
    expected, _ = ev.combine_many([full[0].mass, full[1].mass, discount_mine_class(cut.mass, 0.2)])
    np.testing.assert_allclose(t.mass, expected, atol=1e-12)
    assert t.provenance[0]["params"]["truncation_ramp"] == [0.4, 0.7]


def test_mine_class_discounting_keeps_mine_against_clutter():
    m = ev.mass_from_dict(
        {
            "cylinder": 0.4,
            ("sphere", "cone"): 0.2,
            "clutter": 0.3,
            ("cone", "clutter"): 0.05,
            "Theta": 0.05,
        }
    )
    out = discount_mine_class(m, 0.25)
    mines = ("cylinder", "sphere", "cone")
    expected = ev.mass_from_dict(
        {
            "cylinder": 0.1,
            ("sphere", "cone"): 0.05,
            mines: 0.75 * 0.6,
            "clutter": 0.3,
            ("cone", "clutter"): 0.05,
            "Theta": 0.05,
        }
    )
    np.testing.assert_allclose(out, expected, atol=1e-12)
    # belief in "a mine" and in clutter unchanged, only the class is blurred
    mine_set = ev.THETA - ev.bit("clutter")
    assert ev.belief(out)[mine_set] == pytest.approx(ev.belief(m)[mine_set])
    assert ev.belief(out)[ev.bit("clutter")] == pytest.approx(0.3)
    np.testing.assert_array_equal(discount_mine_class(m, 1.0), m)
    batch = discount_mine_class(np.stack([m, m]), [1.0, 0.25])
    np.testing.assert_allclose(batch, np.stack([m, out]), atol=1e-12)
    with pytest.raises(FusionError, match="reliability"):
        discount_mine_class(m, 1.5)


def test_view_near_nadir_tells_mine_from_clutter_not_which_mine():
    # A cone seen well by one leg and, steeply (ground range 0.3 x altitude), by another
    # whose few-pixel shadow fitted a sphere and ruled the cone out.
    far = make_contact("f", "lf", (0.0, 0.0, 0.6))
    steep = make_contact("n", "ln", (0.0, 0.95, 0.0), ground_range=3.0)
    x = np.zeros(2)
    (plain,) = fuse([far, steep], [0, 0], x, x, discounting=None, nadir_cot=None)
    (t,) = fuse([far, steep], [0, 0], x, x, discounting=None)
    assert plain.decision != "cone"
    assert t.decision == "cone"
    assert t.info["class_reliability"] == pytest.approx([1.0, 0.0])
    expected, _ = ev.combine_many([far.mass, discount_mine_class(steep.mass, 0.0)])
    np.testing.assert_allclose(t.mass, expected, atol=1e-12)
    assert t.provenance[0]["params"]["nadir_cot"] == 1.0
    with pytest.raises(FusionError, match="nadir_cot"):
        fuse([far], [0], x[:1], x[:1], nadir_cot=0.0)
    # what the steep view says against clutter is kept
    clutter = ev.mass_from_dict({"clutter": 0.8, "Theta": 0.2})
    steep_clutter = make_contact("n2", "ln", mass=clutter, ground_range=3.0)
    (c,) = fuse([steep_clutter], [0], x[:1], x[:1], discounting=None)
    assert c.decision == "clutter"
    np.testing.assert_allclose(c.mass, clutter, atol=1e-12)
    # with the default grazing discount too, the steep view is half trusted
    (d,) = fuse([steep_clutter], [0], x[:1], x[:1])
    np.testing.assert_allclose(d.mass, ev.discount(clutter, 0.5), atol=1e-12)
    # a view nearer nadir than its altitude but beyond 0.5 of it, by default
    mid = make_contact("m", "lm", (0.0, 0.95, 0.0), ground_range=7.0)
    assert fuse([mid], [0], x[:1], x[:1])[0].info["class_reliability"] == [0.0]


# ----------------------------------------------------------------- joint fits


def _joint(cylinder_m, sphere_m, cone_m, *, radius=0.4, length=1.5, ids=("a-1", "b-1")):
    from mlo.joint import JointFit

    def fit(cls, d, params):
        return JointFit(cls, params, d, (d,) * len(ids), (d,) * len(ids), tuple(ids), 10)

    cyl = {"radius_m": radius, "length_m": length, "bearing_deg": 40.0, "burial_m": 0.05}
    return {
        "cylinder": fit("cylinder", cylinder_m, cyl),
        "sphere": fit("sphere", sphere_m, {"radius_m": 0.5, "burial_m": 0.0}),
        "cone": fit("cone", cone_m, {"radius_m": 0.6, "burial_m": 0.0}),
    }


def test_joint_cylinder_mass_known_answers():
    from pipeline.fuse import JOINT_RAMP_M, joint_cylinder_mass

    lo, hi = JOINT_RAMP_M
    mid = 0.5 * (lo + hi)
    m, margin = joint_cylinder_mass(_joint(0.3, 0.3 + mid, 0.5), weight=0.9)
    assert margin == pytest.approx(mid)
    assert m[ev.bit("cylinder")] == pytest.approx(0.45) and m[ev.THETA] == pytest.approx(0.55)
    m, _ = joint_cylinder_mass(_joint(0.3, 0.6, 0.7), weight=0.9)  # beyond the ramp
    assert m[ev.bit("cylinder")] == pytest.approx(0.9)
    # A long pipe fits one cylinder far better, but no cylinder mine is 5 m long.
    m, _ = joint_cylinder_mass(_joint(0.3, 0.9, 0.9, length=5.0), weight=0.9)
    assert m[ev.THETA] == 1.0
    # A body of revolution: the cylinder is no better, nothing is said.
    m, margin = joint_cylinder_mass(_joint(0.35, 0.3, 0.4), weight=0.9)
    assert margin == pytest.approx(-0.05) and m[ev.THETA] == 1.0
    m, margin = joint_cylinder_mass(_joint(np.inf, 0.3, 0.4), weight=0.9)
    assert np.isnan(margin) and m[ev.THETA] == 1.0
    with pytest.raises(FusionError, match="weight"):
        joint_cylinder_mass(_joint(0.3, 0.5, 0.5), weight=1.0)
    with pytest.raises(FusionError, match="ramp"):
        joint_cylinder_mass(_joint(0.3, 0.5, 0.5), ramp_m=(0.1, 0.05))


def _shaped(c: Contact) -> Contact:
    c.shadow_mask = np.zeros((8, 8), dtype=bool)
    c.shadow_mask[3:5, 5:8] = True
    c.highlight_mask = np.zeros((8, 8), dtype=bool)
    c.highlight_mask[3:5, 3:5] = True
    return c


def test_joint_fit_turns_a_round_looking_target_into_a_cylinder(monkeypatch):
    import mlo.joint

    calls = []

    def fake(views, *args, **kwargs):
        calls.append([c.contact_id for c in views])
        return _joint(0.25, 0.45, 0.5, ids=[c.contact_id for c in views])

    monkeypatch.setattr(mlo.joint, "joint_fits", fake)
    views = [
        _shaped(make_contact("a-1", "a", (0.5, 0.8, 0.6), heading=0.0)),
        _shaped(make_contact("b-1", "b", (0.5, 0.8, 0.6), heading=90.0)),
    ]
    (before,) = fuse(views, [0, 0], [0.0, 0.0], [0.0, 0.0], joint_weight=None)
    assert before.decision == "sphere" and before.info["joint_fit"] == {"skipped": "off"}
    (t,) = fuse(views, [0, 0], [0.0, 0.0], [0.0, 0.0])
    assert calls == [["a-1", "b-1"]]
    assert t.decision == "cylinder"
    info = t.info["joint_fit"]
    assert info["margin_m"] == pytest.approx(0.2) and info["support"] == pytest.approx(0.9)
    # The target's dimensions are the joint fit's, its axis a true bearing.
    assert t.params == {"radius_m": 0.4, "length_m": 1.5, "orientation_deg": 40.0, "burial_m": 0.05}
    assert t.provenance[-1]["params"]["joint_weight"] == 0.9


def test_joint_fit_is_skipped_where_it_cannot_tell(monkeypatch):
    import mlo.joint

    monkeypatch.setattr(mlo.joint, "joint_fits", lambda *a, **k: pytest.fail("fitted"))
    same_aspect = [
        _shaped(make_contact("a-1", "a", (0.5, 0.8, 0.6), heading=0.0)),
        _shaped(make_contact("b-1", "b", (0.5, 0.8, 0.6), heading=180.0)),
    ]
    (t,) = fuse(same_aspect, [0, 0], [0.0, 0.0], [0.0, 0.0])
    assert t.decision == "sphere" and "headings span 0 deg" in t.info["joint_fit"]["skipped"]
    cylinders = [
        _shaped(make_contact("a-1", "a", (0.9, 0.3, 0.3), heading=0.0)),
        _shaped(make_contact("b-1", "b", (0.9, 0.3, 0.3), heading=90.0)),
    ]
    (t,) = fuse(cylinders, [0, 0], [0.0, 0.0], [0.0, 0.0])
    assert t.decision == "cylinder" and "decision cylinder" in t.info["joint_fit"]["skipped"]
    near = [
        _shaped(make_contact("a-1", "a", (0.5, 0.8, 0.6), heading=0.0, ground_range=5.0)),
        _shaped(make_contact("b-1", "b", (0.5, 0.8, 0.6), heading=90.0)),
    ]
    (t,) = fuse(near, [0, 0], [0.0, 0.0], [0.0, 0.0])
    assert "1 view(s) to fit" in t.info["joint_fit"]["skipped"]
    with pytest.raises(FusionError, match="heading span"):
        fuse(near, [0, 0], [0.0, 0.0], [0.0, 0.0], joint_min_span_deg=120.0)


def test_joint_round_mass_known_answers():
    from pipeline.fuse import JOINT_ROUND_RAMP_M, joint_round_mass

    lo, hi = JOINT_ROUND_RAMP_M
    not_sphere = ev.THETA - ev.bit("sphere")
    not_cone = ev.THETA - ev.bit("cone")
    # One tall cone explains the views better than one sphere: evidence against sphere.
    m, margin = joint_round_mass(_joint(0.5, 0.4 + hi, 0.4), weight=0.9)
    assert margin == pytest.approx(hi)
    assert m[not_sphere] == pytest.approx(0.9) and m[ev.THETA] == pytest.approx(0.1)
    m, _ = joint_round_mass(_joint(0.5, 0.4, 0.4 + 0.5 * (lo + hi)), weight=0.9)
    assert m[not_cone] == pytest.approx(0.45)
    m, margin = joint_round_mass(_joint(0.5, 0.4, 0.4 + 0.5 * lo), weight=0.9)
    assert m[ev.THETA] == 1.0  # inside the ramp's dead zone
    m, margin = joint_round_mass(_joint(0.5, np.inf, 0.4), weight=0.9)
    assert np.isnan(margin) and m[ev.THETA] == 1.0
    # It never conflicts with the cylinder evidence: they answer different questions.
    from pipeline.fuse import joint_cylinder_mass

    cyl, _ = joint_cylinder_mass(_joint(0.3, 0.6, 0.4), weight=0.9)
    rnd, _ = joint_round_mass(_joint(0.3, 0.6, 0.4), weight=0.9)
    _, conflict = ev.combine(cyl, rnd)
    assert conflict == 0.0


def _flaky_joint_fits(monkeypatch, spec):
    """Round-looking views of ``spec`` (id, leg, heading, lat); the "a-1" target's fit fails."""
    import mlo.joint

    def flaky(views, *args, **kwargs):
        if views[0].contact_id == "a-1":
            raise ValueError("degenerate shadow")
        return _joint(0.25, 0.45, 0.5, ids=[c.contact_id for c in views])

    monkeypatch.setattr(mlo.joint, "joint_fits", flaky)
    return [
        _shaped(make_contact(cid, leg, (0.5, 0.8, 0.6), heading=h, lat=lat))
        for cid, leg, h, lat in spec
    ]


def test_a_failed_joint_fit_is_recorded_and_the_others_are_fused(monkeypatch):
    spec = [("a-1", "a", 0.0, 56.0), ("b-1", "b", 90.0, 56.0)]
    spec += [("a-2", "a", 0.0, 56.1), ("b-2", "b", 90.0, 56.1)]
    views = _flaky_joint_fits(monkeypatch, spec)
    failed, fitted = fuse(views, [0, 0, 1, 1], [0.0] * 4, [0.0] * 4)
    assert failed.decision == "sphere"
    assert "a-1, b-1" in failed.info["joint_fit"]["error"]
    assert "degenerate shadow" in failed.info["joint_fit"]["error"]
    assert fitted.decision == "cylinder" and fitted.info["joint_fit"]["support"] > 0


def test_targets_csv_says_what_the_joint_fit_did(monkeypatch):
    from pipeline.report import targets_table

    spec = [("a-1", "a", 0.0, 56.0), ("b-1", "b", 90.0, 56.0)]
    spec += [("a-2", "a", 0.0, 56.1), ("b-2", "b", 90.0, 56.1), ("a-3", "a", 0.0, 56.2)]
    views = _flaky_joint_fits(monkeypatch, spec)
    table = targets_table(fuse(views, [0, 0, 1, 1, 2], [0.0] * 5, [0.0] * 5))
    assert table.joint_fit[0].startswith("error: joint fit of views a-1, b-1 failed")
    assert table.joint_fit[1] == "fitted"
    assert table.joint_cylinder_margin_m[1] == pytest.approx(0.2)
    assert table.joint_round_margin_m[1] == pytest.approx(-0.05)
    assert table.joint_fit[2] == "skipped: 1 view(s) to fit (two needed)"
    assert np.isnan(table.joint_cylinder_margin_m[2])
