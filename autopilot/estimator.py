"""The autopilot's state estimate from its sensors alone (``--feedback estimated``).

What it has is what flight hardware on this aircraft has: the fuselage IMU
(gyros, accelerometers, magnetometer), a barometer and a pitot-static
system (HIL_SENSOR), GPS at 10 Hz (HIL_GPS) and the wing sensors (WINGSENS:
accelerometers and strain gauges named by the aircraft file).  Two filters:

* navigation (:mod:`autopilot.nav_ekf`): attitude, velocity, position,
  gyro and baro biases from IMU, GPS, baro and magnetometer;
* the aircraft (:mod:`autopilot.modal_kf`): the steady-state Kalman filter
  on the linearised complete model, designed with the LQR -- air-relative
  body velocities, body rates and the modal coordinates and rates of both
  half-wings, from roll and pitch (navigation), gyros, accelerometers,
  airspeed and the wing sensors.

Wind = navigation's ground velocity - C_nb times the air-relative body
velocity, low-passed (``WIND_TAU_S``): the aerodynamic model, through the
accelerometers, tells sideslip and angle of attack apart from wind; no zero
sideslip is assumed.  While GPS is lost (no fix for ``GPS_LOST_S``) the
navigation filter is aided by that air velocity plus the wind held at its
last value (dead reckoning on airspeed, as ArduPilot and PX4 do).

The measured variables z of the gain schedule are filled as the truth-fed
builder fills them (autopilot/measure.py): position and attitude from
navigation, the rest from the aircraft filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .control import Measurement, measurement
from .geo import LocalFrame
from .modal_kf import ModalFilter
from .nav_ekf import NavEKF, NavNoise

R_AIR = 287.05287
"""Specific gas constant of dry air [J/(kg K)] (ISA)."""
RHO0_KG_M3 = 1.225
WIND_TAU_S = 5.0
GPS_LOST_S = 1.0
MAG_EVERY = 25
"""Magnetometer fusion every this many IMU samples (10 Hz at 250 Hz: faster makes the heading
over-confident, the magnetometer's bias being unmodelled)."""
N_RIGID_MEAS = 9
"""phi, theta, gyro (3), accel (3), airspeed: the first measurements of the filter (estimator design)."""


@dataclass(frozen=True)
class EstimatedState:
    """The autopilot's belief about its state, in the attribute names the MAVLink encoders read
    (ATTITUDE, GLOBAL_POSITION_INT, VFR_HUD, ... of hale_sitl.mavlink.vehicle, which take any record
    with these fields): flight software builds its own, it never sees the plant's truth record."""

    time_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel_ned_m_s: np.ndarray
    quat_wxyz: np.ndarray
    omega_b_rad_s: np.ndarray
    accel_b_m_s2: np.ndarray
    airspeed_true_m_s: float
    airspeed_indicated_m_s: float
    euler_rad: np.ndarray


class Estimator:
    """Sensors -> the controller's :class:`Measurement`.

    Parameters
    ----------
    schedule : autopilot.schedule.GainSchedule
        Must carry an estimator (``schedule.estimator``).
    declination_rad : float
        Magnetic declination at the flight's location (a WMM value).
    events : callable
        ``events(text, critical)`` -> STATUSTEXT and the console.
    """

    def __init__(self, schedule, *, declination_rad: float = 0.0, events=None, nav_noise: NavNoise = NavNoise()) -> None:
        if schedule.estimator is None:
            raise ValueError(f"{schedule.source} has no estimator design: redesign it with this version "
                             "(hale-sitl design --speeds ...)")
        self.schedule = schedule
        est = schedule.estimator
        self.events = events or (lambda text, critical=False: None)
        self.nav = NavEKF(nav_noise, declination_rad=declination_rad)
        self.kf = ModalFilter(est, self.events)
        self.n_model = est.n_model
        self.z_index = np.array([schedule.index(n) for n in est.state_names[:est.n_model]])
        ix = schedule.index
        self.i_X, self.i_Y, self.i_Z = ix("X"), ix("Y"), ix("Z")
        self.i_phi, self.i_theta, self.i_psi = ix("phi"), ix("theta"), ix("psi")
        self.i_uvw = np.array([ix("u"), ix("v"), ix("w")])
        self._i_pos_att = np.array([self.i_X, self.i_Y, self.i_Z, self.i_phi, self.i_theta, self.i_psi])
        self.n_wing = len(est.wing_channels)
        self.y = np.full(len(est.measurement_names), np.nan)
        self.frame: LocalFrame | None = None
        self.wind_ned_m_s = np.zeros(3)
        self.airspeed_m_s = float("nan")
        self.gps_ok = False
        self.last_gps_t = None
        self.u1 = np.zeros(7)
        """Inputs applied over the coming period, minus the scheduled trim (set by :meth:`applied`)."""
        self.time_s = 0.0
        self._n = 0
        self.z = None
        self.wing_layout_ok: bool | None = None
        # actuator model (design data): u <- u + clip(k (c - u), +-rate dt), k = 1 - exp(-dt / tau)
        dt = est.dt_s
        scale = np.asarray(schedule.input_scale, float)
        tau = np.array([schedule.actuator_lags_s[0]] * 4 + [schedule.actuator_lags_s[1]] * 3)
        rate = np.array([schedule.actuator_rates_per_s[0]] * 4 + [schedule.actuator_rates_per_s[1]] * 3)
        self._act_k = np.where(tau > 0, -np.expm1(-dt / np.maximum(tau, 1e-300)), 1.0)
        self._act_dmax = rate * scale * dt
        self._act_dmin = -self._act_dmax
        if not np.all(self._act_dmax > 0):
            raise ValueError(f"{schedule.source}: actuator rate limits must be > 0")
        self._u_act = None
        self._pending_wind = None  # (a, C_nb, v_ned, v_air_b) of the wind update finish() makes

    # ------------------------------------------------------------------
    def applied(self, inputs: np.ndarray, airspeed_m_s: float) -> None:
        """The inputs (Eq. 43 units) the autopilot commanded for the coming period.

        The filter's input is where the actuators will be, not the command: the servo and
        engine models of the design data (first-order lag, rate limit, one step per period
        as the plant moves them) give it from the commands -- the D u term of the wing
        accelerometers (ailerons act on the wing at once) needs it to a few per cent.

        Called once the commands are sent: it first completes the period's :meth:`update`
        (:meth:`finish`)."""
        self.finish()
        c = np.asarray(inputs, float)
        v = airspeed_m_s if math.isfinite(airspeed_m_s) else float(self.schedule.speeds_m_s[0])
        u0 = self.schedule.at(v).u0
        if self._u_act is None:
            self._u_act = np.array(u0, dtype=float)  # the plant starts at its trim
        # numpy's clip to +-dmax as two ufuncs (dmax > 0: no signed-zero bound, the same values)
        self._u_act += np.minimum(np.maximum(self._act_k * (c - self._u_act), self._act_dmin), self._act_dmax)
        self.u1 = self._u_act - u0

    def _airspeed(self, imu) -> float:
        """True airspeed from the pitot's dynamic pressure and the static pressure and temperature."""
        rho = float(imu.abs_pressure_pa) / (R_AIR * (float(imu.temperature_c) + 273.15))
        q = max(float(imu.diff_pressure_pa), 0.0)
        return math.sqrt(2.0 * q / rho) if rho > 0 else float("nan")

    def update(self, time_s: float, imu, gps, wing) -> Measurement | None:
        """One HIL_SENSOR period.  ``gps``: a fresh fix or None; ``wing``: readings (aircraft file order) or
        None.  None until navigation is aligned (first GPS fix).  The sensor checks and the wind
        estimate of the period are completed by :meth:`applied` (see :meth:`finish`)."""
        self.finish()  # (if the last period's were left: its readings array is refilled below)
        nav = self.nav
        self.time_s = t = float(time_s)
        if not nav.initialised:
            if gps is None:
                return None
            self.frame = LocalFrame(gps.lat_deg, gps.lon_deg, gps.alt_m)
            nav.initialise(t, imu.accel_b_m_s2, imu.mag_b_gauss, (0.0, 0.0, 0.0), gps.vel_ned_m_s,
                           imu.pressure_alt_m, gps.alt_m)
            self.last_gps_t = t
            self.gps_ok = True
        else:
            nav.predict(t, imu.gyro_b_rad_s, imu.accel_b_m_s2)
        tas = self._airspeed(imu)
        if gps is not None and gps.fix_type >= 3:
            n, e, d = self.frame.to_ned(gps.lat_deg, gps.lon_deg, gps.alt_m)
            nav.fuse_gps((n, e, d), gps.vel_ned_m_s)
            if not self.gps_ok:
                self.events(f"GPS regained at t = {t:.1f} s after {t - self.last_gps_t:.1f} s", False)
            self.gps_ok, self.last_gps_t = True, t
        elif self.gps_ok and t - self.last_gps_t > GPS_LOST_S:
            self.gps_ok = False
            self.events(f"GPS lost at t = {self.last_gps_t:.1f} s: dead reckoning on airspeed and wind "
                        f"({self.wind_ned_m_s[0]:.1f}, {self.wind_ned_m_s[1]:.1f}) m/s", True)
        nav.fuse_baro(imu.pressure_alt_m)
        if self._n % MAG_EVERY == 0:
            nav.fuse_mag_heading(imu.mag_b_gauss)
        self._n += 1
        # the aircraft filter
        y = self.y
        euler = nav.euler_rad.tolist()  # once: the same read-out fills y and z (as floats)
        y[:8] = (euler[0], euler[1], *nav.omega_b_rad_s.tolist(), *np.asarray(imu.accel_b_m_s2, float).tolist())
        y[8] = tas
        if wing is not None and len(wing) == self.n_wing:
            y[N_RIGID_MEAS:] = wing
        else:
            y[N_RIGID_MEAS:] = np.nan
        speed = self.airspeed_m_s if math.isfinite(self.airspeed_m_s) else tas
        e = self.kf.step(t, y, self.u1, speed, defer_checks=True)  # checks in finish()
        op = self.schedule.at(speed)
        z = op.z0.copy()
        z[self.z_index] += e[:self.n_model]
        v_air_b = z[self.i_uvw]
        self.airspeed_m_s = float(math.sqrt(v_air_b @ v_air_b))
        C, v_ned, _ = nav.shared_kinematics()  # read only here (nav.C_nb, vel_ned_m_s are copies)
        if self.gps_ok:  # the wind's low-pass (for later periods and the log) in finish()
            a = min(1.0, self.schedule.estimator.dt_s / WIND_TAU_S) if self._n > 1 else 1.0
            self._pending_wind = (a, C, v_ned, v_air_b.copy())  # (C, v_ned: never changed in place)
        else:  # dead reckoning: air velocity + the wind held
            nav.fuse_air_velocity(C @ v_air_b + self.wind_ned_m_s)
            euler = nav.euler_rad.tolist()  # the fusion moved the attitude
        pos = nav.shared_kinematics()[2].tolist()  # after the fusion
        z[self._i_pos_att] = (*pos, *euler)
        self.z = z
        return measurement(t, z, self.airspeed_m_s, nav.alt_m, pos[0], pos[1])

    def finish(self) -> None:
        """What :meth:`update` left for after the answer, as it only serves later periods and the
        log: the modal filter's sensor checks and the wind's low-pass.  :meth:`applied` (once the
        commands are sent) and the next :meth:`update` call it, so nothing is lost; read
        ``wind_ned_m_s`` or the filter's checks after one of them."""
        self.kf.finish()
        pending, self._pending_wind = self._pending_wind, None
        if pending is not None:
            a, C, v_ned, v_air_b = pending
            # wind += a ((v_ned - C v_air) - wind), component by component (numpy's element-wise
            # operations on the same floats), in place
            w, cv = self.wind_ned_m_s, (C @ v_air_b).tolist()
            w[:] = [wi + a * ((vi - ci) - wi) for wi, vi, ci in zip(w.tolist(), v_ned.tolist(), cv)]

    # ------------------------------------------------------------------
    def state_record(self, imu):
        """A HIL_STATE_QUATERNION-like record of the estimate, for the ground station's telemetry."""
        nav = self.nav
        lat, lon, alt = self.frame.to_geodetic(*nav.pos_ned_m)
        rho = float(imu.abs_pressure_pa) / (R_AIR * (float(imu.temperature_c) + 273.15))
        return EstimatedState(time_s=self.time_s, lat_deg=lat, lon_deg=lon, alt_m=alt, vel_ned_m_s=nav.vel_ned_m_s.copy(),
                          quat_wxyz=nav.quat_wxyz.copy(), omega_b_rad_s=nav.omega_b_rad_s.copy(),
                          accel_b_m_s2=np.asarray(imu.accel_b_m_s2, float).copy(),
                          airspeed_true_m_s=self.airspeed_m_s,
                          airspeed_indicated_m_s=self.airspeed_m_s * math.sqrt(max(rho, 0.0) / RHO0_KG_M3),
                          euler_rad=nav.euler_rad.copy())

    def log_names(self) -> list[str]:
        est = self.schedule.estimator
        return (["wind_n_m_s", "wind_e_m_s", "wind_d_m_s", "gps_ok", "sensors_in_use"]
                + [f"nu_{n}" for n in est.measurement_names])

    def log_values(self) -> list[float]:
        return ([*self.wind_ned_m_s, float(self.gps_ok), float(self.kf.mask.sum())]
                + self.kf.innovation.tolist())


__all__ = ["Estimator"]
