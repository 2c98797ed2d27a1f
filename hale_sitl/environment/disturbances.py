"""Deterministic wind disturbances: steady wind, shear, and the discrete 1-cosine gust.

Every model is a pure, immutable object with one method,

    ``wind_at(t_s, points_ned_m) -> (N, 3) wind_ned_m_s``

the velocity of the air [m/s, NED] at each of ``N`` points ``points_ned_m``
[m, NED, the plant's flat-Earth frame whose origin is at ``origin_altitude_m``
MSL] at simulation time ``t_s`` [s] (a scalar, or one time per point, shape
``(N,)``).  The kernel takes one wind vector per aerodynamic point (the quarter
chord of each strip, the tail; ``Plant.set_disturbance``), or one uniform
wind in ``env[3:6]``: :func:`uniform_wind_ned` evaluates a field at one point.

Continuous turbulence (Dryden) is in :mod:`hale_sitl.environment.dryden` and
has the same interface.  Formulas, parameters and standards: docs/disturbances.md.

Frames and signs
----------------
* NED: x north, y east, z down.  An *updraft* has a negative down component.
* Track axes of a gust or turbulence field: ``along`` = horizontal unit vector
  of the flight direction at heading ``heading_rad`` (clockwise from north),
  ``right`` = horizontal, 90 deg clockwise of ``along``, ``down`` = NED down.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from hale_sitl.environment.atmosphere import air_data

RHO_SEA_LEVEL_KG_M3 = 1.225  # ISA sea-level density: EAS = TAS sqrt(rho / rho_0)
FT_M = 0.3048  # international foot [m]


@runtime_checkable
class WindField(Protocol):
    def wind_at(self, t_s, points_ned_m) -> np.ndarray:
        """Air velocity [m/s, NED], shape (N, 3), at points (N, 3) [m, NED] and time t_s [s]."""


# --------------------------------------------------------------------------- helpers
def as_points_ned(points_ned_m) -> np.ndarray:
    """``points_ned_m`` as a float (N, 3) array; a single (3,) point becomes (1, 3)."""
    p = np.asarray(points_ned_m, dtype=float)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points_ned_m must have shape (N, 3) or (3,), got {np.shape(points_ned_m)}")
    return p


def as_times(t_s, n_points: int) -> np.ndarray:
    """``t_s`` broadcast to one time per point, shape (N,)."""
    t = np.asarray(t_s, dtype=float)
    if t.ndim == 0:
        return np.full(n_points, float(t))
    if t.shape != (n_points,):
        raise ValueError(f"t_s must be a scalar or have shape ({n_points},), got {t.shape}")
    return t


def track_axes_ned(heading_rad: float) -> np.ndarray:
    """Rows: the ``along``, ``right`` and ``down`` unit vectors of the track axes, in NED."""
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def point_altitude_m(points_ned_m: np.ndarray, origin_altitude_m: float) -> np.ndarray:
    """Altitude MSL [m] of NED points: the NED origin is at ``origin_altitude_m``, down is positive."""
    return origin_altitude_m - points_ned_m[:, 2]


def uniform_wind_ned(wind_field: WindField, t_s: float, position_ned_m) -> np.ndarray:
    """The wind [m/s, NED], shape (3,), of ``wind_field`` at one point: ``env[3:6]``, the uniform case."""
    return np.asarray(wind_field.wind_at(float(t_s), as_points_ned(position_ned_m)))[0].copy()


# --------------------------------------------------------------------------- steady wind and shear
@dataclass(frozen=True)
class SteadyWind:
    """The same wind [m/s, NED] everywhere and always (e.g. a mean wind)."""

    wind_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def wind_at(self, t_s, points_ned_m) -> np.ndarray:
        p = as_points_ned(points_ned_m)
        as_times(t_s, p.shape[0])
        return np.broadcast_to(np.asarray(self.wind_ned_m_s, dtype=float), p.shape).copy()


@dataclass(frozen=True)
class LinearWindShear:
    """Wind varying linearly with altitude h [m MSL]:

    ``w(h) = wind_ref_ned_m_s + shear_ned_1_s * (h - reference_altitude_m)``

    ``shear_ned_1_s`` is dw/dh [(m/s)/m = 1/s] per NED component.
    """

    wind_ref_ned_m_s: tuple[float, float, float]
    shear_ned_1_s: tuple[float, float, float]
    reference_altitude_m: float
    origin_altitude_m: float

    def wind_at(self, t_s, points_ned_m) -> np.ndarray:
        p = as_points_ned(points_ned_m)
        as_times(t_s, p.shape[0])
        dh = point_altitude_m(p, self.origin_altitude_m) - self.reference_altitude_m
        return np.asarray(self.wind_ref_ned_m_s, float)[None, :] + dh[:, None] * np.asarray(self.shear_ned_1_s, float)


@dataclass(frozen=True)
class PowerLawWindShear:
    """Power-law profile over height above ground z = h - ground_altitude_m [m]:

    ``w(z) = wind_ref_ned_m_s * (z / reference_height_m) ** exponent`` for z > 0, zero at and below ground.

    ``exponent`` 1/7 is the usual neutral-atmosphere value over open terrain.
    """

    wind_ref_ned_m_s: tuple[float, float, float]
    reference_height_m: float
    exponent: float
    origin_altitude_m: float
    ground_altitude_m: float = 0.0

    def __post_init__(self):
        if not self.reference_height_m > 0.0:
            raise ValueError(f"PowerLawWindShear.reference_height_m must be > 0, got {self.reference_height_m}")

    def wind_at(self, t_s, points_ned_m) -> np.ndarray:
        p = as_points_ned(points_ned_m)
        as_times(t_s, p.shape[0])
        z = point_altitude_m(p, self.origin_altitude_m) - self.ground_altitude_m
        factor = np.where(z > 0.0, (np.maximum(z, 0.0) / self.reference_height_m) ** self.exponent, 0.0)
        return factor[:, None] * np.asarray(self.wind_ref_ned_m_s, float)[None, :]


# --------------------------------------------------------------------------- CS-25.341(a) design gust
# CS-25.341(a)(5)(i) (ED Decision 2012/008/R; identical numbers in 14 CFR 25.341(a)(5)(i)):
# U_ref [m/s EAS] at V_C, linear between these altitudes [m].
CS25_UREF_ALTITUDE_M = (0.0, 4572.0, 18288.0)
CS25_UREF_EAS_M_S = (17.07, 13.41, 6.36)
CS25_H_MIN_M, CS25_H_MAX_M = 9.0, 107.0  # CS-25.341(a)(3): gradient distances to investigate


def cs25_reference_gust_velocity_eas(altitude_m: float, speed: str = "VC") -> float:
    """U_ref [m/s EAS] of CS-25.341(a)(5) at ``altitude_m`` [m].

    ``speed`` "VC" (speeds between V_B and V_C, (a)(5)(i)): 17.07 m/s at sea
    level, linear to 13.41 m/s at 4572 m, linear to 6.36 m/s at 18288 m.  The
    regulation tabulates nothing above 18288 m (60 000 ft); this function holds
    6.36 m/s there (and 17.07 m/s below sea level).  "VD" ((a)(5)(ii)): half.
    """
    if speed not in ("VC", "VD"):
        raise ValueError(f"speed must be 'VC' or 'VD', got {speed!r}")
    u = float(np.interp(altitude_m, CS25_UREF_ALTITUDE_M, CS25_UREF_EAS_M_S))
    return u if speed == "VC" else 0.5 * u


def cs25_flight_profile_alleviation_factor(altitude_m: float, max_operating_altitude_m: float,
                                           landing_to_takeoff_weight_ratio: float,
                                           zero_fuel_to_takeoff_weight_ratio: float) -> float:
    """F_g of CS-25.341(a)(6) at ``altitude_m`` [m].

    F_g(0) = 0.5 (F_gz + F_gm), F_gz = 1 - Z_mo / 76200 m, F_gm = sqrt(R2 tan(pi R1 / 4)),
    R1 = MLW/MTOW, R2 = MZFW/MTOW; F_g rises linearly to 1 at Z_mo (and stays 1 above).
    """
    z_mo = max_operating_altitude_m
    if not z_mo > 0.0:
        raise ValueError(f"max_operating_altitude_m must be > 0, got {z_mo}")
    f_gz = 1.0 - z_mo / 76200.0
    f_gm = np.sqrt(zero_fuel_to_takeoff_weight_ratio * np.tan(np.pi * landing_to_takeoff_weight_ratio / 4.0))
    f_g0 = 0.5 * (f_gz + f_gm)
    return float(np.interp(altitude_m, (0.0, z_mo), (f_g0, 1.0)))


def cs25_design_gust_velocity_eas(gradient_m: float, u_ref_eas_m_s: float, f_g: float = 1.0,
                                  check_range: bool = True) -> float:
    """U_ds = U_ref F_g (H / 107 m)^(1/6) [m/s EAS], CS-25.341(a)(4).

    ``check_range`` refuses H outside 9 m .. 107 m, the range (a)(3) asks to investigate.
    """
    if not gradient_m > 0.0:
        raise ValueError(f"gradient_m (H) must be > 0, got {gradient_m}")
    if check_range and not (CS25_H_MIN_M <= gradient_m <= CS25_H_MAX_M):
        raise ValueError(f"gradient_m (H) = {gradient_m} m is outside CS-25.341(a)(3)'s 9 m .. 107 m "
                         "(pass check_range=False to extrapolate)")
    return float(u_ref_eas_m_s * f_g * (gradient_m / 107.0) ** (1.0 / 6.0))


def eas_to_tas(speed_eas_m_s: float, density_kg_m3: float) -> float:
    """True airspeed [m/s] of an equivalent airspeed: V_T = V_E sqrt(rho_0 / rho), rho_0 = 1.225 kg/m^3."""
    return float(speed_eas_m_s * np.sqrt(RHO_SEA_LEVEL_KG_M3 / density_kg_m3))


GUST_KINDS = ("vertical", "lateral", "head_on")


def gust_direction_ned(kind: str, heading_rad: float) -> np.ndarray:
    """Unit vector [NED] of the gust velocity for a positive amplitude.

    "vertical": up (an updraft, NED -z); "lateral": from the left, towards the
    track's right (+right); "head_on": against the flight direction (-along).
    """
    along, right, _ = track_axes_ned(heading_rad)
    if kind == "vertical":
        return np.array([0.0, 0.0, -1.0])
    if kind == "lateral":
        return right
    if kind == "head_on":
        return -along
    raise ValueError(f"gust kind must be one of {GUST_KINDS}, got {kind!r}")


@dataclass(frozen=True)
class OneMinusCosineGust:
    """Discrete 1-cosine gust, a frozen spatial field (CS-25.341(a)(2) shape).

    The gust is a slab whose front is the plane through ``front_position_ned_m``
    normal to the horizontal track direction ``along`` (heading
    ``heading_rad``); the front moves with ``front_velocity_ned_m_s`` (the air
    mass, e.g. the mean wind; zero by default).  A point p at time t lies at the
    penetration distance

        s(p, t) = along . (p - front_position_ned_m - front_velocity_ned_m_s t)   [m]

    and sees the wind

        w = direction_ned * amplitude_m_s / 2 * (1 - cos(pi s / H))   for 0 <= s <= 2H, else 0,

    so an aircraft flying along ``along`` meets the front first with its nose
    and each aerodynamic point sees the gust at its own s: penetration.  The
    peak, ``amplitude_m_s``, is at s = H.  ``amplitude_m_s`` is a *true*
    velocity (the physical wind); :meth:`cs25` converts the regulation's EAS.
    """

    gradient_m: float
    amplitude_m_s: float
    direction_ned: tuple[float, float, float]
    heading_rad: float = 0.0
    front_position_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    front_velocity_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    _along: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if not self.gradient_m > 0.0:
            raise ValueError(f"OneMinusCosineGust.gradient_m (H) must be > 0, got {self.gradient_m}")
        d = np.asarray(self.direction_ned, dtype=float)
        if d.shape != (3,) or not np.isclose(np.linalg.norm(d), 1.0, atol=1e-9):
            raise ValueError(f"OneMinusCosineGust.direction_ned must be a unit 3-vector, got {self.direction_ned}")
        object.__setattr__(self, "_along", track_axes_ned(self.heading_rad)[0])

    @classmethod
    def of_kind(cls, kind: str, gradient_m: float, amplitude_m_s: float, heading_rad: float = 0.0,
                front_position_ned_m=(0.0, 0.0, 0.0), front_velocity_ned_m_s=(0.0, 0.0, 0.0)):
        """A vertical, lateral or head-on gust (:func:`gust_direction_ned`) met on heading ``heading_rad``."""
        return cls(gradient_m, amplitude_m_s, tuple(gust_direction_ned(kind, heading_rad)), heading_rad,
                   tuple(map(float, front_position_ned_m)), tuple(map(float, front_velocity_ned_m_s)))

    @classmethod
    def cs25(cls, kind: str, gradient_m: float, altitude_m: float, f_g: float = 1.0, speed: str = "VC",
             sign: float = 1.0, heading_rad: float = 0.0, front_position_ned_m=(0.0, 0.0, 0.0),
             front_velocity_ned_m_s=(0.0, 0.0, 0.0), density_kg_m3: float | None = None):
        """The CS-25.341(a) design gust: U_ds = U_ref(h) F_g (H/107)^(1/6) EAS, converted to TAS
        with the ISA density at ``altitude_m`` (or ``density_kg_m3``).  ``sign`` -1 gives the negative gust."""
        if sign not in (1.0, -1.0):
            raise ValueError(f"sign must be +1 or -1, got {sign}")
        u_eas = cs25_design_gust_velocity_eas(gradient_m, cs25_reference_gust_velocity_eas(altitude_m, speed), f_g)
        rho = air_data(altitude_m).density_kg_m3 if density_kg_m3 is None else density_kg_m3
        return cls.of_kind(kind, gradient_m, sign * eas_to_tas(u_eas, rho), heading_rad, front_position_ned_m,
                           front_velocity_ned_m_s)

    def penetration_m(self, t_s, points_ned_m) -> np.ndarray:
        """s(p, t) [m] of each point (negative before the front)."""
        p = as_points_ned(points_ned_m)
        t = as_times(t_s, p.shape[0])
        rel = p - np.asarray(self.front_position_ned_m, float) - t[:, None] * np.asarray(self.front_velocity_ned_m_s,
                                                                                           float)
        return rel @ self._along

    def profile_m_s(self, s_m) -> np.ndarray:
        """Gust speed [m/s] at penetration distance(s) ``s_m`` [m]."""
        s = np.asarray(s_m, dtype=float)
        inside = (s >= 0.0) & (s <= 2.0 * self.gradient_m)
        return np.where(inside, 0.5 * self.amplitude_m_s * (1.0 - np.cos(np.pi * s / self.gradient_m)), 0.0)

    def wind_at(self, t_s, points_ned_m) -> np.ndarray:
        u = self.profile_m_s(self.penetration_m(t_s, points_ned_m))
        return u[:, None] * np.asarray(self.direction_ned, float)[None, :]


# --------------------------------------------------------------------------- superposition
@dataclass(frozen=True)
class CompositeWind:
    """The sum of several wind fields (e.g. mean wind + shear + gust + turbulence)."""

    components: tuple = ()

    def wind_at(self, t_s, points_ned_m) -> np.ndarray:
        p = as_points_ned(points_ned_m)
        out = np.zeros(p.shape)
        for c in self.components:
            out = out + c.wind_at(t_s, p)
        return out
