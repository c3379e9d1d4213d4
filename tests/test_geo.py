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
