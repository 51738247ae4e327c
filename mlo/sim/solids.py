"""True 3-D solids with analytic, vectorised ray-surface intersection.

Every solid answers :meth:`Solid.intersect` for a batch of rays: the distance
along each ray to the first entry point on its surface and the outward unit
normal there. Rays come from above (the sonar), so a solid's buried bottom face
is never an entry point and is not modelled; the part of a solid below the
seabed is hidden by the seabed itself in :mod:`mlo.sim.render` (a hit below the
seabed is occluded by the seabed samples in front of it).

Coordinates are the scene's local frame: x east, y north, z up, metres.
Bearings are degrees clockwise from north (grid north of the scene).

Unlike the classifier's height maps these solids have undersides (a sphere's
or a lying cylinder's lower half overhangs the seabed and shadows it), flat and
hollow parts (a tyre's hole shows seabed), and any mix of them (irregular rocks
are unions of rotated ellipsoids).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Box",
    "Compound",
    "Ellipsoid",
    "HorizontalCylinder",
    "Material",
    "Solid",
    "VerticalFrustum",
]

_EPS = 1e-9


@dataclass(frozen=True)
class Material:
    """Backscatter law of a surface.

    ``sigma(i) = lambert * cos(i)**2 + specular * exp(-0.5 * (i / specular_width)**2)``
    per unit surface area, with ``i`` the local incidence angle (from the normal).

    Attributes
    ----------
    lambert : float
        Lambert coefficient (linear, per unit area).
    specular : float
        Peak of the specular lobe (linear, per unit area).
    specular_width_deg : float
        Standard deviation of the specular lobe, degrees.
    """

    lambert: float = 0.05
    specular: float = 0.5
    specular_width_deg: float = 6.0

    def sigma_over_cos(self, cos_i: np.ndarray) -> np.ndarray:
        """``sigma(i) / cos(i)``: backscatter per unit area of the ray tube's cross-section."""
        cos_i = np.clip(cos_i, 1e-3, 1.0)
        inc = np.arccos(cos_i)
        width = np.deg2rad(self.specular_width_deg)
        return self.lambert * cos_i + self.specular * np.exp(-0.5 * (inc / width) ** 2) / cos_i


def _rot_z(bearing_deg: float) -> np.ndarray:
    """Rotation whose columns are the local axes: u along the bearing, v 90 deg clockwise, z up."""
    b = np.deg2rad(bearing_deg)
    u = np.array([np.sin(b), np.cos(b), 0.0])  # along the bearing
    v = np.array([np.cos(b), -np.sin(b), 0.0])  # 90 degrees clockwise of the bearing
    w = np.array([0.0, 0.0, 1.0])
    return np.stack([u, v, w], axis=1)


def _safe_recip(x: np.ndarray) -> np.ndarray:
    """1/x with exact zeros replaced by a tiny signed value, so slab tests need no warnings."""
    x = np.where(np.abs(x) < 1e-12, np.where(x < 0, -1e-12, 1e-12), x)
    return 1.0 / x


@dataclass
class Solid(abc.ABC):
    """Base class: a solid with a bounding sphere and a material.

    Attributes
    ----------
    center : ndarray, shape (3,)
        Centre of the bounding sphere, scene metres.
    bound_radius : float
        Radius of a sphere that contains the solid.
    material : Material
    """

    center: np.ndarray
    bound_radius: float
    material: Material = field(default_factory=Material)

    @abc.abstractmethod
    def intersect(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First entry of each ray into the solid.

        Parameters
        ----------
        origins, dirs : ndarray, shape (n, 3)
            Ray origins and unit directions.

        Returns
        -------
        t : ndarray, shape (n,)
            Distance to the entry point (``inf`` for a miss).
        normal : ndarray, shape (n, 3)
            Outward unit normal at the entry point (undefined for a miss).
        """


@dataclass
class Ellipsoid(Solid):
    """An ellipsoid with semi-axes ``semi_axes`` along its local (u, v, w) axes.

    The local u axis points along ``bearing_deg`` and is tilted up by
    ``tilt_deg`` (rotation about the local v axis), so rocks can lie at any angle.
    A sphere is an ellipsoid with equal semi-axes.
    """

    semi_axes: tuple[float, float, float] = (1.0, 1.0, 1.0)
    bearing_deg: float = 0.0
    tilt_deg: float = 0.0

    def __post_init__(self) -> None:
        rot = _rot_z(self.bearing_deg)
        t = np.deg2rad(self.tilt_deg)
        tilt = np.array(
            [[np.cos(t), 0.0, -np.sin(t)], [0.0, 1.0, 0.0], [np.sin(t), 0.0, np.cos(t)]]
        )
        self._rot = rot @ tilt  # columns: local axes in scene coordinates
        self._scale = np.asarray(self.semi_axes, dtype=np.float64)

    def intersect(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        o = ((origins - self.center) @ self._rot) / self._scale
        d = (dirs @ self._rot) / self._scale
        a = np.einsum("ij,ij->i", d, d)
        b = 2.0 * np.einsum("ij,ij->i", o, d)
        c = np.einsum("ij,ij->i", o, o) - 1.0
        disc = b * b - 4.0 * a * c
        hit = disc >= 0.0
        t = np.full(a.shape, np.inf)
        t_hit = (-b[hit] - np.sqrt(disc[hit])) / (2.0 * a[hit])
        t[hit] = np.where(t_hit > _EPS, t_hit, np.inf)
        p = o + np.where(np.isfinite(t), t, 0.0)[:, None] * d
        n = (p / self._scale) @ self._rot.T
        n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-30
        return t, n


@dataclass
class HorizontalCylinder(Solid):
    """A finite circular cylinder whose axis is horizontal, along ``bearing_deg``.

    ``center`` is the centre of the axis; flat end caps at +-``length / 2``.
    """

    radius: float = 0.5
    length: float = 2.0
    bearing_deg: float = 0.0

    def intersect(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b = np.deg2rad(self.bearing_deg)
        axis = np.array([np.sin(b), np.cos(b), 0.0])
        o = origins - self.center
        along = o @ axis
        da = dirs @ axis
        op = o - along[:, None] * axis
        dp = dirs - da[:, None] * axis
        a2 = np.einsum("ij,ij->i", dp, dp)
        b2 = 2.0 * np.einsum("ij,ij->i", op, dp)
        c2 = np.einsum("ij,ij->i", op, op) - self.radius**2
        disc = b2 * b2 - 4.0 * a2 * c2
        ok = (disc >= 0.0) & (a2 > 1e-12)
        t_side = np.full(a2.shape, np.inf)
        root = (-b2[ok] - np.sqrt(disc[ok])) / (2.0 * a2[ok])
        t_side[ok] = root
        u_side = along + np.where(ok, t_side, 0.0) * da
        t_side = np.where((t_side > _EPS) & (np.abs(u_side) <= self.length / 2), t_side, np.inf)
        t_best = t_side
        n = op + np.where(np.isfinite(t_side), t_side, 0.0)[:, None] * dp
        n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-30
        inv = _safe_recip(da)
        for sign in (-1.0, 1.0):
            t_cap = (sign * self.length / 2 - along) * inv
            pc = op + t_cap[:, None] * dp
            inside = np.einsum("ij,ij->i", pc, pc) <= self.radius**2
            # an entry through this cap moves towards the solid: against the cap's normal
            entering = (sign * da) < 0.0
            t_cap = np.where(inside & entering & (t_cap > _EPS), t_cap, np.inf)
            better = t_cap < t_best
            t_best = np.where(better, t_cap, t_best)
            n[better] = sign * axis
        return t_best, n


@dataclass
class VerticalFrustum(Solid):
    """A vertical-axis truncated cone, optionally hollow (a tyre lying flat).

    ``base`` is the centre of the base circle (which may lie below the seabed
    when buried). Lateral surface from ``base_radius`` at the base to
    ``top_radius`` at ``height``; a flat top; with ``inner_radius > 0`` a
    vertical hole through the middle whose inner wall faces the axis.
    ``top_radius == base_radius`` is an upright cylinder; ``top_radius == 0``
    a full cone.
    """

    base: np.ndarray = field(default_factory=lambda: np.zeros(3))
    base_radius: float = 0.5
    top_radius: float = 0.25
    height: float = 0.4
    inner_radius: float = 0.0

    def intersect(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        o = origins - self.base
        k = (self.top_radius - self.base_radius) / self.height
        dx, dy, dz = dirs[:, 0], dirs[:, 1], dirs[:, 2]
        ox, oy, oz = o[:, 0], o[:, 1], o[:, 2]
        rho0 = self.base_radius + k * oz
        a = dx * dx + dy * dy - k * k * dz * dz
        b = 2.0 * (ox * dx + oy * dy) - 2.0 * k * dz * rho0
        c = ox * ox + oy * oy - rho0 * rho0
        disc = b * b - 4.0 * a * c
        ok = (disc >= 0.0) & (np.abs(a) > 1e-12)
        sq = np.sqrt(np.where(ok, disc, 0.0))
        den = np.where(ok, 2.0 * a, 1.0)
        t_best = np.full(a.shape, np.inf)
        n = np.zeros_like(o)
        for root in ((-b - sq) / den, (-b + sq) / den):
            z = oz + root * dz
            rho = self.base_radius + k * z
            valid = ok & (root > _EPS) & (z >= 0.0) & (z <= self.height) & (rho >= 0.0)
            better = valid & (root < t_best)
            t_best = np.where(better, root, t_best)
            px, py = ox + root * dx, oy + root * dy
            nn = np.stack([px, py, -k * rho], axis=1)
            nn /= np.linalg.norm(nn, axis=1, keepdims=True) + 1e-30
            n[better] = nn[better]
        # flat top (an annulus when hollow)
        t_top = (self.height - oz) * _safe_recip(dz)
        px, py = ox + t_top * dx, oy + t_top * dy
        r2 = px * px + py * py
        on_top = (r2 <= self.top_radius**2) & (r2 >= self.inner_radius**2) & (dz < 0.0)
        t_top = np.where(on_top & (t_top > _EPS), t_top, np.inf)
        better = t_top < t_best
        t_best = np.where(better, t_top, t_best)
        n[better] = (0.0, 0.0, 1.0)
        if self.inner_radius > 0.0:
            # inner wall of the hole: the ray leaves the hole's cylinder (larger root)
            a_i = dx * dx + dy * dy
            b_i = 2.0 * (ox * dx + oy * dy)
            c_i = ox * ox + oy * oy - self.inner_radius**2
            disc_i = b_i * b_i - 4.0 * a_i * c_i
            ok_i = (disc_i >= 0.0) & (a_i > 1e-12)
            t_in = (-b_i + np.sqrt(np.where(ok_i, disc_i, 0.0))) / np.where(ok_i, 2 * a_i, 1.0)
            z = oz + t_in * dz
            valid = ok_i & (t_in > _EPS) & (z >= 0.0) & (z <= self.height)
            better = valid & (t_in < t_best)
            t_best = np.where(better, t_in, t_best)
            px, py = ox + t_in * dx, oy + t_in * dy
            nn = np.stack([-px, -py, np.zeros_like(px)], axis=1)
            nn /= np.linalg.norm(nn, axis=1, keepdims=True) + 1e-30
            n[better] = nn[better]
        return t_best, n


@dataclass
class Box(Solid):
    """A rectangular box, ``size`` = (length along ``bearing_deg``, width, height).

    ``center`` is the box's centre (the centre of the bounding sphere).
    """

    size: tuple[float, float, float] = (1.0, 0.5, 0.5)
    bearing_deg: float = 0.0

    def intersect(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rot = _rot_z(self.bearing_deg)
        o = (origins - self.center) @ rot
        d = dirs @ rot
        half = np.asarray(self.size, dtype=np.float64) / 2
        inv = _safe_recip(d)
        t1 = (-half - o) * inv
        t2 = (half - o) * inv
        t_lo = np.minimum(t1, t2)
        t_hi = np.maximum(t1, t2)
        t_near = t_lo.max(axis=1)
        t_far = t_hi.min(axis=1)
        face = t_lo.argmax(axis=1)
        hit = (t_near <= t_far) & (t_near > _EPS)
        t = np.where(hit, t_near, np.inf)
        local_n = np.zeros_like(o)
        rows = np.arange(o.shape[0])
        local_n[rows, face] = -np.sign(d[rows, face])
        return t, local_n @ rot.T


@dataclass
class Compound(Solid):
    """The union of several solids (an irregular rock, a cluster of boulders)."""

    parts: tuple[Solid, ...] = ()

    def intersect(self, origins: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t_best = np.full(origins.shape[0], np.inf)
        n_best = np.zeros_like(origins)
        for part in self.parts:
            t, n = part.intersect(origins, dirs)
            better = t < t_best
            t_best = np.where(better, t, t_best)
            n_best[better] = n[better]
        return t_best, n_best
