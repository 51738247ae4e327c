"""The classifier's search and memberships on analytic cases and on rich-renderer views.

The analytic tests check that the search recovers what its own forward model produced
(an identifiability check of the search, not an accuracy measure). The tests at the
end classify views of :func:`mlo.sim.simulate_view` (ray-cast solids, speckle, rough
seabeds: not the classifier's line-of-sight model) with their true masks, on several
seeds; accuracy over many views is measured in benchmarks/classify.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mlo import shapes
from mlo.classify import (
    FLAT_CAP_DIMENSIONS,
    MINE_DIMENSIONS,
    ClassificationError,
    _Problem,
    _Search,
    classify_contact,
    classify_contacts,
    initial_estimates,
    omega_haus,
    omega_high,
    omega_par,
)
from mlo.contact import CLASSES, Contact, ContactGeometry
from mlo.errors import ConfigError
from mlo.evidence import FRAME, decide
from mlo.shadow import line_of_sight_shadow

PA, PC = 0.08, 0.05
_FN = {
    "cylinder": shapes.cylinder_height,
    "sphere": shapes.sphere_height,
    "cone": shapes.cone_height,
}


def _own_model_contact(cls, params, *, ground=20.0, altitude=8.0, shape=(60, 140)):
    range0 = ground - 1.5
    geom = ContactGeometry(altitude, range0, PA, PC, 0.0, "starboard")
    h = _FN[cls](shape, PA, PC, center_rc=(shape[0] / 2, 1.5 / PC), **params)
    shadow = line_of_sight_shadow(h, geom.ground_range(shape[1]), altitude)
    highlight = (h > 0) & ~shadow
    snippet = np.ones(shape, np.float32)
    return Contact("c1", "L", "starboard", 30.0, ground, geom, snippet, highlight, shadow)


@pytest.fixture(scope="module")
def cylinder_contact():
    return _own_model_contact(
        "cylinder", {"radius_m": 0.3, "length_m": 2.0, "orientation_deg": 20.0, "burial_m": 0.05}
    )


@pytest.mark.parametrize(
    ("cls", "params"),
    [
        ("sphere", {"radius_m": 0.5, "burial_m": 0.1}),
        ("cone", {"radius_m": 0.6}),
        ("cylinder", {"radius_m": 0.3, "length_m": 2.0, "orientation_deg": 80.0, "burial_m": 0.0}),
        ("cylinder", {"radius_m": 0.4, "length_m": 1.6, "orientation_deg": 135.0, "burial_m": 0.1}),
    ],
)
def test_search_recovers_its_own_model(cls, params):
    out = classify_contact(_own_model_contact(cls, params))
    fit = out.fits[cls]
    assert fit.hausdorff_m <= 0.15  # a couple of pixels: grid steps and registration
    assert fit.params["radius_m"] == pytest.approx(params["radius_m"], abs=0.15)
    if cls == "cylinder":
        assert fit.params["length_m"] == pytest.approx(params["length_m"], abs=0.3)
        diff = (fit.params["orientation_deg"] - params["orientation_deg"] + 90) % 180 - 90
        assert abs(diff) <= 12.0
    assert fit.omega_final > 0.5
    assert out.mass.shape == (16,)
    assert out.mass.sum() == pytest.approx(1.0)


def test_early_abandonment_and_skipping_are_lossless(cylinder_contact):
    fast = classify_contact(cylinder_contact)
    slow = classify_contact(cylinder_contact, early_abandon=False, skip_cheap_zero=False)
    for cls in CLASSES:
        assert fast.fits[cls].omega_final == pytest.approx(slow.fits[cls].omega_final)
        if fast.fits[cls].skipped is None:
            assert fast.fits[cls].hausdorff_m == slow.fits[cls].hausdorff_m
            assert fast.fits[cls].params == slow.fits[cls].params
    rec = fast.info["classify"]
    assert sum(rec["n_abandoned"].values()) > 0
    assert sum(slow.info["classify"]["n_abandoned"].values()) == 0
    np.testing.assert_allclose(fast.mass, slow.mass)


def test_skip_is_recorded():
    # A long thin cylinder: its highlight is too elongated for a sphere or a cone.
    pipe = _own_model_contact(
        "cylinder", {"radius_m": 0.15, "length_m": 3.0, "orientation_deg": 0.0}
    )
    out = classify_contact(pipe)
    rec = out.info["classify"]
    assert rec["initial"]["elongation"] > 10.0
    for cls in ("sphere", "cone"):
        assert out.fits[cls].skipped.startswith("cheap factors zero")
        assert out.fits[cls].n_evaluated == 0 and out.fits[cls].omega_final == 0.0
    assert rec["n_skipped"] == len(rec["skipped"]) == 2
    assert out.fits["cylinder"].skipped is None and out.fits["cylinder"].n_evaluated > 0
    full = classify_contact(pipe, skip_cheap_zero=False)
    assert full.fits["cylinder"] == out.fits["cylinder"]
    np.testing.assert_allclose(full.mass, out.mass)


def test_contact_is_not_mutated_and_provenance_appended(cylinder_contact):
    before = dataclasses.replace(cylinder_contact)
    out = classify_contacts([cylinder_contact])[0]
    assert cylinder_contact.fits == {} and cylinder_contact.mass is None
    assert cylinder_contact.provenance == before.provenance == []
    assert out.provenance[-1]["stage"] == "classify"
    assert out.provenance[-1]["params"]["clutter_threshold"] == 0.18
    assert set(out.fits) == set(CLASSES)


def test_empty_shadow_is_all_clutter():
    c = _own_model_contact("sphere", {"radius_m": 0.5})
    c = dataclasses.replace(c, shadow_mask=np.zeros_like(c.shadow_mask))
    out = classify_contact(c)
    assert all(f.omega_final == 0.0 and f.skipped == "empty shadow" for f in out.fits.values())
    assert out.mass[1 << FRAME.index("clutter")] == pytest.approx(out.mass.max())


def test_initial_height_from_shadow_length():
    # A rectangular shadow of length L at range r: h = L H / (r + L).
    shape, altitude, range0 = (40, 120), 9.0, 15.0
    geom = ContactGeometry(altitude, range0, PA, PC, 0.0, "port")
    shadow = np.zeros(shape, bool)
    shadow[10:30, 40:100] = True
    highlight = np.zeros(shape, bool)
    highlight[12:28, 36:40] = True
    c = Contact("c", "L", "port", 20.0, 17.0, geom, np.ones(shape, np.float32), highlight, shadow)
    est = initial_estimates(c)
    length, r = 60 * PC, range0 + 40 * PC
    assert est.shadow_length_m == pytest.approx(length)
    assert est.height_m == pytest.approx(length * altitude / (r + length))
    assert est.orientation_deg == pytest.approx(0.0, abs=1e-6)
    assert est.major_m > est.minor_m and est.elongation > 1


def test_shadow_cut_by_the_swath_end_is_matched_as_cut():
    # A sphere whose shadow runs past the last recorded column (NaN beyond, the swath's
    # far end): the synthetic shadows are cut at the same column, so the fit still finds
    # the sphere. The same cut mask with the columns recorded (a shadow that really ends
    # there) is a lower object.
    params = {"radius_m": 0.5, "burial_m": 0.1}
    full = _own_model_contact("sphere", params)
    cols = np.flatnonzero(full.shadow_mask.any(axis=0))
    cut = int(0.5 * (cols[0] + cols[-1]))
    shadow = full.shadow_mask.copy()
    shadow[:, cut:] = False
    snippet = full.snippet.copy()
    snippet[:, cut:] = np.nan
    censored = classify_contact(dataclasses.replace(full, shadow_mask=shadow, snippet=snippet))
    short = classify_contact(dataclasses.replace(full, shadow_mask=shadow))
    assert censored.info["classify"]["shadow_censored"]
    assert not short.info["classify"]["shadow_censored"]
    assert not classify_contact(full).info["classify"]["shadow_censored"]
    fit = censored.fits["sphere"]
    assert fit.hausdorff_m <= 0.15
    assert fit.params["radius_m"] == pytest.approx(0.5, abs=0.15)

    def top(f):
        return f.params["radius_m"] * 2 - f.params["burial_m"]

    assert top(fit) == pytest.approx(0.9, abs=0.15)
    assert top(short.fits["sphere"]) < top(fit) - 0.2


def test_ties_go_to_the_most_mine_like(cylinder_contact):
    est = initial_estimates(cylinder_contact)
    problem = _Problem(cylinder_contact, est, crop_margin_m=1.0, pad_px=8)
    search = _Search(problem, "sphere", early_abandon=True, dimensions=MINE_DIMENSIONS)
    search._offer(0.2, np.array([1.6, 0.0]), np.zeros(2))  # implausibly big sphere
    search._offer(0.2, np.array([0.6, 0.1]), np.zeros(2))  # same distance, mine-like
    search._offer(0.2, np.array([0.9, 0.1]), np.zeros(2))  # plausible but less typical
    assert search.best_p.tolist() == [0.6, 0.1]
    search._offer(0.19, np.array([1.6, 0.0]), np.zeros(2))  # strictly better wins
    assert search.best_p.tolist() == [1.6, 0.0]


def test_memberships():
    assert omega_haus(0.1) == 1.0 and omega_haus(np.inf) == 0.0
    np.testing.assert_allclose(omega_haus(0.55, expected_m=0.3, sigma_m=0.25), np.exp(-0.5))
    h = np.linspace(0, 3, 31)
    assert np.all(np.diff(omega_haus(h)) <= 0)
    assert omega_par("cylinder", {"radius_m": 0.4, "length_m": 2.0}) == 1.0
    assert omega_par("cylinder", {"radius_m": 0.15, "length_m": 2.0}) == pytest.approx(0.5)
    assert omega_par("cylinder", {"radius_m": 0.4, "length_m": 5.0}) == 0.0
    assert omega_par("sphere", {"radius_m": 1.075}) == pytest.approx(0.5)
    assert omega_high("cylinder", 1.0) == pytest.approx(0.6) and omega_high("cylinder", 6.0) == 1.0
    # Relative term: 0.2 m worse than the contact's best fit costs exp(-1/2).
    assert omega_haus(0.5, best_m=0.3) == pytest.approx(np.exp(-0.5 * (0.2 / 0.6) ** 2 - 0.5))
    assert omega_haus(0.3, best_m=0.3) == omega_haus(0.3)
    assert omega_high("sphere", 1.0) == 1.0 and omega_high("sphere", 10.0) == 0.0
    assert omega_high("sphere", 7.5) == pytest.approx(0.5)
    assert omega_high("cone", float("nan")) == 1.0
    with pytest.raises(ConfigError, match="valid classes"):
        omega_high("torus", 1.0)


def test_bad_input(cylinder_contact):
    bad = dataclasses.replace(
        cylinder_contact, geometry=dataclasses.replace(cylinder_contact.geometry, altitude_m=0.0)
    )
    with pytest.raises(ClassificationError, match="altitude_m"):
        classify_contact(bad)
    with pytest.raises(ConfigError, match="cone_model must be one of"):
        classify_contact(cylinder_contact, cone_model="round")
    with pytest.raises(ConfigError, match="clutter_threshold"):
        classify_contact(cylinder_contact, clutter_threshold=2.0)
    with pytest.raises(ConfigError, match="max_steps"):
        classify_contact(cylinder_contact, max_steps=0)


def test_three_parameter_cone_option():
    c = _own_model_contact("cone", {"radius_m": 0.6, "top_radius_m": 0.2, "height_m": 0.6})
    paper = classify_contact(c)
    three = classify_contact(c, cone_model="three_parameter")
    assert three.fits["cone"].hausdorff_m <= paper.fits["cone"].hausdorff_m
    assert {"top_radius_m", "height_m"} <= set(three.fits["cone"].params)


def _write_detect_dir(folder, contacts):
    """A folder in the format of ``mlo detect`` (pipeline/commands/detect.py)."""
    from pipeline.commands.detect import contacts_table

    contacts_table(contacts).to_csv(folder / "contacts.csv", index=False)
    arrays = {}
    for c in contacts:
        for name in (
            "snippet",
            "highlight_mask",
            "shadow_mask",
            "highlight_contour",
            "shadow_contour",
        ):
            arrays[f"{c.contact_id}__{name}"] = np.asarray(getattr(c, name))
    np.savez_compressed(folder / "contacts.npz", **arrays)


def test_cli_classify_reads_an_earlier_detect_table(tmp_path, cylinder_contact):
    # A contacts.csv of an earlier `mlo detect`, without object_ground_range_m.
    import pandas as pd

    from pipeline.commands.classify import read_detect_dir

    _write_detect_dir(tmp_path, [cylinder_contact])
    table = pd.read_csv(tmp_path / "contacts.csv").drop(columns="object_ground_range_m")
    table.to_csv(tmp_path / "contacts.csv", index=False)
    (c,) = read_detect_dir(tmp_path)
    assert np.isnan(c.object_ground_range_m)
    assert c.position_ground_range_m == pytest.approx(cylinder_contact.ground_range_m, abs=1e-3)


def test_cli_classify_reads_detect_output(tmp_path, cylinder_contact, capsys):
    import json

    import pandas as pd

    from pipeline.cli import main

    flagged = dataclasses.replace(cylinder_contact, contact_id="c2", false_alarm="too big")
    _write_detect_dir(tmp_path, [cylinder_contact, flagged])
    assert main(["classify", str(tmp_path)]) == 0
    table = pd.read_csv(tmp_path / "classified.csv")
    assert table["contact_id"].tolist() == ["c1"]
    assert table["decision"].iloc[0] == "cylinder"
    assert table["cylinder_radius_m"].iloc[0] == pytest.approx(0.3, abs=0.1)
    summary = json.loads((tmp_path / "classify.json").read_text())
    assert summary["classified"] == 1 and summary["false_alarms_not_classified"] == 1
    assert "classified 1 of 2" in capsys.readouterr().out
    assert main(["classify", str(tmp_path), "--include-false-alarms"]) == 0
    assert len(pd.read_csv(tmp_path / "classified.csv")) == 2


def test_cli_classify_missing_files(tmp_path, capsys):
    from pipeline.cli import main

    assert main(["classify", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "contacts.csv" in err and "not the output folder of 'mlo detect'" in err


def _degenerate(kind):
    shadow = np.zeros((40, 60), bool)
    highlight = np.zeros((40, 60), bool)
    range0 = 15.0
    if kind == "one pixel":
        shadow[20, 30] = True
    elif kind == "whole snippet":
        shadow[:] = True
    elif kind == "at the border":
        shadow[:, 50:] = True
        highlight[10:30, 45:48] = True
    elif kind == "at nadir":
        range0 = 0.0
        shadow[15:25, 5:20] = True
        highlight[15:25, 2:5] = True
    geom = ContactGeometry(8.0, range0, 0.1, 0.1, 0.0, "port")
    return Contact(
        "d", "L", "port", 20.0, range0 + 1.0, geom, np.ones((40, 60), np.float32), highlight, shadow
    )


@pytest.mark.parametrize("kind", ["one pixel", "whole snippet", "at the border", "at nadir"])
def test_degenerate_contacts_give_valid_masses(kind):
    out = classify_contact(_degenerate(kind))
    assert np.all(np.isfinite(out.mass)) and out.mass.min() >= 0
    assert out.mass.sum() == pytest.approx(1.0, abs=1e-12)
    for fit in out.fits.values():
        assert 0.0 <= fit.omega_final <= 1.0


def test_mission_specific_dimension_table():
    sph = _own_model_contact("sphere", {"radius_m": 0.5, "burial_m": 0.1})
    small = {**MINE_DIMENSIONS, "sphere": {"radius_m": (0.2, 0.3, 0.05)}}
    general = classify_contact(sph)
    mission = classify_contact(sph, dimensions=small)
    assert general.fits["sphere"].omega_par == 1.0
    assert mission.fits["sphere"].omega_par == 0.0  # a 0.5 m sphere is not the expected mine
    assert mission.provenance[-1]["params"]["dimensions"]["sphere"]["radius_m"] == [0.2, 0.3, 0.05]
    with pytest.raises(ConfigError, match="needs 'length_m'"):
        classify_contact(
            sph, dimensions={**MINE_DIMENSIONS, "cylinder": {"radius_m": (0.2, 0.6, 0.1)}}
        )
    with pytest.raises(ConfigError, match="elongation_table"):
        classify_contact(sph, elongation_table={"cylinder": (1.0, 1.0, 0.0)})
    with pytest.raises(ConfigError, match="unknown parameter 'mass_kg'"):
        odd = {**MINE_DIMENSIONS, "sphere": {"radius_m": (0.3, 1.0, 0.15), "mass_kg": (1, 2, 1)}}
        classify_contact(sph, dimensions=odd)
    flat = classify_contact(sph, dimensions=FLAT_CAP_DIMENSIONS)  # derived rows are valid
    assert flat.fits["sphere"].omega_par == general.fits["sphere"].omega_par == 1.0


def test_visible_height_ratio_is_derived_from_the_fit():
    # Sphere r = 0.5 sunk 0.65 m shows 0.35 m = 0.7 radii: below the flat-cap ramp.
    flat = {"radius_m": 0.5, "burial_m": 0.65}
    assert omega_par("sphere", flat) == 1.0  # the default table does not constrain burial
    assert omega_par("sphere", flat, dimensions=FLAT_CAP_DIMENSIONS) == 0.0
    half = {"radius_m": 0.5, "burial_m": 0.5}  # 1.0 radii: half-way up the ramp
    assert omega_par("sphere", half, dimensions=FLAT_CAP_DIMENSIONS) == pytest.approx(0.5)
    assert omega_par("sphere", {"radius_m": 0.5}, dimensions=FLAT_CAP_DIMENSIONS) == 1.0
    # Cone: (height - burial) / radius; the paper's height 0.8 r when not given.
    cone = {"radius_m": 0.8, "burial_m": 0.0, "height_m": 0.24}  # 0.3 radii
    assert omega_par("cone", cone, dimensions=FLAT_CAP_DIMENSIONS) == 0.0
    assert omega_par("cone", {"radius_m": 0.8}, dimensions=FLAT_CAP_DIMENSIONS) == 1.0
    # A given ratio is used as is.
    given = {"radius_m": 0.5, "visible_height_ratio": 2.0, "burial_m": 0.9}
    assert omega_par("sphere", given, dimensions=FLAT_CAP_DIMENSIONS) == 1.0
    odd = {**MINE_DIMENSIONS, "sphere": {"radius_m": (0.3, 1.0, 0.15), "mass_kg": (1, 2, 1)}}
    with pytest.raises(ConfigError, match="neither given nor derivable"):
        omega_par("sphere", {"radius_m": 0.5}, dimensions=odd)


# ---------------------------------------------------------------- rich renderer views


def _rich_contacts(cls, subtype, seeds, n, *, ground_range_m=(12.0, 28.0)):
    """True-mask contacts of rich-renderer views (n per seed)."""
    from benchmarks.classify import true_mask_contact
    from mlo.sim import simulate_view
    from mlo.sim.scene import random_object

    out = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        for i in range(n):
            obj = random_object(cls, subtype, rng)
            view = simulate_view(
                obj,
                altitude_m=float(rng.uniform(7.0, 11.0)),
                ground_range_m=float(rng.uniform(*ground_range_m)),
                aspect_deg=float(rng.uniform(0.0, 180.0)),
                seabed=("sand", "mud", "ripples")[i % 3],
                pixel_m=0.1,
                rng=rng,
            )
            out.append(true_mask_contact(view, f"{subtype}{seed}-{i}"))
    return out


@pytest.fixture(scope="module")
def rich_spheres():
    return _rich_contacts("sphere", "mine", (101, 102, 103), 4)


@pytest.fixture(scope="module")
def rich_tyres():
    return _rich_contacts("clutter", "tyre", (201, 202, 203), 4)


def _decisions(contacts, **kw):
    return [decide(classify_contact(c, **kw).mass) for c in contacts]


def test_rich_spheres_at_short_and_mid_range_are_spheres_not_cones(rich_spheres):
    # At 12-28 m the shadow of a sphere is well resolved: its sphere fit wins; the
    # sphere/cone confusion of single views is a long-range (> 30 m) effect.
    dec = _decisions(rich_spheres)
    assert dec.count("sphere") >= 9, dec
    assert dec.count("cone") <= 1, dec
    assert dec.count("clutter") == 0, dec


def test_flat_cap_table_lowers_tyres_not_spheres(rich_tyres, rich_spheres):
    # A tyre (0.15-0.35 m high) is matched by the mine classes only as a deeply sunk
    # sphere, cylinder or cone: the flat-cap table lowers its best membership, while a
    # sphere's own fit (proud or sunk by at most 40 % of its diameter) keeps its own.
    def best(contacts, **kw):
        outs = [classify_contact(c, **kw) for c in contacts]
        return np.array([max(o.fits[k].omega_final for k in CLASSES) for o in outs]), outs

    tyre_default, _ = best(rich_tyres)
    tyre_flat, flat_outs = best(rich_tyres, dimensions=FLAT_CAP_DIMENSIONS)
    # An extra factor <= 1, and the tie-break maximises omega_par first: never higher.
    assert np.all(tyre_flat <= tyre_default + 1e-12), (tyre_default, tyre_flat)
    assert tyre_flat.mean() <= tyre_default.mean() - 0.03, (tyre_default, tyre_flat)
    recorded = flat_outs[0].provenance[-1]["params"]["dimensions"]
    assert recorded["sphere"]["visible_height_ratio"] == [1.2, 2.0, 0.4]
    sphere_default = [classify_contact(c).fits["sphere"].omega_final for c in rich_spheres]
    sphere_flat = [
        classify_contact(c, dimensions=FLAT_CAP_DIMENSIONS).fits["sphere"].omega_final
        for c in rich_spheres
    ]
    assert np.mean(sphere_flat) >= np.mean(sphere_default) - 0.05
