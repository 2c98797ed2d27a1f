"""The wing sensors' readings in ``DEBUG_FLOAT_ARRAY`` messages named "WINGSENS".

What flight hardware on a flexible wing has: accelerometers and strain gauges
(the aircraft file's ``[[wing_sensor]]`` table, channel order as there), sent
by the plant every sensor period, apart from the truth ELASTIC message.
Float layout (documented in docs/mavlink.md)::

    data[0]  n, the number of channels
    data[1]  layout id: CRC-24 of the channel names joined by "," (an
             integer below 2^24, exact in float32), so that a receiver can
             check the channels are the ones its design expects
    data[2 .. 2 + n - 1]  the readings, SI (m/s^2, N m), float32
    the rest 0

``array_id`` is 1 (ELASTIC uses 0 and up); one message carries 56 channels.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from .codec import time_usec

WINGSENS_NAME = "WINGSENS"
WINGSENS_ARRAY_ID = 1
MAX_CHANNELS = 56


def layout_id(names) -> int:
    """CRC-24 (OpenPGP polynomial 0x864CFB) of the channel names joined by ","."""
    crc = 0xB704CE
    for byte in ",".join(names).encode("ascii"):
        crc ^= byte << 16
        for _ in range(8):
            crc <<= 1
            if crc & 0x1000000:
                crc ^= 0x1864CFB
    return crc & 0xFFFFFF


_NAME = WINGSENS_NAME.encode("ascii")
_ZEROS = [0.0] * MAX_CHANNELS


def wingsens_fields(time_s: float, values, layout: int) -> tuple:
    """The WINGSENS ``DEBUG_FLOAT_ARRAY``'s field values (pymavlink's constructor order) for the
    readings ``values`` (n <= 56) at ``time_s`` [s]: the layout of the module docstring."""
    v = np.asarray(values, dtype=float).ravel()
    if v.size > MAX_CHANNELS:
        raise ValueError(f"WINGSENS carries at most {MAX_CHANNELS} channels (got {v.size})")
    data = [float(v.size), float(layout)] + v.tolist() + _ZEROS[v.size:]
    return time_usec(time_s), _NAME, WINGSENS_ARRAY_ID, data


def encode_wingsens(time_s: float, values, layout: int) -> "mavlink.MAVLink_debug_float_array_message":
    """One WINGSENS message for the readings ``values`` (n <= 56) at ``time_s`` [s]."""
    return mavlink.MAVLink_debug_float_array_message(*wingsens_fields(time_s, values, layout))


def is_wingsens(msg) -> bool:
    name = msg.name.decode("ascii", "replace") if isinstance(msg.name, bytes) else msg.name
    return name.rstrip("\x00") == WINGSENS_NAME


def decode_wingsens(msg) -> tuple[float, int, np.ndarray]:
    """(time_s, layout id, readings) of a WINGSENS message.

    Raises
    ------
    ValueError
        A channel count out of range or non-finite header.
    """
    d = msg.data
    n, lay = float(d[0]), float(d[1])  # (floats: a decoded message's; math.isfinite is numpy's isfinite of them)
    if not (math.isfinite(n) and 0 <= n <= MAX_CHANNELS and n.is_integer()):
        raise ValueError(f"WINGSENS channel count {d[0]!r} out of range 0..{MAX_CHANNELS}")
    n = int(n)
    return msg.time_usec * 1e-6, int(lay) if math.isfinite(lay) else -1, np.array(d[2:2 + n], dtype=float)


__all__ = ["MAX_CHANNELS", "WINGSENS_ARRAY_ID", "WINGSENS_NAME", "decode_wingsens", "encode_wingsens",
           "is_wingsens", "layout_id", "wingsens_fields"]
