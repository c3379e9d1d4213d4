"""PX4's azimuthal equidistant map projection (src/lib/geo): round trip and known distances."""
import math

import numpy as np
import pytest

from companion.geo import EARTH_RADIUS_M, GeoReference

HOME = GeoReference(47.397742, 8.545594, 488.0)  # PX4 SITL's default home


def test_round_trip_within_a_millimetre():
    rng = np.random.default_rng(3)
    for n, e in rng.uniform(-5000.0, 5000.0, size=(200, 2)):
        lat, lon = HOME.reproject(n, e)
        n2, e2 = HOME.project(lat, lon)
        assert abs(n2 - n) < 1e-3 and abs(e2 - e) < 1e-3


def test_distances_are_great_circle_arcs_from_home():
    # equidistant projection: distance from the reference is preserved exactly along any azimuth
    lat, lon = HOME.reproject(1000.0, 0.0)
    assert lat - HOME.lat_deg == pytest.approx(math.degrees(1000.0 / EARTH_RADIUS_M), rel=1e-9)
    assert lon == pytest.approx(HOME.lon_deg, abs=1e-12)
    lat, lon = HOME.reproject(0.0, 1000.0)
    assert lon > HOME.lon_deg and lat < HOME.lat_deg + 1e-12  # east, slightly south on the sphere


def test_altitude_is_amsl_minus_down():
    assert HOME.to_global(0.0, 0.0, -10.0)[2] == pytest.approx(498.0)
    assert HOME.to_local(*HOME.to_global(3.0, -4.0, -10.0)) == pytest.approx((3.0, -4.0, -10.0), abs=1e-6)
    lat7, lon7, alt_mm = HOME.to_mavlink_int(0.0, 0.0, 0.0)
    assert (lat7, lon7, alt_mm) == (473977420, 85455940, 488000)


def test_non_finite_reference_refused():
    with pytest.raises(ValueError):
        GeoReference(math.nan, 0.0)


def _haversine_m(lat1, lon1, lat2, lon2):
    p1, p2, dl = math.radians(lat1), math.radians(lat2), math.radians(lon2 - lon1)
    h = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2.0 * EARTH_RADIUS_M * math.asin(math.sqrt(h))


@pytest.mark.parametrize("lat, lon", [(48.3, 8.545594), (47.397742, 10.0), (46.0, 7.0), (52.0, 13.4)])
def test_far_points_keep_their_great_circle_distance(lat, lon):
    """The projection is equidistant at any range (PX4's map_projection_project): 100-600 km from home the
    projected distance equals the great-circle arc, and the direction keeps its quadrant (north/east signs)."""
    n, e = HOME.project(lat, lon)
    assert math.hypot(n, e) == pytest.approx(_haversine_m(HOME.lat_deg, HOME.lon_deg, lat, lon), rel=1e-9)
    assert math.copysign(1.0, n) == math.copysign(1.0, lat - HOME.lat_deg) or abs(lat - HOME.lat_deg) < 1e-9
    assert math.copysign(1.0, e) == math.copysign(1.0, lon - HOME.lon_deg) or abs(lon - HOME.lon_deg) < 1e-9


def test_latitude_is_refused_beyond_the_poles_and_kept_at_them():
    assert GeoReference(90.0, 0.0).lat_deg == 90.0 and GeoReference(-90.0, 0.0).lat_deg == -90.0
    for lat in (90.001, -90.001, 180.0, -91.0):
        with pytest.raises(ValueError, match="lat_deg"):
            GeoReference(lat, 0.0)
