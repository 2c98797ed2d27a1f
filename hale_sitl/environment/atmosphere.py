"""Air data from the 1976 standard atmosphere (the ``ambiance`` package)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ambiance import Atmosphere

STANDARD_GRAVITY = 9.80665  # [m/s^2]
MAX_ALTITUDE_M = 80_000.0  # ambiance's upper limit (it covers -5 km .. 81 km)


@dataclass(frozen=True)
class AirData:
    altitude_m: float
    density_kg_m3: float
    speed_of_sound_m_s: float
    pressure_pa: float
    temperature_k: float


def air_data(altitude_m: float) -> AirData:
    """ISA air data at geometric altitude ``altitude_m`` [m]."""
    if not (-5000.0 <= altitude_m <= MAX_ALTITUDE_M):
        raise ValueError(f"altitude {altitude_m} m is outside the standard atmosphere (-5 km .. 80 km)")
    a = Atmosphere(float(altitude_m))
    return AirData(float(altitude_m), float(a.density[0]), float(a.speed_of_sound[0]),
                   float(a.pressure[0]), float(a.temperature[0]))


def environment_vector(altitude_m: float, wind_ned_m_s=(0.0, 0.0, 0.0), g_m_s2: float = STANDARD_GRAVITY,
                       air: AirData | None = None, point_wind_ned_m_s=None) -> np.ndarray:
    """The ``env`` array of the equations of motion: [rho, a, g, wind N, E, D]
    (uniform wind), or with ``point_wind_ned_m_s`` (n_strips, 3) [m/s, NED]
    the wind at every aerodynamic point appended (``wind_ned_m_s`` is then the
    wind at the body origin; see :mod:`hale_sitl.model.dynamics`)."""
    air = air_data(altitude_m) if air is None else air
    head = np.array([air.density_kg_m3, air.speed_of_sound_m_s, g_m_s2, *wind_ned_m_s], dtype=float)
    if point_wind_ned_m_s is None:
        return head
    w = np.asarray(point_wind_ned_m_s, dtype=float)
    if w.ndim != 2 or w.shape[1] != 3:
        raise ValueError(f"point_wind_ned_m_s must have shape (n_strips, 3), got {w.shape}")
    return np.concatenate((head, w.ravel()))
