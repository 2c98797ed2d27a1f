"""The plant's per-period HIL messages straight to MAVLink payloads (issue 9).

Every sensor period :class:`~hale_sitl.mavlink.hil.HilLink` sends HIL_SENSOR, WINGSENS and, when
due, HIL_GPS, HIL_STATE_QUATERNION and ELASTIC.  The functions here give each as a
:class:`~hale_sitl.mavlink.fastcodec.PayloadMessage`: the field values of
:func:`~hale_sitl.mavlink.codec.encode_hil_sensor`, :func:`~hale_sitl.mavlink.codec.encode_hil_gps`,
:func:`~hale_sitl.mavlink.codec.encode_hil_state_quaternion`,
:func:`~hale_sitl.mavlink.elastic.encode_elastic` and
:func:`~hale_sitl.mavlink.wingsens.encode_wingsens` (the same conversions, in the order the
pymavlink constructors take them), packed without the pymavlink message objects
(:func:`~hale_sitl.mavlink.fastcodec.fields_packer`): the same bytes on the wire and in the tlog
(tests/test_hil_payloads.py compares them with those encoders and pymavlink's ``pack`` over
random values).  Those encoders stay the reference and the API for everything else.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from .codec import PA_PER_HPA, G0_M_S2, _f, _i16, _i32, _u16, _sat_int, course_over_ground_cdeg, deg_e7, time_usec
from .elastic import ELASTIC_NAME, FLOATS_PER_MESSAGE, elastic_values
from .fastcodec import fields_packer
from .wingsens import MAX_CHANNELS, WINGSENS_ARRAY_ID, WINGSENS_NAME

_SENSOR = fields_packer(mavlink.MAVLink_hil_sensor_message)
_GPS = fields_packer(mavlink.MAVLink_hil_gps_message)
_STATE = fields_packer(mavlink.MAVLink_hil_state_quaternion_message)
_FLOATS = fields_packer(mavlink.MAVLink_debug_float_array_message)
_ELASTIC_NAME = ELASTIC_NAME.encode("ascii")
_WINGSENS_NAME = WINGSENS_NAME.encode("ascii")


def hil_sensor(t_us: int, imu, fields_updated: int):
    """HIL_SENSOR stamped ``t_us`` [us] (``codec.encode_hil_sensor``'s fields, sensor id 0)."""
    a, g, m = _f(imu.accel_b_m_s2), _f(imu.gyro_b_rad_s), _f(imu.mag_b_gauss)
    return _SENSOR(t_us, a[0], a[1], a[2], g[0], g[1], g[2], m[0], m[1], m[2],
                   float(imu.abs_pressure_pa) / PA_PER_HPA, float(imu.diff_pressure_pa) / PA_PER_HPA,
                   float(imu.pressure_alt_m), float(imu.temperature_c), int(fields_updated), 0)


def hil_gps(gps):
    """HIL_GPS (``codec.encode_hil_gps``'s fields, sensor id 0)."""
    v = _f(gps.vel_ned_m_s)
    return _GPS(time_usec(gps.time_s), int(gps.fix_type), deg_e7(gps.lat_deg), deg_e7(gps.lon_deg),
                _i32(gps.alt_m * 1e3), _u16(gps.eph_m * 100.0), _u16(gps.epv_m * 100.0),
                _u16(math.hypot(v[0], v[1]) * 100.0), _i16(v[0] * 100.0), _i16(v[1] * 100.0), _i16(v[2] * 100.0),
                course_over_ground_cdeg(v), _sat_int(gps.satellites, 0, 255), 0, 0)


def hil_state_quaternion(truth):
    """HIL_STATE_QUATERNION (``codec.encode_hil_state_quaternion``'s fields)."""
    v, w, a = _f(truth.vel_ned_m_s), _f(truth.omega_b_rad_s), _f(truth.accel_b_m_s2)
    return _STATE(time_usec(truth.time_s), _f(truth.quat_wxyz), w[0], w[1], w[2], deg_e7(truth.lat_deg),
                  deg_e7(truth.lon_deg), _i32(truth.alt_m * 1e3), _i16(v[0] * 100.0), _i16(v[1] * 100.0),
                  _i16(v[2] * 100.0), _u16(truth.airspeed_indicated_m_s * 100.0),
                  _u16(truth.airspeed_true_m_s * 100.0), _i16(a[0] / G0_M_S2 * 1e3), _i16(a[1] / G0_M_S2 * 1e3),
                  _i16(a[2] / G0_M_S2 * 1e3))


def elastic(sample) -> list:
    """The ELASTIC DEBUG_FLOAT_ARRAY(s) of ``sample`` (``elastic.encode_elastic``'s fields)."""
    values = elastic_values(sample)
    t_us = time_usec(sample.time_s)
    return [_FLOATS(t_us, _ELASTIC_NAME, k, values[k * FLOATS_PER_MESSAGE:(k + 1) * FLOATS_PER_MESSAGE])
            for k in range(len(values) // FLOATS_PER_MESSAGE)]


_WING_ZEROS = [0.0] * FLOATS_PER_MESSAGE


def wingsens(time_s: float, values, layout: int):
    """The WINGSENS DEBUG_FLOAT_ARRAY of ``values`` (``wingsens.encode_wingsens``'s fields)."""
    v = np.asarray(values, dtype=float).ravel()
    if v.size > MAX_CHANNELS:
        raise ValueError(f"WINGSENS carries at most {MAX_CHANNELS} channels (got {v.size})")
    data = [float(v.size), float(layout)] + v.tolist() + _WING_ZEROS[:FLOATS_PER_MESSAGE - 2 - v.size]
    return _FLOATS(time_usec(time_s), _WINGSENS_NAME, WINGSENS_ARRAY_ID, data)


__all__ = ["elastic", "hil_gps", "hil_sensor", "hil_state_quaternion", "wingsens"]
