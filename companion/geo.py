"""Local NED <-> WGS-84 latitude/longitude, the way PX4 does it.

PX4 relates its local position (x north, y east, z down, metres, origin at the
EKF origin / home) to latitude and longitude with an azimuthal equidistant
projection about the reference point on a sphere of radius 6 371 000 m
(PX4-Autopilot ``src/lib/geo``: ``MapProjection::project`` / ``reproject``).
Altitude is AMSL: ``alt_m = ref_alt_m - z_m``.

Everything that publishes or reads global positions (the simulated vehicle's
GLOBAL_POSITION_INT and missions, the PX4 simulator's HIL_GPS) uses this one
implementation so that a waypoint uploaded in lat/lon lands where PX4 would put it.
Pure math, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

#: PX4's CONSTANTS_RADIUS_OF_EARTH [m]
EARTH_RADIUS_M = 6_371_000.0


@dataclass(frozen=True)
class GeoReference:
    """Reference point of the local NED frame (home)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0  # AMSL

    def __post_init__(self):
        for name in ("lat_deg", "lon_deg", "alt_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite")
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError("lat_deg must be within [-90, 90]")

    def project(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(north_m, east_m) of a point, azimuthal equidistant about the reference."""
        lat0, lon0 = math.radians(self.lat_deg), math.radians(self.lon_deg)
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        sin_lat, cos_lat = math.sin(lat), math.cos(lat)
        cos_dlon = math.cos(lon - lon0)
        arg = min(1.0, max(-1.0, math.sin(lat0) * sin_lat + math.cos(lat0) * cos_lat * cos_dlon))
        c = math.acos(arg)
        k = 1.0 if abs(c) < 1e-12 else c / math.sin(c)
        north = k * (math.cos(lat0) * sin_lat - math.sin(lat0) * cos_lat * cos_dlon) * EARTH_RADIUS_M
        east = k * cos_lat * math.sin(lon - lon0) * EARTH_RADIUS_M
        return north, east

    def reproject(self, north_m: float, east_m: float) -> tuple[float, float]:
        """(lat_deg, lon_deg) of a local point; the inverse of :meth:`project`."""
        lat0, lon0 = math.radians(self.lat_deg), math.radians(self.lon_deg)
        x, y = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
        c = math.hypot(x, y)
        if c < 1e-15:
            return self.lat_deg, self.lon_deg
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
        lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
        return math.degrees(lat), math.degrees(lon)

    def to_global(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m AMSL) of a local NED point."""
        lat, lon = self.reproject(north_m, east_m)
        return lat, lon, self.alt_m - down_m

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(north_m, east_m, down_m) of a global point (altitude AMSL)."""
        n, e = self.project(lat_deg, lon_deg)
        return n, e, self.alt_m - alt_m

    def to_mavlink_int(self, north_m: float, east_m: float, down_m: float) -> tuple[int, int, int]:
        """(lat 1e7 deg, lon 1e7 deg, alt mm AMSL) as MAVLink's *_INT messages carry them."""
        lat, lon, alt = self.to_global(north_m, east_m, down_m)
        return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000.0))
