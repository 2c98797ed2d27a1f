"""Vehicle services against real pymavlink ground-station clients on loopback.

Expected behaviour comes from the MAVLink protocol specs (parameter, mission,
command, message-interval and timesync microservices); rates are checked by
counting messages over a span of simulation time driven by the test.
"""

import io
import os
import socket
import subprocess
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from hale_sitl.mavlink import Parameter, ParameterStore, TlogWriter, VehicleServices, VehicleSnapshot, open_link  # noqa: E402
from hale_sitl.records import StateTruth  # noqa: E402


class Plant:
    """Stands in for the plant: a truth record at the current sim time."""

    def __init__(self):
        self.time_s = 0.0

    def snapshot(self):
        t = StateTruth(time_s=self.time_s, lat_deg=47.0, lon_deg=8.0, alt_m=500.0,
                       vel_ned_m_s=np.array([10.0, 0.0, 0.0]), quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
                       omega_b_rad_s=np.zeros(3), accel_b_m_s2=np.array([0.0, 0.0, -9.80665]),
                       airspeed_true_m_s=10.0, airspeed_indicated_m_s=9.5)
        return VehicleSnapshot(truth=t, controls=np.array([0.5] * 4 + [0.0] * 3), battery_voltage_v=25.0,
                               battery_remaining_pct=90)


@pytest.fixture
def vehicle(tmp_path):
    plant = Plant()
    tlog = TlogWriter(tmp_path / "gcs.tlog")
    link = open_link("udpin:127.0.0.1:0", system_id=1, component_id=1, tlog=tlog)
    effects = {}
    params = ParameterStore()
    params.add(Parameter("TRIM_ARSPD", 10.0, 5.0, 30.0, description="trim airspeed [m/s]",
                         on_change=lambda n, v: effects.__setitem__(n, v)))
    veh = VehicleServices(link, params, plant.snapshot)
    params.add(Parameter("HB_MODE", 0, 0, 10, is_int=True, description="HEARTBEAT custom_mode",
                         on_change=lambda n, v: setattr(veh, "custom_mode", int(v))))
    params.add(Parameter("SYSID_THISMAV", 1, 1, 255, is_int=True))
    veh.plant, veh.effects, veh.tlog_path = plant, effects, tmp_path / "gcs.tlog"
    yield veh
    link.close()
    tlog.close()


def gcs(vehicle, sysid=255):
    port = vehicle.transport.local_address[1]
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=190,
                                   dialect="common")
    c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return c


def pump(vehicle, client, msg_type, time_s=None, timeout_s=2.0, cond=None):
    """Run the vehicle (fixed sim time) until the client gets ``msg_type``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        vehicle.update(vehicle.plant.time_s if time_s is None else time_s, timeout_s=0.005)
        while True:
            m = client.recv_match(type=msg_type, blocking=False)
            if m is None:
                break
            if cond is None or cond(m):
                return m
    return None


def drain(client, seconds=0.2):
    """Everything the client receives within ``seconds`` (wall)."""
    out = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        m = client.recv_match(blocking=True, timeout=0.02)
        if m is not None:
            out.append(m)
    return out


def test_heartbeat_identity(vehicle):
    c = gcs(vehicle)
    try:
        hb = pump(vehicle, c, "HEARTBEAT")
        assert hb is not None
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert hb.type == M.MAV_TYPE_FIXED_WING and hb.autopilot == M.MAV_AUTOPILOT_GENERIC
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert hb.system_status == M.MAV_STATE_ACTIVE and hb.mavlink_version == 3
    finally:
        c.close()


def test_parameter_protocol(vehicle):
    c = gcs(vehicle)
    try:
        c.mav.param_request_list_send(1, 1)
        values = {}
        deadline = time.monotonic() + 2
        while len(values) < 3 and time.monotonic() < deadline:
            vehicle.update(0.0, 0.005)
            for m in drain(c, 0.02):
                if m.get_type() == "PARAM_VALUE":
                    values[m.param_index] = m
        assert sorted(values) == [0, 1, 2]
        assert all(m.param_count == 3 for m in values.values())
        assert values[0].param_id == "TRIM_ARSPD" and values[0].param_value == 10.0
        assert values[0].param_type == M.MAV_PARAM_TYPE_REAL32
        assert values[1].param_type == M.MAV_PARAM_TYPE_INT32

        c.mav.param_request_read_send(1, 1, b"SYSID_THISMAV", -1)
        m = pump(vehicle, c, "PARAM_VALUE")
        assert (m.param_id, m.param_index, m.param_value) == ("SYSID_THISMAV", 2, 1.0)
        c.mav.param_request_read_send(1, 1, b"", 1)
        m = pump(vehicle, c, "PARAM_VALUE")
        assert m.param_id == "HB_MODE"

        # in range: accepted, echoed, takes effect
        c.mav.param_set_send(1, 1, b"TRIM_ARSPD", 12.5, M.MAV_PARAM_TYPE_REAL32)
        m = pump(vehicle, c, "PARAM_VALUE")
        assert m.param_value == 12.5 and vehicle.effects == {"TRIM_ARSPD": 12.5}
        # out of range: rejected, the unchanged value is echoed
        c.mav.param_set_send(1, 1, b"TRIM_ARSPD", 99.0, M.MAV_PARAM_TYPE_REAL32)
        m = pump(vehicle, c, "PARAM_VALUE")
        assert m.param_value == 12.5 and vehicle.params["TRIM_ARSPD"] == 12.5
        # an integer parameter whose effect is visible on the wire
        c.mav.param_set_send(1, 1, b"HB_MODE", 7.0, M.MAV_PARAM_TYPE_INT32)
        assert pump(vehicle, c, "PARAM_VALUE").param_value == 7.0
        vehicle.plant.time_s = 5.0
        hb = pump(vehicle, c, "HEARTBEAT", cond=lambda h: h.custom_mode == 7)
        assert hb is not None
    finally:
        c.close()


def test_mission_protocol(vehicle):
    c = gcs(vehicle)
    try:
        c.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
        m = pump(vehicle, c, "MISSION_COUNT")
        assert m.count == 0 and m.target_system == 255
        # upload two items: the vehicle must request seq 0 then 1, then ACK
        c.mav.mission_count_send(1, 1, 2, M.MAV_MISSION_TYPE_MISSION)
        for seq in (0, 1):
            req = pump(vehicle, c, "MISSION_REQUEST_INT")
            assert req.seq == seq
            c.mav.mission_item_int_send(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                                        0, 1, 0, 0, 0, 0, 470000000 + seq, 80000000, 100.0 + seq,
                                        M.MAV_MISSION_TYPE_MISSION)
        ack = pump(vehicle, c, "MISSION_ACK")
        assert ack.type == M.MAV_MISSION_ACCEPTED
        c.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
        assert pump(vehicle, c, "MISSION_COUNT").count == 2
        c.mav.mission_request_int_send(1, 1, 1, M.MAV_MISSION_TYPE_MISSION)
        item = pump(vehicle, c, "MISSION_ITEM_INT")
        assert (item.seq, item.x, item.z) == (1, 470000001, 101.0)
        c.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
        assert pump(vehicle, c, "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
        c.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
        assert pump(vehicle, c, "MISSION_COUNT").count == 0
    finally:
        c.close()


def test_commands(vehicle):
    c = gcs(vehicle)
    try:
        c.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                0, 0, 0, 0, 0, 0)
        ack = pump(vehicle, c, "COMMAND_ACK")
        assert (ack.command, ack.result) == (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_RESULT_ACCEPTED)
        ver = pump(vehicle, c, "AUTOPILOT_VERSION")
        assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert ver.flight_sw_version >> 8 == (0 << 16) | (1 << 8) | 0  # hale_sitl 0.1.0

        c.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_VFR_HUD, 0, 0, 0, 0, 0, 0)
        assert pump(vehicle, c, "COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
        assert pump(vehicle, c, "VFR_HUD").groundspeed == pytest.approx(10.0)

        c.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 1, 0, 0, 0, 0, 0, 0)
        assert pump(vehicle, c, "COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
        assert pump(vehicle, c, "AUTOPILOT_VERSION") is not None

        c.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = pump(vehicle, c, "COMMAND_ACK")
        assert (ack.command, ack.result) == (M.MAV_CMD_NAV_TAKEOFF, M.MAV_RESULT_UNSUPPORTED)

        # addressed to another system: no answer
        c.mav.command_long_send(42, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0)
        assert pump(vehicle, c, "COMMAND_ACK", timeout_s=0.3) is None
    finally:
        c.close()


def count_over_sim_span(vehicle, client, t0, span_s, dt=0.01):
    """Drive sim time t0 .. t0+span_s (exclusive) and count by type."""
    counts = {}
    n = int(round(span_s / dt))
    for k in range(n):
        vehicle.update(t0 + k * dt)
        while (m := client.recv_match(blocking=False)) is not None:
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    for m in drain(client, 0.1):
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    return counts


def test_message_interval_and_data_stream(vehicle):
    c = gcs(vehicle)
    try:
        vehicle.update(0.0, 0.2)  # learn the peer
        counts = count_over_sim_span(vehicle, c, 0.0, 10.0)
        assert counts["ATTITUDE"] == pytest.approx(10 * 10, abs=1)  # default 10 Hz
        assert counts["HEARTBEAT"] == pytest.approx(10, abs=1)
        assert counts["SERVO_OUTPUT_RAW"] == pytest.approx(2 * 10, abs=1)

        c.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE,
                                40000, 0, 0, 0, 0, 0)  # 25 Hz
        ack = pump(vehicle, c, "COMMAND_ACK", time_s=10.0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        counts = count_over_sim_span(vehicle, c, 10.0, 10.0)
        assert counts["ATTITUDE"] == pytest.approx(25 * 10, abs=1)

        c.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE,
                                -1, 0, 0, 0, 0, 0)
        pump(vehicle, c, "COMMAND_ACK", time_s=20.0)
        c.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA2, 1, 1)  # VFR_HUD 1 Hz
        c.mav.command_long_send(1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE,
                                0, 0, 0, 0, 0, 0)
        mi = pump(vehicle, c, "MESSAGE_INTERVAL", time_s=20.0)
        assert (mi.message_id, mi.interval_us) == (M.MAVLINK_MSG_ID_ATTITUDE, -1)
        counts = count_over_sim_span(vehicle, c, 21.0, 10.0)
        assert counts.get("ATTITUDE", 0) == 0
        assert counts["VFR_HUD"] == pytest.approx(10, abs=1)

        c.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE,
                                0, 0, 0, 0, 0, 0)  # back to default
        pump(vehicle, c, "COMMAND_ACK", time_s=31.0)
        counts = count_over_sim_span(vehicle, c, 32.0, 10.0)
        assert counts["ATTITUDE"] == pytest.approx(100, abs=1)
    finally:
        c.close()


def test_timesync_uses_sim_time(vehicle):
    c = gcs(vehicle)
    try:
        c.mav.timesync_send(0, 123456789)
        m = pump(vehicle, c, "TIMESYNC", time_s=7.5)
        assert (m.tc1, m.ts1) == (7_500_000_000, 123456789)
    finally:
        c.close()


def test_two_ground_stations_served(vehicle):
    a, b = gcs(vehicle, 255), gcs(vehicle, 254)
    try:
        vehicle.update(0.0, 0.2)
        vehicle.update(0.0, 0.05)
        assert len(vehicle.transport.peers) == 2
        vehicle.update(1.0)
        for c in (a, b):
            assert c.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0) is not None
        b.mav.param_request_read_send(1, 1, b"TRIM_ARSPD", -1)
        assert pump(vehicle, b, "PARAM_VALUE", time_s=1.0).param_id == "TRIM_ARSPD"
        a.mav.param_request_read_send(1, 1, b"HB_MODE", -1)
        assert pump(vehicle, a, "PARAM_VALUE", time_s=1.0, cond=lambda m: m.param_id == "HB_MODE") is not None
    finally:
        a.close()
        b.close()


def packet(msg, sysid=255):
    buf = io.BytesIO()
    M.MAVLink(buf, srcSystem=sysid, srcComponent=190).send(msg)
    return buf.getvalue()


def bad_datagrams():
    good = packet(M.MAVLink_param_request_read_message(1, 1, b"TRIM_ARSPD", -1))
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    flipped_payload = bytearray(good)
    flipped_payload[12] ^= 0x01
    truncated = good[:-4]
    garbage = b"\x00\x01hello world"
    return good, [bad_crc, bytes(flipped_payload), truncated, garbage, b"", b"\xfd"]


def test_bad_datagrams_dropped_and_counted(vehicle):
    good, bad = bad_datagrams()
    c = gcs(vehicle)
    port = vehicle.transport.local_address[1]
    # a second station that writes raw datagrams; replies come back to it
    raw = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250, dialect="common")
    try:
        pump(vehicle, c, "HEARTBEAT")
        before = vehicle.transport.counters.received
        for d in bad:
            raw.write(d)
        time.sleep(0.05)
        vehicle.update(1.0, 0.1)
        counters = vehicle.transport.counters
        assert counters.dropped_bad_crc == 2  # CRC byte and a payload bit flipped
        assert counters.dropped_malformed == 3  # truncated, garbage, lone magic byte
        assert counters.received == before
        # a truncated packet followed by a good one in the same datagram: the
        # truncated one reads as a bad-CRC frame, the good one is recovered
        raw.write(bad[2] + good)
        m = pump(vehicle, raw, "PARAM_VALUE", time_s=1.0)
        assert m is not None and counters.dropped_bad_crc == 3 and counters.received == before + 1
        assert counters.dropped_malformed == 3
        raw.write(good)
        m = pump(vehicle, raw, "PARAM_VALUE", time_s=1.0)
        assert m is not None and m.param_id == "TRIM_ARSPD"
    finally:
        raw.close()
        c.close()


def test_tlog_records_both_directions(vehicle):
    c = gcs(vehicle)
    try:
        c.mav.param_request_read_send(1, 1, b"TRIM_ARSPD", -1)
        assert pump(vehicle, c, "PARAM_VALUE", time_s=3.0) is not None
    finally:
        c.close()
    vehicle.transport.tlog.close()
    log = mavutil.mavlink_connection(str(vehicle.tlog_path), dialect="common")
    seen = set()
    stamps = []
    for _ in range(10000):
        m = log.recv_match()
        if m is None:
            break
        seen.add((m.get_srcSystem(), m.get_type()))
        stamps.append(m._timestamp)
    assert (255, "HEARTBEAT") in seen and (255, "PARAM_REQUEST_READ") in seen
    assert (1, "HEARTBEAT") in seen and (1, "PARAM_VALUE") in seen
    assert min(stamps) >= 0.0 and max(stamps) <= 3.0  # simulation time
    out = subprocess.run([sys.executable, os.path.join(os.path.dirname(sys.executable), "mavlogdump.py"),
                          "--types", "PARAM_VALUE", str(vehicle.tlog_path)],
                         capture_output=True, text=True, timeout=30)
    assert "TRIM_ARSPD" in out.stdout


def test_nonsense_values_answered_not_raised(vehicle):
    c = gcs(vehicle)
    try:
        nan = float("nan")
        c.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, nan, 0, 0, 0, 0, 0, 0)
        assert pump(vehicle, c, "COMMAND_ACK").result == M.MAV_RESULT_DENIED
        c.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE, nan,
                                0, 0, 0, 0, 0)
        assert pump(vehicle, c, "COMMAND_ACK").result == M.MAV_RESULT_DENIED
        c.mav.param_set_send(1, 1, b"TRIM_ARSPD", nan, M.MAV_PARAM_TYPE_REAL32)
        assert pump(vehicle, c, "PARAM_VALUE").param_value == 10.0  # unchanged
        c.mav.param_set_send(1, 1, b"HB_MODE", 2.5, M.MAV_PARAM_TYPE_INT32)
        assert pump(vehicle, c, "PARAM_VALUE").param_value == 0.0  # not an integer
        c.mav.mission_request_int_send(1, 1, 5, M.MAV_MISSION_TYPE_MISSION)
        assert pump(vehicle, c, "MISSION_ACK").type == M.MAV_MISSION_INVALID_SEQUENCE
    finally:
        c.close()
