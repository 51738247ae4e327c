"""The shape table: read-only defaults, and a new shape added through the table alone."""

from __future__ import annotations

import dataclasses
import math
import types

import numpy as np
import pytest

from mlo import shapes
from mlo.classify import (
    ELONGATION,
    FLAT_CAP_DIMENSIONS,
    MINE_DIMENSIONS,
    classify_contact,
    omega_par,
)
from mlo.contact import CLASSES, FACTORS, ClassFit, Contact, ContactGeometry
from mlo.errors import ConfigError
from mlo.shadow import line_of_sight_shadow
from mlo.shapes import SHAPES, ShapeModel

PA, PC = 0.08, 0.05


def _hemisphere_kernel(dy, dx, cols):
    """A dome: half a sphere of radius r standing on its flat face, sunk by the burial."""
    r, burial = cols[0], cols[1]
    under = r * r - (dy * dy + dx * dx)
    top = np.sqrt(np.maximum(under, 0.0)) - burial
    return np.where(under >= 0, np.maximum(top, 0.0), 0.0)


#: A toy clutter shape: the sphere's model with a dome's kernel and full height r,
#: feeding no mass (``evidence=None``). One entry: nothing else names it.
HEMISPHERE = dataclasses.replace(
    SHAPES["sphere"],
    name="hemisphere",
    kernel=_hemisphere_kernel,
    full_height=lambda p: p[:, 0],
    params_full_height=lambda params: np.asarray(params["radius_m"], dtype=np.float64),
    start=shapes._partial(shapes._round_start, full_ratio=1.0),
    grids=shapes._partial(shapes._round_grids, height_ratio=shapes._ratio(1.0)),
    evidence=None,
    dimensions=types.MappingProxyType({"radius_m": (0.3, 1.0, 0.15)}),
    elongation=(10.0, 5.0, 0.0),
    joint=None,
)


def _dome_contact(radius=0.6, *, ground=20.0, altitude=8.0, shape=(60, 140)):
    geom = ContactGeometry(altitude, ground - 1.5, PA, PC, 0.0, "starboard")
    dy, dx = shapes.grid_m(shape, PA, PC, (shape[0] / 2, 1.5 / PC))
    h = _hemisphere_kernel(dy, dx, [radius, 0.0])
    shadow = line_of_sight_shadow(h, geom.ground_range(shape[1]), altitude)
    highlight = (h > 0) & ~shadow
    snippet = np.ones(shape, np.float32)
    return Contact("d1", "L", "starboard", 30.0, ground, geom, snippet, highlight, shadow)


def test_default_tables_are_read_only_and_from_the_models():
    assert list(SHAPES) == list(CLASSES)
    for table in (SHAPES, MINE_DIMENSIONS, ELONGATION, FLAT_CAP_DIMENSIONS):
        with pytest.raises(TypeError):
            table["cylinder"] = None
    with pytest.raises(TypeError):
        MINE_DIMENSIONS["sphere"]["radius_m"] = (0.0, 1.0, 0.1)
    assert MINE_DIMENSIONS["cylinder"] == {"radius_m": (0.2, 0.6, 0.1), "length_m": (1.0, 3.5, 0.5)}
    assert ELONGATION == {
        "cylinder": (1.5, 4.0, 0.6),
        "sphere": (10.0, 5.0, 0.0),
        "cone": (10.0, 5.0, 0.0),
    }
    assert FLAT_CAP_DIMENSIONS["cone"]["visible_height_ratio"] == (0.5, 1.5, 0.15)
    assert {SHAPES[c].evidence for c in CLASSES} == set(CLASSES)
    assert [SHAPES[c].search for c in CLASSES] == ["descent", "exhaustive", "exhaustive"]
    with pytest.raises(ValueError, match="search must be one of"):
        dataclasses.replace(SHAPES["sphere"], search="random")


def test_class_fit_factors_are_data():
    fit = ClassFit(0.2, {}, factors={"haus": 0.5, "par": 0.8, "high": 0.5})
    assert (fit.omega_haus, fit.omega_par, fit.omega_high) == (0.5, 0.8, 0.5)
    assert fit.omega_final == 0.5 * 0.8 * 0.5 and fit.skip_code is None
    legacy = ClassFit(0.2, {}, 0.5, 0.8, 0.5, 0.2)  # positional, as before
    assert legacy.factors == fit.factors and legacy.omega_final == 0.2
    assert math.isnan(ClassFit(0.2, {}, factors={"haus": 1.0}).omega_par)
    with pytest.raises(TypeError, match="not both"):
        ClassFit(0.2, {}, 0.5, factors={"haus": 0.5})


def test_skip_codes_beside_the_messages():
    c = _dome_contact()
    out = classify_contact(dataclasses.replace(c, shadow_mask=np.zeros_like(c.shadow_mask)))
    assert {f.skip_code for f in out.fits.values()} == {"empty_shadow"}
    assert out.estimates is None
    pipe = classify_contact(c, elongation_table={**ELONGATION, "cylinder": (20.0, 30.0, 0.0)})
    assert pipe.fits["cylinder"].skip_code == "cheap_factors_zero"
    assert pipe.fits["cylinder"].skipped.startswith("cheap factors zero (omega_high=0")
    assert pipe.estimates is not None
    assert pipe.estimates.height_m == pipe.info["classify"]["initial"]["height_m"]


def test_a_toy_shape_added_through_the_table_alone():
    import pandas as pd

    from pipeline.report import contacts_table

    contact = _dome_contact()
    table = {**SHAPES, "hemisphere": HEMISPHERE}
    out = classify_contact(contact, shapes=table)
    assert list(out.fits) == [*CLASSES, "hemisphere"]
    dome = out.fits["hemisphere"]
    assert list(dome.factors) == list(FACTORS) and dome.skipped is None
    assert dome.params["radius_m"] == pytest.approx(0.6, abs=0.15)
    assert dome.hausdorff_m <= min(out.fits[c].hausdorff_m for c in CLASSES) + 1e-9
    assert out.provenance[-1]["params"]["shapes"] == [*CLASSES, "hemisphere"]
    # Its membership feeds no mass: the mass is the mine classes' alone.
    from mlo.evidence import mass_from_memberships

    expected = mass_from_memberships(*(out.fits[c].omega_final for c in CLASSES))
    np.testing.assert_array_equal(out.mass, expected)
    # ... and its columns follow the mine classes' in the contacts table.
    df = contacts_table([out])
    for column in ("hausdorff_m", "omega_haus", "omega_final", "skipped", "radius_m"):
        assert f"hemisphere_{column}" in df.columns
    assert df["hemisphere_omega_final"].iloc[0] == pytest.approx(dome.omega_final)
    assert isinstance(df, pd.DataFrame)
    # Mapped onto the sphere's mass bit instead, the larger membership is the sphere's.
    as_sphere = {**SHAPES, "hemisphere": dataclasses.replace(HEMISPHERE, evidence="sphere")}
    out2 = classify_contact(contact, shapes=as_sphere)
    w = [out2.fits[c].omega_final for c in CLASSES]
    w[1] = max(w[1], out2.fits["hemisphere"].omega_final)
    np.testing.assert_array_equal(out2.mass, mass_from_memberships(*w))
    assert omega_par("hemisphere", {"radius_m": 0.6}, shapes=table) == 1.0


def test_bad_shape_tables_are_refused():
    contact = _dome_contact()
    with pytest.raises(ConfigError, match="must be a ShapeModel named 'dome'"):
        classify_contact(contact, shapes={**SHAPES, "dome": HEMISPHERE})
    bad = dataclasses.replace(HEMISPHERE, evidence="clutter")
    with pytest.raises(ConfigError, match="evidence must be one of"):
        classify_contact(contact, shapes={**SHAPES, "hemisphere": bad})
    assert isinstance(HEMISPHERE, ShapeModel)
