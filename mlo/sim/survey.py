"""Surveys: lawn-mower plans, vehicle motion and navigation error.

A :class:`SurveySpec` says everything about a simulated survey: the scene
(seabed and how many objects), the plan (parallel lines with alternating
direction, optional cross lines), the vehicle's motion (speed, altitude,
heading wander, crab, pitch and roll that all vary slowly) and the navigation
error written into the files (a per-leg offset, a slowly varying drift and
per-ping jitter on position; a bias and jitter on heading). The truth keeps the
true track.

Scene coordinates are metres east/north of the survey origin on its UTM grid
(``x = easting - E0``, ``y = northing - N0``); :class:`LocalGrid` converts to
WGS84 and gives the true bearing of grid north (meridian convergence), so
headings written to the legs are true headings.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyproj
from pyproj.aoi import AreaOfInterest
from pyproj.database import query_utm_crs_info
from scipy import ndimage

from mlo.sim.render import SonarSpec
from mlo.sim.scene import RippleField, SeabedSpec, SedimentPatch

__all__ = [
    "LegPlan",
    "LocalGrid",
    "MotionSpec",
    "NavErrorSpec",
    "SurveySpec",
    "Track",
    "lawnmower_plan",
    "simulate_track",
]


@dataclass(frozen=True)
class MotionSpec:
    """How the vehicle moves (every variation is a smooth random process).

    Attributes
    ----------
    speed_m_s, speed_variation : float
        Mean speed and its relative rms variation.
    altitude_m, altitude_variation_m : float
        Mean altitude above the seabed and its rms variation.
    heading_wander_deg : float
        Rms slow wander of the track direction about the planned line.
    crab_deg : float
        Rms difference between heading and track direction (current).
    cross_track_m : float
        Rms cross-track deviation from the planned line.
    pitch_deg, roll_deg : float
        Rms pitch and roll.
    period_s : float
        Correlation time of speed, altitude and heading variations.
    attitude_period_s : float
        Correlation time of pitch and roll.
    """

    speed_m_s: float = 1.8
    speed_variation: float = 0.05
    altitude_m: float = 7.5
    altitude_variation_m: float = 0.8
    heading_wander_deg: float = 1.0
    crab_deg: float = 1.5
    cross_track_m: float = 1.0
    pitch_deg: float = 1.0
    roll_deg: float = 1.5
    period_s: float = 30.0
    attitude_period_s: float = 6.0


@dataclass(frozen=True)
class NavErrorSpec:
    """Navigation error written into the legs (the truth keeps the true track).

    Attributes
    ----------
    offset_m : float
        Rms of a constant per-leg position offset (each axis).
    drift_m, drift_period_s : float
        Rms and correlation time of a slowly varying position error (each axis).
    jitter_m : float
        Rms per-ping position jitter.
    heading_bias_deg, heading_jitter_deg : float
        Rms per-leg heading bias and per-ping heading noise.
    """

    offset_m: float = 1.5
    drift_m: float = 0.7
    drift_period_s: float = 40.0
    jitter_m: float = 0.08
    heading_bias_deg: float = 0.5
    heading_jitter_deg: float = 0.2


def _default_seabed() -> SeabedSpec:
    return SeabedSpec(
        extent_m=(-112.0, 112.0, -125.0, 125.0),
        grid_m=0.2,
        base="sand",
        slope=(0.006, -0.004),
        roughness_rms_m=0.02,
        roughness_corr_m=1.0,
        ripples=(
            RippleField(
                center_m=(25.0, -25.0),
                radius_m=45.0,
                wavelength_m=0.8,
                amplitude_m=0.02,
                crest_bearing_deg=30.0,
                edge_m=8.0,
            ),
            RippleField(
                center_m=(-45.0, 45.0),
                radius_m=35.0,
                wavelength_m=1.2,
                amplitude_m=0.03,
                crest_bearing_deg=110.0,
                edge_m=8.0,
            ),
        ),
        patches=(
            SedimentPatch(center_m=(-40.0, -35.0), radius_m=25.0, kind="mud", edge_m=8.0),
            SedimentPatch(center_m=(45.0, 40.0), radius_m=18.0, kind="gravel", edge_m=6.0),
            SedimentPatch(center_m=(5.0, 10.0), radius_m=10.0, kind="rock", edge_m=4.0),
        ),
    )


@dataclass(frozen=True)
class SurveySpec:
    """A simulated survey: scene, plan, vehicle, sonar, errors.

    Attributes
    ----------
    seed : int
        Everything random is drawn from ``numpy.random.SeedSequence(seed)``.
    origin_lat, origin_lon : float
        WGS84 position of the scene origin.
    n_lines, line_spacing_m, line_length_m, line_heading_deg : int, float, float, float
        Parallel lines (alternating direction), centred on the origin.
    n_cross_lines, cross_spacing_m : int, float
        Lines at right angles to the first set, centred on the origin.
    n_objects : int
        Objects placed in ``object_area_m`` (half-widths east, north).
    object_area_m : (float, float)
    min_separation_m : float
        Smallest distance between two object centres.
    seabed : SeabedSpec
    sonar : SonarSpec
    motion : MotionSpec
    nav : NavErrorSpec
    water_depth_m : float
        Depth of the seabed at the origin (sets the sonar depth).
    start_time : str
        ISO time of the first ping of the first leg.
    leg_gap_s : float
        Time between the end of one leg and the start of the next.
    faint_mine_fraction : float
        Chance that a mine is of glass fibre (a faint echo) instead of metal; default 0.
    deep_burial_fraction : float
        Chance that a mine is deeply buried (0.4-0.7 of its radius, of its height for a
        cone) instead of the usual 0-0.4 of the radius; default 0. Both are drawn from
        their own stream, so a survey with them has the same objects at the same places.
    """

    seed: int = 20260614
    origin_lat: float = 48.4520
    origin_lon: float = -68.5110
    n_lines: int = 4
    line_spacing_m: float = 35.0
    line_length_m: float = 120.0
    line_heading_deg: float = 0.0
    n_cross_lines: int = 2
    cross_spacing_m: float = 35.0
    n_objects: int = 24
    object_area_m: tuple[float, float] = (45.0, 42.0)
    min_separation_m: float = 9.0
    seabed: SeabedSpec = field(default_factory=_default_seabed)
    sonar: SonarSpec = field(default_factory=SonarSpec)
    motion: MotionSpec = field(default_factory=MotionSpec)
    nav: NavErrorSpec = field(default_factory=NavErrorSpec)
    water_depth_m: float = 22.0
    start_time: str = "2026-06-14T09:00:00"
    leg_gap_s: float = 60.0
    faint_mine_fraction: float = 0.0
    deep_burial_fraction: float = 0.0

    def __post_init__(self) -> None:
        for name, value in (
            ("faint_mine_fraction", self.faint_mine_fraction),
            ("deep_burial_fraction", self.deep_burial_fraction),
        ):
            if not 0.0 <= value <= 1.0:
                msg = f"{name} must be in [0, 1], got {value}"
                raise ValueError(msg)
        if self.n_lines + self.n_cross_lines < 1:
            msg = "a survey needs at least one leg (n_lines + n_cross_lines >= 1)"
            raise ValueError(msg)
        if self.n_objects < 0:
            msg = f"n_objects must be >= 0, got {self.n_objects}"
            raise ValueError(msg)

    @property
    def ping_rate_hz(self) -> float:
        """Ping rate: the two-way travel time to the last sample, plus 10 %."""
        return self.sonar.sound_speed_m_s / (2.0 * self.sonar.slant_range_max_m) / 1.1


@dataclass(frozen=True)
class LegPlan:
    """One planned line: start point (scene metres), heading (grid degrees), length."""

    leg_id: str
    start_xy: tuple[float, float]
    heading_deg: float
    length_m: float


def lawnmower_plan(spec: SurveySpec) -> list[LegPlan]:
    """The legs of a lawn-mower survey: parallel lines in alternating directions, then cross lines.

    Parameters
    ----------
    spec : SurveySpec

    Returns
    -------
    list of LegPlan
        Ids ``leg_00``, ``leg_01``, ... in the order flown.
    """
    plans = []
    half = spec.line_length_m / 2
    for group, (n, spacing, heading) in enumerate(
        (
            (spec.n_lines, spec.line_spacing_m, spec.line_heading_deg),
            (spec.n_cross_lines, spec.cross_spacing_m, spec.line_heading_deg + 90.0),
        )
    ):
        hd = np.deg2rad(heading)
        along = np.array([np.sin(hd), np.cos(hd)])
        right = np.array([np.cos(hd), -np.sin(hd)])
        for i in range(n):
            offset = (i - (n - 1) / 2) * spacing
            forward = (i + group) % 2 == 0
            direction = along if forward else -along
            start = offset * right - half * direction
            plans.append(
                LegPlan(
                    leg_id=f"leg_{len(plans):02d}",
                    start_xy=(float(start[0]), float(start[1])),
                    heading_deg=float((heading if forward else heading + 180.0) % 360.0),
                    length_m=float(spec.line_length_m),
                )
            )
    return plans


@dataclass
class Track:
    """True and recorded motion of one leg, per ping.

    Attributes
    ----------
    time_s : ndarray, shape (n,)
        Seconds from the leg's first ping.
    xy : ndarray, shape (n, 2)
        True sonar position, scene metres.
    heading_deg : ndarray, shape (n,)
        True vehicle heading (grid bearing; beams are perpendicular to it).
    altitude_m, pitch_deg, roll_deg, speed_m_s : ndarray, shape (n,)
    nav_xy : ndarray, shape (n, 2)
        Position as recorded (with navigation error).
    nav_heading_deg : ndarray, shape (n,)
        Heading as recorded (grid bearing, with error).
    """

    time_s: np.ndarray
    xy: np.ndarray
    heading_deg: np.ndarray
    altitude_m: np.ndarray
    pitch_deg: np.ndarray
    roll_deg: np.ndarray
    speed_m_s: np.ndarray
    nav_xy: np.ndarray
    nav_heading_deg: np.ndarray


def _smooth(rng: np.random.Generator, n: int, corr_samples: float) -> np.ndarray:
    """Unit-rms smooth random process of ``n`` samples with Gaussian correlation."""
    pad = int(3 * corr_samples) + 1
    white = rng.standard_normal(n + 2 * pad)
    f = ndimage.gaussian_filter1d(white, max(corr_samples, 1e-3), mode="reflect")[pad : pad + n]
    return f / (np.sqrt(np.mean(f**2)) + 1e-12)


def simulate_track(plan: LegPlan, spec: SurveySpec, rng: np.random.Generator) -> Track:
    """Fly one planned line: true motion with smooth variations, and the recorded nav.

    Parameters
    ----------
    plan : LegPlan
    spec : SurveySpec
    rng : numpy.random.Generator

    Returns
    -------
    Track
    """
    m = spec.motion
    rate = spec.ping_rate_hz
    dt = 1.0 / rate
    n = int(np.ceil(plan.length_m / (m.speed_m_s * dt)))
    corr = m.period_s * rate / 2
    speed = m.speed_m_s * (1.0 + m.speed_variation * _smooth(rng, n, corr))
    track_dir = plan.heading_deg + m.heading_wander_deg * _smooth(rng, n, corr)
    heading = track_dir + m.crab_deg * (0.5 + 0.5 * _smooth(rng, n, corr))
    td = np.deg2rad(track_dir)
    step = speed * dt
    dx = np.concatenate([[0.0], np.cumsum(step[:-1] * np.sin(td[:-1]))])
    dy = np.concatenate([[0.0], np.cumsum(step[:-1] * np.cos(td[:-1]))])
    hd0 = np.deg2rad(plan.heading_deg)
    right = np.array([np.cos(hd0), -np.sin(hd0)])
    cross = m.cross_track_m * _smooth(rng, n, corr)
    xy = np.column_stack(
        [plan.start_xy[0] + dx + cross * right[0], plan.start_xy[1] + dy + cross * right[1]]
    )
    altitude = m.altitude_m + m.altitude_variation_m * _smooth(rng, n, corr)
    att = m.attitude_period_s * rate / 2
    pitch = m.pitch_deg * _smooth(rng, n, att)
    roll = m.roll_deg * _smooth(rng, n, att)
    e = spec.nav
    drift_corr = e.drift_period_s * rate / 2
    nav_err = np.column_stack(
        [
            e.offset_m * rng.standard_normal()
            + e.drift_m * _smooth(rng, n, drift_corr)
            + e.jitter_m * rng.standard_normal(n)
            for _ in range(2)
        ]
    )
    nav_heading = (
        heading
        + e.heading_bias_deg * rng.standard_normal()
        + e.heading_jitter_deg * (rng.standard_normal(n))
    )
    return Track(
        time_s=np.arange(n) * dt,
        xy=xy,
        heading_deg=np.mod(heading, 360.0),
        altitude_m=altitude,
        pitch_deg=pitch,
        roll_deg=roll,
        speed_m_s=speed,
        nav_xy=xy + nav_err,
        nav_heading_deg=np.mod(nav_heading, 360.0),
    )


class LocalGrid:
    """Scene metres <-> WGS84 through the UTM zone of the survey origin.

    Parameters
    ----------
    origin_lat, origin_lon : float
        WGS84 degrees of the scene origin.

    Attributes
    ----------
    crs : pyproj.CRS
        The UTM zone (EPSG:326xx / 327xx).
    e0, n0 : float
        UTM easting and northing of the origin.
    """

    def __init__(self, origin_lat: float, origin_lon: float) -> None:
        infos = query_utm_crs_info(
            datum_name="WGS 84",
            area_of_interest=AreaOfInterest(origin_lon, origin_lat, origin_lon, origin_lat),
        )
        codes = sorted(
            i.code
            for i in infos
            if i.auth_name == "EPSG" and i.code.startswith(("326", "327")) and not i.deprecated
        )
        if not codes:
            msg = f"no UTM zone covers the origin ({origin_lat}, {origin_lon})"
            raise ValueError(msg)
        self.crs = pyproj.CRS.from_epsg(int(codes[0]))
        self._to_ll = pyproj.Transformer.from_crs(self.crs, "EPSG:4326", always_xy=True)
        self._from_ll = pyproj.Transformer.from_crs("EPSG:4326", self.crs, always_xy=True)
        self._geod = pyproj.Geod(ellps="WGS84")
        self.e0, self.n0 = self._from_ll.transform(origin_lon, origin_lat)

    @property
    def epsg(self) -> str:
        """``"EPSG:326xx"``."""
        return f"EPSG:{self.crs.to_epsg()}"

    def to_lonlat(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scene metres to (lon, lat) WGS84 degrees."""
        lon, lat = self._to_ll.transform(np.asarray(x) + self.e0, np.asarray(y) + self.n0)
        return np.asarray(lon), np.asarray(lat)

    def grid_north_bearing(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """True bearing (degrees) of grid north at scene points: add it to a grid bearing."""
        x = np.atleast_1d(np.asarray(x, dtype=np.float64))
        y = np.atleast_1d(np.asarray(y, dtype=np.float64))
        lon0, lat0 = self.to_lonlat(x, y)
        lon1, lat1 = self.to_lonlat(x, y + 10.0)
        az, _, _ = self._geod.inv(lon0, lat0, lon1, lat1)
        return np.asarray(az)
