"""ISA air data from ``ambiance`` as a lookup table, for use inside the loop.

One ``ambiance.Atmosphere`` call costs about 0.4 ms, longer than a whole
sensor period of physics, so the 1976 standard atmosphere is evaluated once
(vectorised) on a 5 m altitude grid and interpolated linearly.  Density and
pressure vary as exp(-h/H) with H >= 6 km, so the interpolation error is at
most (5 m / H)^2 / 8 ~ 1e-7 relative: far below any sensor noise.
"""

from __future__ import annotations

import functools

import math
from dataclasses import dataclass

import numpy as np
from ambiance import Atmosphere

STANDARD_GRAVITY = 9.80665
"""[m/s^2]"""
RHO0_KG_M3 = 1.225
"""Sea-level ISA density [kg/m^3] (defines equivalent/indicated airspeed)."""
KELVIN = 273.15


@dataclass(frozen=True)
class Air:
    """Air data at one altitude (SI)."""

    altitude_m: float
    density_kg_m3: float
    speed_of_sound_m_s: float
    pressure_pa: float
    temperature_k: float


class IsaTable:
    """Tabulated ISA between ``lo_m`` and ``hi_m`` [m] with ``step_m`` spacing."""

    def __init__(self, lo_m: float = -4000.0, hi_m: float = 79000.0, step_m: float = 5.0) -> None:
        self.h = np.arange(lo_m, hi_m + step_m / 2, step_m)
        atm = Atmosphere(self.h)
        self.rho = np.asarray(atm.density, float)
        self.a = np.asarray(atm.speed_of_sound, float)
        self.p = np.asarray(atm.pressure, float)
        self.T = np.asarray(atm.temperature, float)
        self._p_rev = self.p[::-1].copy()
        self._h_rev = self.h[::-1].copy()
        self._lo, self._step = float(lo_m), float(step_m)
        # the columns as lists of floats: the same numbers, indexed without numpy scalars
        self._columns = (self.rho.tolist(), self.a.tolist(), self.p.tolist(), self.T.tolist())

    def __call__(self, altitude_m: float) -> Air:
        """Air data at geometric altitude [m].

        Raises
        ------
        ValueError
            Outside the table (the standard atmosphere ends at 80 km).
        """
        h = float(altitude_m)
        f = (h - self._lo) / self._step
        i = math.floor(f) if math.isfinite(f) else -1
        if not 0 <= i < self.h.size - 1:
            raise ValueError(f"altitude {h} m is outside the tabulated standard atmosphere "
                             f"({self.h[0]:.0f} .. {self.h[-1]:.0f} m)")
        w = f - i
        rho, a, p, T = self._columns
        return Air(h, rho[i] + w * (rho[i + 1] - rho[i]), a[i] + w * (a[i + 1] - a[i]),
                   p[i] + w * (p[i + 1] - p[i]), T[i] + w * (T[i + 1] - T[i]))

    def pressure_altitude(self, pressure_pa: float) -> float:
        """ISA altitude [m] at which the static pressure is ``pressure_pa`` [Pa]."""
        return float(np.interp(pressure_pa, self._p_rev, self._h_rev))


@functools.lru_cache(maxsize=1)
def isa_table() -> IsaTable:
    """The default table, built once per process on first use (~10 ms) and shared: an IsaTable is
    never changed after it is built, so sharing it is safe; build your own for another grid."""
    return IsaTable()
