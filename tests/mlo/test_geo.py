import csv

import numpy as np
import pyproj
import pytest

from mlo.errors import NavigationError
from mlo.geo import Georeferencer, survey_crs
from mlo.io import NavigationRepairWarning, open_xtf
from mlo.preprocess import slant_to_ground_range
from tests.mlo.test_preprocess import synthetic_leg

GEOD = pyproj.Geod(ellps="WGS84")


@pytest.mark.parametrize(
    ("lon", "lat", "epsg"),
    [(-68.83, 48.44, 32619), (3.0 + 1e-6, 51.0, 32631), (151.2, -33.9, 32756), (-0.5, 0.1, 32630)],
)
def test_survey_crs_is_the_utm_zone_of_the_centre(lon, lat, epsg):
    assert survey_crs(lon, lat).to_epsg() == epsg
    assert survey_crs(np.array([lon - 0.01, lon + 0.01]), np.array([lat, lat])).to_epsg() == epsg


def test_survey_crs_agrees_with_pyprojs_area_of_interest_query():
    """survey_crs filters the zones it read once; pyproj's own query by the point is the
    reference, at zone and hemisphere boundaries (both zones qualify: the western one)."""
    from pyproj.aoi import AreaOfInterest
    from pyproj.database import query_utm_crs_info

    rng = np.random.default_rng(3)
    points = [(-72.0, 10.0), (-66.0, 48.5), (0.0, 0.0), (6.0, -45.0), (180.0, 5.0), (-180.0, -5.0)]
    points += [(3.0, 60.0), (9.0, 79.0), (15.0, 84.0), (-100.0, -80.0)]
    points += list(zip(rng.uniform(-180, 180, 8), rng.uniform(-80, 84, 8), strict=True))
    for lon, lat in points:
        infos = query_utm_crs_info(
            datum_name="WGS 84", area_of_interest=AreaOfInterest(lon, lat, lon, lat)
        )
        codes = sorted(
            int(i.code) for i in infos if i.code.startswith(("326", "327")) and not i.deprecated
        )
        assert survey_crs(lon, lat).to_epsg() == codes[0], (lon, lat)


def test_survey_crs_bad_input():
    with pytest.raises(NavigationError, match="finite"):
        survey_crs(np.nan, 10.0)
    with pytest.raises(NavigationError, match="finite"):
        survey_crs([], [])
    with pytest.raises(NavigationError, match=r"not WGS84 degrees: longitudes \[170, 190\]"):
        survey_crs([170.0, 190.0], [10.0, 10.0])
    with pytest.raises(NavigationError, match=r"latitudes \[10, 91\]"):
        survey_crs([10.0, 10.0], [10.0, 91.0])


def survey_points(lon_c, lat_c, *, n=2000, half_deg=0.1, seed=0):
    """Contacts scattered over a survey centred on (lon_c, lat_c), longitudes wrapped."""
    rng = np.random.default_rng(seed)
    lat = np.clip(lat_c + rng.uniform(-half_deg, half_deg, n), -90.0, 90.0)
    lon = lon_c + rng.uniform(-half_deg, half_deg, n)
    return (lon + 180.0) % 360.0 - 180.0, lat


def projected_vs_geodesic(crs, lon, lat, *, seed=0, dist_m=5.0):
    """Relative error of projected distances between each point and one dist_m away."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(0.0, 360.0, lon.size)
    lon2, lat2, _ = GEOD.fwd(lon, lat, az, np.full(lon.size, dist_m))
    transformer = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    x1, y1 = transformer.transform(lon, lat)
    x2, y2 = transformer.transform(lon2, lat2)
    return np.hypot(x2 - x1, y2 - y1) / GEOD.inv(lon, lat, lon2, lat2)[2] - 1.0


@pytest.mark.parametrize(
    ("lon_c", "lat_c", "epsg"),
    [
        (180.0, 51.5, (32660, 32601)),  # Aleutians, across the antimeridian
        (180.0, -17.0, (32760, 32701)),  # Fiji
        (-179.95, 0.5, (32601,)),  # most contacts west of 180
        (179.95, -0.5, (32760,)),
        (10.0, 83.9, (32632,)),  # UTM's northern limit
        (10.0, 85.0, None),  # polar stereographic
        (-120.0, 89.0, None),
        (0.0, 89.95, None),  # the pole inside the survey
        (45.0, -80.5, None),
        (180.0, -85.0, None),
    ],
)
def test_survey_crs_distances_agree_with_geodesics(lon_c, lat_c, epsg):
    """A survey's CRS is conformal with scale within 0.1 % over the survey: across the
    antimeridian (where the centre of the longitudes' range is near 0 deg) and beyond
    UTM's 84 N / 80 S (where no UTM zone exists)."""
    lon, lat = survey_points(lon_c, lat_c)
    crs = survey_crs(lon, lat)
    assert crs.is_projected
    if epsg is None:
        assert "Polar Stereographic" in crs.name
        assert crs.to_epsg() is None
    else:
        assert crs.to_epsg() in epsg
        central_meridian = -183.0 + 6.0 * (crs.to_epsg() % 100)
        assert abs((lon_c - central_meridian + 180.0) % 360.0 - 180.0) <= 3.0
    # UTM's scale is 1.0010 at a zone's edge on the equator, and 1.0011 at 3.1 deg from
    # the central meridian, where the surveys centred 0.05 deg from 180 end.
    np.testing.assert_array_less(np.abs(projected_vs_geodesic(crs, lon, lat)), 1.1e-3)
    # The same survey with its points in another order, or by one point: the same CRS.
    perm = np.random.default_rng(1).permutation(lon.size)
    assert survey_crs(lon[perm], lat[perm]) == crs


def test_survey_crs_longitude_arc_across_180():
    # 179.9 E .. 179.9 W: the shortest arc is 0.2 deg wide, centred on 180.
    assert survey_crs([179.9, -179.9], [10.0, 10.0]).to_epsg() == 32660
    assert survey_crs([-179.8, 179.9], [10.0, 10.0]).to_epsg() == 32601  # centre 179.95 W
    assert survey_crs([-179.9, 179.8], [10.0, 10.0]).to_epsg() == 32660  # centre 179.95 E
    # The mean of the longitudes (near 0 deg) is not their centre: the weights do not matter.
    lon = np.r_[np.full(640, -179.95), np.full(360, 179.95)]
    assert survey_crs(lon, np.full(1000, 51.5)).to_epsg() in (32660, 32601)
    # A survey that does not cross 180 is unchanged: the centre of its range.
    assert survey_crs([-10.0, 150.0], [0.0, 0.0]).to_epsg() == 32642  # centre 70 E
    # Longitudes all round the circle (a survey around the pole): any arc, a CRS.
    ring = np.linspace(-180.0, 180.0, 37)
    assert "Polar Stereographic" in survey_crs(ring, np.full(37, 88.0)).name


def test_survey_crs_of_100000_points():
    rng = np.random.default_rng(5)
    lon = (179.95 + rng.uniform(0.0, 0.1, 100_000) + 180.0) % 360.0 - 180.0
    lat = rng.uniform(-17.1, -17.0, 100_000)
    assert survey_crs(lon, lat).to_epsg() in (32701, 32760)


def test_survey_crs_wider_than_a_zone_keeps_the_zone_of_its_centre():
    """The documented bound: scale ~0.9996 (1 + (dlon cos(lat))^2 / 2) at dlon from the
    central meridian, dlon <= half the survey's width + 3 deg."""
    lon = np.array([170.0, -170.0])  # 20 deg wide across the antimeridian
    for lat0 in (0.0, 45.0):
        crs = survey_crs(lon, np.full(2, lat0))
        assert crs.to_epsg() in (32660, 32601, 32760, 32701)
        proj = pyproj.Proj(crs)
        for edge in lon:
            dlon = 10.0 + 3.0
            bound = 0.9996 * (1.0 + (np.deg2rad(dlon) * np.cos(np.deg2rad(lat0))) ** 2 / 2)
            scale = proj.get_factors(edge, lat0).meridional_scale
            assert scale <= bound * (1 + 1e-3)
    # The examples of the docstring: 1 % at 8.1 deg from the central meridian at the equator.
    proj = pyproj.Proj(survey_crs(3.0, 0.0))
    assert proj.get_factors(3.0 + 8.1, 0.0).meridional_scale == pytest.approx(1.0097, abs=1e-4)


def track_leg(seed, *, n=400, heading=None, curve=0.0):
    """A leg whose towfish follows a known track: from lon/lat by geodesic steps."""
    rng = np.random.default_rng(seed)
    if heading is None:
        heading = (30.0 + 90.0 * seed + curve * np.linspace(0, 1, n)) % 360.0
    leg = synthetic_leg(seed, n_ping=n)
    lon = np.empty(n)
    lat = np.empty(n)
    lon[0], lat[0] = -4.0 + 0.1 * seed, 50.0 - 0.2 * seed
    step = 0.15 + 0.01 * rng.standard_normal(n)
    for i in range(1, n):  # building test input, not a hot path
        lon[i], lat[i], _ = GEOD.fwd(lon[i - 1], lat[i - 1], heading[i - 1], step[i])
    wobble = heading + rng.normal(0.0, 1.5, n)  # crab / yaw noise on the recorded heading
    leg = leg.assign_coords(lon=("ping", lon), lat=("ping", lat), heading=("ping", wobble % 360))
    return leg


@pytest.mark.parametrize("heading", [0.0, 90.0, 200.0, 359.0])
def test_pixel_direction_and_distance_against_geodesics(heading):
    leg = track_leg(0, n=50, heading=np.full(50, heading))
    leg = leg.assign_coords(heading=("ping", np.full(50, heading)))
    geo = Georeferencer(leg)
    for side, offset in (("starboard", 90.0), ("port", -90.0)):
        lon, lat = geo.pixel_to_lonlat(side, 20.0, 25.0)
        az, _, dist = GEOD.inv(leg["lon"].values[20], leg["lat"].values[20], lon, lat)
        # UTM scale error near the central meridian is < 0.1 %: < 3 cm at 25 m.
        assert dist == pytest.approx(25.0, abs=0.03)
        # The meridian convergence (0.8 deg here, 1 deg from the central meridian) is
        # taken into account: the true azimuth is heading +- 90 deg.
        assert ((az - (heading + offset) + 180.0) % 360.0 - 180.0) == pytest.approx(0.0, abs=0.01)


@pytest.mark.parametrize("lon0", [-5.9, -3.0, -0.1])  # zone 30: west edge, centre, east edge
def test_meridian_convergence_across_a_zone(lon0):
    leg = track_leg(0, n=10, heading=np.full(10, 0.0))
    leg = leg.assign_coords(
        lon=("ping", leg["lon"].values - leg["lon"].values[0] + lon0),
        heading=("ping", np.zeros(10)),
    )
    geo = Georeferencer(leg, crs=pyproj.CRS.from_epsg(32630))
    lon, lat = geo.pixel_to_lonlat("starboard", 5.0, 30.0)
    az, _, dist = GEOD.inv(leg["lon"].values[5], leg["lat"].values[5], lon, lat)
    assert az == pytest.approx(90.0, abs=0.01)
    assert dist == pytest.approx(30.0, rel=1.5e-3)  # UTM scale 0.9996-1.0010 in the zone


def test_heading_offset_and_course_over_ground():
    # The vehicle moves due north while its compass reads 20 deg (crab, or a
    # magnetic heading 20 deg east of true).
    n = 200
    leg = track_leg(0, n=n, heading=np.zeros(n))
    leg = leg.assign_coords(heading=("ping", np.full(n, 20.0)))
    recorded = Georeferencer(leg)
    corrected = Georeferencer(leg, heading_offset_deg=-20.0)
    course = Georeferencer(leg, heading_source="course")
    np.testing.assert_allclose(corrected.heading % 360.0, 0.0, atol=1e-9)
    np.testing.assert_allclose(((course.heading + 180.0) % 360.0) - 180.0, 0.0, atol=0.05)
    for geo, expected in ((recorded, 110.0), (corrected, 90.0), (course, 90.0)):
        lon, lat = geo.pixel_to_lonlat("starboard", 100.0, 20.0)
        az = GEOD.inv(leg["lon"].values[100], leg["lat"].values[100], lon, lat)[0] % 360.0
        assert az == pytest.approx(expected, abs=0.1)
    towed = Georeferencer(leg, heading_source="course", layback_m=10.0, crs=course.crs)
    assert towed.y[50] == pytest.approx(course.y[50] - 10.0, abs=0.01)
    with pytest.raises(ValueError, match="heading_source must be one of"):
        Georeferencer(leg, heading_source="gyro")
    still = leg.assign_coords(lon=("ping", np.full(n, -4.0)), lat=("ping", np.full(n, 50.0)))
    with pytest.raises(NavigationError, match="course over ground is undefined"):
        Georeferencer(still, heading_source="course")


def test_layback_puts_the_towfish_behind_the_antenna():
    leg = track_leg(1, n=30, heading=np.full(30, 45.0))
    leg = leg.assign_coords(heading=("ping", np.full(30, 45.0)))
    plain = Georeferencer(leg)
    towed = Georeferencer(leg, layback_m=12.0, crs=plain.crs)
    dx = towed.x - plain.x
    dy = towed.y - plain.y
    np.testing.assert_allclose(np.hypot(dx, dy), 12.0, atol=1e-6)
    # Behind along -heading: 225 deg true, i.e. 225 deg + the meridian convergence on the grid.
    np.testing.assert_allclose(towed.heading % 360.0, 45.0, atol=1e-9)
    np.testing.assert_allclose(
        np.rad2deg(np.arctan2(dx, dy)) % 360.0, (towed.grid_heading + 180.0) % 360.0, atol=1e-9
    )
    lon_f, lat_f = towed.transformer.transform(towed.x, towed.y, direction="INVERSE")
    az, _, dist = GEOD.inv(leg["lon"].values, leg["lat"].values, lon_f, lat_f)
    np.testing.assert_allclose(az % 360.0, 225.0, atol=0.01)
    np.testing.assert_allclose(dist, 12.0, rtol=1e-3)  # UTM scale near the meridian
    x0, y0 = plain.pixel_to_xy("starboard", 10.0, 0.0)
    x1, y1 = towed.pixel_to_xy("starboard", 10.0, 0.0)
    assert np.hypot(x1 - x0, y1 - y0) == pytest.approx(12.0)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_round_trip_lonlat_pixel_lonlat(seed):
    rng = np.random.default_rng(100 + seed)
    leg = track_leg(seed, curve=40.0)
    geo = Georeferencer(leg)
    # Points in the swath: made by the forward map from random pixels, so they are
    # imaged by the leg; the round trip starts from their lon/lat.
    n = 3000
    side = rng.choice(["port", "starboard"], n)
    ping = rng.uniform(30, leg.sizes["ping"] - 30, n)
    ground = rng.uniform(0.5, 40.0, n)
    lon, lat = geo.pixel_to_lonlat(side, ping, ground)
    side2, ping2, ground2 = geo.lonlat_to_pixel(lon, lat)
    assert not np.isnan(ping2).any()
    lon3, lat3 = geo.pixel_to_lonlat(side2, ping2, ground2)
    _, _, dist = GEOD.inv(lon, lat, lon3, lat3)
    assert dist.max() < 0.1
    assert dist.max() < 1e-6  # in fact exact to rounding
    # The recovered pixel is abeam of the point: the same side, and the same ground
    # range wherever the point is abeam of a single ping.
    assert np.all(side2 == side)


def test_inverse_recovers_the_pixel_on_a_straight_track():
    rng = np.random.default_rng(7)
    leg = track_leg(0, n=300, heading=np.full(300, 70.0))
    leg = leg.assign_coords(heading=("ping", np.full(300, 70.0)))
    geo = Georeferencer(leg)
    side = rng.choice(["port", "starboard"], 500)
    ping = rng.uniform(0, 299, 500)
    ground = rng.uniform(0.1, 40.0, 500)
    x, y = geo.pixel_to_xy(side, ping, ground)
    side2, ping2, ground2 = geo.xy_to_pixel(x, y)
    assert np.all(side2 == side)
    np.testing.assert_allclose(ping2, ping, atol=1e-6)
    np.testing.assert_allclose(ground2, ground, atol=1e-6)


def test_points_never_abeam_have_no_ping():
    leg = track_leg(0, n=100, heading=np.full(100, 0.0))
    leg = leg.assign_coords(heading=("ping", np.zeros(100)))
    geo = Georeferencer(leg)
    ahead_x, ahead_y = geo.x[-1] + 5.0, geo.y[-1] + 50.0
    behind_x, behind_y = geo.x[0] - 5.0, geo.y[0] - 50.0
    side, ping, ground = geo.xy_to_pixel([ahead_x, behind_x], [ahead_y, behind_y])
    assert np.isnan(ping).all() and np.isnan(ground).all()
    assert side.tolist() == ["starboard", "port"]


def test_one_transformer_reused_and_bad_pixels():
    leg = track_leg(2, n=20)
    geo = Georeferencer(leg)
    assert isinstance(geo.transformer, pyproj.Transformer)
    before = geo.transformer
    geo.pixel_to_lonlat(["port", "starboard"], [1.0, 2.0], [3.0, 4.0])
    geo.lonlat_to_pixel(leg["lon"].values[:3], leg["lat"].values[:3])
    assert geo.transformer is before
    with pytest.raises(ValueError, match=r"unknown side\(s\) \['left'\]"):
        geo.pixel_to_xy("left", 1.0, 1.0)
    with pytest.raises(ValueError, match="ping indices outside"):
        geo.pixel_to_xy("port", 19.5, 1.0)
    with pytest.raises(ValueError, match="projected CRS"):
        Georeferencer(leg, crs=pyproj.CRS("EPSG:4326"))
    broken = leg.assign_coords(lat=("ping", np.where(np.arange(20) == 3, np.nan, leg["lat"])))
    with pytest.raises(NavigationError, match="1 pings have non-finite"):
        Georeferencer(broken)


def _caris_points(shared_data):
    with (shared_data / "scotsman" / "wreck_reference_points_caris.csv").open() as fh:
        rows = list(csv.DictReader(fh, skipinitialspace=True))
    return np.array([float(r["longitude"]) for r in rows]), np.array(
        [float(r["latitude"]) for r in rows]
    )


@pytest.mark.realdata
def test_opensidescan_pick_lies_on_the_caris_wreck(scotsman_xtf, shared_data):
    with pytest.warns(NavigationRepairWarning):
        leg = open_xtf(scotsman_xtf)
    channel, sample, file_ping = map(
        int, (scotsman_xtf.with_suffix(".xtf.hits")).read_text().split()
    )
    assert (channel, sample, file_ping) == (1, 138, 281)
    # The hit counts pings from the file's first ping; the reader dropped ping 0 (no
    # nav) and records each ping's index in the file as `file_ping`.
    assert leg.attrs["nav_pings_dropped_start"] == 1
    (ping,) = np.flatnonzero(leg["file_ping"].values == file_ping)
    assert ping == file_ping - 1
    # Channel 1 is starboard, stored near to far: the sample index is the Leg's.
    side = "starboard"
    # The wreck's first return is at the pick: the starboard ping is dark before it
    # (water) and bright just after it.
    row = leg["intensity"].sel(side=side).values[ping]
    assert np.median(row[sample + 10 : sample + 60]) > 20 * np.median(row[60:120])
    slant = float(leg["slant_range"].values[sample])
    ground = float(slant_to_ground_range(slant, float(leg["altitude"].values[ping])))
    assert 0.0 <= ground < 3.0
    geo = Georeferencer(leg)
    x, y = geo.pixel_to_xy(side, ping, ground)
    cx, cy = geo.transformer.transform(*_caris_points(shared_data))
    nearest = float(np.min(np.hypot(cx - x, cy - y)))
    centroid = float(np.hypot(cx.mean() - x, cy.mean() - y))
    print(f"pick -> nearest CARIS point {nearest:.1f} m, CARIS centroid {centroid:.1f} m")
    assert nearest < 30.0
    assert centroid < 30.0
    # The recorded heading is 14-24 deg right of the course over ground (crab, or a
    # magnetic heading); with the course the pick barely moves (it is 1.5 m abeam).
    course = Georeferencer(leg, heading_source="course", crs=geo.crs)
    xc, yc = course.pixel_to_xy(side, ping, ground)
    assert np.hypot(xc - x, yc - y) < 1.0
    assert np.min(np.hypot(cx - xc, cy - yc)) < 30.0
    lon, lat = geo.pixel_to_lonlat(side, ping, ground)
    side2, ping2, ground2 = geo.lonlat_to_pixel(lon, lat)
    lon2, lat2 = geo.pixel_to_lonlat(side2, ping2, ground2)
    assert GEOD.inv(lon, lat, lon2, lat2)[2] < 0.1


def geodesic_leg(lon0, lat0, azimuth, *, n=60, step_m=0.5):
    """A leg along a geodesic from (lon0, lat0), its heading the geodesic's azimuth."""
    leg = synthetic_leg(0, n_ping=n)
    lon, lat, heading = np.empty(n), np.empty(n), np.empty(n)
    lon[0], lat[0], heading[0] = lon0, lat0, azimuth
    for i in range(1, n):  # building test input, not a hot path
        lon[i], lat[i], back = GEOD.fwd(lon[i - 1], lat[i - 1], heading[i - 1], step_m)
        heading[i] = (back + 180.0) % 360.0
    return leg.assign_coords(lon=("ping", lon), lat=("ping", lat), heading=("ping", heading))


@pytest.mark.parametrize(
    ("lon0", "lat0", "azimuth"),
    [
        (179.99998, 0.5, 90.0),  # eastward across the antimeridian
        (-179.99998, -0.5, 270.0),  # westward
        (179.99998, 51.5, 80.0),
        (10.0, 89.99985, 0.0),  # across the North Pole
        (45.0, 85.0, 300.0),
        (45.0, -80.5, 30.0),
    ],
)
def test_pixels_against_geodesics_at_the_antimeridian_and_the_poles(lon0, lat0, azimuth):
    leg = geodesic_leg(lon0, lat0, azimuth)
    lon, lat = leg["lon"].values, leg["lat"].values
    if lat0 < 89.0:
        assert np.ptp(lon) > 359.0 or abs(lon0) < 170.0  # the leg crosses +-180
    geo = Georeferencer(leg)
    pings = np.arange(5, 55, 7)
    for side, offset in (("starboard", 90.0), ("port", -90.0)):
        plon, plat = geo.pixel_to_lonlat(side, pings.astype(float), 25.0)
        az, _, dist = GEOD.inv(lon[pings], lat[pings], plon, plat)
        np.testing.assert_allclose(dist, 25.0, atol=0.025)  # scale within 0.1 %
        turn = (az - (leg["heading"].values[pings] + offset) + 180.0) % 360.0 - 180.0
        np.testing.assert_allclose(turn, 0.0, atol=0.01)
        side2, ping2, ground2 = geo.lonlat_to_pixel(plon, plat)
        assert np.all(side2 == side)
        np.testing.assert_allclose(ping2, pings, atol=1e-6)
        np.testing.assert_allclose(ground2, 25.0, atol=1e-6)
