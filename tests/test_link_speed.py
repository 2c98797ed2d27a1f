"""The HIL link's short paths (issue 9) against the long ones they replace.

* a datagram walked frame by frame (FrameParser._walk) gives the messages and counters of the
  general scan (the stream path, which never walks), whatever bad frame interrupts the walk;
* light records (FrameParser(light=True)) carry the field values and ids of pymavlink's decode;
* TlogWriter.write_received_many / write_many write the bytes, counts and drops of one
  write_received / write per packet;
* ElasticDecoder's one-message path gives the sample of the reassembly (unpack_elastic of the
  packed sample), and longer samples still reassemble;
* a receive returns every frame of a period's datagram at once, and the next datagram on the
  next call.
"""

from __future__ import annotations

import io
import os

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from hale_sitl.mavlink import elastic  # noqa: E402
from hale_sitl.mavlink.fastcodec import LightMessage  # noqa: E402
from hale_sitl.mavlink.framing import FrameParser, LinkCounters  # noqa: E402
from hale_sitl.mavlink.tlog import TlogWriter  # noqa: E402
from hale_sitl.mavlink.transport import open_link  # noqa: E402
from hale_sitl.records import ElasticSample  # noqa: E402


def packed(msg, seq=0, sysid=7, compid=3):
    buf = io.BytesIO()
    mav = M.MAVLink(buf, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    mav.send(msg)
    return buf.getvalue()


def hot_messages(rng):
    r = lambda: float(rng.normal())  # noqa: E731
    return [
        M.MAVLink_hil_sensor_message(123456, r(), r(), r(), r(), r(), r(), r(), r(), r(), 1013.0, 0.5, 18000.0,
                                     -56.5, 0x1FFF, 0),
        M.MAVLink_hil_gps_message(123456, 3, 474000000, 85000000, 18000000, 50, 80, 5000, 10, -20, 3, 9000,
                                  12, 0, 0),
        M.MAVLink_hil_state_quaternion_message(123456, [1.0, r(), r(), r()], r(), r(), r(), 474000000, 85000000,
                                               18000000, 5000, 10, -20, 5000, 5100, 10, -5, 980),
        M.MAVLink_debug_float_array_message(123456, b"ELASTIC", 0, [r() for _ in range(58)]),
        M.MAVLink_hil_actuator_controls_message(123456, [r() for _ in range(16)], 128, 1),
    ]


def _scan(data):
    """The general scan alone: a stream chunk (never walked), complete frames only."""
    c = LinkCounters()
    got = FrameParser(c).feed(data, stream=True)
    return [(m.get_type(), f) for m, f in got], c


def _walked(data):
    c = LinkCounters()
    got = FrameParser(c).feed(data)
    return [(m.get_type(), f) for m, f in got], c


def test_a_walked_datagram_is_the_general_scan():
    rng = np.random.default_rng(1)
    frames = [packed(m, seq=i) for i, m in enumerate(hot_messages(rng))]
    good = b"".join(frames)
    bad_crc = bytearray(frames[2])
    bad_crc[-1] ^= 0xFF
    unknown = bytearray(frames[0])
    unknown[7:10] = (60000).to_bytes(3, "little")  # an id no dialect message has
    heartbeat = packed(M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, 4, 3))
    cases = [
        good,
        frames[0] + bytes(bad_crc) + frames[3],
        frames[0] + b"garbage\x00\x01" + frames[1],
        frames[1] + bytes(unknown) + frames[4],
        heartbeat + good,
        frames[0] + b"\xfd\x05" + frames[1],  # a lone start byte between two frames
    ]
    for data in cases:
        (ours, c1), (ref, c2) = _walked(data), _scan(data)
        assert ours == ref
        assert c1 == c2
    assert [t for t, _ in _walked(good)[0]] == [m.get_type() for m in hot_messages(rng)]


def test_light_records_carry_pymavlink_fields():
    rng = np.random.default_rng(2)
    for i, msg in enumerate(hot_messages(rng)):
        data = packed(msg, seq=40 + i)
        (ref, _), = FrameParser(LinkCounters()).feed(data)
        (light, frame), = FrameParser(LinkCounters(), light=True).feed(data)
        assert isinstance(light, LightMessage) and not isinstance(ref, LightMessage)
        assert frame == data
        assert light.get_type() == ref.get_type() and light.get_msgId() == ref.get_msgId()
        for name in ref.get_fieldnames():
            assert getattr(light, name) == getattr(ref, name), (ref.get_type(), name)
        assert (light.get_srcSystem(), light.get_srcComponent(), light.get_seq()) == (7, 3, 40 + i)
        h, hr = light._header, ref.get_header()
        assert (h.msgId, h.srcSystem, h.srcComponent, h.seq, h.mlen) == \
            (hr.msgId, hr.srcSystem, hr.srcComponent, hr.seq, hr.mlen)
    # a message of another type stays pymavlink's
    hb = packed(M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, 4, 3))
    (m, _), = FrameParser(LinkCounters(), light=True).feed(hb)
    assert isinstance(m, M.MAVLink_heartbeat_message)


def test_tlog_many_is_one_by_one(tmp_path):
    rng = np.random.default_rng(3)
    packets = [packed(m, seq=i) for i, m in enumerate(hot_messages(rng))]
    one, many = TlogWriter(tmp_path / "one.tlog", epoch_s=1.5, max_received_per_s=7), \
        TlogWriter(tmp_path / "many.tlog", epoch_s=1.5, max_received_per_s=7)
    for k, t in enumerate((0.004, 0.008, 0.9, 1.0, 1.004, 2.5)):  # the budget of 7 a second runs out
        group = packets[: 1 + k % len(packets)]
        for p in group:
            one.write_received(t, p)
        many.write_received_many(t, group)
        one.write(t, packets[0])
        many.write_many(t, [packets[0]])
    for w in (one, many):
        w.close()
    assert (tmp_path / "one.tlog").read_bytes() == (tmp_path / "many.tlog").read_bytes()
    assert (one.packets, one.dropped) == (many.packets, many.dropped) and one.dropped > 0


def _sample(nb, nt, rng):
    v = lambda n: rng.normal(size=n)  # noqa: E731
    return ElasticSample(time_s=0.5, q_r=v(nb), q_l=v(nb), xi_r=v(nt), xi_l=v(nt), s_r=v(nb), s_l=v(nb),
                         eta_r=v(nt), eta_l=v(nt), tip_deflection_r_m=0.1, tip_deflection_l_m=0.2,
                         tip_twist_r_rad=0.01, tip_twist_l_rad=0.02, root_bending_moment_r_nm=1e4,
                         root_bending_moment_l_nm=1.1e4)


@pytest.mark.parametrize("nb,nt", [(2, 2), (12, 12)])
def test_elastic_decoder_paths(nb, nt):
    rng = np.random.default_rng(4)
    sample = _sample(nb, nt, rng)
    msgs = elastic.encode_elastic(sample)
    assert (len(msgs) == 1) == ((nb, nt) == (2, 2))
    # what the reassembly gives: the packed vector through float32, unpacked
    flat = np.concatenate([np.float32(np.array(m.data)).astype(float) for m in msgs])
    expected = elastic.unpack_elastic(flat, msgs[0].time_usec * 1e-6)
    dec = elastic.ElasticDecoder()
    got = None
    for m in msgs:
        data = packed(m)
        (light, _), = FrameParser(LinkCounters(), light=True).feed(data)
        got = dec.feed(light)
        if m is not msgs[-1]:
            assert got is None and dec.pending > 0
    assert dec.pending == 0 and got is not None
    for name in ElasticSample.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(got, name), getattr(expected, name))


def test_a_period_datagram_is_received_whole_and_the_next_on_the_next_call():
    rng = np.random.default_rng(5)
    plant = open_link("udpin:127.0.0.1:0", light_messages=True)
    port = plant.local_address[1]
    ap = open_link(f"udpout:127.0.0.1:{port}", light_messages=True)
    try:
        ap.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, 4, 3))
        assert [m.get_type() for m in plant.recv(1.0)] == ["HEARTBEAT"]
        for k in range(2):
            with plant.coalesced():
                for m in hot_messages(rng)[:4]:
                    plant.send(m, time_s=0.004 * k)
            got = ap.recv(1.0)
            assert [m.get_type() for m in got] == [m.get_type() for m in hot_messages(rng)[:4]]
            assert all(isinstance(m, LightMessage) for m in got)
        assert ap.recv(0.0) == []
    finally:
        plant.close()
        ap.close()


@pytest.mark.parametrize("coalesce", [True, False])
def test_one_datagram_per_period_or_per_message(coalesce):
    """HilLink(coalesce=False) (``plant --hil-datagram-per-message``): one message a datagram, for
    clients that read one; the messages and their order are the same either way."""
    import socket

    from hale_sitl.mavlink.hil import HilLink
    from hale_sitl.records import GpsSample, ImuSample

    hil = HilLink("udpin:127.0.0.1:0", coalesce=coalesce)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(1.0)
    try:
        hb = packed(M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, 4, 3))
        client.sendto(hb, hil.transport.local_address)
        hil.poll(1.0)
        imu = ImuSample(0.004, np.zeros(3), np.zeros(3), np.zeros(3), 7000.0, 100.0, 18000.0, -56.5)
        gps = GpsSample(0.004, 47.0, 8.0, 18000.0, np.array([50.0, 0.0, 0.0]))
        with hil.coalesced():
            hil.send_gps(0.004, gps)
            hil.send_sensors(0.004, imu)
        datagrams = []
        client.settimeout(0.3)
        try:
            while True:
                datagrams.append(client.recvfrom(65535)[0])
        except socket.timeout:
            pass
        types = [m.get_type() for d in datagrams for m, _ in FrameParser(LinkCounters()).feed(d)]
        assert types == ["HEARTBEAT", "HIL_GPS", "HIL_SENSOR"]
        assert len(datagrams) == (1 if coalesce else 3)
    finally:
        client.close()
        hil.close()
