"""The environment the equations of motion see: the ICAO standard atmosphere (1993, Doc 7488,
identical to the 1976 US standard atmosphere up to 32 km), gravity, and the ``env`` array of
:mod:`hale_sitl.model.dynamics`.

* :func:`isa` -- the standard atmosphere in closed form, layer by layer (T, p, rho, a, mu), for
  scalars or arrays of geometric altitude; the ``ambiance`` package (which imports
  ``scipy.optimize``, ~0.5 s, at import) is the independent reference in tests/test_sensors.py;
* :func:`air_data` -- one evaluation (for set-up, analyses, checks);
* :class:`IsaTable` / :func:`isa_table` -- the same atmosphere tabulated on a 5 m grid and
  interpolated linearly, for use inside the loop: density and pressure vary as exp(-h/H) with
  H >= 6 km, so the interpolation error is at most (5 m / H)^2 / 8 ~ 1e-7 relative;
* :func:`environment_vector` -- the one builder of ``env``, in the layout the equations of motion
  name (``ENV_RHO``, ``ENV_SOUND_SPEED``, ``ENV_G``, ``ENV_WIND``, ``ENV_POINT_WIND`` of
  :mod:`hale_sitl.model.dynamics`).  The environment is the bottom layer and imports nothing of
  the model, so the layout is written here in that order and tests/test_kernel_speedup.py checks
  each entry sits at its named index.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from hale_sitl import STANDARD_GRAVITY

MIN_ALTITUDE_M = -5000.0
MAX_ALTITUDE_M = 80_000.0  # the ICAO table ends at 80 km geopotential (~81 km geometric)

# ICAO Doc 7488 (1993), Table D: the constants and, per layer, geopotential base height H_b [m],
# base temperature T_b [K], lapse rate beta [K/m] and the tabulated base pressure p_b [Pa]
G0_M_S2 = STANDARD_GRAVITY  # the ICAO table's g0 is standard gravity: one definition (hale_sitl.STANDARD_GRAVITY)
R_AIR_J_KG_K = 287.05287
KAPPA = 1.4
SUTHERLAND_BETA_S = 1.458e-6  # [kg/(m s K^0.5)]
SUTHERLAND_S_K = 110.4
EARTH_RADIUS_M = 6_356_766.0  # nominal radius for geopotential height
LAYER_H_B_M = (-5.0e3, 0.0, 11.0e3, 20.0e3, 32.0e3, 47.0e3, 51.0e3, 71.0e3)
LAYER_T_B_K = (320.65, 288.15, 216.65, 216.65, 228.65, 270.65, 270.65, 214.65)
LAYER_BETA_K_M = (-6.5e-3, -6.5e-3, 0.0, 1.0e-3, 2.8e-3, 0.0, -2.8e-3, -2.0e-3)
LAYER_P_B_PA = (1.77687e5, 1.01325e5, 2.26320e4, 5.47487e3, 8.68014e2, 1.10906e2, 6.69384e1, 3.95639e0)
_H_B, _T_B = np.array(LAYER_H_B_M), np.array(LAYER_T_B_K)
_BETA, _P_B = np.array(LAYER_BETA_K_M), np.array(LAYER_P_B_PA)


def isa(altitude_m):
    """The ICAO standard atmosphere at geometric altitude ``altitude_m`` [m] (scalar or array).

    Returns ``(T [K], p [Pa], rho [kg/m^3], a [m/s], mu [Pa s])``, each a float array of the
    shape of ``altitude_m``.  Geopotential height H = r h / (r + h); in the layer of H
    (below -5 km the first, above 71 km the last, extended), T = T_b + beta (H - H_b) and the
    hydrostatic equation with the ideal gas gives p = p_b exp(-g0 (H - H_b) / (R T)) for
    beta = 0 and p = p_b (1 + beta (H - H_b) / T_b)^(-g0 / (beta R)) otherwise; rho = p / (R T),
    a = sqrt(kappa R T), mu = beta_s T^1.5 / (T + S) (Sutherland).  The operations are those of
    ``ambiance`` in the same order (its numbers, bit for bit, in the tests).
    """
    h0 = np.asarray(altitude_m, dtype=float)
    h = h0.reshape(-1)  # 1-d: numpy's 0-d power can differ from the array loop in the last bit
    H = EARTH_RADIUS_M * h / (EARTH_RADIUS_M + h)
    i = np.clip(np.searchsorted(_H_B, H, side="right") - 1, 0, _H_B.size - 1)
    H_b, T_b, beta, p_b = _H_B[i], _T_B[i], _BETA[i], _P_B[i]
    dH = H - H_b
    T = T_b + beta * dH
    flat = beta == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(flat, p_b * np.exp((-G0_M_S2 / (R_AIR_J_KG_K * T)) * dH),
                     p_b * (1 + (beta / T_b) * dH) ** (np.divide(1, beta, out=np.zeros_like(beta), where=~flat)
                                                       * (-G0_M_S2 / R_AIR_J_KG_K)))
    rho = p / (R_AIR_J_KG_K * T)
    a = np.sqrt(KAPPA * R_AIR_J_KG_K * T)
    mu = SUTHERLAND_BETA_S * T**1.5 / (T + SUTHERLAND_S_K)
    return tuple(v.reshape(h0.shape) for v in (T, p, rho, a, mu))


@dataclass(frozen=True)
class Air:
    """Air data at one altitude (SI)."""

    altitude_m: float
    density_kg_m3: float
    speed_of_sound_m_s: float
    pressure_pa: float
    temperature_k: float


def air_data(altitude_m: float) -> Air:
    """ISA air data at geometric altitude ``altitude_m`` [m] (one :func:`isa` evaluation, ~20 us)."""
    if not (MIN_ALTITUDE_M <= altitude_m <= MAX_ALTITUDE_M):
        raise ValueError(f"altitude {altitude_m} m is outside the standard atmosphere (-5 km .. 80 km)")
    T, p, rho, a, _ = isa(float(altitude_m))
    return Air(float(altitude_m), float(rho), float(a), float(p), float(T))


class IsaTable:
    """Tabulated ISA between ``lo_m`` and ``hi_m`` [m] with ``step_m`` spacing."""

    def __init__(self, lo_m: float = -4000.0, hi_m: float = 79000.0, step_m: float = 5.0) -> None:
        self.h = np.arange(lo_m, hi_m + step_m / 2, step_m)
        self.T, self.p, self.rho, self.a, _ = isa(self.h)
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


def environment_vector(altitude_m: float | None = None, wind_ned_m_s=(0.0, 0.0, 0.0), g_m_s2: float = STANDARD_GRAVITY,
                       air: Air | None = None, point_wind_ned_m_s=None) -> np.ndarray:
    """The ``env`` array of the equations of motion (:mod:`hale_sitl.model.dynamics`): density
    (``ENV_RHO``), speed of sound (``ENV_SOUND_SPEED``), gravity (``ENV_G``), the wind [m/s, NED]
    (``ENV_WIND``: uniform, or the wind at the body origin), and with ``point_wind_ned_m_s``
    (n_strips, 3) [m/s, NED] the wind at every aerodynamic point from ``ENV_POINT_WIND`` on.
    ``air``: the air data if already known (else :func:`air_data` at ``altitude_m``)."""
    air = air_data(altitude_m) if air is None else air
    w = [float(v) for v in wind_ned_m_s]
    head = np.array([air.density_kg_m3, air.speed_of_sound_m_s, g_m_s2, w[0], w[1], w[2]], dtype=float)
    if point_wind_ned_m_s is None:
        return head
    pw = np.asarray(point_wind_ned_m_s, dtype=float)
    if pw.ndim != 2 or pw.shape[1] != 3:
        raise ValueError(f"point_wind_ned_m_s must have shape (n_strips, 3), got {pw.shape}")
    return np.concatenate((head, pw.ravel()))
