"""Analytic ray-solid intersections against brute-force marching of inside tests."""

from __future__ import annotations

import numpy as np
import pytest

from mlo.sim.solids import Box, Compound, Ellipsoid, HorizontalCylinder, VerticalFrustum


def _inside_ellipsoid(e, p):
    q = ((p - e.center) @ e._rot) / e._scale
    return np.einsum("...k,...k->...", q, q) < 1.0


def _inside_hcyl(c, p):
    b = np.deg2rad(c.bearing_deg)
    axis = np.array([np.sin(b), np.cos(b), 0.0])
    o = p - c.center
    u = o @ axis
    perp = o - u[..., None] * axis
    return (np.abs(u) < c.length / 2) & (np.einsum("...k,...k->...", perp, perp) < c.radius**2)


def _inside_frustum(f, p):
    o = p - f.base
    rho = f.base_radius + (f.top_radius - f.base_radius) * o[..., 2] / f.height
    r = np.hypot(o[..., 0], o[..., 1])
    return (o[..., 2] > 0) & (o[..., 2] < f.height) & (r < rho) & (r > f.inner_radius)


def _inside_box(bx, p):
    b = np.deg2rad(bx.bearing_deg)
    u = np.array([np.sin(b), np.cos(b), 0.0])
    v = np.array([np.cos(b), -np.sin(b), 0.0])
    o = p - bx.center
    half = np.asarray(bx.size) / 2
    return (np.abs(o @ u) < half[0]) & (np.abs(o @ v) < half[1]) & (np.abs(o[..., 2]) < half[2])


SOLIDS = [
    (
        Ellipsoid(
            center=np.array([0.0, 0.0, 0.3]),
            bound_radius=1.0,
            semi_axes=(0.9, 0.5, 0.4),
            bearing_deg=30.0,
            tilt_deg=15.0,
        ),
        _inside_ellipsoid,
    ),
    (
        HorizontalCylinder(
            center=np.array([0.0, 0.0, 0.3]),
            bound_radius=1.2,
            radius=0.3,
            length=2.0,
            bearing_deg=60.0,
        ),
        _inside_hcyl,
    ),
    (
        VerticalFrustum(
            center=np.array([0.0, 0.0, 0.3]),
            bound_radius=1.0,
            base=np.array([0.0, 0.0, 0.0]),
            base_radius=0.7,
            top_radius=0.3,
            height=0.6,
        ),
        _inside_frustum,
    ),
    (
        VerticalFrustum(
            center=np.array([0.0, 0.0, 0.15]),
            bound_radius=0.7,
            base=np.array([0.0, 0.0, 0.0]),
            base_radius=0.5,
            top_radius=0.5,
            height=0.3,
            inner_radius=0.3,
        ),
        _inside_frustum,
    ),
    (
        Box(
            center=np.array([0.0, 0.0, 0.3]),
            bound_radius=1.2,
            size=(1.6, 0.8, 0.6),
            bearing_deg=20.0,
        ),
        _inside_box,
    ),
]


@pytest.mark.parametrize(("solid", "inside"), SOLIDS)
def test_first_hit_matches_marching(solid, inside):
    rng = np.random.default_rng(0)
    n = 300
    # rays from a sonar-like height towards points around the solid
    origins = np.column_stack(
        [rng.uniform(-15, -5, n), rng.uniform(-3, 3, n), rng.uniform(4, 9, n)]
    )
    targets = np.column_stack([rng.uniform(-1.2, 1.2, n), rng.uniform(-1.2, 1.2, n), np.zeros(n)])
    d = targets - origins
    dist = np.linalg.norm(d, axis=1)
    d /= dist[:, None]
    t, normal = solid.intersect(origins, d)
    step = 2e-3
    s = np.arange(0, dist.max() + 0.01, step)
    pts = origins[:, None, :] + s[None, :, None] * d[:, None, :]
    ins = inside(solid, pts) & (s[None, :] <= dist[:, None])
    hit_m = ins.any(axis=1)
    first = np.where(hit_m, s[ins.argmax(axis=1)], np.inf)
    # the same rays hit; grazing rays may differ by one marching step
    agree = np.isfinite(t) == hit_m
    assert agree.mean() > 0.98
    both = np.isfinite(t) & hit_m
    assert both.sum() > 50
    np.testing.assert_allclose(t[both], first[both], atol=2 * step)
    # normals are unit and face the incoming ray
    np.testing.assert_allclose(np.linalg.norm(normal[both], axis=1), 1.0, atol=1e-9)
    assert np.all(np.einsum("ij,ij->i", normal[both], d[both]) < 1e-9)


def test_compound_is_union():
    a = Ellipsoid(center=np.array([0.0, 0.0, 0.0]), bound_radius=0.5, semi_axes=(0.5, 0.5, 0.5))
    b = Ellipsoid(center=np.array([0.8, 0.0, 0.0]), bound_radius=0.5, semi_axes=(0.5, 0.5, 0.5))
    u = Compound(center=np.zeros(3), bound_radius=1.5, parts=(a, b))
    o = np.array([[5.0, 0.0, 0.0], [-5.0, 0.0, 0.0], [0.0, 5.0, 3.0]])
    d = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t, _ = u.intersect(o, d)
    np.testing.assert_allclose(t[:2], [5.0 - 1.3, 5.0 - 0.5])
    assert np.isinf(t[2])


def test_tyre_hole_shows_seabed():
    tyre = VerticalFrustum(
        center=np.array([0.0, 0.0, 0.15]),
        bound_radius=0.7,
        base=np.zeros(3),
        base_radius=0.5,
        top_radius=0.5,
        height=0.3,
        inner_radius=0.3,
    )
    down = np.array([[0.0, 0.0, -1.0]])
    t, _ = tyre.intersect(np.array([[0.0, 0.0, 5.0]]), down)
    assert np.isinf(t[0])  # straight down the hole: no hit
    t, n = tyre.intersect(np.array([[0.4, 0.0, 5.0]]), down)
    assert t[0] == pytest.approx(4.7) and n[0, 2] == pytest.approx(1.0)
