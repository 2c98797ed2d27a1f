"""The plant's per-period HIL messages packed straight from the records (hale_sitl/mavlink/hil_payloads.py)
against the reference encoders (codec / elastic / wingsens, pymavlink message objects) and pymavlink's own
``pack``: the same bytes over random values (NaN, inf, out of range included), MAVLink 2, with and
without signing; and HilLink's datagrams and tlog against the reference encoders' frames.  Both share
the field conversions (codec.*_fields, elastic.elastic_fields, wingsens.wingsens_fields): those are
checked against the encoders of the reference commit (the conversions as they were written before,
run from that commit's code) and by independent arithmetic in tests/test_mavlink_codec.py."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from hale_sitl.mavlink import codec, elastic, fastcodec, hil_payloads, wingsens
from hale_sitl.records import ActuatorCommand, ElasticSample, GpsSample, ImuSample, StateTruth


def _x(rng, shape=()):
    """Random floats over many magnitudes, now and then NaN / inf / huge (saturation)."""
    v = rng.normal(0.0, 10.0 ** rng.integers(-3, 7), shape)
    special = rng.random(shape) < 0.04
    return np.where(special, rng.choice([np.nan, np.inf, -np.inf, 1e12, -1e12], shape), v)


def _imu(rng, t):
    return ImuSample(time_s=t, accel_b_m_s2=_x(rng, 3), gyro_b_rad_s=_x(rng, 3), mag_b_gauss=_x(rng, 3),
                     abs_pressure_pa=float(_x(rng)), diff_pressure_pa=float(_x(rng)), pressure_alt_m=float(_x(rng)),
                     temperature_c=float(_x(rng)))


def _gps(rng, t):
    return GpsSample(time_s=t, lat_deg=float(rng.uniform(-90, 90)), lon_deg=float(rng.uniform(-180, 180)),
                     alt_m=float(_x(rng)), vel_ned_m_s=_x(rng, 3) if rng.random() < 0.9 else np.zeros(3),
                     eph_m=float(abs(_x(rng))), epv_m=float(abs(_x(rng))))


def _truth(rng, t):
    return StateTruth(time_s=t, lat_deg=float(rng.uniform(-90, 90)), lon_deg=float(rng.uniform(-180, 180)),
                      alt_m=float(_x(rng)), vel_ned_m_s=_x(rng, 3), quat_wxyz=rng.normal(size=4),
                      omega_b_rad_s=_x(rng, 3), accel_b_m_s2=_x(rng, 3), airspeed_true_m_s=float(_x(rng)),
                      airspeed_indicated_m_s=float(_x(rng)), euler_rad=rng.normal(size=3))


def _elastic(rng, t, nb, nt):
    arrays = {name: _x(rng, nb if count == "n_bending" else nt) for name, count in elastic.ELASTIC_ARRAYS}
    return ElasticSample(time_s=t, **arrays, **{n: float(_x(rng)) for n in elastic.ELASTIC_HEADER[2:]})


def _pair(signed):
    out = []
    for _ in range(2):
        mav = M.MAVLink(None, srcSystem=7, srcComponent=3)
        mav.seq = 250
        if signed:
            mav.signing.secret_key = bytes(range(32))
            mav.signing.link_id = 5
            mav.signing.timestamp = 123456789012
            mav.signing.sign_outgoing = True
        out.append(mav)
    return out


def _same(reference, payloads, mavs):
    """``reference()`` (the reference encoders' messages) and ``payloads()`` (ours) give the same
    bytes, or both refuse the input with the same error."""
    try:
        ref_msgs = reference()
    except (ValueError, OverflowError) as e:
        with pytest.raises(type(e)):
            payloads()
        return
    fast_msgs = payloads()
    ref, fast = mavs
    assert len(ref_msgs) == len(fast_msgs)
    for r, f in zip(ref_msgs, fast_msgs):
        expected = r.pack(ref)  # pymavlink's own pack of the reference encoder's message
        ref.seq = (ref.seq + 1) % 256
        assert isinstance(f, fastcodec.PayloadMessage)
        assert f.pack(fast) == expected
        fast.seq = (fast.seq + 1) % 256
        assert fast.signing.timestamp == ref.signing.timestamp


@pytest.mark.parametrize("signed", [False, True])
def test_the_payloads_are_the_reference_encoders_bytes(signed):
    rng = np.random.default_rng(17 + signed)
    mavs = _pair(signed)
    for i in range(400):
        t = float(rng.choice([rng.uniform(0, 1e5), 0.0, -1.0, np.nan, 1e16])) if i % 7 == 0 else rng.uniform(0, 1e5)
        imu = _imu(rng, float(rng.uniform(0, 1e5)))  # its own stamp is not the one sent
        fields = int(rng.integers(0, 2**32))

        def sensor():
            ref = codec.encode_hil_sensor(imu, fields)
            ref.time_usec = codec.time_usec(t)  # what HilLink.send_sensors sent
            return [ref]

        _same(sensor, lambda: [hil_payloads.hil_sensor(codec.time_usec(t), imu, fields)], mavs)
        gps, truth = _gps(rng, t), _truth(rng, t)
        _same(lambda: [codec.encode_hil_gps(gps)], lambda: [hil_payloads.hil_gps(gps)], mavs)
        _same(lambda: [codec.encode_hil_state_quaternion(truth)], lambda: [hil_payloads.hil_state_quaternion(truth)],
              mavs)
        nb, nt = (int(v) for v in rng.integers(0, 14, 2))  # up to three messages
        sample = _elastic(rng, t, nb, nt)
        _same(lambda: elastic.encode_elastic(sample), lambda: hil_payloads.elastic(sample), mavs)
        flat = elastic.pack_elastic(sample).tolist()  # the layout by a second route
        assert np.array_equal(elastic.elastic_values(sample), flat + [0.0] * (-len(flat) % elastic.FLOATS_PER_MESSAGE),
                              equal_nan=True)
        readings = _x(rng, int(rng.integers(0, wingsens.MAX_CHANNELS + 1)))
        layout = int(rng.integers(0, 2**24))
        _same(lambda: [wingsens.encode_wingsens(t, readings, layout)],
              lambda: [hil_payloads.wingsens(t, readings, layout)], mavs)


def test_too_many_wing_channels_are_refused_as_before():
    with pytest.raises(ValueError):
        wingsens.encode_wingsens(0.0, np.zeros(wingsens.MAX_CHANNELS + 1), 0)
    with pytest.raises(ValueError):
        hil_payloads.wingsens(0.0, np.zeros(wingsens.MAX_CHANNELS + 1), 0)


def test_a_mavlink1_link_packs_the_same_message():
    rng = np.random.default_rng(5)
    ref, fast = _pair(False)
    imu = _imu(rng, 1.0)
    msg = codec.encode_hil_sensor(imu, 7)
    msg.time_usec = 123
    assert hil_payloads.hil_sensor(123, imu, 7).pack(fast, force_mavlink1=True) == msg.pack(ref, force_mavlink1=True)


def test_hil_link_sends_the_reference_encoders_frames(tmp_path):
    # HilLink over loopback: every frame it sends (datagram and tlog) against the frames of the
    # reference encoders packed by pymavlink with the same ids and sequence numbers
    from hale_sitl.mavlink.hil import HilLink
    from hale_sitl.mavlink.tlog import TlogWriter
    from hale_sitl.mavlink.transport import UdpClientTransport

    rng = np.random.default_rng(8)
    tlog = TlogWriter(tmp_path / "hil.tlog")
    link = HilLink("udpin:127.0.0.1:0", tlog=tlog, wing_channels=("a", "b", "c"), elastic_rate_hz=250.0)
    peer = UdpClientTransport("127.0.0.1", link.transport.local_address[1], system_id=1, component_id=1)
    expected, got = [], []
    try:
        peer.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_GENERIC, 0, 0, 0, 3))
        for _ in range(50):
            if link.poll(0.05) is None and link.transport.peers:
                break
        link.streams.set_interval(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 4000.0)
        every = (codec.HIL_SENSOR_ACCEL | codec.HIL_SENSOR_GYRO | codec.HIL_SENSOR_MAG | codec.HIL_SENSOR_BARO
                 | codec.HIL_SENSOR_DIFF_PRESSURE)
        for k in range(30):  # 0.12 s: one HEARTBEAT (1 Hz), first
            t = k / 250.0
            imu, gps, truth, sample, wing = _imu(rng, t), _gps(rng, t), _truth(rng, t), _elastic(rng, t, 2, 2), _x(rng, 3)
            gps = dataclasses.replace(gps, vel_ned_m_s=np.nan_to_num(gps.vel_ned_m_s))  # (NaN: no course, refused)
            with link.coalesced():
                link.send_gps(t, gps)
                link.send_state(t, truth)
                link.send_elastic(t, sample)
                link.send_wing(t, wing)
                link.send_sensors(t, imu)
            sensor = codec.encode_hil_sensor(imu, every)
            sensor.time_usec = codec.time_usec(t)
            expected += [codec.encode_hil_gps(gps), codec.encode_hil_state_quaternion(truth),
                         *elastic.encode_elastic(sample), wingsens.encode_wingsens(t, wing, wingsens.layout_id("abc")),
                         sensor]
        for _ in range(100):
            msgs = peer.recv(0.2)
            if not msgs:
                break
            got += [bytes(m.get_msgbuf()) for m in msgs]
    finally:
        peer.close()
        link.close()
        tlog.close()
    assert got[0][7] == M.MAVLINK_MSG_ID_HEARTBEAT
    ref = M.MAVLink(None, srcSystem=1, srcComponent=1)
    ref.seq = (got[0][4] + 1) % 256
    want = []
    for m in expected:
        want.append(m.pack(ref))
        ref.seq = (ref.seq + 1) % 256
    assert got[1:] == want
    # the tlog: the peer's HEARTBEAT received, then every frame sent, each after an 8-byte stamp
    data = (tmp_path / "hil.tlog").read_bytes()
    logged, at = [], 0
    while at < len(data):
        at += 8
        n = data[at + 1] + 12 + (13 if data[at + 2] & 1 else 0)
        logged.append(data[at:at + n])
        at += n
    assert logged[0][7] == M.MAVLINK_MSG_ID_HEARTBEAT and logged[1] == got[0] and logged[2:] == want


def _padded(values) -> np.ndarray:
    """The reference padding: 16 float64 zeros, the first of them overwritten by the values given."""
    flat = [float(v) for v in np.ravel(np.asarray(values, dtype=object))][:16]
    out = np.zeros(16)
    for i, v in enumerate(flat):
        out[i] = v
    return out


def test_the_link_decodes_the_actuators_as_the_reference_decoder():
    # HilLink._handle (channels.decode_actuators, its 16-channel fast path included) against the
    # fields written out, from pymavlink's message and from the light record of its frame; and
    # pad_controls for every shape an actuator message or a caller gives
    from hale_sitl.mavlink import channels
    from hale_sitl.mavlink.hil import HilLink

    rng = np.random.default_rng(11)
    link = HilLink("udpin:127.0.0.1:0")
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    try:
        for _ in range(200):
            controls = [float(v) for v in _x(rng, 16)]
            t_us, flags = int(rng.integers(0, 2**63)), int(rng.integers(0, 2**63))
            msg = M.MAVLink_hil_actuator_controls_message(t_us, controls, int(rng.integers(0, 256)), flags)
            light = fastcodec.decode_frame_light(msg.pack(mav))
            want = _padded(np.float32(controls))  # (float32 on the wire)
            for m in (msg, light):
                link._handle(m)
                got = link.latest
                assert type(got) is ActuatorCommand and got.source == "HIL_ACTUATOR_CONTROLS"
                assert got.time_s == t_us * 1e-6 and got.lockstep is bool(flags & 1)
                assert got.controls.dtype == np.float64 and got.controls.shape == (16,)
                assert np.array_equal(got.controls, want if m is light else _padded(controls), equal_nan=True)
            servo = M.MAVLink_servo_output_raw_message(t_us % 2**32, 0, *(int(v) for v in rng.integers(900, 2100, 16)))
            link._handle(servo)
            want = ActuatorCommand(servo.time_usec * 1e-6, link.latest.controls, False, "SERVO_OUTPUT_RAW")
            assert link.latest == want
            assert link.latest.controls.shape == (16,)
    finally:
        link.close()
    for values in ([], [0.5], [float(v) for v in _x(rng, 7)], tuple(_x(rng, 16)), _x(rng, 16), _x(rng, 20).tolist(),
                   _x(rng, (4, 4)), _x(rng, (4, 4)).tolist(), np.float32(_x(rng, 16)), list(range(16)), 0.25):
        got = channels.pad_controls(values)
        assert got.dtype == np.float64 and got.shape == (16,)
        assert np.array_equal(got, _padded(values), equal_nan=True)
        if isinstance(values, np.ndarray):
            assert not np.shares_memory(got, values)  # a record of its own


def test_a_payload_message_reads_like_the_message_it_packs():
    # what a link-fault filter reads of a sent message (time_usec, the type), and every field
    rng = np.random.default_rng(4)
    imu = _imu(rng, 2.0)
    ref = codec.encode_hil_sensor(imu, 15)
    ref.time_usec = 4242
    got = hil_payloads.hil_sensor(4242, imu, 15)
    assert got.get_type() == "HIL_SENSOR" and got.time_usec == 4242
    for name in ref.fieldnames:
        a, b = getattr(got, name), getattr(ref, name)
        assert a == b or (a != a and b != b) or np.float32(b) == np.float32(a), name


REFERENCE_ENCODERS = """
import pickle, sys
import numpy as np
from pymavlink.dialects.v20 import common as M
from hale_sitl.mavlink import codec, elastic, wingsens
from hale_sitl.sensors.samples import ActuatorCommand, ElasticSample, GpsSample, ImuSample, StateTruth  # the reference tree's path
cases = pickle.load(open(sys.argv[1], "rb"))
mav = M.MAVLink(None, srcSystem=7, srcComponent=3)
out = []
for c in cases:
    msgs = []
    imu = ImuSample(**c["imu"])
    sensor = codec.encode_hil_sensor(imu, c["fields"])
    sensor.time_usec = codec.time_usec(c["t"])
    msgs += [sensor, codec.encode_highres_imu(imu, c["fields"] & 0xFFFF), codec.encode_hil_gps(GpsSample(**c["gps"])),
             codec.encode_hil_state_quaternion(StateTruth(**c["truth"])),
             *elastic.encode_elastic(ElasticSample(**c["elastic"]))]
    try:
        msgs.append(wingsens.encode_wingsens(c["t"], c["wing"], c["layout"]))
    except ValueError:
        pass
    frames = []
    for m in msgs:
        mav.seq = 0
        frames.append(m.pack(mav))
    out.append(frames)
pickle.dump(out, open(sys.argv[2], "wb"))
"""


def test_the_conversions_are_the_reference_commits(tmp_path):
    """This tree's per-period payloads (and HIGHRES_IMU, which shares HIL_SENSOR's fields) against the
    reference commit's encoders, run from its own code in a subprocess (the conversions as written
    before they were shared), over random records: the same frames."""
    import os
    import pickle
    import subprocess
    import sys

    from tests.test_speed_bit_identity import _reference_tree

    tree = _reference_tree()
    rng = np.random.default_rng(23)
    cases = []
    for i in range(300):
        t = float(rng.uniform(0, 1e5)) if i % 9 else float(rng.choice([0.0, -1.0, np.nan, 1e16]))
        nb, nt = (int(v) for v in rng.integers(0, 14, 2))
        gps = _gps(rng, t)
        gps = dataclasses.replace(gps, vel_ned_m_s=np.nan_to_num(gps.vel_ned_m_s))  # (NaN: no course, refused)
        cases.append({"t": t, "fields": int(rng.integers(0, 2**32)), "layout": int(rng.integers(0, 2**24)),
                      "imu": dataclasses.asdict(_imu(rng, float(rng.uniform(0, 1e5)))),
                      "gps": dataclasses.asdict(gps), "truth": dataclasses.asdict(_truth(rng, t)),
                      "elastic": dataclasses.asdict(_elastic(rng, t, nb, nt)),
                      "wing": _x(rng, int(rng.integers(0, wingsens.MAX_CHANNELS + 4)))})
    (tmp_path / "cases.pkl").write_bytes(pickle.dumps(cases))
    subprocess.run([sys.executable, "-c", REFERENCE_ENCODERS, str(tmp_path / "cases.pkl"), str(tmp_path / "ref.pkl")],
                   env=dict(os.environ, PYTHONPATH=str(tree)), cwd=tree, check=True, timeout=300)
    reference = pickle.loads((tmp_path / "ref.pkl").read_bytes())
    mav = M.MAVLink(None, srcSystem=7, srcComponent=3)
    for c, want in zip(cases, reference, strict=True):
        imu = ImuSample(**c["imu"])
        msgs = [hil_payloads.hil_sensor(codec.time_usec(c["t"]), imu, c["fields"]),
                codec.encode_highres_imu(imu, c["fields"] & 0xFFFF), hil_payloads.hil_gps(GpsSample(**c["gps"])),
                hil_payloads.hil_state_quaternion(StateTruth(**c["truth"])),
                *hil_payloads.elastic(ElasticSample(**c["elastic"]))]
        if c["wing"].size <= wingsens.MAX_CHANNELS:
            msgs.append(hil_payloads.wingsens(c["t"], c["wing"], c["layout"]))
        got = []
        for m in msgs:
            mav.seq = 0
            got.append(m.pack(mav))
        assert got == want
