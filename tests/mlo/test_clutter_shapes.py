"""Clutter shape models (:data:`mlo.shapes.CLUTTER_SHAPES`): kernels, search, classifier keywords.

The kernels are checked against their geometry (heights, footprints, holes). The
search tests fit a model to the line-of-sight shadow of the same model: they check
that the search finds what it is given (parameters recovered, the right model best),
not that clutter is told from mines on data the classifier did not make (that is
``python -m benchmarks clutter``).
"""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from mlo.classify import classify_contact, validate_classify_parameters
from mlo.contact import CLASSES, Contact, ContactGeometry
from mlo.errors import ConfigError
from mlo.shadow import line_of_sight_shadow
from mlo.shapes import (
    CLUTTER_SHAPES,
    SHAPES,
    cuboid_height,
    ellipsoid_height,
    grid_m,
    torus_height,
    torus_heights,
)
from pipeline.config import PipelineConfig
from pipeline.graph import STAGES

PA, PC = 0.04, 0.04
ALL = tuple(CLUTTER_SHAPES)


def _area(h: np.ndarray) -> float:
    return float((h > 0).sum()) * PA * PC


def test_the_table_is_read_only_and_feeds_no_mass():
    assert set(CLUTTER_SHAPES) == {"cuboid", "torus", "long_cylinder", "rock"}
    assert not set(CLUTTER_SHAPES) & set(SHAPES)
    assert all(model.evidence is None for model in CLUTTER_SHAPES.values())
    with pytest.raises(TypeError):
        CLUTTER_SHAPES["boat"] = CLUTTER_SHAPES["cuboid"]  # type: ignore[index]
    # The long cylinder is the cylinder's kernel (and its compiled path) beyond mine lengths.
    assert CLUTTER_SHAPES["long_cylinder"].kernel is SHAPES["cylinder"].kernel
    assert CLUTTER_SHAPES["long_cylinder"].dimensions["length_m"][0] > 3.5


def test_cuboid_heights_and_footprint():
    shape = (101, 101)
    h = cuboid_height(shape, PA, PC, width_m=1.0, length_m=2.0, height_m=0.6, orientation_deg=0.0)
    assert h[50, 50] == pytest.approx(0.6)
    assert _area(h) == pytest.approx(2.0 * 1.0, rel=0.06)
    # Axis along track (rows): 2 m along, 1 m across.
    rows, cols = np.nonzero(h)
    assert (rows.max() - rows.min() + 1) * PA == pytest.approx(2.0, abs=2 * PA)
    assert (cols.max() - cols.min() + 1) * PC == pytest.approx(1.0, abs=2 * PC)
    turned = cuboid_height(
        shape, PA, PC, width_m=1.0, length_m=2.0, height_m=0.6, orientation_deg=90.0
    )
    assert np.array_equal(turned > 0, (h > 0).T)
    buried = cuboid_height(
        shape, PA, PC, width_m=1.0, length_m=2.0, height_m=0.6, orientation_deg=0.0, burial_m=0.2
    )
    assert buried.max() == pytest.approx(0.4)
    assert (
        cuboid_height(
            shape,
            PA,
            PC,
            width_m=1.0,
            length_m=2.0,
            height_m=0.6,
            orientation_deg=0.0,
            burial_m=0.7,
        ).max()
        == 0.0
    )


def test_torus_has_a_hole_and_a_tube_high_ring():
    shape = (101, 101)
    h = torus_height(shape, PA, PC, radius_m=0.8, tube_radius_m=0.2)
    assert h[50, 50] == 0.0  # the hole: seabed
    assert h.max() == pytest.approx(0.4, abs=0.01)  # the tube's diameter
    dy, dx = grid_m(shape, PA, PC, (50.0, 50.0))
    rho = np.hypot(dy, dx)
    assert np.all(h[rho > 0.8 + 1e-9] == 0.0)
    assert np.all(h[rho < 0.4 - 1e-9] == 0.0)
    # Ring area pi (R^2 - (R - 2a)^2).
    assert _area(h) == pytest.approx(np.pi * (0.8**2 - 0.4**2), rel=0.05)
    # Half-buried: the top at the tube's radius; a tube of half the radius closes the hole.
    assert torus_heights(dy, dx, 0.8, 0.2, 0.2).max() == pytest.approx(0.2, abs=0.01)
    assert torus_heights(dy, dx, 0.8, 0.4, 0.0)[50, 50] == pytest.approx(0.4)
    with pytest.raises(ValueError, match="tube_radius_m"):
        torus_height(shape, PA, PC, radius_m=0.8, tube_radius_m=0.5)


def test_ellipsoid_top_and_footprint():
    shape = (121, 121)
    h = ellipsoid_height(
        shape, PA, PC, radius_m=1.0, aspect=0.6, flatness=0.4, orientation_deg=30.0
    )
    assert h.max() == pytest.approx(0.8, abs=1e-6)  # 2 x flatness x radius
    assert _area(h) == pytest.approx(np.pi * 1.0 * 0.6, rel=0.05)
    buried = ellipsoid_height(
        shape, PA, PC, radius_m=1.0, aspect=0.6, flatness=0.4, orientation_deg=30.0, burial_m=0.4
    )
    assert buried.max() == pytest.approx(0.4, abs=1e-6)
    # Buried to its equator: the footprint is still the full ellipse (the widest section).
    assert _area(buried) == pytest.approx(_area(h), rel=0.02)
    with pytest.raises(ValueError, match="aspect"):
        ellipsoid_height(shape, PA, PC, radius_m=1.0, aspect=0.0, flatness=0.4, orientation_deg=0)


def _contact(heights: np.ndarray, *, ground: float = 18.0, altitude: float = 8.0) -> Contact:
    geom = ContactGeometry(altitude, ground - 1.2, PA, PC, 0.0, "starboard")
    shadow = line_of_sight_shadow(heights, geom.ground_range(heights.shape[1]), altitude)
    highlight = (heights > 0) & ~shadow
    snippet = np.ones(heights.shape, np.float32)
    return Contact("c1", "L", "starboard", 30.0, ground, geom, snippet, highlight, shadow)


def _grid() -> tuple[tuple[int, int], tuple[float, float]]:
    """Snippet shape and object centre (rows, columns) of the search tests."""
    return (90, 200), (45.0, 30.0)


def test_each_model_is_best_on_its_own_shadow_and_recovers_its_size():
    shape, centre = _grid()
    cases = {
        "cuboid": cuboid_height(
            shape,
            PA,
            PC,
            width_m=0.9,
            length_m=1.6,
            height_m=0.5,
            orientation_deg=30.0,
            center_rc=centre,
        ),
        "torus": torus_height(shape, PA, PC, radius_m=0.5, tube_radius_m=0.15, center_rc=centre),
        "rock": ellipsoid_height(
            shape,
            PA,
            PC,
            radius_m=0.7,
            aspect=0.65,
            flatness=0.45,
            orientation_deg=60.0,
            burial_m=0.1,
            center_rc=centre,
        ),
    }
    for name, heights in cases.items():
        out = classify_contact(_contact(heights), clutter_shapes=ALL)
        own = out.fits[name].hausdorff_m
        mines = min(out.fits[c].hausdorff_m for c in CLASSES)
        assert own < mines, (name, own, mines)
    fit = classify_contact(_contact(cases["cuboid"]), clutter_shapes=("cuboid",)).fits["cuboid"]
    # Reported with the length the longer side, whichever way round the search found it.
    assert fit.params["length_m"] >= fit.params["width_m"]
    assert fit.params["length_m"] == pytest.approx(1.6, abs=0.15)
    assert fit.params["width_m"] == pytest.approx(0.9, abs=0.2)
    assert fit.params["height_m"] == pytest.approx(0.5, abs=0.1)
    assert abs((fit.params["orientation_deg"] - 30.0 + 90.0) % 180.0 - 90.0) < 10.0


def test_long_cylinder_is_searched_only_where_it_can_matter():
    shape, centre = _grid()
    from mlo.shapes import cylinder_height

    # A short highlight: no length on the long cylinder's grid is plausible for it.
    short = cylinder_height(
        shape, PA, PC, radius_m=0.3, length_m=1.2, orientation_deg=0.0, center_rc=centre
    )
    fits = classify_contact(_contact(short), clutter_shapes=("long_cylinder",)).fits
    assert fits["long_cylinder"].skip_code == "cheap_factors_zero"
    # A 6 m pipe: the mine shapes already decide clutter (too long), no need to fit it.
    big = (200, 200), (100.0, 30.0)
    pipe = cylinder_height(
        big[0], PA, PC, radius_m=0.2, length_m=6.0, orientation_deg=5.0, center_rc=big[1]
    )
    plain = classify_contact(_contact(pipe))
    out = classify_contact(_contact(pipe), clutter_shapes=("long_cylinder",))
    assert out.fits["long_cylinder"].skip_code == "mines_decided_clutter"
    np.testing.assert_array_equal(out.mass, plain.mass)
    # 3.5 m: a cylinder mine at the edge of its lengths; the long cylinder is fitted.
    drum = cylinder_height(
        big[0], PA, PC, radius_m=0.3, length_m=3.5, orientation_deg=5.0, center_rc=big[1]
    )
    fits = classify_contact(_contact(drum), clutter_shapes=("long_cylinder",)).fits
    assert fits["long_cylinder"].skipped is None
    assert fits["long_cylinder"].params["length_m"] == pytest.approx(3.5, abs=0.3)
    assert fits["long_cylinder"].factors["par"] > 0


def test_clutter_models_lower_mine_memberships_only_through_the_reference():
    shape, centre = _grid()
    tyre = _contact(torus_height(shape, PA, PC, radius_m=0.5, tube_radius_m=0.15, center_rc=centre))
    plain = classify_contact(tyre)
    with_models = classify_contact(tyre, clutter_shapes=ALL)
    for cls in CLASSES:  # same fits of the mine shapes ...
        assert with_models.fits[cls].hausdorff_m == plain.fits[cls].hausdorff_m
        assert with_models.fits[cls].params == plain.fits[cls].params
    # ... the torus explains the shadow better, so the mine shapes' omega_haus falls ...
    assert (
        with_models.info["classify"]["best_hausdorff_m"]
        < plain.info["classify"]["best_hausdorff_m"]
    )
    assert all(
        with_models.fits[c].factors["haus"] <= plain.fits[c].factors["haus"] for c in CLASSES
    )
    assert any(with_models.fits[c].factors["haus"] < plain.fits[c].factors["haus"] for c in CLASSES)
    # ... and a margin larger than any distance leaves the mine memberships as they were.
    far = classify_contact(tyre, clutter_shapes=ALL, clutter_margin_m=100.0)
    np.testing.assert_array_equal(far.mass, plain.mass)
    record = far.provenance[-1]["params"]
    assert record["clutter_shapes"] == list(ALL)
    assert record["clutter_margin_m"] == 100.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"clutter_shapes": ("boat",)}, "unknown clutter shape"),
        ({"clutter_shapes": "cuboid"}, "list of names"),
        ({"clutter_margin_m": -0.1}, "clutter_margin_m"),
        ({"clutter_margin_m": float("nan")}, "clutter_margin_m"),
    ],
)
def test_bad_clutter_keywords_are_refused(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        validate_classify_parameters(**kwargs)


def test_a_clutter_shape_already_fitted_is_refused():
    shapes = {**SHAPES, "cuboid": CLUTTER_SHAPES["cuboid"]}
    with pytest.raises(ConfigError, match="already among the shapes"):
        validate_classify_parameters(shapes=shapes, clutter_shapes=("cuboid",))


def test_configuration_key_reaches_the_classify_stage():
    config = PipelineConfig().replace(classify={"clutter_shapes": ["torus", "rock"]})
    assert PipelineConfig.from_dict(tomllib.loads(config.to_toml())) == config
    # Set, the key is part of the classification's cache key.
    assert PipelineConfig().section_hash("classify") != config.section_hash("classify")
    shape, centre = _grid()
    tyre = _contact(torus_height(shape, PA, PC, radius_m=0.5, tube_radius_m=0.15, center_rc=centre))
    kw = {**config.classify.kwargs(), **config.evidence.kwargs()}
    (out,) = STAGES["classify"]([tyre], **kw)
    assert {"torus", "rock"} <= set(out.fits)
    with pytest.raises(ConfigError, match=r"\[classify\] clutter_shapes"):
        PipelineConfig().replace(classify={"clutter_shapes": ["torus", 3]})
