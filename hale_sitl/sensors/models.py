"""Sensor models of the plant: what an IMU, magnetometer, air-data sensors, a
GPS receiver and wing-mounted sensors read, given the true motion.

Every sensor adds ``bias + white noise`` to its true value (:class:`Noise`):

* ``bias`` is drawn once, when the sensor is built, from N(0, bias_sigma^2)
  (a turn-on bias, constant over the run);
* ``white`` is drawn every sample from N(0, white_sigma^2).

Randomness comes from a seeded :class:`numpy.random.Generator`; each sensor
gets its own child stream (``Generator.spawn``) so that the readings of one
sensor do not depend on how often another is sampled.  ``enabled = False``
(:meth:`SensorSuite.set_noise`) returns true values; the bias stays drawn so
switching back gives the same bias.

Default noise figures (1 sigma, per sample), chosen as a typical
autopilot-grade MEMS IMU and air-data set:

================  ===================  ================  ==============
sensor            quantity             white             bias
================  ===================  ================  ==============
accelerometer     specific force       0.03 m/s^2        0.02 m/s^2
gyroscope         angular rate         0.003 rad/s       0.0005 rad/s
magnetometer      field                0.002 gauss       0.005 gauss
barometer         static pressure      1.0 Pa            5.0 Pa
thermometer       static temperature   0.1 K             0.3 K
pitot             differential press.  0.5 Pa            0.3 Pa
GPS               position N, E, D     0.3, 0.3, 0.5 m   1.0, 1.0, 1.5 m
GPS               velocity N, E, D     0.05 m/s          0
wing tip accel.   z specific force     0.05 m/s^2        0.02 m/s^2
root strain       bending moment       50 N m            20 N m
================  ===================  ================  ==============
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .airdata import KELVIN, RHO0_KG_M3, Air, IsaTable, isa_table
from .geodesy import GeodeticOrigin
from .samples import ElasticSample, GpsSample, ImuSample, StateTruth

EARTH_FIELD_NED_GAUSS = (0.21, 0.0, 0.42)
"""Fixed Earth magnetic field in NED [gauss]: horizontal 0.21 G due north
(declination 0), vertical 0.42 G down (inclination ~63 deg, central Europe)."""


@dataclass
class Noise:
    """Additive bias + white noise of one (vector) sensor.

    Parameters
    ----------
    rng : numpy.random.Generator
        This sensor's own stream.
    white_sigma, bias_sigma : float or array_like
        1-sigma white noise per sample and turn-on bias, in the sensor's unit.
    size : int
        Number of components.
    enabled : bool
        False: :meth:`apply` returns the true value.
    """

    rng: np.random.Generator
    white_sigma: np.ndarray
    bias_sigma: np.ndarray
    size: int = 3
    enabled: bool = True
    bias: np.ndarray = field(init=False)

    def __post_init__(self):
        self.white_sigma = np.broadcast_to(np.asarray(self.white_sigma, float), (self.size,)).copy()
        self.bias_sigma = np.broadcast_to(np.asarray(self.bias_sigma, float), (self.size,)).copy()
        self.bias = self.rng.normal(0.0, 1.0, self.size) * self.bias_sigma

    def apply(self, true_value):
        """True value -> measured value (same shape)."""
        if not self.enabled:
            return np.array(true_value, dtype=float, copy=True)
        return np.asarray(true_value, float) + self.bias + self.rng.normal(0.0, 1.0, self.size) * self.white_sigma


@dataclass(frozen=True)
class NoiseFigures:
    """1-sigma white / bias figures of the whole sensor set (table above)."""

    accel_white: float = 0.03
    accel_bias: float = 0.02
    gyro_white: float = 0.003
    gyro_bias: float = 0.0005
    mag_white: float = 0.002
    mag_bias: float = 0.005
    baro_white_pa: float = 1.0
    baro_bias_pa: float = 5.0
    temp_white_k: float = 0.1
    temp_bias_k: float = 0.3
    diff_white_pa: float = 0.5
    diff_bias_pa: float = 0.3
    gps_pos_white_m: tuple = (0.3, 0.3, 0.5)
    gps_pos_bias_m: tuple = (1.0, 1.0, 1.5)
    gps_vel_white_m_s: float = 0.05
    tip_accel_white: float = 0.05
    tip_accel_bias: float = 0.02
    root_moment_white_nm: float = 50.0
    root_moment_bias_nm: float = 20.0


@dataclass(frozen=True)
class Kinematics:
    """True motion of the body axes at one instant, body axes unless named.

    ``v_b`` is the inertial velocity of the body origin, ``v_dot_b`` its
    rate of change as seen in the rotating body axes (so the inertial
    acceleration of the origin is ``v_dot_b + omega x v_b``).
    """

    time_s: float
    R_ned_m: np.ndarray
    euler_rad: np.ndarray
    C_ned_to_b: np.ndarray
    v_b: np.ndarray
    omega_b: np.ndarray
    v_dot_b: np.ndarray
    omega_dot_b: np.ndarray
    g_b: np.ndarray
    """Gravity vector in body axes [m/s^2]."""
    air_b: np.ndarray
    """Velocity relative to the air, body axes [m/s]."""
    V: np.ndarray
    """All velocities of Eq. (6)."""
    V_dot: np.ndarray


def cross(a, b) -> np.ndarray:
    """a x b for 3-vectors (numpy.cross costs ~50 us a call)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def specific_force(k: Kinematics, r_b) -> np.ndarray:
    """Specific force [m/s^2] at a point fixed in the body axes at ``r_b`` [m].

    a = v_dot + omega x v + omega_dot x r + omega x (omega x r), f = a - g_b.
    """
    r = np.asarray(r_b, float)
    w = k.omega_b
    a = k.v_dot_b + cross(w, k.v_b) + cross(k.omega_dot_b, r) + cross(w, cross(w, r))
    return a - k.g_b


def quaternion_from_euler(phi: float, theta: float, psi: float) -> np.ndarray:
    """3-2-1 Euler angles [rad] -> quaternion body relative to NED (w, x, y, z)."""
    cf, sf = math.cos(phi / 2), math.sin(phi / 2)
    ct, st = math.cos(theta / 2), math.sin(theta / 2)
    cp, sp = math.cos(psi / 2), math.sin(psi / 2)
    return np.array([
        cf * ct * cp + sf * st * sp,
        sf * ct * cp - cf * st * sp,
        cf * st * cp + sf * ct * sp,
        cf * ct * sp - sf * st * cp,
    ])


@dataclass(frozen=True)
class SensorConfig:
    """Where the sensors are and how they err.

    Attributes
    ----------
    imu_position_b_m : tuple
        IMU (and magnetometer) location in body axes [m]; default the
        payload/avionics pod of the bundled aircraft.
    earth_field_ned_gauss : tuple
        Magnetic field in NED [gauss].
    noise : bool
        Start with noise on.
    figures : NoiseFigures
        1-sigma figures.
    """

    imu_position_b_m: tuple = (0.5, 0.0, 0.5)
    earth_field_ned_gauss: tuple = EARTH_FIELD_NED_GAUSS
    noise: bool = True
    figures: NoiseFigures = NoiseFigures()


class SensorSuite:
    """All sensors of the plant.

    Parameters
    ----------
    fa : FlexibleAircraft
        For the layout, mode shapes, wing geometry and stiffness.
    origin : GeodeticOrigin
        Origin of the local NED frame.
    rng : numpy.random.Generator
        Seeded generator; same seed, same readings.
    config : SensorConfig
    isa : IsaTable, optional
        Standard atmosphere (pressure altitude of the barometer).
    """

    def __init__(self, fa, origin: GeodeticOrigin, rng: np.random.Generator, config: SensorConfig = SensorConfig(),
                 isa: IsaTable | None = None):
        self.fa, self.origin, self.config = fa, origin, config
        self.isa = isa or isa_table()
        L, f = fa.layout, config.figures
        streams = rng.spawn(9)
        self.accel = Noise(streams[0], f.accel_white, f.accel_bias)
        self.gyro = Noise(streams[1], f.gyro_white, f.gyro_bias)
        self.mag = Noise(streams[2], f.mag_white, f.mag_bias)
        self.baro = Noise(streams[3], f.baro_white_pa, f.baro_bias_pa, size=1)
        self.temp = Noise(streams[4], f.temp_white_k, f.temp_bias_k, size=1)
        self.diff = Noise(streams[5], f.diff_white_pa, f.diff_bias_pa, size=1)
        self.gps_pos = Noise(streams[6], f.gps_pos_white_m, f.gps_pos_bias_m)
        self.gps_vel = Noise(streams[7], f.gps_vel_white_m_s, 0.0)
        self.wing = Noise(streams[8], [f.tip_accel_white] * 2 + [f.root_moment_white_nm] * 2,
                          [f.tip_accel_bias] * 2 + [f.root_moment_bias_nm] * 2, size=4)
        self.set_noise(config.noise)
        self.r_imu = np.asarray(config.imu_position_b_m, float)
        self.m_ned = np.asarray(config.earth_field_ned_gauss, float)
        # wing geometry: tip of the elastic axis, shapes at the tip and root
        ac = fa.aircraft
        l = ac.wing.half_length_m
        self.U_tip = np.asarray(fa.shapes.bending([l])[0], float)
        self.U2_root = np.asarray(fa.shapes.bending_d2([0.0])[0], float)
        self.EI_root = float(ac.wing.stations.EI_Nm2[0])
        self.Ct = {"r": ac.C_r.T, "l": ac.C_l.T}  # wing axes -> body axes
        self.half_length_m = l

    @property
    def noise_enabled(self) -> bool:
        return self.accel.enabled

    def set_noise(self, enabled: bool) -> None:
        """Switch every sensor's noise (bias and white) on or off."""
        for n in (self.accel, self.gyro, self.mag, self.baro, self.temp, self.diff, self.gps_pos, self.gps_vel, self.wing):
            n.enabled = bool(enabled)

    # ------------------------------------------------------------------
    def kinematics(self, time_s, x, V, V_dot, g_m_s2, wind_ned) -> Kinematics:
        """Collect the true motion from the state, V and V_dot."""
        from hale_sitl.model.dynamics import euler_dcm

        L = self.fa.layout
        eul = np.asarray(x[L.theta], float)
        C = euler_dcm(eul[0], eul[1], eul[2])
        v, w = V[L.V_v], V[L.V_omega]
        return Kinematics(
            time_s=float(time_s), R_ned_m=np.asarray(x[L.R], float), euler_rad=eul, C_ned_to_b=C,
            v_b=v, omega_b=w, v_dot_b=V_dot[L.V_v], omega_dot_b=V_dot[L.V_omega],
            g_b=C @ np.array([0.0, 0.0, g_m_s2]), air_b=v - C @ np.asarray(wind_ned, float), V=V, V_dot=V_dot,
        )

    def imu(self, k: Kinematics, air: Air) -> ImuSample:
        """IMU, magnetometer, barometer, thermometer and pitot."""
        tas = float(np.linalg.norm(k.air_b))
        q_dyn = 0.5 * air.density_kg_m3 * tas * tas  # incompressible pitot, 1/2 rho V^2
        p = float(self.baro.apply([air.pressure_pa])[0])
        return ImuSample(
            time_s=k.time_s,
            accel_b_m_s2=self.accel.apply(specific_force(k, self.r_imu)),
            gyro_b_rad_s=self.gyro.apply(k.omega_b),
            mag_b_gauss=self.mag.apply(k.C_ned_to_b @ self.m_ned),
            abs_pressure_pa=p,
            diff_pressure_pa=float(self.diff.apply([q_dyn])[0]),
            pressure_alt_m=self.isa.pressure_altitude(p),
            temperature_c=float(self.temp.apply([air.temperature_k])[0]) - KELVIN,
        )

    def gps(self, k: Kinematics) -> GpsSample:
        """GPS fix of the body origin (antenna offset neglected)."""
        n, e, d = self.gps_pos.apply(k.R_ned_m)
        lat, lon, alt = self.origin.to_geodetic(n, e, d)
        return GpsSample(time_s=k.time_s, lat_deg=lat, lon_deg=lon, alt_m=alt,
                         vel_ned_m_s=self.gps_vel.apply(k.C_ned_to_b.T @ k.v_b),
                         eph_m=float(np.hypot(*self.config.figures.gps_pos_white_m[:2])) if self.noise_enabled else 0.1,
                         epv_m=float(self.config.figures.gps_pos_white_m[2]) * 2 if self.noise_enabled else 0.1)

    def truth(self, k: Kinematics, air: Air) -> StateTruth:
        """Ground truth of the body axes (no noise)."""
        lat, lon, alt = self.origin.to_geodetic(*k.R_ned_m)
        tas = float(np.linalg.norm(k.air_b))
        return StateTruth(
            time_s=k.time_s, lat_deg=lat, lon_deg=lon, alt_m=alt,
            vel_ned_m_s=k.C_ned_to_b.T @ k.v_b,
            quat_wxyz=quaternion_from_euler(*k.euler_rad),
            omega_b_rad_s=np.array(k.omega_b, copy=True),
            accel_b_m_s2=specific_force(k, self.r_imu),
            airspeed_true_m_s=tas,
            airspeed_indicated_m_s=tas * math.sqrt(air.density_kg_m3 / RHO0_KG_M3),
            euler_rad=np.array(k.euler_rad, copy=True),
        )

    def _tip_specific_force_z(self, k: Kinematics, side: str, q, s, s_dot) -> float:
        """Body-z specific force [m/s^2] at the elastic-axis tip of one wing.

        r = C_i^T (0, l, U q), r' = C_i^T (0, 0, U s), r'' = C_i^T (0, 0, U s_dot);
        f = v_dot + w x v + w_dot x r + w x (w x r) + 2 w x r' + r'' - g_b.
        """
        Ct = self.Ct[side]
        r = Ct @ np.array([0.0, self.half_length_m, self.U_tip @ q])
        rd = Ct @ np.array([0.0, 0.0, self.U_tip @ s])
        rdd = Ct @ np.array([0.0, 0.0, self.U_tip @ s_dot])
        f = specific_force(k, r) + 2.0 * cross(k.omega_b, rd) + rdd
        return float(f[2])

    def elastic(self, k: Kinematics, x, tips: dict | None = None) -> ElasticSample:
        """Modal state (true) and the wing sensors (noisy).

        Root bending moment M = EI(0) U''(0) q [N m], positive when the
        curvature bends the tip down (lift bending the wing up gives M < 0).
        """
        L, fa = self.fa.layout, self.fa
        V, Vd = k.V, k.V_dot
        tips = fa.tip_values(x) if tips is None else tips
        q_r, q_l = x[L.q_r], x[L.q_l]
        true = np.array([
            self._tip_specific_force_z(k, "r", q_r, V[L.V_s_r], Vd[L.V_s_r]),
            self._tip_specific_force_z(k, "l", q_l, V[L.V_s_l], Vd[L.V_s_l]),
            self.EI_root * float(self.U2_root @ q_r),
            self.EI_root * float(self.U2_root @ q_l),
        ])
        meas = self.wing.apply(true)
        return ElasticSample(
            time_s=k.time_s,
            q_r=np.array(q_r), q_l=np.array(q_l), xi_r=np.array(x[L.xi_r]), xi_l=np.array(x[L.xi_l]),
            s_r=np.array(V[L.V_s_r]), s_l=np.array(V[L.V_s_l]), eta_r=np.array(V[L.V_eta_r]), eta_l=np.array(V[L.V_eta_l]),
            tip_accel_z_r_m_s2=float(meas[0]), tip_accel_z_l_m_s2=float(meas[1]),
            root_bending_moment_r_nm=float(meas[2]), root_bending_moment_l_nm=float(meas[3]),
            **tips,
        )
