"""Joint multi-view fits on views of the rich renderer (not the fit's line-of-sight model).

Each object is imaged by :func:`mlo.sim.simulate_view` from four headings (0, 90,
180, 270 degrees: a lawn-mower leg pair and its cross lines), its contacts are
extracted and classified view by view as the pipeline does, and the joint fit is
made over them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mlo.classify import classify_contact
from mlo.contact import orientation_to_bearing
from mlo.extract import extract_view
from mlo.joint import JointFitError, bearing_to_orientation, joint_fit, joint_fits, joint_views

HEADINGS = (0.0, 90.0, 180.0, 270.0)


def _object(kind: str, rng: np.random.Generator) -> dict:
    if kind == "cylinder":  # the short cylinders the views alone call sphere or cone
        r = rng.uniform(0.3, 0.5)
        params = {
            "radius_m": r,
            "length_m": rng.uniform(1.2, 1.6),
            "burial_m": r * rng.uniform(0, 0.3),
        }
    elif kind == "sphere":
        r = rng.uniform(0.35, 0.6)
        params = {"radius_m": r, "burial_m": r * rng.uniform(0, 0.3)}
    else:  # "cone" the paper's, "tallcone" 1.0-1.2 x its base radius
        r = rng.uniform(0.5, 0.8)
        h = 0.8 * r if kind == "cone" else rng.uniform(1.0, 1.2) * r
        params = {"radius_m": r, "top_radius_m": 0.5 * r, "height_m": h, "burial_m": 0.0}
        kind = "cone"
    return {"class": kind, "subtype": "mine", "params": params}


def _views(kind: str, seed: int) -> tuple[list, float]:
    from mlo.sim import simulate_view

    rng = np.random.default_rng(4000 + seed)
    obj = _object(kind, rng)
    bearing = float(rng.uniform(0, 180))
    views = []
    for k, heading in enumerate(HEADINGS):
        v = simulate_view(
            obj,
            altitude_m=8.0,
            ground_range_m=float(rng.uniform(15, 30)),
            aspect_deg=float((bearing - heading) % 180.0),  # starboard: bearing = heading + aspect
            seabed="sand",
            pixel_m=0.1,
            rng=rng,
            heading_deg=heading,
        )
        c = extract_view(
            v.snippet, v.geometry, seed_rc=tuple(v.object["center_rc"]), contact_id=f"v{k}"
        )
        if c.shadow_mask.any() and c.highlight_mask.any():
            views.append(classify_contact(c))
    return views, bearing


@pytest.fixture(scope="module")
def fitted():
    out = {}
    for kind, seeds in (
        ("cylinder", (0, 2)),
        ("sphere", (0, 1)),
        ("cone", (0,)),
        ("tallcone", (0, 1, 2, 3)),
    ):
        for seed in seeds:
            views, bearing = _views(kind, seed)
            out[kind, seed] = (joint_fits(joint_views(views)), bearing, views)
    return out


def _margin(fits) -> float:
    return min(fits["sphere"].distance_m, fits["cone"].distance_m) - fits["cylinder"].distance_m


@pytest.mark.parametrize("side", ["port", "starboard"])
def test_bearing_to_orientation_inverts_orientation_to_bearing(side):
    for heading in (0.0, 37.5, 181.0, 359.0):
        for theta in (0.0, 12.0, 89.9, 135.0, 179.0):
            bearing = orientation_to_bearing(theta, heading, side)
            back = float(bearing_to_orientation(bearing, heading, side))
            assert abs((back - theta + 90.0) % 180.0 - 90.0) < 1e-9


def test_joint_fit_prefers_one_cylinder_for_a_short_cylinder_seen_from_several_aspects(fitted):
    for seed in (0, 2):
        fits, bearing, _ = fitted["cylinder", seed]
        assert len(fits["cylinder"].contact_ids) >= 3
        # The joint sphere and cone fits are worse by more than the evidence's ramp start.
        assert _margin(fits) > 0.04, seed
        # The shared axis is the object's (within the coarse bearing step).
        axis = fits["cylinder"].params["bearing_deg"]
        assert abs((axis - bearing + 90.0) % 180.0 - 90.0) < 20.0, (seed, axis, bearing)
        # One length for all views, of the object's size class.
        assert 0.9 <= fits["cylinder"].params["length_m"] <= 1.9


def test_joint_fit_of_a_body_of_revolution_gives_the_cylinder_no_margin(fitted):
    for key in (("sphere", 0), ("sphere", 1), ("cone", 0)):
        fits, _, _ = fitted[key]
        assert _margin(fits) < 0.04, key
        # Sharing the parameters costs a sphere little: its views agree on a radius.
    fits, _, _ = fitted["sphere", 0]
    own = np.mean(fits["sphere"].own_distances_m)
    assert fits["sphere"].distance_m - own < 0.1


def test_joint_fit_records_what_it_did(fitted):
    fits, _, _ = fitted["sphere", 0]
    f = fits["sphere"]
    assert f.cls == "sphere" and set(f.params) == {"radius_m", "burial_m"}
    assert len(f.view_distances_m) == len(f.own_distances_m) == len(f.contact_ids)
    assert np.isclose(f.distance_m, np.mean(f.view_distances_m))
    assert all(o <= v + 1e-12 for o, v in zip(f.own_distances_m, f.view_distances_m, strict=True))
    assert f.n_evaluated > 0
    assert fits["cylinder"].params["length_m"] >= 2.0 * fits["cylinder"].params["radius_m"] - 1e-9


def test_joint_views_drop_unclassified_and_near_nadir_views(fitted):
    _, _, views = fitted["sphere", 0]
    near = dataclasses.replace(views[0], ground_range_m=4.0, contact_id="near")
    unclassified = dataclasses.replace(views[1], mass=None, contact_id="unclassified")
    kept = joint_views([*views, near, unclassified])
    assert [c.contact_id for c in kept] == [c.contact_id for c in views]
    assert "near" in [c.contact_id for c in joint_views([*views, near], min_cot=None)]


def test_joint_fit_rejects_bad_input(fitted):
    _, _, views = fitted["sphere", 0]
    with pytest.raises(JointFitError, match="at least two views"):
        joint_fit(views[:1], "sphere")
    with pytest.raises(JointFitError, match="unknown class"):
        joint_fit(views, "torus")
    empty = dataclasses.replace(views[0], shadow_mask=np.zeros_like(views[0].shadow_mask))
    with pytest.raises(JointFitError, match="no shadow"):
        joint_fit([empty, views[1]], "sphere")


def test_joint_cone_of_one_height_tells_a_tall_cone_from_a_sphere(fitted):
    """Views call a cone taller than the paper's a sphere; one cone for all views fits better.

    Not always (1 of seeds 0-5 goes the other way): the evidence is graded by the
    margin, and the test asks it of most tall cones, and of every sphere the other way.
    """
    tall = [fitted["tallcone", seed][0] for seed in (0, 1, 2, 3)]
    margins = [f["sphere"].distance_m - f["cone"].distance_m for f in tall]
    assert sum(m > 0.02 for m in margins) >= 3, margins
    for f, m in zip(tall, margins, strict=True):
        if m > 0.02:
            assert f["cone"].params["height_m"] > 0.9 * f["cone"].params["radius_m"]
    for seed in (0, 1):  # one sphere fits all views clearly better than one cone
        fits, _, _ = fitted["sphere", seed]
        assert fits["cone"].distance_m - fits["sphere"].distance_m > 0.02, seed


def test_axis_difference_is_signed_and_modulo_180():
    from mlo.contact import axis_difference_deg

    assert axis_difference_deg(10.0, 170.0) == pytest.approx(20.0)
    assert axis_difference_deg(170.0, 10.0) == pytest.approx(-20.0)
    assert axis_difference_deg(0.0, 90.0) == pytest.approx(-90.0)  # [-90, 90)
    np.testing.assert_allclose(axis_difference_deg([0.0, 359.0], 180.0), [0.0, -1.0])
