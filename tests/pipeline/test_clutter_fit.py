"""Evidence for clutter from clutter models that fit a target's shadows (fuse.ClutterFits)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mlo import evidence as ev
from mlo.contact import ClassFit
from pipeline import fuse
from pipeline.config import PipelineConfig
from pipeline.fuse import clutter_fit_margin, clutter_fit_mass, fuse_targets
from tests.pipeline.test_fuse import make_contact

CLUTTER = 1 << ev.FRAME.index("clutter")


def _with_torus(contact, torus_m, *, mine_m=0.2):
    """A view whose mine shapes fit at ``mine_m`` and whose torus fit is ``torus_m``."""
    fits = {k: dataclasses.replace(f, hausdorff_m=mine_m) for k, f in contact.fits.items()}
    fits["torus"] = ClassFit(hausdorff_m=torus_m, params={"radius_m": 0.5})
    return dataclasses.replace(contact, fits=fits)


def _cone_view(cid, leg, torus_m=None, **kw):
    c = make_contact(cid, leg, (0.05, 0.1, 0.9), **kw)
    return c if torus_m is None else _with_torus(c, torus_m)


def test_margin_is_the_mean_over_usable_views():
    views = [_cone_view("a-1", "a", 0.15), _cone_view("b-1", "b", 0.19), _cone_view("c-1", "c")]
    # Margins -0.05 and -0.01 (the third view fitted no torus): mean -0.03.
    assert clutter_fit_margin(views, "torus") == pytest.approx(-0.03)
    # A view nearer nadir than ground range / altitude 1 does not count ...
    near = _cone_view("d-1", "d", 0.0, ground_range=5.0)
    assert clutter_fit_margin([*views, near], "torus") == pytest.approx(-0.03)
    # ... nor a tie (it says nothing about the shape), nor a failed search (inf).
    tie = _cone_view("e-1", "e", 0.2)
    assert clutter_fit_margin([*views, tie], "torus") == pytest.approx(-0.03)
    assert np.isnan(clutter_fit_margin([tie], "torus"))
    assert np.isnan(clutter_fit_margin(views[2:], "torus"))
    assert np.isnan(clutter_fit_margin([_cone_view("f-1", "f", np.inf)], "torus"))


@pytest.mark.parametrize(
    ("torus_m", "support"),
    [(0.10, 1.0), (0.15, 1.0), (0.175, 0.5), (0.2 + 0.01, 0.0), (0.5, 0.0)],
)
def test_support_follows_the_ramp(torus_m, support):
    mass, margins = clutter_fit_mass([_cone_view("a-1", "a", torus_m)], weight=0.9)
    assert margins["torus"] == pytest.approx(torus_m - 0.2)
    assert mass[CLUTTER] == pytest.approx(0.9 * support, abs=1e-9)
    assert mass[ev.THETA] == pytest.approx(1.0 - 0.9 * support, abs=1e-9)


def test_without_clutter_fits_fusion_is_unchanged():
    views = [_cone_view("a-1", "a"), _cone_view("b-1", "b")]
    on = fuse_targets(views, [0, 0], [0.0, 0.0], [0.0, 0.0])
    off = fuse_targets(
        views,
        [0, 0],
        [0.0, 0.0],
        [0.0, 0.0],
        sources=fuse.evidence_sources(clutter_fit_weight=None),
    )
    np.testing.assert_array_equal(on[0].mass, off[0].mass)
    assert "clutter_fit" not in on[0].info.get("evidence", {})


def test_a_torus_that_explains_every_view_makes_the_target_clutter():
    cones = [_cone_view("a-1", "a", 0.35), _cone_view("b-1", "b", 0.30)]  # torus worse: a mine
    (mine,) = fuse_targets(cones, [0, 0], [0.0, 0.0], [0.0, 0.0])
    assert mine.decision == "cone"
    tyres = [_cone_view("a-1", "a", 0.12), _cone_view("b-1", "b", 0.14)]  # clearly better
    (tyre,) = fuse_targets(tyres, [0, 0], [0.0, 0.0], [0.0, 0.0])
    assert tyre.decision == "clutter"
    assert tyre.info["evidence"]["clutter_fit"] == pytest.approx(0.99)


def test_options_from_the_configuration_and_bad_values_refused():
    config = PipelineConfig().replace(fuse={"clutter_fit_ramps_m": {"torus": [-0.05, 0.0]}})
    (source,) = [s for s in config.fuse.sources() if s.name == "clutter_fit"]
    assert source.record()["clutter_fit_ramps_m"] == {"torus": [-0.05, 0.0]}
    for bad, match in [
        ({"clutter_fit_weight": 1.0}, "clutter_fit_weight must be in"),
        ({"clutter_fit_ramps_m": {"boat": [0.0, 1.0]}}, "unknown clutter model 'boat'"),
        ({"clutter_fit_ramps_m": {"torus": [0.1, 0.0]}}, "full < none"),
        ({"clutter_fit_ramps_m": {}}, "must be a table"),
    ]:
        with pytest.raises(Exception, match=match):
            PipelineConfig().replace(fuse=bad)
