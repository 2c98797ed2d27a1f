"""HIL link against a pymavlink client behaving like PX4's simulator module.

The client (a thread, bounded in time) sends HEARTBEAT, asks for
HIL_STATE_QUATERNION at 200 Hz with COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL
(as PX4's SimulatorMavlink does) and answers every HIL_SENSOR with
HIL_ACTUATOR_CONTROLS stamped with that sensor's time_usec and the lockstep
flag.  Controls encode the sensor index so pairing is checked exactly.
"""

import io
import os
import socket
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from hale_sitl.mavlink import HilLink  # noqa: E402
from hale_sitl.mavlink import codec  # noqa: E402
from hale_sitl.records import ElasticSample, GpsSample, ImuSample, StateTruth  # noqa: E402


DT = 0.004  # 250 Hz


def controls_for(time_usec):
    k = int(round(time_usec / (DT * 1e6)))
    c = [0.0] * 16
    c[0] = (k % 100) / 100.0
    c[4] = ((k % 50) - 25) / 25.0
    return c


class FakePx4(threading.Thread):
    """PX4-simulator-like client; answers each HIL_SENSOR in lockstep."""

    def __init__(self, url, stale_first=False, servo_raw=False, max_s=15.0):
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(url, source_system=1, source_component=1, dialect="common")
        self.stop = threading.Event()
        self.counts = {}
        self.sensors = []
        self.acks = []
        self.elastic = []
        self.stale_first = stale_first
        self.servo_raw = servo_raw
        self.max_s = max_s

    def run(self):
        c = self.conn
        c.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE)
        c.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 5000, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + self.max_s
        while not self.stop.is_set() and time.monotonic() < deadline:
            m = c.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            kind = m.get_type()
            self.counts[kind] = self.counts.get(kind, 0) + 1
            if kind == "COMMAND_ACK":
                self.acks.append(m)
            elif kind == "DEBUG_FLOAT_ARRAY":
                self.elastic.append(m)
            elif kind == "HIL_SENSOR":
                self.sensors.append(m)
                if self.stale_first and len(self.sensors) > 1:
                    prev = self.sensors[-2].time_usec
                    c.mav.hil_actuator_controls_send(prev, controls_for(prev), 0, 1)
                if self.servo_raw:
                    pwm = [1000 + int(1000 * controls_for(m.time_usec)[0])] + [1500] * 15
                    c.mav.servo_output_raw_send(m.time_usec % (1 << 32), 0, *pwm)
                else:
                    c.mav.hil_actuator_controls_send(m.time_usec, controls_for(m.time_usec),
                                                     M.MAV_MODE_FLAG_SAFETY_ARMED, 1)

    def finish(self):
        self.stop.set()
        self.join(timeout=2.0)
        self.conn.close()


def imu(t):
    return ImuSample(time_s=t, abs_pressure_pa=90000.0 + t)


def truth(t):
    return StateTruth(time_s=t, lat_deg=47.0, lon_deg=8.0, alt_m=1000.0, vel_ned_m_s=np.array([12.0, 0, 0]),
                      quat_wxyz=np.array([1.0, 0, 0, 0]), omega_b_rad_s=np.zeros(3),
                      accel_b_m_s2=np.array([0, 0, -9.80665]), airspeed_true_m_s=12.0,
                      airspeed_indicated_m_s=11.0)


def wait_until(pred, link, timeout_s=3.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not pred():
        link.poll(0.01)
    return pred()


def run_lockstep(link, px4, n_steps):
    assert wait_until(lambda: link.streams.interval_us(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION) == 5000, link)
    answers = []
    for k in range(n_steps):
        t = k * DT
        sent = link.send_sensors(t, imu(t))
        link.send_state(t, truth(t))
        if k % 25 == 0:
            link.send_gps(t, GpsSample(time_s=t, lat_deg=47.0, lon_deg=8.0, alt_m=1000.0))
        cmd = link.wait_for_actuators(sent, timeout_s=1.0)
        assert cmd is not None, f"no answer to HIL_SENSOR {k}"
        answers.append((sent, cmd))
    return answers


def test_px4_like_lockstep_over_udp():
    link = HilLink("udpin:127.0.0.1:0")
    px4 = FakePx4(f"udpout:127.0.0.1:{link.transport.local_address[1]}")
    px4.start()
    try:
        answers = run_lockstep(link, px4, 500)
        for sent, cmd in answers:
            assert cmd.lockstep and cmd.source == "HIL_ACTUATOR_CONTROLS"
            assert round(cmd.time_s * 1e6) == sent  # the answer to *this* sensor
            np.testing.assert_allclose(cmd.controls, controls_for(sent), atol=1e-7)
        assert link.stats.lockstep_timeouts == 0 and link.stats.stale_actuators == 0
        assert link.autopilot_heartbeat is not None
        assert px4.acks and px4.acks[0].result == M.MAV_RESULT_ACCEPTED
        assert px4.acks[0].command == M.MAV_CMD_SET_MESSAGE_INTERVAL
    finally:
        time.sleep(0.05)
        px4.finish()
        link.close()
    # 500 sensor periods of 4 ms = 2 s of simulation time
    assert px4.counts["HIL_SENSOR"] == 500
    assert [m.time_usec for m in px4.sensors] == [round(k * DT * 1e6) for k in range(500)]
    assert px4.counts["HIL_STATE_QUATERNION"] == pytest.approx(200 * 2.0, abs=1)
    assert px4.counts["HIL_GPS"] == 20
    assert px4.counts["HEARTBEAT"] == 2  # t = 0 s and 1 s
    assert px4.sensors[3].abs_pressure == pytest.approx((90000.0 + 3 * DT) / 100.0)


def test_stale_answers_skipped_and_counted():
    link = HilLink("udpin:127.0.0.1:0")
    px4 = FakePx4(f"udpout:127.0.0.1:{link.transport.local_address[1]}", stale_first=True)
    px4.start()
    try:
        answers = run_lockstep(link, px4, 50)
        assert all(round(cmd.time_s * 1e6) == sent for sent, cmd in answers)
        assert link.stats.stale_actuators == 49
    finally:
        px4.finish()
        link.close()


def test_hil_state_quaternion_off_by_default_and_timeout_counted():
    link = HilLink("udpin:127.0.0.1:0")
    try:
        assert not any(link.send_state(k * DT, truth(k * DT)) for k in range(10))
        t0 = time.monotonic()
        assert link.wait_for_actuators(link.send_sensors(0.0, imu(0.0)), timeout_s=0.1) is None
        assert time.monotonic() - t0 < 1.0
        assert link.stats.lockstep_timeouts == 1
    finally:
        link.close()


def test_servo_output_raw_accepted():
    link = HilLink("udpin:127.0.0.1:0")
    px4 = FakePx4(f"udpout:127.0.0.1:{link.transport.local_address[1]}", servo_raw=True)
    px4.start()
    try:
        answers = run_lockstep(link, px4, 20)
        for sent, cmd in answers:
            assert cmd.source == "SERVO_OUTPUT_RAW" and not cmd.lockstep
            # motor PWM 1000..2000 -> 0..1, surfaces at 1500 -> 0
            assert cmd.controls[0] == pytest.approx(int(1000 * controls_for(sent)[0]) / 1000.0)
            assert np.all(cmd.controls[4:7] == 0.0)
        assert link.poll(0.0) is answers[-1][1] or link.poll(0.0).source == "SERVO_OUTPUT_RAW"
    finally:
        px4.finish()
        link.close()


def test_lockstep_over_tcpin():
    link = HilLink("tcpin:127.0.0.1:0")
    px4 = FakePx4(f"tcp:127.0.0.1:{link.transport.local_address[1]}")
    try:
        px4.start()
        assert link.transport.wait_for_client(3.0)
        answers = run_lockstep(link, px4, 100)
        assert all(round(cmd.time_s * 1e6) == sent and cmd.lockstep for sent, cmd in answers)
    finally:
        px4.finish()
        link.close()


def test_fields_updated_follow_sensor_rates():
    link = HilLink("udpin:127.0.0.1:0", mag_rate_hz=50.0, baro_rate_hz=25.0)
    px4 = FakePx4(f"udpout:127.0.0.1:{link.transport.local_address[1]}")
    px4.start()
    try:
        run_lockstep(link, px4, 250)  # 1 s of simulation time
    finally:
        time.sleep(0.05)
        px4.finish()
        link.close()
    flags = [m.fields_updated for m in px4.sensors]
    assert len(flags) == 250
    assert all(f & 0b111111 == 0b111111 for f in flags)  # accel + gyro always fresh
    assert sum(1 for f in flags if f & (0b111 << 6) == 0b111 << 6) == 50  # mag 50 Hz
    assert sum(1 for f in flags if f & (1 << 9)) == 25  # baro 25 Hz
    assert all(bool(f & (1 << 9)) == bool(f & (1 << 10)) == bool(f & (1 << 12)) for f in flags)


def test_elastic_state_on_the_wire():
    link = HilLink("udpin:127.0.0.1:0")
    px4 = FakePx4(f"udpout:127.0.0.1:{link.transport.local_address[1]}")
    px4.start()
    try:
        assert wait_until(lambda: link.autopilot_heartbeat is not None, link)
        s = ElasticSample(time_s=0.5, q_r=np.array([0.1, 0.2]), q_l=np.array([0.3, 0.4]), xi_r=np.array([0.01]),
                          xi_l=np.array([0.02]), s_r=np.array([1.0, 2.0]), s_l=np.array([3.0, 4.0]),
                          eta_r=np.array([0.5]), eta_l=np.array([0.6]), tip_deflection_r_m=-2.0,
                          tip_deflection_l_m=-2.1, tip_twist_r_rad=0.03, tip_twist_l_rad=0.04)
        link.send_elastic(0.5, s)
        deadline = time.monotonic() + 2
        while not px4.elastic and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        px4.finish()
        link.close()
    (m,) = px4.elastic
    assert m.name == "ELASTIC" and m.time_usec == 500000 and m.array_id == 0
    # docs/mavlink.md layout: n_bending, n_torsion, tip deflection r/l, twist r/l,
    # tip accel r/l, root moment r/l, q_r, q_l, xi_r, xi_l, s_r, s_l, eta_r, eta_l
    expected = [2, 1, -2.0, -2.1, 0.03, 0.04, 0, 0, 0, 0, 0.1, 0.2, 0.3, 0.4, 0.01, 0.02, 1, 2, 3, 4, 0.5, 0.6]
    np.testing.assert_allclose(m.data[:22], expected, rtol=1e-6)
    assert not any(m.data[22:])


def test_bad_datagrams_at_hil_link_dropped_and_counted():
    link = HilLink("udpin:127.0.0.1:0")
    good, bad = bad_datagrams()
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    px4 = FakePx4(f"udpout:127.0.0.1:{link.transport.local_address[1]}")
    px4.start()
    try:
        assert wait_until(lambda: link.autopilot_heartbeat is not None, link)
        for d in bad:
            raw.sendto(d, link.transport.local_address)
        # a wrong-CRC actuator message must not be taken as an answer
        act = bytearray(_packet(M.MAVLink_hil_actuator_controls_message(10**9, [1.0] * 16, 0, 1)))
        act[-1] ^= 0x55
        raw.sendto(bytes(act), link.transport.local_address)
        time.sleep(0.05)
        link.poll(0.05)
        c = link.counters
        assert (c.dropped_bad_crc, c.dropped_malformed) == (3, 3)
        assert link.latest is None
        answers = run_lockstep(link, px4, 20)  # still answering afterwards
        assert all(round(cmd.time_s * 1e6) == sent for sent, cmd in answers)
    finally:
        raw.close()
        px4.finish()
        link.close()


def _packet(msg):
    buf = io.BytesIO()
    M.MAVLink(buf, srcSystem=1, srcComponent=1).send(msg)
    return buf.getvalue()


def bad_datagrams():
    """A good HEARTBEAT and six bad datagrams: 2 wrong-CRC, 3 malformed, 1 empty."""
    good = _packet(M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, 4, 3))
    flipped = bytearray(good)
    flipped[11] ^= 0x01
    return good, [good[:-1] + bytes([good[-1] ^ 0xFF]), bytes(flipped), good[:-4], b"\x00\x01hello", b"", b"\xfd"]


def test_codec_time_is_simulation_time():
    assert codec.time_usec(1234.567891) == 1234567891


def test_udpout_hil_link_sends_first():
    listener = mavutil.mavlink_connection("udpin:127.0.0.1:0", dialect="common")
    port = listener.port.getsockname()[1]
    link = HilLink(f"udpout:127.0.0.1:{port}")
    try:
        link.send_sensors(2.0, imu(2.0))
        m = listener.recv_match(type="HIL_SENSOR", blocking=True, timeout=2.0)
        assert m is not None and m.time_usec == 2_000_000
        listener.mav.hil_actuator_controls_send(2_000_000, [0.5] + [0.0] * 15, 0, 1)
        cmd = link.wait_for_actuators(timeout_s=2.0)
        assert cmd is not None and cmd.controls[0] == 0.5
    finally:
        link.close()
        listener.close()


def test_a_coalesced_period_is_one_datagram_that_pymavlink_parses_whole():
    """HilLink.coalesced(): the period's messages leave in one UDP datagram, in order."""
    hil = HilLink("udpin:127.0.0.1:0")
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    client.settimeout(2.0)
    try:
        mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        client.sendto(mav.heartbeat_encode(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(mav),
                      hil.transport.local_address)
        hil.poll(0.5)
        hil.streams.set_interval(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 4000)
        with hil.coalesced():
            hil.send_state(1.0, truth(1.0))
            hil.send_sensors(1.0, imu(1.0))
        data, _ = client.recvfrom(65535)
        client.settimeout(0.2)
        with pytest.raises(socket.timeout):
            client.recvfrom(65535)  # nothing else came: one datagram
        parser = M.MAVLink(None)
        kinds = [m.get_type() for m in parser.parse_buffer(data)]
        assert kinds[-2:] == ["HIL_STATE_QUATERNION", "HIL_SENSOR"] and "BAD_DATA" not in kinds
    finally:
        client.close()
        hil.close()
