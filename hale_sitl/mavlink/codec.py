"""SI records <-> MAVLink messages: the only place wire units appear.

Every encoder is a pure function of an SI record (``hale_sitl.records``)
returning a pymavlink message object; nothing here opens a socket or reads a
clock.  Wire units: lat/lon [degE7], altitude [mm], velocity [cm/s], course
and heading [cdeg], pressure [hPa], acceleration in HIL_STATE_QUATERNION [mG],
GPS accuracy [cm], time ``time_usec`` [us] and ``time_boot_ms`` [ms] taken
from simulation time.  Integers are rounded to nearest and saturated to their
field's range so a wild value can never make packing fail.
"""

from __future__ import annotations

import math
import struct

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from hale_sitl import STANDARD_GRAVITY
from hale_sitl.records import GpsSample, ImuSample, StateTruth, record_maker

from . import channels

G0_M_S2 = STANDARD_GRAVITY
"""Standard gravity: 1 mG = G0 / 1000 [m/s^2]."""
PA_PER_HPA = 100.0
UINT16_UNKNOWN = 65535
ALTITUDE_TERRAIN_UNKNOWN_M = -1001.0
"""ALTITUDE.altitude_terrain below -1000 m means unknown (MAVLink spec)."""
STATUSTEXT_CHUNK = 50
"""Characters per STATUSTEXT message."""

HIL_SENSOR_ACCEL = 0b111
HIL_SENSOR_GYRO = 0b111 << 3
HIL_SENSOR_MAG = 0b111 << 6
HIL_SENSOR_BARO = (
    mavlink.HIL_SENSOR_UPDATED_ABS_PRESSURE
    | mavlink.HIL_SENSOR_UPDATED_PRESSURE_ALT
    | mavlink.HIL_SENSOR_UPDATED_TEMPERATURE
)
"""Static pressure, pressure altitude and temperature (PX4's BARO group)."""
HIL_SENSOR_DIFF_PRESSURE = mavlink.HIL_SENSOR_UPDATED_DIFF_PRESSURE
HIL_SENSOR_ALL = HIL_SENSOR_ACCEL | HIL_SENSOR_GYRO | HIL_SENSOR_MAG | HIL_SENSOR_BARO | HIL_SENSOR_DIFF_PRESSURE


# --------------------------------------------------------------------- helpers
def _sat_int(value: float, lo: int, hi: int) -> int:
    try:
        r = int(round(value))  # NaN and inf raise: the one test on the hot path
    except (ValueError, OverflowError):
        return 0 if lo <= 0 <= hi else lo
    return lo if r < lo else hi if r > hi else r


def _i16(value: float) -> int:
    return _sat_int(value, -32768, 32767)


def _u16(value: float) -> int:
    return _sat_int(value, 0, 65534)


def _i32(value: float) -> int:
    return _sat_int(value, -(2**31), 2**31 - 1)


def time_usec(time_s: float) -> int:
    """Simulation time [s] -> ``time_usec`` [us] (uint64)."""
    return _sat_int(time_s * 1e6, 0, 2**64 - 1)


def time_boot_ms(time_s: float) -> int:
    """Simulation time [s] -> ``time_boot_ms`` [ms] (uint32, wraps)."""
    return int(round(max(time_s, 0.0) * 1e3)) % (1 << 32)


def deg_e7(angle_deg: float) -> int:
    """Latitude/longitude [deg] -> [degE7]."""
    return _i32(angle_deg * 1e7)


def cdeg_0_360(angle_rad: float) -> int:
    """Angle [rad] -> [cdeg] wrapped to 0..35999."""
    cdeg = int(round(math.degrees(angle_rad) * 100.0)) % 36000
    return cdeg


def course_over_ground_cdeg(vel_ned_m_s, min_speed_m_s: float = 0.01) -> int:
    """Course over ground atan2(v_e, v_n) [cdeg] 0..35999; 65535 (unknown)
    below ``min_speed_m_s`` [m/s] of ground speed."""
    vn, ve = float(vel_ned_m_s[0]), float(vel_ned_m_s[1])
    if math.hypot(vn, ve) < min_speed_m_s:
        return UINT16_UNKNOWN
    return cdeg_0_360(math.atan2(ve, vn))


def euler_from_quat(quat_wxyz) -> np.ndarray:
    """Quaternion (body relative to NED, scalar first) -> roll, pitch, yaw
    (3-2-1) [rad]."""
    w, x, y, z = (float(v) for v in quat_wxyz)
    return _euler(w, x, y, z)


def _euler(w: float, x: float, y: float, z: float) -> np.ndarray:
    """:func:`euler_from_quat` of the quaternion's components as floats."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


FLOAT64 = np.dtype(np.float64)
"""numpy's float64 dtype: arrays of float64 mostly carry this object (``is`` is the cheap test)."""


def _f(values) -> list[float]:
    if type(values) is np.ndarray and values.ndim == 1 and (values.dtype is FLOAT64 or values.dtype == FLOAT64):
        return values.tolist()  # the same floats, without a float() call each
    return [float(v) for v in values]


# ---------------------------------------------------------------- HIL link
# Each ``*_fields`` function gives a message's field values, converted to wire units, in the order
# its pymavlink constructor takes them: the one place those conversions are written.  The
# ``encode_*`` functions build pymavlink's message from them; hale_sitl.mavlink.hil_payloads packs
# them straight into a payload (the plant's per-period messages).
def hil_sensor_fields(t_us: int, imu: ImuSample, fields_updated: int = HIL_SENSOR_ALL, sensor_id: int = 0) -> tuple:
    """``HIL_SENSOR``'s (and ``HIGHRES_IMU``'s: the same fields in the same order) field values for
    ``imu`` stamped ``t_us`` [us] (see :func:`encode_hil_sensor`)."""
    a, g, m = _f(imu.accel_b_m_s2), _f(imu.gyro_b_rad_s), _f(imu.mag_b_gauss)
    return (t_us, a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2],
            float(imu.abs_pressure_pa) / PA_PER_HPA, float(imu.diff_pressure_pa) / PA_PER_HPA,
            float(imu.pressure_alt_m), float(imu.temperature_c), int(fields_updated), int(sensor_id))


def encode_hil_sensor(imu: ImuSample, fields_updated: int = HIL_SENSOR_ALL, sensor_id: int = 0):
    """ImuSample -> ``HIL_SENSOR``.

    Parameters
    ----------
    imu : ImuSample
        Specific force [m/s^2], rates [rad/s], field [gauss], pressures [Pa],
        pressure altitude [m], temperature [degC].
    fields_updated : int
        Bitmask of fresh fields (``HIL_SENSOR_ACCEL | ...``); stale fields are
        still sent with their last value.
    sensor_id : int
        Sensor instance (0).
    """
    return mavlink.MAVLink_hil_sensor_message(*hil_sensor_fields(time_usec(imu.time_s), imu, fields_updated, sensor_id))


# the received records of every sensor period, without the frozen dataclasses' __init__ (the same fields)
_IMU, _GPS, _TRUTH = record_maker(ImuSample), record_maker(GpsSample), record_maker(StateTruth)


def hil_gps_fields(gps: GpsSample, sensor_id: int = 0) -> tuple:
    """``HIL_GPS``'s field values for ``gps`` (see :func:`encode_hil_gps`)."""
    v = _f(gps.vel_ned_m_s)
    return (time_usec(gps.time_s), int(gps.fix_type), deg_e7(gps.lat_deg), deg_e7(gps.lon_deg),
            _i32(gps.alt_m * 1e3), _u16(gps.eph_m * 100.0), _u16(gps.epv_m * 100.0),
            _u16(math.hypot(v[0], v[1]) * 100.0), _i16(v[0] * 100.0), _i16(v[1] * 100.0), _i16(v[2] * 100.0),
            course_over_ground_cdeg(v), _sat_int(gps.satellites, 0, 255), int(sensor_id), 0)


def encode_hil_gps(gps: GpsSample, sensor_id: int = 0):
    """GpsSample -> ``HIL_GPS`` (degE7, mm MSL, cm/s, cdeg, eph/epv in cm).

    ``yaw`` is 0 (not available), as from a single-antenna receiver.
    """
    return mavlink.MAVLink_hil_gps_message(*hil_gps_fields(gps, sensor_id))


def hil_state_quaternion_fields(truth: StateTruth) -> tuple:
    """``HIL_STATE_QUATERNION``'s field values for ``truth`` (see :func:`encode_hil_state_quaternion`)."""
    v, w, a = _f(truth.vel_ned_m_s), _f(truth.omega_b_rad_s), _f(truth.accel_b_m_s2)
    return (time_usec(truth.time_s), _f(truth.quat_wxyz), w[0], w[1], w[2], deg_e7(truth.lat_deg),
            deg_e7(truth.lon_deg), _i32(truth.alt_m * 1e3), _i16(v[0] * 100.0), _i16(v[1] * 100.0),
            _i16(v[2] * 100.0), _u16(truth.airspeed_indicated_m_s * 100.0), _u16(truth.airspeed_true_m_s * 100.0),
            _i16(a[0] / G0_M_S2 * 1e3), _i16(a[1] / G0_M_S2 * 1e3), _i16(a[2] / G0_M_S2 * 1e3))


def encode_hil_state_quaternion(truth: StateTruth):
    """StateTruth -> ``HIL_STATE_QUATERNION`` (ground truth).

    Quaternion w,x,y,z [-]; body rates [rad/s]; lat/lon [degE7]; alt [mm];
    NED velocity [cm/s]; indicated/true airspeed [cm/s]; specific force [mG].
    """
    return mavlink.MAVLink_hil_state_quaternion_message(*hil_state_quaternion_fields(truth))


# Decoders of HIL_SENSOR, HIL_GPS and HIL_STATE_QUATERNION from their payload's values in wire order
# (a light record's ``wire_fields()``, hale_sitl.mavlink.fastcodec: the autopilot's receiving end,
# without a message object's attributes); the decoders of message objects below read the same values.
_WIRE_ORDER = {
    mavlink.MAVLink_hil_sensor_message: ("time_usec", "xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag",
                                         "ymag", "zmag", "abs_pressure", "diff_pressure", "pressure_alt",
                                         "temperature", "fields_updated", "id"),
    mavlink.MAVLink_hil_gps_message: ("time_usec", "lat", "lon", "alt", "eph", "epv", "vel", "vn", "ve", "vd", "cog",
                                      "fix_type", "satellites_visible", "id", "yaw"),
    mavlink.MAVLink_hil_state_quaternion_message: ("time_usec", "attitude_quaternion", "rollspeed", "pitchspeed",
                                                   "yawspeed", "lat", "lon", "alt", "vx", "vy", "vz",
                                                   "ind_airspeed", "true_airspeed", "xacc", "yacc", "zacc"),
}
for _cls, _order in _WIRE_ORDER.items():
    if tuple(_cls.ordered_fieldnames) != _order:  # the positions below are these
        raise ImportError(f"pymavlink's {_cls.msgname} wire order is not the one decode_*_wire reads")


def decode_hil_sensor_wire(w) -> ImuSample:
    """:func:`decode_hil_sensor` of ``HIL_SENSOR``'s values in wire order."""
    return _IMU(w[0] * 1e-6, np.array(w[1:4], dtype=float), np.array(w[4:7], dtype=float),
                np.array(w[7:10], dtype=float), w[10] * PA_PER_HPA, w[11] * PA_PER_HPA, w[12], w[13])


def decode_hil_gps_wire(w) -> GpsSample:
    """:func:`decode_hil_gps` of ``HIL_GPS``'s values in wire order."""
    return _GPS(w[0] * 1e-6, w[1] * 1e-7, w[2] * 1e-7, w[3] * 1e-3,
                np.array([float(w[7]) * 1e-2, float(w[8]) * 1e-2, float(w[9]) * 1e-2]),
                w[4] * 1e-2, w[5] * 1e-2, w[11], w[12])


def decode_hil_state_quaternion_wire(w) -> StateTruth:
    """:func:`decode_hil_state_quaternion` of ``HIL_STATE_QUATERNION``'s values in wire order
    (the quaternion is w[1:5])."""
    qw, qx, qy, qz = float(w[1]), float(w[2]), float(w[3]), float(w[4])
    g = G0_M_S2
    return _TRUTH(w[0] * 1e-6, w[8] * 1e-7, w[9] * 1e-7, w[10] * 1e-3,
                  np.array([float(w[11]) * 1e-2, float(w[12]) * 1e-2, float(w[13]) * 1e-2]),
                  np.array([qw, qx, qy, qz]),
                  np.array(w[5:8], dtype=float),
                  np.array([float(w[16]) * g * 1e-3, float(w[17]) * g * 1e-3, float(w[18]) * g * 1e-3]),
                  w[15] * 1e-2, w[14] * 1e-2, _euler(qw, qx, qy, qz))


def _wire_values(msg) -> list:
    """A message's field values in wire order (``ordered_fieldnames``, array fields flattened): what
    the ``decode_*_wire`` functions read, for a pymavlink message object or a light record."""
    wire_fields = getattr(msg, "wire_fields", None)
    if wire_fields is not None:  # a light record (hale_sitl.mavlink.fastcodec): its unpacked payload
        return wire_fields()
    out = []
    for name in msg.ordered_fieldnames:
        v = getattr(msg, name)
        if isinstance(v, (list, tuple, np.ndarray)):
            out.extend(v)
        else:
            out.append(v)
    return out


def decode_hil_sensor(msg) -> ImuSample:
    """``HIL_SENSOR`` -> ImuSample (SI; all fields, fresh or not)."""
    return decode_hil_sensor_wire(_wire_values(msg))


def decode_hil_gps(msg) -> GpsSample:
    """``HIL_GPS`` -> GpsSample (SI)."""
    return decode_hil_gps_wire(_wire_values(msg))


def decode_hil_state_quaternion(msg) -> StateTruth:
    """``HIL_STATE_QUATERNION`` -> StateTruth (SI; Euler angles from the quaternion)."""
    return decode_hil_state_quaternion_wire(_wire_values(msg))


# ------------------------------------------------------------- GCS streams
def encode_attitude(truth: StateTruth):
    """StateTruth -> ``ATTITUDE`` (roll/pitch/yaw [rad] computed from the
    quaternion, body rates [rad/s])."""
    roll, pitch, yaw = euler_from_quat(truth.quat_wxyz)
    w = _f(truth.omega_b_rad_s)
    return mavlink.MAVLink_attitude_message(time_boot_ms(truth.time_s), roll, pitch, yaw, w[0], w[1], w[2])


def encode_attitude_quaternion(truth: StateTruth):
    """StateTruth -> ``ATTITUDE_QUATERNION`` (q1..q4 = w,x,y,z)."""
    q, w = _f(truth.quat_wxyz), _f(truth.omega_b_rad_s)
    return mavlink.MAVLink_attitude_quaternion_message(
        time_boot_ms(truth.time_s), q[0], q[1], q[2], q[3], w[0], w[1], w[2], [0.0, 0.0, 0.0, 0.0]
    )


def encode_global_position_int(truth: StateTruth, home_alt_m: float = 0.0):
    """StateTruth -> ``GLOBAL_POSITION_INT`` (degE7; alt MSL and relative to
    ``home_alt_m`` [m] in mm; NED velocity cm/s; heading cdeg from yaw)."""
    v = _f(truth.vel_ned_m_s)
    yaw = euler_from_quat(truth.quat_wxyz)[2]
    return mavlink.MAVLink_global_position_int_message(
        time_boot_ms(truth.time_s),
        deg_e7(truth.lat_deg),
        deg_e7(truth.lon_deg),
        _i32(truth.alt_m * 1e3),
        _i32((truth.alt_m - home_alt_m) * 1e3),
        _i16(v[0] * 100.0),
        _i16(v[1] * 100.0),
        _i16(v[2] * 100.0),
        cdeg_0_360(yaw),
    )


def encode_gps_raw_int(truth: StateTruth, eph_m: float = 1.0, epv_m: float = 1.5,
                       fix_type: int = 3, satellites: int = 12):
    """StateTruth -> ``GPS_RAW_INT`` (an ideal receiver at the true position).

    ``eph``/``epv`` are dilutions of precision x100 (sent as 100, i.e. 1.0);
    the accuracies ``eph_m``, ``epv_m`` [m] go to ``h_acc``/``v_acc`` [mm].
    """
    v = _f(truth.vel_ned_m_s)
    return mavlink.MAVLink_gps_raw_int_message(
        time_usec(truth.time_s),
        int(fix_type),
        deg_e7(truth.lat_deg),
        deg_e7(truth.lon_deg),
        _i32(truth.alt_m * 1e3),
        100,
        100,
        _u16(math.hypot(v[0], v[1]) * 100.0),
        course_over_ground_cdeg(v),
        _sat_int(satellites, 0, 255),
        _i32(truth.alt_m * 1e3),
        _sat_int(eph_m * 1e3, 0, 2**32 - 1),
        _sat_int(epv_m * 1e3, 0, 2**32 - 1),
        0,
        0,
        0,
    )


def throttle_percent(controls) -> int:
    """Mean of the thrust channels of the channel map [%] 0..100."""
    c = channels.clip_controls(controls)
    return _sat_int(100.0 * float(np.mean(c[list(channels.THRUST_CHANNELS)])), 0, 100)


def encode_vfr_hud(truth: StateTruth, controls):
    """StateTruth (+ actuator controls for throttle) -> ``VFR_HUD``.

    airspeed = indicated [m/s], groundspeed [m/s], heading [deg] 0..359,
    throttle [%], alt MSL [m], climb = -v_down [m/s].
    """
    v = _f(truth.vel_ned_m_s)
    heading = int(round(math.degrees(euler_from_quat(truth.quat_wxyz)[2]))) % 360
    return mavlink.MAVLink_vfr_hud_message(
        float(truth.airspeed_indicated_m_s),
        math.hypot(v[0], v[1]),
        heading,
        throttle_percent(controls),
        float(truth.alt_m),
        -v[2],
    )


SYS_STATUS_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
)


def encode_sys_status(voltage_v: float | None, current_a: float | None, remaining_pct: float | None,
                      drop_rate: float = 0.0, errors_comm: int = 0, present: int = SYS_STATUS_SENSORS,
                      enabled: int | None = None, health: int | None = None):
    """Battery, sensor and link health -> ``SYS_STATUS``.

    Parameters
    ----------
    voltage_v : float or None
        Battery voltage [V] (sent in mV; None -> UINT16_MAX, unknown).
    current_a : float or None
        Battery current [A] (sent in cA; None -> -1, unknown).
    remaining_pct : float or None
        Remaining energy [%] (None -> -1, unknown).
    drop_rate : float
        Fraction of received packets dropped [-] (sent in c%).
    errors_comm : int
        Number of dropped packets.
    present, enabled, health : int
        MAV_SYS_STATUS_SENSOR bitmasks (``enabled``/``health`` default to
        ``present``).
    """
    voltage = UINT16_UNKNOWN if voltage_v is None else _sat_int(voltage_v * 1e3, 0, 65534)
    current = -1 if current_a is None else _i16(current_a * 100.0)
    remaining = -1 if remaining_pct is None else _sat_int(remaining_pct, 0, 100)
    enabled = present if enabled is None else enabled
    health = present if health is None else health
    return mavlink.MAVLink_sys_status_message(
        int(present), int(enabled), int(health),
        0,
        voltage,
        current,
        remaining,
        _sat_int(drop_rate * 1e4, 0, 10000),
        _sat_int(errors_comm, 0, 65535),
        0, 0, 0, 0,
    )


def encode_servo_output_raw(truth: StateTruth, controls, port: int = 0):
    """Actuator controls -> ``SERVO_OUTPUT_RAW`` stamped with the truth's
    simulation time (PWM per :mod:`hale_sitl.mavlink.channels`)."""
    return channels.encode_servo_output_raw(truth.time_s, controls, port)


def encode_home_position(lat_deg: float, lon_deg: float, alt_m: float, time_s: float):
    """Home (WGS-84 [deg], altitude MSL [m]) -> ``HOME_POSITION``.

    lat/lon [degE7], altitude [mm]; the local position of home is the local
    origin (x = y = z = 0), ``q`` = identity (level ground), no approach
    vector; ``time_usec`` = simulation time.
    """
    return mavlink.MAVLink_home_position_message(
        deg_e7(lat_deg), deg_e7(lon_deg), _i32(alt_m * 1e3),
        0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, time_usec(time_s),
    )


def encode_extended_sys_state(landed_state: int, vtol_state: int = mavlink.MAV_VTOL_STATE_UNDEFINED):
    """MAV_LANDED_STATE (+ MAV_VTOL_STATE) -> ``EXTENDED_SYS_STATE``."""
    return mavlink.MAVLink_extended_sys_state_message(int(vtol_state), int(landed_state))


def encode_system_time(time_s: float, epoch_s: float = 0.0):
    """``SYSTEM_TIME``: ``time_unix_usec`` = ``epoch_s`` + simulation time
    [us]; ``time_boot_ms`` = simulation time [ms]."""
    return mavlink.MAVLink_system_time_message(time_usec(epoch_s + time_s), time_boot_ms(time_s))


def encode_altitude(truth: StateTruth, home_alt_m: float, imu: ImuSample | None = None):
    """StateTruth (+ IMU) -> ``ALTITUDE`` [m, up positive].

    ``altitude_monotonic`` = the IMU's pressure altitude (the true MSL
    altitude without an IMU sample); ``altitude_amsl`` = MSL;
    ``altitude_local`` and ``altitude_relative`` = above home (the local
    origin); terrain unknown (below -1000); bottom clearance -1 (no
    measurement).
    """
    alt = float(truth.alt_m)
    mono = float(imu.pressure_alt_m) if imu is not None else alt
    return mavlink.MAVLink_altitude_message(
        time_usec(truth.time_s), mono, alt, alt - home_alt_m, alt - home_alt_m, ALTITUDE_TERRAIN_UNKNOWN_M, -1.0)


def encode_scaled_pressure(imu: ImuSample):
    """ImuSample -> ``SCALED_PRESSURE`` (static and differential pressure
    [hPa], temperature [cdegC]; the differential-pressure sensor's own
    temperature is not known: 0)."""
    return mavlink.MAVLink_scaled_pressure_message(
        time_boot_ms(imu.time_s),
        float(imu.abs_pressure_pa) / PA_PER_HPA,
        float(imu.diff_pressure_pa) / PA_PER_HPA,
        _i16(float(imu.temperature_c) * 100.0),
        0,
    )


def encode_highres_imu(imu: ImuSample, fields_updated: int = HIL_SENSOR_ALL, sensor_id: int = 0):
    """ImuSample -> ``HIGHRES_IMU`` (same units and ``fields_updated`` bits
    as HIL_SENSOR: m/s^2, rad/s, gauss, hPa, m, degC)."""
    fields = hil_sensor_fields(time_usec(imu.time_s), imu, fields_updated, sensor_id)
    return mavlink.MAVLink_highres_imu_message(*fields)


def _deg_0_360(angle_rad: float) -> int:
    if not math.isfinite(angle_rad):
        return 0
    return int(round(math.degrees(angle_rad))) % 360


def encode_nav_controller_output(nav):
    """Navigation controller state (SI) -> ``NAV_CONTROLLER_OUTPUT``.

    ``nav`` has the attributes of :class:`hale_sitl.mavlink.vehicle.NavOutput`:
    ``nav_roll_rad``, ``nav_pitch_rad`` -> [deg]; ``nav_bearing_rad``,
    ``target_bearing_rad`` -> integer [deg] 0..359 (as ArduPilot);
    ``wp_dist_m`` -> [m] 0..65535; ``alt_error_m`` [m], ``aspd_error_m_s``
    [m/s], ``xtrack_error_m`` [m] unchanged.
    """
    return mavlink.MAVLink_nav_controller_output_message(
        math.degrees(float(nav.nav_roll_rad)),
        math.degrees(float(nav.nav_pitch_rad)),
        _deg_0_360(float(nav.nav_bearing_rad)),
        _deg_0_360(float(nav.target_bearing_rad)),
        _sat_int(float(nav.wp_dist_m), 0, 65535),
        float(nav.alt_error_m),
        float(nav.aspd_error_m_s),
        float(nav.xtrack_error_m),
    )


def encode_mission_current(seq: int, total: int | None, mission_state: int = mavlink.MISSION_STATE_UNKNOWN):
    """``MISSION_CURRENT``: current item ``seq``; ``total`` items on the
    vehicle (None or 0 -> UINT16_MAX, no mission); MISSION_STATE."""
    n = UINT16_UNKNOWN if not total else _sat_int(total, 0, 65534)
    return mavlink.MAVLink_mission_current_message(_sat_int(seq, 0, 65535), n, int(mission_state), 0)


def encode_named_value_float(time_s: float, name: str, value: float):
    """``NAMED_VALUE_FLOAT`` (name cut to its 10 characters)."""
    return mavlink.MAVLink_named_value_float_message(
        time_boot_ms(time_s), str(name).encode("ascii", "replace")[:10], float(value))


def encode_statustext(text: str, severity: int = mavlink.MAV_SEVERITY_INFO, chunk_id: int = 0) -> list:
    """Text -> ``STATUSTEXT`` messages (MAVLink 2 chunking).

    Up to 50 characters: one message with ``id`` 0.  Longer: 50-character
    chunks with ``id = chunk_id`` (must be non-zero) and ``chunk_seq`` 0, 1,
    ...; a text whose length is a multiple of 50 gets a final empty chunk so
    the receiver sees the terminating NUL.  Non-ASCII characters become '?'.
    """
    raw = str(text).encode("ascii", "replace")
    if len(raw) <= STATUSTEXT_CHUNK:
        return [mavlink.MAVLink_statustext_message(int(severity), raw, 0, 0)]
    if not 0 < chunk_id < 65536:
        raise ValueError(f"STATUSTEXT chunk id {chunk_id}: must be 1..65535 for a text over 50 characters")
    chunks = [raw[i:i + STATUSTEXT_CHUNK] for i in range(0, len(raw), STATUSTEXT_CHUNK)]
    if len(raw) % STATUSTEXT_CHUNK == 0:
        chunks.append(b"")
    if len(chunks) > 256:
        raise ValueError(f"STATUSTEXT of {len(raw)} characters: more than 256 chunks")
    return [mavlink.MAVLink_statustext_message(int(severity), c, int(chunk_id), k) for k, c in enumerate(chunks)]


# ------------------------------------------------------- PROTOCOL_VERSION
MAVLINK_MSG_ID_PROTOCOL_VERSION = 300


class MAVLink_protocol_version_message(mavlink.MAVLink_message):
    """``PROTOCOL_VERSION`` (id 300, minimal.xml; missing from pymavlink's
    common dialect): version, min/max version (x100), spec and library git
    hashes (8 bytes each).  Packed like pymavlink's generated classes;
    CRC extra 217 from the field list (see the MAVLink CRC_EXTRA rule)."""

    id = MAVLINK_MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version: int, min_version: int, max_version: int,
                 spec_version_hash=(0,) * 8, library_version_hash=(0,) * 8):
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.version = version
        self.min_version = min_version
        self.max_version = max_version
        self.spec_version_hash = list(spec_version_hash)
        self.library_version_hash = list(library_version_hash)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(
            self.version, self.min_version, self.max_version, *self.spec_version_hash, *self.library_version_hash),
            force_mavlink1=force_mavlink1)


def encode_protocol_version(version: int = 200, min_version: int = 100, max_version: int = 200):
    """``PROTOCOL_VERSION``: MAVLink 2 active (200), 1 .. 2 supported; git
    hashes unknown (zeros)."""
    return MAVLink_protocol_version_message(version, min_version, max_version)
