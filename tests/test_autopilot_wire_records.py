"""The autopilot's receive from wire values (issue 9): ``codec.decode_*_wire`` and
``autopilot.hil_decode`` on a light record's ``wire_fields()`` against the decoders as they were on
pymavlink's own decode (tests/test_hil_records.py's second implementation), on random field values,
signed and unsigned, zero-trimmed payloads among them; and the HIL client's frames from light
records against the same client fed pymavlink's message objects (the message-field path)."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from autopilot import hil_decode
from hale_sitl.mavlink import codec, elastic, wingsens

from .test_hil_records import (DECODERS, _elastic_args, _frames, _light, _old_unpack_elastic, _old_wingsens,
                               _same_bits, _same_record, _wingsens_args)

WIRE = {codec.decode_hil_sensor: codec.decode_hil_sensor_wire, codec.decode_hil_gps: codec.decode_hil_gps_wire,
        codec.decode_hil_state_quaternion: codec.decode_hil_state_quaternion_wire}


@pytest.mark.parametrize("signed", [False, True])
@pytest.mark.parametrize("cls, new, old", DECODERS, ids=lambda x: getattr(x, "msgname", ""))
def test_wire_records_are_the_old_decoders(cls, new, old, signed):
    rng = np.random.default_rng(hash(("wire", cls.msgname, signed)) % 2**32)
    trimmed = 0
    for frame, ref in _frames(cls, rng, 300, signed):
        trimmed += frame[1] < cls.unpacker.size
        light = _light(frame)
        _same_record(WIRE[new](light.wire_fields()), old(ref))
        assert "_filled" not in vars(light)  # the fields were never set: the wire values were enough
    assert trimmed > 0


@pytest.mark.parametrize("signed", [False, True])
def test_wire_elastic_samples_are_the_old_unpack(signed):
    rng = np.random.default_rng(41 + signed)
    for frame, ref in _frames(M.MAVLink_debug_float_array_message, rng, 300, signed, _elastic_args):
        light = _light(frame)
        w = light.wire_fields()
        assert hil_decode.array_name(w) == hil_decode.ELASTIC_NAME
        got = hil_decode.elastic_of(w, elastic.ElasticDecoder(), light)
        _same_record(got, _old_unpack_elastic(np.array(ref.data, dtype=float), ref.time_usec * 1e-6))
    # chunks held by the decoder: the message goes to it (here a new time discards the held chunk)
    dec = elastic.ElasticDecoder()
    values = rng.normal(size=len(elastic.ELASTIC_HEADER) + 4 * 24)
    values[:2] = 12, 12
    first = M.MAVLink_debug_float_array_message(700, b"ELASTIC", 0, list(values[:58]))
    one = [msg for _, msg in _frames(M.MAVLink_debug_float_array_message, rng, 1, False, _elastic_args)][0]
    assert dec.feed(_light(first.pack(M.MAVLink(None)))) is None and dec.pending == 1
    light = _light(one.pack(M.MAVLink(None)))
    got = hil_decode.elastic_of(light.wire_fields(), dec, light)
    _same_record(got, _old_unpack_elastic(np.array(one.data, dtype=float), one.time_usec * 1e-6))
    assert dec.incomplete == 1 and dec.pending == 0
    # a negative count is refused as before
    bad = M.MAVLink_debug_float_array_message(5, b"ELASTIC", 0, [-1.0, 2.0] + [0.5] * 56)
    light = _light(bad.pack(M.MAVLink(None)))
    with pytest.raises(ValueError):
        hil_decode.elastic_of(light.wire_fields(), elastic.ElasticDecoder(), light)


@pytest.mark.parametrize("signed", [False, True])
def test_wire_wingsens_readings_are_the_old_decode(signed):
    rng = np.random.default_rng(51 + signed)
    outcomes = []
    for frame, ref in _frames(M.MAVLink_debug_float_array_message, rng, 300, signed, _wingsens_args):
        w = _light(frame).wire_fields()
        assert hil_decode.array_name(w) == hil_decode.WINGSENS_NAME
        got, want = _outcome(hil_decode.wingsens_of, w), _outcome(_old_wingsens, ref)
        assert got[1] is want[1]  # refused (ValueError) by both, or by neither
        if want[1] is None:
            _same_bits(got[0], want[0])
        outcomes.append(want[1])
    assert ValueError in outcomes and None in outcomes


def _outcome(decode, arg):
    """(result, None) or (None, the ValueError's type)."""
    try:
        return decode(arg), None
    except ValueError as e:
        return None, type(e)


def test_array_names_as_pymavlink_compares_them():
    """The raw name up to its first NUL equals an ASCII name exactly when pymavlink's str of the field,
    less trailing NULs, does (what is_wingsens and ElasticDecoder compare)."""
    for raw in (b"ELASTIC\0\0\0", b"ELASTIC", b"ELASTICX\0\0", b"\0ELASTIC\0\0", b"ELAS\0TIC\0\0", b"WINGSENS\0\0",
                b"WINGSENS\0X", b"\xffWINGSENS\0", b"", b"\0" * 10):
        msg = M.MAVLink_debug_float_array_message(1, raw.ljust(10, b"\0")[:10], 0, [0.0] * 58)
        light = _light(msg.pack(M.MAVLink(None)))
        name = hil_decode.array_name(light.wire_fields())
        assert (name == hil_decode.WINGSENS_NAME) == wingsens.is_wingsens(msg), raw
        assert (name == hil_decode.ELASTIC_NAME) == (msg.name.rstrip("\x00") == elastic.ELASTIC_NAME), raw
