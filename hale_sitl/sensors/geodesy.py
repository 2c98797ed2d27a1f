"""Local NED <-> WGS-84 geodetic coordinates, flat-earth (tangent-plane) form.

The plant keeps its position R = [X, Y, Z] in a local north-east-down frame
about an origin (lat0, lon0, alt0); the sensors convert to WGS-84 with the
meridian and prime-vertical radii of curvature at the origin::

    lat = lat0 + X / (R_M + alt0)
    lon = lon0 + Y / ((R_N + alt0) cos lat0)
    alt = alt0 - Z

Good to a few centimetres over the tens of kilometres a test or a mission
covers (the neglected terms are of order d^2 tan(lat) / R, d the distance);
the altitude is measured along the local vertical of the *curved* earth, i.e.
the flat-earth model is one in which level flight keeps a constant altitude.
Altitude above mean sea level is taken equal to the ellipsoidal height (no
geoid model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_A_M = 6378137.0
"""Semi-major axis [m]."""
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
"""First eccentricity squared [-]."""


def radii_of_curvature(lat_deg: float) -> tuple[float, float]:
    """Meridian R_M and prime-vertical R_N radii of curvature [m] at ``lat_deg``."""
    s = math.sin(math.radians(lat_deg))
    w = math.sqrt(1.0 - WGS84_E2 * s * s)
    return WGS84_A_M * (1.0 - WGS84_E2) / w**3, WGS84_A_M / w


@dataclass(frozen=True)
class GeodeticOrigin:
    """Origin of the local NED frame.

    Attributes
    ----------
    lat_deg, lon_deg : float
        WGS-84 latitude and longitude of the origin [deg].
    alt_m : float
        Altitude of the origin above mean sea level [m] (Z = 0 there).
    """

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 0.0

    def __post_init__(self):
        if not -89.0 <= self.lat_deg <= 89.0:
            raise ValueError(f"origin latitude {self.lat_deg} deg: must be within +-89 deg (flat-earth model)")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(f"origin longitude {self.lon_deg} deg: must be within +-180 deg")

    def to_geodetic(self, north_m: float, east_m: float, down_m: float) -> tuple[float, float, float]:
        """NED offset [m] -> (lat [deg], lon [deg], alt MSL [m])."""
        rm, rn = radii_of_curvature(self.lat_deg)
        lat = self.lat_deg + math.degrees(north_m / (rm + self.alt_m))
        lon = self.lon_deg + math.degrees(east_m / ((rn + self.alt_m) * math.cos(math.radians(self.lat_deg))))
        lon = (lon + 180.0) % 360.0 - 180.0
        return lat, lon, self.alt_m - down_m

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """Inverse of :meth:`to_geodetic`."""
        rm, rn = radii_of_curvature(self.lat_deg)
        dlon = (lon_deg - self.lon_deg + 180.0) % 360.0 - 180.0
        north = math.radians(lat_deg - self.lat_deg) * (rm + self.alt_m)
        east = math.radians(dlon) * (rn + self.alt_m) * math.cos(math.radians(self.lat_deg))
        return north, east, self.alt_m - alt_m
