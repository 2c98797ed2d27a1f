"""The plant's per-period HIL messages straight to MAVLink payloads (issue 9).

Every sensor period :class:`~hale_sitl.mavlink.hil.HilLink` sends HIL_SENSOR, WINGSENS and, when
due, HIL_GPS, HIL_STATE_QUATERNION and ELASTIC.  The functions here give each as a
:class:`~hale_sitl.mavlink.fastcodec.PayloadMessage`: the field values of
:func:`~hale_sitl.mavlink.codec.hil_sensor_fields`, :func:`~hale_sitl.mavlink.codec.hil_gps_fields`,
:func:`~hale_sitl.mavlink.codec.hil_state_quaternion_fields`,
:func:`~hale_sitl.mavlink.elastic.elastic_fields` and
:func:`~hale_sitl.mavlink.wingsens.wingsens_fields` (what the ``encode_*`` functions build
pymavlink's messages from), packed without the pymavlink message objects
(:func:`~hale_sitl.mavlink.fastcodec.fields_packer`): the same bytes on the wire and in the tlog
(tests/test_hil_payloads.py compares them with the encoders' messages and pymavlink's ``pack`` over
random values).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from .codec import hil_gps_fields, hil_sensor_fields, hil_state_quaternion_fields
from .elastic import elastic_fields
from .fastcodec import fields_packer
from .wingsens import wingsens_fields

_SENSOR = fields_packer(mavlink.MAVLink_hil_sensor_message)
_GPS = fields_packer(mavlink.MAVLink_hil_gps_message)
_STATE = fields_packer(mavlink.MAVLink_hil_state_quaternion_message)
_FLOATS = fields_packer(mavlink.MAVLink_debug_float_array_message)


def hil_sensor(t_us: int, imu, fields_updated: int):
    """HIL_SENSOR stamped ``t_us`` [us] (sensor id 0)."""
    return _SENSOR(*hil_sensor_fields(t_us, imu, fields_updated))


def hil_gps(gps):
    """HIL_GPS (sensor id 0)."""
    return _GPS(*hil_gps_fields(gps))


def hil_state_quaternion(truth):
    """HIL_STATE_QUATERNION."""
    return _STATE(*hil_state_quaternion_fields(truth))


def elastic(sample) -> list:
    """The ELASTIC DEBUG_FLOAT_ARRAY(s) of ``sample``."""
    return [_FLOATS(*fields) for fields in elastic_fields(sample)]


def wingsens(time_s: float, values, layout: int):
    """The WINGSENS DEBUG_FLOAT_ARRAY of ``values``."""
    return _FLOATS(*wingsens_fields(time_s, values, layout))


__all__ = ["elastic", "hil_gps", "hil_sensor", "hil_state_quaternion", "wingsens"]
