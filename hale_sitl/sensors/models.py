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

from hale_sitl.model.dynamics import euler_dcm

from .airdata import KELVIN, RHO0_KG_M3, Air, IsaTable, isa_table
from .geodesy import GeodeticOrigin
from hale_sitl.records import ElasticSample, GpsSample, ImuSample, StateTruth
from .wing import WingSensors, WingSensorSet

NOISE_BLOCK = 250
"""White-noise samples drawn per generator call (:meth:`Noise._draw`): one second at 250 Hz."""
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
        self._bias0, self._sigma0 = float(self.bias[0]), float(self.white_sigma[0])
        self._block = np.empty((0, self.size))  # white draws ahead of use, consumed row by row
        self._next = 0
        self._block_scalars: list = []

    def _draw(self) -> np.ndarray:
        """The next N(0, 1) draw of this sensor (size,).  Drawn ahead in blocks of
        :data:`NOISE_BLOCK` samples: one generator call per block gives the same numbers, in the
        same order, as one call per sample (numpy's Generator fills arrays draw by draw)."""
        if self._next >= self._block.shape[0]:
            self._block = self.rng.normal(0.0, 1.0, (NOISE_BLOCK, self.size))
            self._block_scalars = self._block[:, 0].tolist()
            self._next = 0
        self._next += 1
        return self._block[self._next - 1]

    def take(self, k: int) -> np.ndarray:
        """The next ``k`` N(0, 1) draws (k, size), as ``k`` calls of :meth:`_draw` would give them
        and leaving the sensor where they would (the same blocks of :data:`NOISE_BLOCK`)."""
        out = np.empty((k, self.size))
        i = 0
        while i < k:
            if self._next >= self._block.shape[0]:
                self._draw()
                self._next -= 1
            m = min(k - i, self._block.shape[0] - self._next)
            out[i:i + m] = self._block[self._next:self._next + m]
            self._next += m
            i += m
        return out

    def snapshot(self):
        """Where the sensor's stream is (:meth:`restore` goes back there)."""
        return (self.rng.bit_generator.state, self._block, self._next, self._block_scalars)

    def restore(self, snap) -> None:
        state, self._block, self._next, self._block_scalars = snap
        self.rng.bit_generator.state = state

    def apply(self, true_value):
        """True value -> measured value (same shape)."""
        if not self.enabled:
            return np.array(true_value, dtype=float, copy=True)
        return np.asarray(true_value, float) + self.bias + self._draw() * self.white_sigma

    def apply_scalar(self, true_value: float) -> float:
        """:meth:`apply` of a one-component sensor on a float: the same number
        from the same draw, without the arrays."""
        if not self.enabled:
            return float(true_value)
        self._draw()
        return float(true_value) + self._bias0 + self._block_scalars[self._next - 1] * self._sigma0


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
    f_imu_b: np.ndarray | None = None
    """Specific force at the IMU [m/s^2] (:meth:`SensorSuite.kinematics` fills
    it in; None: computed from the motion when needed)."""


def cross(a, b) -> np.ndarray:
    """a x b for 3-vectors (numpy.cross costs ~50 us a call)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _specific_force(v_dot, w, v, w_dot, g, r) -> tuple[float, float, float]:
    """a = v_dot + w x v + w_dot x r + w x (w x r), f = a - g, on float 3-tuples.

    The operations of the array form in the same order (each component on
    its own, the sums left to right), so the same numbers to the bit."""
    w0, w1, w2 = w
    v0, v1, v2 = v
    d0, d1, d2 = w_dot
    r0, r1, r2 = r
    c0, c1, c2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0  # w x r
    return (v_dot[0] + (w1 * v2 - w2 * v1) + (d1 * r2 - d2 * r1) + (w1 * c2 - w2 * c1) - g[0],
            v_dot[1] + (w2 * v0 - w0 * v2) + (d2 * r0 - d0 * r2) + (w2 * c0 - w0 * c2) - g[1],
            v_dot[2] + (w0 * v1 - w1 * v0) + (d0 * r1 - d1 * r0) + (w0 * c1 - w1 * c0) - g[2])


def specific_force(k: Kinematics, r_b) -> np.ndarray:
    """Specific force [m/s^2] at a point fixed in the body axes at ``r_b`` [m].

    a = v_dot + omega x v + omega_dot x r + omega x (omega x r), f = a - g_b.
    """
    v_dot, w, v, w_dot, g, r = (np.asarray(a, float).tolist() for a in (k.v_dot_b, k.omega_b, k.v_b, k.omega_dot_b,
                                                                         k.g_b, r_b))
    return np.array(_specific_force(v_dot, w, v, w_dot, g, r))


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
                 isa: IsaTable | None = None, period_s: float = 1.0 / 250.0):
        self.fa, self.origin, self.config = fa, origin, config
        self.isa = isa or isa_table()
        L, f = fa.layout, config.figures
        streams = rng.spawn(10)  # the first nine as before the wing sensors: the same readings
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
        self.wing_set = WingSensorSet(fa)
        ws = self.wing_set
        self.wing_sensors = WingSensors(ws, Noise(streams[9], ws.white_sigma, ws.bias_sigma, size=ws.n), period_s)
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
        self._r_imu = self.r_imu.tolist()
        # body-axes direction of each wing's z axis (third column of C_i^T), as floats
        self._z_wing_b = {side: np.ascontiguousarray(Ct[:, 2]).tolist() for side, Ct in self.Ct.items()}
        self._sl = (L.theta, L.R, L.V_v, L.V_omega, L.q_r, L.q_l, L.xi_r, L.xi_l,
                    L.V_s_r, L.V_s_l, L.V_eta_r, L.V_eta_l)

    @property
    def noise_enabled(self) -> bool:
        return self.accel.enabled

    def set_noise(self, enabled: bool) -> None:
        """Switch every sensor's noise (bias and white) on or off."""
        for n in (self.accel, self.gyro, self.mag, self.baro, self.temp, self.diff, self.gps_pos, self.gps_vel, self.wing,
                  self.wing_sensors.noise):
            n.enabled = bool(enabled)

    # ------------------------------------------------------------------
    def kinematics(self, time_s, x, V, V_dot, g_m_s2, wind_ned, C_ned_to_b=None, air_b=None) -> Kinematics:
        """Collect the true motion from the state, V and V_dot.

        ``C_ned_to_b``, ``air_b``: the NED -> body matrix of ``x``
        (``euler_dcm`` of its Euler angles) and the air velocity
        ``v - C_ned_to_b @ wind_ned`` if already known, else computed here."""
        sl_theta, sl_R, sl_v, sl_w = self._sl[:4]
        eul = np.asarray(x[sl_theta], float)
        C = euler_dcm(eul[0], eul[1], eul[2]) if C_ned_to_b is None else C_ned_to_b
        v, w = V[sl_v], V[sl_w]
        v_dot, w_dot = V_dot[sl_v], V_dot[sl_w]
        g_b = C @ np.array([0.0, 0.0, g_m_s2])
        f_imu = _specific_force(v_dot.tolist(), w.tolist(), v.tolist(), w_dot.tolist(), g_b.tolist(), self._r_imu)
        return Kinematics(
            time_s=float(time_s), R_ned_m=np.asarray(x[sl_R], float), euler_rad=eul, C_ned_to_b=C,
            v_b=v, omega_b=w, v_dot_b=v_dot, omega_dot_b=w_dot,
            g_b=g_b, air_b=v - C @ np.asarray(wind_ned, float) if air_b is None else air_b, V=V, V_dot=V_dot,
            f_imu_b=np.array(f_imu),
        )

    def _f_imu(self, k: Kinematics) -> np.ndarray:
        """Specific force at the IMU (a copy)."""
        return specific_force(k, self.r_imu) if k.f_imu_b is None else k.f_imu_b.copy()

    def imu(self, k: Kinematics, air: Air) -> ImuSample:
        """IMU, magnetometer, barometer, thermometer and pitot."""
        a = k.air_b
        tas = math.sqrt(a.dot(a))  # = numpy.linalg.norm(a), to the bit
        q_dyn = 0.5 * air.density_kg_m3 * tas * tas  # incompressible pitot, 1/2 rho V^2
        p = self.baro.apply_scalar(air.pressure_pa)
        return ImuSample(
            time_s=k.time_s,
            accel_b_m_s2=self.accel.apply(self._f_imu(k)),
            gyro_b_rad_s=self.gyro.apply(k.omega_b),
            mag_b_gauss=self.mag.apply(k.C_ned_to_b @ self.m_ned),
            abs_pressure_pa=p,
            diff_pressure_pa=self.diff.apply_scalar(q_dyn),
            pressure_alt_m=self.isa.pressure_altitude(p),
            temperature_c=self.temp.apply_scalar(air.temperature_k) - KELVIN,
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
        a = k.air_b
        tas = math.sqrt(a.dot(a))  # = numpy.linalg.norm(a), to the bit
        return StateTruth(
            time_s=k.time_s, lat_deg=lat, lon_deg=lon, alt_m=alt,
            vel_ned_m_s=k.C_ned_to_b.T @ k.v_b,
            quat_wxyz=quaternion_from_euler(*k.euler_rad),
            omega_b_rad_s=np.array(k.omega_b, copy=True),
            accel_b_m_s2=self._f_imu(k),
            airspeed_true_m_s=tas,
            airspeed_indicated_m_s=tas * math.sqrt(air.density_kg_m3 / RHO0_KG_M3),
            euler_rad=np.array(k.euler_rad, copy=True),
        )

    def _tip_specific_force_z(self, k: Kinematics, side: str, q, s, s_dot, motion=None) -> float:
        """Body-z specific force [m/s^2] at the elastic-axis tip of one wing.

        r = C_i^T (0, l, U q), r' = C_i^T (0, 0, U s), r'' = C_i^T (0, 0, U s_dot);
        f = v_dot + w x v + w_dot x r + w x (w x r) + 2 w x r' + r'' - g_b.
        C_i^T (0, 0, z) is z times the third column of C_i^T (the other
        products are zeros): the same numbers as the matrix product.
        ``motion``: (v_dot, omega, v, omega_dot, g) of ``k`` as float lists,
        if already at hand.
        """
        r = (self.Ct[side] @ np.array([0.0, self.half_length_m, self.U_tip @ q])).tolist()
        e0, e1, e2 = self._z_wing_b[side]
        zd, zdd = float(self.U_tip @ s), float(self.U_tip @ s_dot)
        rd0, rd1 = e0 * zd, e1 * zd
        if motion is None:
            motion = [a.tolist() for a in (k.v_dot_b, k.omega_b, k.v_b, k.omega_dot_b, k.g_b)]
        w = motion[1]
        f2 = _specific_force(*motion, r)[2]
        return f2 + 2.0 * (w[0] * rd1 - w[1] * rd0) + e2 * zdd

    def elastic(self, k: Kinematics, x, tips: dict | None = None) -> ElasticSample:
        """Modal state (true) and the wing sensors (noisy).

        Root bending moment M = EI(0) U''(0) q [N m], positive when the
        curvature bends the tip down (lift bending the wing up gives M < 0).
        """
        sl_q_r, sl_q_l, sl_xi_r, sl_xi_l, sl_s_r, sl_s_l, sl_eta_r, sl_eta_l = self._sl[4:]
        V, Vd = k.V, k.V_dot
        tips = self.fa.tip_values(x) if tips is None else tips
        x, V = np.array(x, dtype=float), np.array(V, dtype=float)  # copies: the sample's arrays are views of these
        q_r, q_l = x[sl_q_r], x[sl_q_l]
        motion = [a.tolist() for a in (k.v_dot_b, k.omega_b, k.v_b, k.omega_dot_b, k.g_b)]
        true = np.array([
            self._tip_specific_force_z(k, "r", q_r, V[sl_s_r], Vd[sl_s_r], motion),
            self._tip_specific_force_z(k, "l", q_l, V[sl_s_l], Vd[sl_s_l], motion),
            self.EI_root * float(self.U2_root @ q_r),
            self.EI_root * float(self.U2_root @ q_l),
        ])
        meas = self.wing.apply(true).tolist()
        return ElasticSample(
            time_s=k.time_s,
            q_r=q_r, q_l=q_l, xi_r=x[sl_xi_r], xi_l=x[sl_xi_l],
            s_r=V[sl_s_r], s_l=V[sl_s_l], eta_r=V[sl_eta_r], eta_l=V[sl_eta_l],
            tip_accel_z_r_m_s2=meas[0], tip_accel_z_l_m_s2=meas[1],
            root_bending_moment_r_nm=meas[2], root_bending_moment_l_nm=meas[3],
            **tips,
        )
