"""Georeferencing of sidescan pixels: (side, ping, ground range) <-> map coordinates.

Geometry (flat seabed, beams perpendicular to the vehicle's axis):

- the towfish is ``layback_m`` behind the GPS antenna along ``-heading``;
- a pixel at ground range ``r`` lies at ``r`` from the towfish along heading + 90 deg
  (starboard) or heading - 90 deg (port); heading in degrees true, clockwise
  from north, easting = x, northing = y. Headings are true bearings: they are
  turned into grid bearings of the projected CRS with the meridian convergence
  at each ping (up to ~2 deg at the edge of a UTM zone);
- the heading is the recorded one (plus an optional offset, e.g. the magnetic
  declination for a compass that records magnetic heading), or the course over
  ground of the smoothed track (``heading_source="course"``);
- at a fractional ping the towfish position (projected) and the heading
  (unwrapped) are linearly interpolated between the two neighbouring pings.

:class:`Georeferencer` holds one :class:`pyproj.Transformer` (WGS84 lon/lat to
the survey's projected CRS, ``always_xy=True``) reused for every conversion in
both directions, and a KD-tree of the towfish track for the inverse mapping.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import pyproj
import xarray as xr
from pyproj.crs import GeographicCRS, ProjectedCRS
from pyproj.crs.coordinate_operation import PolarStereographicBConversion
from pyproj.database import query_utm_crs_info
from scipy import ndimage
from scipy.spatial import cKDTree

from mlo.errors import NavigationError
from mlo.leg import SIDES

__all__ = ["HEADING_SOURCES", "Georeferencer", "survey_crs"]

#: Valid values of ``Georeferencer(heading_source=...)``.
HEADING_SOURCES: tuple[str, ...] = ("recorded", "course")


def _course(x: np.ndarray, y: np.ndarray, *, window_m: float, source: str | None) -> np.ndarray:
    """Grid course over ground (degrees) of a track, smoothed over ``window_m`` of it."""
    n = x.size
    if n < 2:
        return np.zeros(n)
    per_ping = float(np.hypot(np.diff(x), np.diff(y)).sum()) / (n - 1)
    size = 1 if per_ping <= 0 else 2 * max(1, round(0.5 * window_m / per_ping)) + 1
    xs = ndimage.uniform_filter1d(x, size=min(size, 2 * (n // 2) + 1), mode="nearest")
    ys = ndimage.uniform_filter1d(y, size=min(size, 2 * (n // 2) + 1), mode="nearest")
    dx = np.gradient(xs)
    dy = np.gradient(ys)
    still = (dx == 0) & (dy == 0)
    if still.any():
        msg = (
            f"the course over ground is undefined at {int(still.sum())} pings (track not "
            "moving over the smoothing window); use heading_source='recorded'"
        )
        raise NavigationError(msg, path=source)
    return np.rad2deg(np.arctan2(dx, dy))


def _longitude_arc_centre(lon: np.ndarray) -> float:
    """Centre (degrees) of the shortest arc of the circle holding every longitude.

    The complement of the largest gap between consecutive longitudes on the circle.
    When the longitudes span at most 180 deg the gap across +-180 is the largest,
    and the arc is their range ``[min, max]`` (O(n), no sort); otherwise the
    longitudes are sorted (O(n log n)) and the arc starts after the largest gap
    (e.g. 179.9 E .. 179.9 W: centre 180, the arc 0.2 deg wide). The centre is in
    [-180, 180].
    """
    lo = float(lon.min())
    hi = float(lon.max())
    if hi - lo <= 180.0:
        return 0.5 * (lo + hi)
    ordered = np.sort(lon, axis=None)
    gaps = np.diff(ordered)
    i = int(np.argmax(gaps))
    wrap = 360.0 - (hi - lo)
    if wrap >= gaps[i]:
        return 0.5 * (lo + hi)
    centre = 0.5 * (float(ordered[i + 1]) + float(ordered[i]) + 360.0)
    return centre - 360.0 if centre > 180.0 else centre


def _polar_crs(lon_c: float, lat_c: float) -> pyproj.CRS:
    """Polar stereographic (variant B, WGS84) true to scale at ``lat_c``, oriented on ``lon_c``.

    The standard parallel and the longitude of origin are the survey centre rounded
    to 0.01 deg, so that legs of one survey usually share the CRS and its name stays
    legible.
    """
    lat_ts = round(lat_c, 2)
    lon_0 = round(lon_c, 2)
    if lon_0 <= -180.0:
        lon_0 += 360.0
    pole = "North" if lat_ts > 0 else "South"
    conversion = PolarStereographicBConversion(
        latitude_standard_parallel=lat_ts, longitude_origin=lon_0
    )
    name = f"WGS 84 / Polar Stereographic {pole} (lat_ts {lat_ts:.2f}, lon_0 {lon_0:.2f})"
    return ProjectedCRS(conversion, name=name, geodetic_crs=GeographicCRS(datum="WGS84"))


def survey_crs(lon: Any, lat: Any) -> pyproj.CRS:
    """A conformal projected CRS for a survey: the WGS84 UTM zone of its centre, or a
    polar stereographic projection beyond UTM's 84 N / 80 S.

    The centre is that of the survey's bounding box on the sphere: the middle of
    the latitudes' range and the middle of the shortest arc of the circle holding
    every longitude, so a survey across the antimeridian (179.9 E .. 179.9 W) is
    centred on 180 deg and gets UTM zone 60 or 1 (central meridian 177 E or
    177 W), not a zone near Greenwich.

    - Between 80 S and 84 N: the UTM zone (EPSG:326xx north, 327xx south, from
      pyproj's CRS database) whose area of use contains the centre; on a zone
      boundary the lower-numbered zone. Its scale factor at a point ``dlon`` (deg)
      from the zone's central meridian is about ``0.9996 (1 + (dlon cos(lat))^2 / 2)``
      (``dlon`` in radians in the formula): -0.04 % .. +0.10 % across a 6 deg
      zone on the equator. A survey wider than its zone keeps the zone of its
      centre: for a longitude arc ``w`` wide, ``dlon <= w / 2 + 3 deg``, which
      bounds the scale error at its far edge by that formula: on the equator
      +0.6 % at ``dlon`` = 6.4 deg and +1.0 % at 8.1 deg (the far edge of a
      survey 10 deg wide), at 45 N +0.27 % and +0.46 %. Distances there are too
      long by that factor; a survey that wide is better split.
    - Beyond 84 N or 80 S (no UTM zone): polar stereographic variant B on WGS84
      (EPSG method 9829), true to scale on the centre's parallel and oriented on
      the centre's meridian (both rounded to 0.01 deg). The scale error grows
      about as ``dlat (90 - |lat|) / 2`` (radians) with the distance ``dlat``
      from that parallel: +-0.04 % over 84.5 .. 85.5 N, +0.14 % .. -0.05 % over
      85 N .. the pole. (UPS, EPSG:5041 / 5042, is not used: its scale is 0.9967
      at 84 N and 0.994 at the pole, distances 0.3 % to 0.6 % short.)

    Parameters
    ----------
    lon, lat : float or array_like
        Longitude(s) in [-180, 180] and latitude(s) in [-90, 90], WGS84 degrees
        (e.g. every contact of a survey).

    Returns
    -------
    pyproj.CRS
        The projected CRS (easting, northing in metres).

    Raises
    ------
    NavigationError
        When the coordinates are empty, not finite, or not WGS84 degrees.

    Notes
    -----
    O(n) for n points whose longitudes span at most 180 deg (their range is the
    shortest arc); O(n log n) otherwise (one sort): 100,000 points in a few
    milliseconds. The UTM zones are read from pyproj's database once per process.
    """
    lon = np.asarray(lon, dtype=np.float64)
    lat = np.asarray(lat, dtype=np.float64)
    if lon.size == 0 or lat.size == 0 or not (np.isfinite(lon).all() and np.isfinite(lat).all()):
        msg = "survey_crs needs finite longitudes and latitudes"
        raise NavigationError(msg)
    lon_lo, lon_hi = float(lon.min()), float(lon.max())
    lat_lo, lat_hi = float(lat.min()), float(lat.max())
    if not (-180.0 <= lon_lo <= lon_hi <= 180.0 and -90.0 <= lat_lo <= lat_hi <= 90.0):
        msg = (
            f"survey coordinates are not WGS84 degrees: longitudes [{lon_lo:.6g}, "
            f"{lon_hi:.6g}] (valid [-180, 180]), latitudes [{lat_lo:.6g}, {lat_hi:.6g}] "
            "(valid [-90, 90])"
        )
        raise NavigationError(msg)
    lon_c = _longitude_arc_centre(lon)
    lat_c = 0.5 * (lat_lo + lat_hi)
    codes = [
        code
        for code, (west, south, east, north) in _utm_zones()
        if west <= lon_c <= east and south <= lat_c <= north
    ]
    if not codes:
        return _polar_crs(lon_c, lat_c)
    # On a zone boundary both zones qualify; the lower-numbered (western) one is taken.
    return pyproj.CRS.from_epsg(codes[0])


@functools.lru_cache(maxsize=1)
def _utm_zones() -> tuple[tuple[int, tuple[float, float, float, float]], ...]:
    """Every WGS84 UTM zone (EPSG 326xx north, 327xx south, not deprecated) with its
    area of use (west, south, east, north), in code order, from pyproj's CRS database.

    Queried once per process: a query of the database takes about 0.16 s whether it
    asks for one point's zones or all of them, and :func:`survey_crs` is called for
    every leg. The areas are those the query by area of interest tests (bounds
    included: a point on a zone boundary is in both zones).
    """
    infos = query_utm_crs_info(datum_name="WGS 84")
    zones = [
        (int(info.code), tuple(float(v) for v in info.area_of_use.bounds))
        for info in infos
        if info.auth_name == "EPSG" and info.code.startswith(("326", "327")) and not info.deprecated
    ]
    return tuple(sorted(zones))


class Georeferencer:
    """Map pixels of one leg to projected and geographic coordinates, and back.

    Parameters
    ----------
    leg : xarray.Dataset
        A Leg or GR leg: per-ping coords ``lat``, ``lon`` (WGS84 degrees) and
        ``heading`` (degrees true) are used.
    crs : pyproj.CRS, optional
        Projected CRS for easting/northing; default :func:`survey_crs` of the leg.
    layback_m : float, default 0.0
        Horizontal distance of the towfish behind the GPS antenna (metres,
        along ``-heading``); 0 for a hull-mounted sonar or an AUV whose nav is
        the vehicle's own.
    search_pings : int, optional
        Half-width (pings) of the window around the nearest track point searched
        by :meth:`lonlat_to_pixel`; default enough pings to travel 2 x the largest
        ground range of the leg (at least 50).
    heading_source : {"recorded", "course"}, default "recorded"
        The direction the beams are perpendicular to: the leg's ``heading``
        (the vehicle's axis), or the course over ground of the antenna track
        smoothed over ``course_window_m`` (for a towfish that trails its tow
        point, or a compass of doubtful calibration).
    heading_offset_deg : float, default 0.0
        Added to the recorded heading (e.g. the magnetic declination, east
        positive, when the heading is magnetic). Not used with "course".
    course_window_m : float, default 5.0
        Along-track length of the running mean of the positions before the
        course is differentiated (positions repeated over several pings, as
        many files record them, would make per-ping courses meaningless).

    Attributes
    ----------
    crs : pyproj.CRS
    transformer : pyproj.Transformer
        WGS84 (lon, lat) -> ``crs`` (easting, northing), ``always_xy=True``;
        used in both directions.
    x, y : ndarray, shape (n_pings,)
        Towfish easting and northing (m) at each ping.
    heading : ndarray, shape (n_pings,)
        Unwrapped beam heading (degrees true) at each ping.
    grid_heading : ndarray, shape (n_pings,)
        The same as a grid bearing in :attr:`crs` (degrees from grid north).
    """

    def __init__(
        self,
        leg: xr.Dataset,
        *,
        crs: pyproj.CRS | None = None,
        layback_m: float = 0.0,
        search_pings: int | None = None,
        heading_source: str = "recorded",
        heading_offset_deg: float = 0.0,
        course_window_m: float = 5.0,
    ) -> None:
        if heading_source not in HEADING_SOURCES:
            msg = f"heading_source must be one of {HEADING_SOURCES}, got {heading_source!r}"
            raise ValueError(msg)
        if not (np.isfinite(heading_offset_deg) and np.isfinite(course_window_m)):
            msg = "heading_offset_deg and course_window_m must be finite"
            raise ValueError(msg)
        source = leg.attrs.get("source") if isinstance(leg.attrs.get("source"), str) else None
        for name in ("lat", "lon", "heading"):
            if name not in leg.coords:
                msg = f"georeferencing needs the per-ping coordinate '{name}'"
                raise NavigationError(msg, path=source)
        lon = np.asarray(leg["lon"].values, dtype=np.float64)
        lat = np.asarray(leg["lat"].values, dtype=np.float64)
        heading = np.asarray(leg["heading"].values, dtype=np.float64)
        if lon.size == 0:
            msg = "georeferencing needs at least one ping"
            raise NavigationError(msg, path=source)
        bad = ~(np.isfinite(lon) & np.isfinite(lat) & np.isfinite(heading))
        if bad.any():
            msg = f"{int(bad.sum())} pings have non-finite lat, lon or heading"
            raise NavigationError(msg, path=source)
        if not np.isfinite(layback_m):
            msg = f"layback_m must be finite, got {layback_m}"
            raise ValueError(msg)
        self.crs = survey_crs(lon, lat) if crs is None else pyproj.CRS.from_user_input(crs)
        if not self.crs.is_projected:
            msg = f"crs must be a projected CRS, got {self.crs.name}"
            raise ValueError(msg)
        self.transformer = pyproj.Transformer.from_crs("EPSG:4326", self.crs, always_xy=True)
        self.layback_m = float(layback_m)
        self.heading_source = heading_source
        ax, ay = self.transformer.transform(lon, lat)
        ax = np.asarray(ax, dtype=np.float64)
        ay = np.asarray(ay, dtype=np.float64)
        # Grid bearing of true north at each ping (meridian convergence), from the
        # same transformer: towards a point 1e-5 deg further north on the meridian,
        # or from one 1e-5 deg further south within 1e-5 deg of the North Pole
        # (where the meridian's direction is still defined by its longitude).
        step = np.where(lat + 1e-5 <= 90.0, 1e-5, -1e-5)
        nx, ny = self.transformer.transform(lon, lat + step)
        sign = np.sign(step)
        north = np.rad2deg(np.arctan2(sign * (np.asarray(nx) - ax), sign * (np.asarray(ny) - ay)))
        if heading_source == "course":
            grid = _course(ax, ay, window_m=float(course_window_m), source=source)
            self.heading = np.unwrap(grid - north, period=360.0)
        else:
            self.heading = np.unwrap(heading + float(heading_offset_deg), period=360.0)
        self.grid_heading = self.heading + north
        h = np.deg2rad(self.grid_heading)
        self.x = ax - self.layback_m * np.sin(h)
        self.y = ay - self.layback_m * np.cos(h)
        self.n_pings = lon.size
        self._tree = cKDTree(np.column_stack([self.x, self.y]))
        if search_pings is None:
            search_pings = self._default_search_pings(leg)
        if int(search_pings) < 1:
            msg = f"search_pings must be >= 1, got {search_pings}"
            raise ValueError(msg)
        self.search_pings = int(search_pings)

    def _default_search_pings(self, leg: xr.Dataset) -> int:
        if "ground_range" in leg.coords:
            reach = float(np.max(leg["ground_range"].values))
        elif "slant_range_max_m" in leg.attrs:
            reach = float(leg.attrs["slant_range_max_m"])
        else:
            reach = 100.0
        steps = np.hypot(np.diff(self.x), np.diff(self.y))
        track = float(steps.sum())
        per_ping = track / max(self.n_pings - 1, 1)
        if per_ping <= 0:
            return max(self.n_pings, 1)
        return max(50, int(np.ceil(2.0 * reach / per_ping)))

    # --- forward ----------------------------------------------------------------------

    def _check_pixel(self, side: Any, ping: Any, ground_range_m: Any):
        side_arr = np.asarray(side)
        ping_arr = np.asarray(ping, dtype=np.float64)
        gr = np.asarray(ground_range_m, dtype=np.float64)
        side_arr, ping_arr, gr = np.broadcast_arrays(side_arr, ping_arr, gr)
        names = side_arr.astype(str)
        unknown = sorted(set(np.unique(names).tolist()) - set(SIDES))
        if unknown:
            msg = f"unknown side(s) {unknown}; valid: {list(SIDES)}"
            raise ValueError(msg)
        outside = ~((ping_arr >= 0) & (ping_arr <= self.n_pings - 1))
        if outside.any():
            msg = (
                f"{int(outside.sum())} ping indices outside the leg's [0, {self.n_pings - 1}] "
                f"(or not finite)"
            )
            raise ValueError(msg)
        sign = np.where(names == "starboard", 1.0, -1.0)
        return sign, ping_arr, gr

    def _track_at(self, ping: np.ndarray):
        index = np.arange(self.n_pings, dtype=np.float64)
        x = np.interp(ping, index, self.x)
        y = np.interp(ping, index, self.y)
        h = np.deg2rad(np.interp(ping, index, self.grid_heading))
        return x, y, h

    def pixel_to_xy(
        self, side: Any, ping: Any, ground_range_m: Any
    ) -> tuple[np.ndarray, np.ndarray]:
        """Easting and northing (m, in :attr:`crs`) of pixels.

        Parameters
        ----------
        side : str or array_like of str
            ``"port"`` or ``"starboard"``.
        ping : float or array_like
            Ping index, fractional allowed, in ``[0, n_pings - 1]``.
        ground_range_m : float or array_like
            Ground range from the towfish (m, >= 0; NaN gives NaN).

        Returns
        -------
        easting, northing : ndarray
            Broadcast shape of the inputs.
        """
        sign, ping_arr, gr = self._check_pixel(side, ping, ground_range_m)
        x, y, h = self._track_at(ping_arr)
        # Starboard unit vector is heading + 90 deg: (cos h, -sin h) in (east, north).
        reach = sign * gr
        return x + reach * np.cos(h), y - reach * np.sin(h)

    def pixel_to_lonlat(
        self, side: Any, ping: Any, ground_range_m: Any
    ) -> tuple[np.ndarray, np.ndarray]:
        """WGS84 longitude and latitude (degrees) of pixels (arguments as :meth:`pixel_to_xy`)."""
        x, y = self.pixel_to_xy(side, ping, ground_range_m)
        lon, lat = self.transformer.transform(x, y, direction="INVERSE")
        return np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64)

    # --- inverse ----------------------------------------------------------------------

    def xy_to_pixel(
        self, easting: Any, northing: Any, *, chunk: int = 1024
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Side, fractional ping and ground range of points given in :attr:`crs`.

        The pixel of a point P is where P is abeam of the towfish: the along-heading
        component ``g(s) = (P - T(s)) . u(s)`` vanishes (``T`` the interpolated
        towfish position and ``u`` the unit heading vector at fractional ping
        ``s``). The nearest track point (KD-tree, O(log n) per point) centres a
        window of ``search_pings`` pings each way in which the sign changes of
        ``g`` between consecutive pings are found (vectorised over points and
        window); within each bracketing segment the root is refined by bisection
        on the same interpolation the forward mapping uses, so the round trip is
        exact to rounding. When several crossings exist (turns), the one with the
        smallest ground range is returned.

        Parameters
        ----------
        easting, northing : array_like
            Projected coordinates (m), same shape.
        chunk : int, default 1024
            Points processed at a time (bounds memory to ``chunk x (2 search_pings + 1)``).

        Returns
        -------
        side : ndarray of str
            ``"port"`` or ``"starboard"`` (for points never abeam of the track: the
            side at the nearest track point).
        ping : ndarray of float
            Fractional ping index; NaN where the point is never abeam of the
            towfish within the leg (before its start or after its end).
        ground_range_m : ndarray of float
            Ground range (m, >= 0); NaN where ``ping`` is NaN.
        """
        px = np.asarray(easting, dtype=np.float64)
        py = np.asarray(northing, dtype=np.float64)
        px, py = np.broadcast_arrays(px, py)
        shape = px.shape
        px = px.ravel()
        py = py.ravel()
        side = np.empty(px.size, dtype="<U9")
        ping = np.full(px.size, np.nan)
        ground = np.full(px.size, np.nan)
        for start in range(0, px.size, int(chunk)):
            sl = slice(start, start + int(chunk))
            side[sl], ping[sl], ground[sl] = self._invert(px[sl], py[sl])
        return side.reshape(shape), ping.reshape(shape), ground.reshape(shape)

    def lonlat_to_pixel(self, lon: Any, lat: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Side, fractional ping and ground range of WGS84 points (see :meth:`xy_to_pixel`)."""
        x, y = self.transformer.transform(
            np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64)
        )
        return self.xy_to_pixel(x, y)

    def _along(self, px, py, seg, t):
        """Along-heading offset g and starboard offset of points at segment seg + fraction t."""
        s = seg + t
        x, y, h = self._track_at(s)
        dx = px - x
        dy = py - y
        return dx * np.sin(h) + dy * np.cos(h), dx * np.cos(h) - dy * np.sin(h)

    def _invert(self, px: np.ndarray, py: np.ndarray):
        n = self.n_pings
        finite = np.isfinite(px) & np.isfinite(py)
        qx = np.where(finite, px, self.x[0])
        qy = np.where(finite, py, self.y[0])
        _, nearest = self._tree.query(np.column_stack([qx, qy]))
        nearest = np.asarray(nearest, dtype=np.intp)
        # Side at the nearest track point, the fallback for points never abeam.
        h0 = np.deg2rad(self.grid_heading[nearest])
        cross0 = (qx - self.x[nearest]) * np.cos(h0) - (qy - self.y[nearest]) * np.sin(h0)
        side = np.where(cross0 >= 0, "starboard", "port").astype("<U9")
        ping = np.full(px.size, np.nan)
        ground = np.full(px.size, np.nan)
        if n < 2:
            return side, ping, ground
        w = min(self.search_pings, n - 1)
        lo = np.clip(nearest - w, 0, n - 1 - 2 * w if n - 1 >= 2 * w else 0)
        offsets = np.arange(min(2 * w + 1, n))
        window = lo[:, None] + offsets[None, :]  # (points, window) ping indices
        h = np.deg2rad(self.grid_heading[window])
        g = (qx[:, None] - self.x[window]) * np.sin(h) + (qy[:, None] - self.y[window]) * np.cos(h)
        ga, gb = g[:, :-1], g[:, 1:]
        crossing = ((ga >= 0) & (gb <= 0)) | ((ga <= 0) & (gb >= 0))
        crossing &= ~((ga == 0) & (gb == 0))
        # Linear estimate of each crossing's fraction, then its ground range, to choose
        # the crossing nearest the towfish before refining it.
        denom = np.where(crossing, ga - gb, 1.0)
        frac = np.clip(np.where(crossing, ga / denom, 0.0), 0.0, 1.0)
        seg_all = window[:, :-1]
        _, c_est = self._along(qx[:, None], qy[:, None], seg_all, frac)
        cost = np.where(crossing, np.abs(c_est), np.inf)
        best = np.argmin(cost, axis=1)
        rows = np.arange(px.size)
        found = np.isfinite(cost[rows, best]) & finite
        seg = seg_all[rows, best].astype(np.float64)
        # Bisection on [0, 1] of the bracketing segment (g changes sign there); 50
        # halvings bring the fraction to rounding precision.
        t_lo = np.zeros(px.size)
        t_hi = np.ones(px.size)
        g_lo = ga[rows, best]
        for _ in range(50):
            t_mid = 0.5 * (t_lo + t_hi)
            g_mid, _ = self._along(qx, qy, seg, t_mid)
            same = np.sign(g_mid) == np.sign(g_lo)
            t_lo = np.where(same, t_mid, t_lo)
            g_lo = np.where(same, g_mid, g_lo)
            t_hi = np.where(same, t_hi, t_mid)
        t = 0.5 * (t_lo + t_hi)
        _, cross = self._along(qx, qy, seg, t)
        ping = np.where(found, seg + t, np.nan)
        ground = np.where(found, np.abs(cross), np.nan)
        side = np.where(found, np.where(cross >= 0, "starboard", "port"), side).astype("<U9")
        return side, ping, ground
