"""Local flat-earth navigation frame (north-east-down about an origin).

The same projection as the plant's (hale_sitl/sensors/geodesy.py; written
again here because flight software does not import the plant): north and
east scale with the WGS-84 meridian and prime-vertical radii at the origin.
Over the plant's flat earth it is exact; against the real, curved earth it
differs from the tangent plane by the meridians' convergence, about
d^2 tan(lat) / (2 R): 2 m at 5 km, 8 m at 10 km at 47 deg N (tested against
ECEF).  Nothing here knows the plant.
"""

from __future__ import annotations

import math

STANDARD_GRAVITY_M_S2 = 9.80665
"""g0 (ISO 80000-3; the plant's flat earth has this gravity): the autopilot's one g."""
WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def wrap_pi(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


class LocalFrame:
    """North-east-down [m] about a geodetic origin (lat, lon [deg], alt MSL [m])."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        self.lat_deg, self.lon_deg, self.alt_m = float(lat_deg), float(lon_deg), float(alt_m)
        lat = math.radians(lat_deg)
        s2 = math.sin(lat) ** 2
        rn = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s2)  # prime vertical
        rm = rn * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s2)  # meridian
        self._m_per_rad_lat = rm + alt_m
        self._m_per_rad_lon = (rn + alt_m) * math.cos(lat)

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        n = math.radians(lat_deg - self.lat_deg) * self._m_per_rad_lat
        e = math.radians(lon_deg - self.lon_deg) * self._m_per_rad_lon
        return n, e, self.alt_m - alt_m

    def to_geodetic(self, n_m: float, e_m: float, d_m: float = 0.0) -> tuple[float, float, float]:
        lat = self.lat_deg + math.degrees(n_m / self._m_per_rad_lat)
        lon = self.lon_deg + math.degrees(e_m / self._m_per_rad_lon)
        return lat, lon, self.alt_m - d_m


def bearing_rad(n0: float, e0: float, n1: float, e1: float) -> float:
    """Bearing from point 0 to point 1 in the local frame [rad, 0 north, + east]."""
    return math.atan2(e1 - e0, n1 - n0)
