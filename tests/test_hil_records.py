"""The HIL link's received records (issue 9: built without the frozen dataclasses' ``__init__`` and
without per-record numpy arithmetic) against the decode as it was, on pymavlink's own decode.

Random field values (every field's wire range, zeros trimmed by MAVLink 2, NaN/inf in floats) are
packed by pymavlink, unsigned and signed, and then

* received the autopilot's way: ``FrameParser(light=True)`` (fastcodec's light records) and the
  ``hale_sitl.mavlink`` decoders (codec.decode_hil_*, ElasticDecoder, decode_wingsens);
* received by pymavlink's own parser and turned into records by the formulas of the decoders as
  they were before (written out below: the second implementation).

Every field of the two records must be the same bits (value, dtype, type).  Truncated frames are
dropped and counted, never decoded.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from hale_sitl import STANDARD_GRAVITY
from hale_sitl.mavlink import codec, elastic, wingsens
from hale_sitl.mavlink.framing import FrameParser, LinkCounters
from hale_sitl.records import record_maker
from hale_sitl.records import ElasticSample, GpsSample, ImuSample, StateTruth

from .test_fastcodec import _pair, _random_args


# ------------------------------------------------------------ the decoders as they were (41f492b)
def _old_euler(quat_wxyz):
    w, x, y, z = (float(v) for v in quat_wxyz)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def _old_hil_sensor(msg):
    return ImuSample(time_s=msg.time_usec * 1e-6, accel_b_m_s2=np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float),
                     gyro_b_rad_s=np.array([msg.xgyro, msg.ygyro, msg.zgyro], dtype=float),
                     mag_b_gauss=np.array([msg.xmag, msg.ymag, msg.zmag], dtype=float),
                     abs_pressure_pa=msg.abs_pressure * 100.0, diff_pressure_pa=msg.diff_pressure * 100.0,
                     pressure_alt_m=msg.pressure_alt, temperature_c=msg.temperature)


def _old_hil_gps(msg):
    return GpsSample(time_s=msg.time_usec * 1e-6, lat_deg=msg.lat * 1e-7, lon_deg=msg.lon * 1e-7,
                     alt_m=msg.alt * 1e-3, vel_ned_m_s=np.array([msg.vn, msg.ve, msg.vd], dtype=float) * 1e-2,
                     eph_m=msg.eph * 1e-2, epv_m=msg.epv * 1e-2, fix_type=msg.fix_type,
                     satellites=msg.satellites_visible)


def _old_hil_state_quaternion(msg):
    q = np.array(msg.attitude_quaternion, dtype=float)
    return StateTruth(time_s=msg.time_usec * 1e-6, lat_deg=msg.lat * 1e-7, lon_deg=msg.lon * 1e-7,
                      alt_m=msg.alt * 1e-3, vel_ned_m_s=np.array([msg.vx, msg.vy, msg.vz], dtype=float) * 1e-2,
                      quat_wxyz=q, omega_b_rad_s=np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed], dtype=float),
                      accel_b_m_s2=np.array([msg.xacc, msg.yacc, msg.zacc], dtype=float) * STANDARD_GRAVITY * 1e-3,
                      airspeed_true_m_s=msg.true_airspeed * 1e-2, airspeed_indicated_m_s=msg.ind_airspeed * 1e-2,
                      euler_rad=_old_euler(q))


def _old_unpack_elastic(values, time_s):
    values = np.asarray(values, dtype=float)
    counts = {"n_bending": int(round(values[0])), "n_torsion": int(round(values[1]))}
    fields = {n: float(values[i]) for i, n in enumerate(elastic.ELASTIC_HEADER[2:], start=2)}
    at = len(elastic.ELASTIC_HEADER)
    for name, count in elastic.ELASTIC_ARRAYS:
        n = counts[count]
        fields[name] = values[at:at + n].copy()
        at += n
    return ElasticSample(time_s=time_s, **fields)


def _old_wingsens(msg):
    d = msg.data
    n, lay = d[0], d[1]
    if not (np.isfinite(n) and 0 <= n <= wingsens.MAX_CHANNELS and float(n).is_integer()):
        raise ValueError("channel count")
    n = int(n)
    return msg.time_usec * 1e-6, int(lay) if np.isfinite(lay) else -1, np.array(d[2:2 + n], dtype=float)


# ------------------------------------------------------------ helpers
def _same_bits(a, b, where=""):
    """Equal as stored: the same type, and for numbers / arrays the same dtype and bytes."""
    assert type(a) is type(b), (where, type(a), type(b))
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), where
    elif isinstance(a, float):
        assert np.float64(a).tobytes() == np.float64(b).tobytes(), (where, a, b)
    elif isinstance(a, tuple):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b)):
            _same_bits(x, y, f"{where}[{k}]")
    else:
        assert a == b, (where, a, b)


def _same_record(got, ref):
    assert type(got) is type(ref)
    for name in type(ref).__dataclass_fields__:
        _same_bits(getattr(got, name), getattr(ref, name), name)


def _frames(cls, rng, n, signed, make_args=None):
    """``n`` random messages of ``cls`` packed by pymavlink (signed or not): (frame, pymavlink's decode)."""
    sender, _ = _pair(bytes(range(32)) if signed else None)
    reference = M.MAVLink(None)
    out = []
    for _ in range(n):
        frame = cls(*(make_args or _random_args)(cls, rng)).pack(sender)
        sender.seq = (sender.seq + 1) % 256
        out.append((frame, reference.decode(bytearray(frame))))
    assert all((f[2] & M.MAVLINK_IFLAG_SIGNED) == (M.MAVLINK_IFLAG_SIGNED if signed else 0) for f, _ in out)
    return out


def _light(frame):
    (msg, got_frame), = FrameParser(LinkCounters(), light=True).feed(frame)
    assert got_frame == frame
    return msg


DECODERS = [
    (M.MAVLink_hil_sensor_message, codec.decode_hil_sensor, _old_hil_sensor),
    (M.MAVLink_hil_gps_message, codec.decode_hil_gps, _old_hil_gps),
    (M.MAVLink_hil_state_quaternion_message, codec.decode_hil_state_quaternion, _old_hil_state_quaternion),
]


# ------------------------------------------------------------ tests
@pytest.mark.parametrize("signed", [False, True])
@pytest.mark.parametrize("cls, new, old", DECODERS, ids=lambda x: getattr(x, "msgname", ""))
def test_records_are_the_old_decoders_on_pymavlink_s_decode(cls, new, old, signed):
    rng = np.random.default_rng(hash((cls.msgname, signed)) % 2**32)
    trimmed = 0
    for frame, ref in _frames(cls, rng, 300, signed):
        trimmed += frame[1] < cls.unpacker.size
        _same_record(new(_light(frame)), old(ref))
        _same_record(new(ref), old(ref))  # pymavlink's own message objects still decode the same
    assert trimmed > 0  # MAVLink 2's zero-trimmed payloads were among them


def _elastic_args(cls, rng):
    """DEBUG_FLOAT_ARRAY "ELASTIC" of a random (nb, nt) layout that fits one message, random floats."""
    nb, nt = int(rng.integers(0, 5)), int(rng.integers(0, 5))
    n = len(elastic.ELASTIC_HEADER) + 4 * (nb + nt)
    data = [float(nb), float(nt)] + rng.normal(0, 10.0 ** rng.integers(-3, 4), n - 2).tolist()
    data += [0.0] * (elastic.FLOATS_PER_MESSAGE - n)
    return [int(rng.integers(0, 2**40)), b"ELASTIC", 0, data]


@pytest.mark.parametrize("signed", [False, True])
def test_elastic_samples_are_the_old_unpack(signed):
    rng = np.random.default_rng(11 + signed)
    for frame, ref in _frames(M.MAVLink_debug_float_array_message, rng, 300, signed, _elastic_args):
        got = elastic.ElasticDecoder().feed(_light(frame))
        _same_record(got, _old_unpack_elastic(np.array(ref.data, dtype=float), ref.time_usec * 1e-6))
    # a negative mode count is refused as before (unpack_elastic's ValueError)
    bad = M.MAVLink_debug_float_array_message(5, b"ELASTIC", 0, [-1.0, 2.0] + [0.5] * 56)
    with pytest.raises(ValueError):
        elastic.ElasticDecoder().feed(_light(bad.pack(_pair()[0])))
    # a layout longer than one message: reassembled, the same sample as unpacking the whole vector
    values = rng.normal(size=len(elastic.ELASTIC_HEADER) + 4 * 24)
    values[:2] = 12, 12
    msgs = [M.MAVLink_debug_float_array_message(777, b"ELASTIC", k, list(values[58 * k:58 * k + 58])
                                                + [0.0] * max(0, 58 * k + 58 - len(values))) for k in range(2)]
    dec = elastic.ElasticDecoder()
    sender, _ = _pair()
    got = [dec.feed(_light(m.pack(sender))) for m in msgs][-1]
    _same_record(got, _old_unpack_elastic(np.float32(values).astype(float), 777 * 1e-6))


def _wingsens_args(cls, rng):
    n = int(rng.integers(0, wingsens.MAX_CHANNELS + 1))
    data = [float(n), float(rng.integers(0, 2**24))] + rng.normal(size=n).tolist()
    if rng.random() < 0.1:
        data[int(rng.integers(0, 2))] = float(rng.choice([np.nan, np.inf, 60.0, 2.5, -1.0]))
    return [int(rng.integers(0, 2**40)), b"WINGSENS", wingsens.WINGSENS_ARRAY_ID, data + [0.0] * (58 - len(data))]


@pytest.mark.parametrize("signed", [False, True])
def test_wingsens_readings_are_the_old_decode(signed):
    rng = np.random.default_rng(21 + signed)
    refused = 0
    for frame, ref in _frames(M.MAVLink_debug_float_array_message, rng, 300, signed, _wingsens_args):
        light = _light(frame)
        assert wingsens.is_wingsens(light) and wingsens.is_wingsens(ref)
        try:
            expected = _old_wingsens(ref)
        except ValueError:
            refused += 1
            with pytest.raises(ValueError):
                wingsens.decode_wingsens(light)
            continue
        _same_bits(wingsens.decode_wingsens(light), expected)
    assert refused > 0


@pytest.mark.parametrize("cls", [c for c, _, _ in DECODERS], ids=lambda c: c.msgname)
def test_truncated_frames_are_dropped_and_counted(cls):
    rng = np.random.default_rng(31)
    for frame, _ref in _frames(cls, rng, 40, False):
        cut = frame[:int(rng.integers(1, len(frame)))]
        c = LinkCounters()
        assert FrameParser(c, light=True).feed(cut) == []
        assert c.received == 0 and c.dropped >= 1


def test_record_maker_is_the_dataclass_constructor():
    make = record_maker(StateTruth)
    args = (1.5, 47.0, 8.0, 18000.0, np.arange(3.0), np.arange(4.0), np.ones(3), -np.ones(3), 50.0, 20.0, np.zeros(3))
    a, b = make(*args), StateTruth(*args)
    assert repr(a) == repr(b) and vars(a).keys() == vars(b).keys()
    with pytest.raises(Exception):  # still frozen
        a.lat_deg = 0.0
    with pytest.raises(TypeError):
        make(*args[:-1])
    import dataclasses

    names = [f.name for f in dataclasses.fields(StateTruth)]
    c = make(**dict(zip(names, args)))  # by name, as the plant builds its records
    assert repr(c) == repr(b)
    with pytest.raises(TypeError):
        make(**dict(zip(names[:-1], args)))
