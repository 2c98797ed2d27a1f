"""The vehicle services as real ground stations use them.

Several pymavlink clients on one ``udpin`` port (each with its own rates and
its own replies), the home, protocol-version, ping, status-text and mission
microservices checked against the MAVLink spec, the autopilot's handler
hooks, and MAVSDK (a real ground-station library) when it is installed.
Rates are measured by counting messages over a span of simulation time
driven by the test.  Everything runs on 127.0.0.1 with bounded loops.
"""

import math
import os
import socket
import struct
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402
from pymavlink.generator.mavcrc import x25crc  # noqa: E402

from hale_sitl.mavlink import Parameter, ParameterStore, VehicleServices, VehicleSnapshot, open_link  # noqa: E402
from hale_sitl.mavlink.vehicle import NavOutput  # noqa: E402
from hale_sitl.records import ImuSample, StateTruth  # noqa: E402

from .helpers import wait_until_mavsdk_health  # noqa: E402

LAT, LON, ALT = 47.0, 8.0, 500.0


class Plant:
    """A truth record at the current sim time; extra snapshot fields in ``extra``."""

    def __init__(self):
        self.time_s = 0.0
        self.lat, self.lon, self.alt = LAT, LON, ALT
        self.extra = {}

    def snapshot(self):
        t = StateTruth(time_s=self.time_s, lat_deg=self.lat, lon_deg=self.lon, alt_m=self.alt,
                       vel_ned_m_s=np.array([10.0, 0.0, 0.0]), quat_wxyz=np.array([1.0, 0.0, 0.0, 0.0]),
                       omega_b_rad_s=np.zeros(3), accel_b_m_s2=np.array([0.0, 0.0, -9.80665]),
                       airspeed_true_m_s=10.0, airspeed_indicated_m_s=9.5)
        return VehicleSnapshot(truth=t, **self.extra)


def make_vehicle(url="udpin:127.0.0.1:0", **kwargs):
    plant = Plant()
    params = ParameterStore([
        Parameter("TRIM_ARSPD", 10.0, 5.0, 30.0, description="trim airspeed [m/s]"),
        Parameter("HB_MODE", 1, 0, 10, is_int=True),
    ])
    veh = VehicleServices(open_link(url), params, plant.snapshot, **kwargs)
    veh.plant = plant
    return veh


@pytest.fixture
def vehicle():
    veh = make_vehicle()
    yield veh
    veh.transport.close()


@pytest.fixture
def stations(vehicle):
    """Three ground stations A, B, C (sysids 255, 254, 253), all known to the vehicle."""
    port = vehicle.transport.local_address[1]
    cs = []
    for sysid in (255, 254, 253):
        c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=190,
                                       dialect="common")
        c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        cs.append(c)
    deadline = time.monotonic() + 2.0
    while len(vehicle.transport.peers) < 3 and time.monotonic() < deadline:
        vehicle.update(0.0, 0.02)
    assert len(vehicle.transport.peers) == 3
    yield cs
    for c in cs:
        c.close()


def received(client):
    out = []
    while (m := client.recv_match(blocking=False)) is not None:
        out.append(m)
    return out


def exchange(vehicle, clients, time_s=None, wall_s=0.25):
    """Run the vehicle at a fixed sim time for ``wall_s`` and return what
    each client received (list per client)."""
    got = [[] for _ in clients]
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        vehicle.update(vehicle.plant.time_s if time_s is None else time_s, timeout_s=0.005)
        for i, c in enumerate(clients):
            got[i].extend(received(c))
    return got


def of_type(msgs, kind):
    return [m for m in msgs if m.get_type() == kind]


def latest(vehicle, client, time_s):
    """The last message of each type the client gets at sim time ``time_s``."""
    return {m.get_type(): m for m in exchange(vehicle, [client], time_s=time_s)[0]}


def wait_for(vehicle, client, kind, cond=None, time_s=None, timeout_s=2.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        vehicle.update(vehicle.plant.time_s if time_s is None else time_s, timeout_s=0.005)
        for m in received(client):
            if m.get_type() == kind and (cond is None or cond(m)):
                return m
    return None


def count_over(vehicle, clients, t0, span_s, dt=0.01):
    """Drive sim time t0 .. t0 + span_s (exclusive) in steps dt; counts by type per client."""
    counts = [{} for _ in clients]
    for k in range(int(round(span_s / dt))):
        vehicle.update(t0 + k * dt)
        for i, c in enumerate(clients):
            for m in received(c):
                counts[i][m.get_type()] = counts[i].get(m.get_type(), 0) + 1
    time.sleep(0.05)
    for i, c in enumerate(clients):
        for m in received(c):
            counts[i][m.get_type()] = counts[i].get(m.get_type(), 0) + 1
    return counts


# ----------------------------------------------------------- rates per peer
def test_each_station_gets_its_own_rates(vehicle, stations):
    a, b, c = stations
    a.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE, 20000,
                            0, 0, 0, 0, 0)  # 50 Hz for A
    assert wait_for(vehicle, a, "COMMAND_ACK", time_s=0.0).result == M.MAV_RESULT_ACCEPTED
    b.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_ALL, 4, 1)  # what MAVProxy sends: 4 Hz
    exchange(vehicle, stations, time_s=0.0, wall_s=0.2)
    counts = count_over(vehicle, stations, 1.0, 10.0)
    assert counts[0]["ATTITUDE"] == pytest.approx(50 * 10, abs=1)  # A: its 50 Hz, not B's 4 Hz
    assert counts[1]["ATTITUDE"] == pytest.approx(4 * 10, abs=1)
    assert counts[2]["ATTITUDE"] == pytest.approx(10 * 10, abs=1)  # C asked nothing: default 10 Hz
    # B's ALL request set every grouped stream of B to 4 Hz, nobody else's
    assert counts[1]["VFR_HUD"] == pytest.approx(40, abs=1) and counts[0]["VFR_HUD"] == pytest.approx(40, abs=1)
    assert counts[1]["GLOBAL_POSITION_INT"] == pytest.approx(40, abs=1)
    assert counts[0]["GLOBAL_POSITION_INT"] == pytest.approx(50, abs=1)  # default 5 Hz
    assert counts[2]["SERVO_OUTPUT_RAW"] == pytest.approx(20, abs=1)  # default 2 Hz
    assert counts[1]["SERVO_OUTPUT_RAW"] == pytest.approx(40, abs=1)
    for cnt in counts:
        assert cnt["HEARTBEAT"] == pytest.approx(10, abs=1)

    # GET_MESSAGE_INTERVAL answers each station about its own schedule
    for client, expected in ((a, 20000), (b, 250000), (c, 100000)):
        client.mav.command_long_send(1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE,
                                     0, 0, 0, 0, 0, 0)
        mi = wait_for(vehicle, client, "MESSAGE_INTERVAL", time_s=11.0)
        assert (mi.message_id, mi.interval_us) == (M.MAVLINK_MSG_ID_ATTITUDE, expected)


def test_rates_above_50_hz_are_not_capped(vehicle, stations):
    a = stations[0]
    a.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE, 5000,
                            0, 0, 0, 0, 0)  # 200 Hz
    assert wait_for(vehicle, a, "COMMAND_ACK", time_s=0.0).result == M.MAV_RESULT_ACCEPTED
    counts = count_over(vehicle, [a], 1.0, 2.0, dt=0.0025)  # updates at 400 Hz of sim time
    assert counts[0]["ATTITUDE"] == pytest.approx(200 * 2, abs=1)
    counts = count_over(vehicle, [a], 4.0, 2.0, dt=0.01)  # updates at 100 Hz bound the delivery
    assert counts[0]["ATTITUDE"] == pytest.approx(100 * 2, abs=1)


def test_replies_go_to_the_requester_only(vehicle, stations):
    a, b, _ = stations
    exchange(vehicle, stations, time_s=0.0, wall_s=0.1)  # streams of t = 0 sent; nothing else is due

    def only_b(send, kind, n=1):
        send()
        got_a, got_b = exchange(vehicle, [a, b], time_s=0.0)
        assert len(of_type(got_b, kind)) == n, kind
        assert of_type(got_a, kind) == [], kind
        return of_type(got_b, kind)

    only_b(lambda: b.mav.param_request_read_send(1, 1, b"TRIM_ARSPD", -1), "PARAM_VALUE")
    only_b(lambda: b.mav.param_request_list_send(1, 1), "PARAM_VALUE", n=2)
    only_b(lambda: b.mav.param_set_send(1, 1, b"TRIM_ARSPD", 99.0, M.MAV_PARAM_TYPE_REAL32), "PARAM_VALUE")
    only_b(lambda: b.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                           0, 0, 0, 0, 0, 0), "AUTOPILOT_VERSION")
    only_b(lambda: b.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0), "COMMAND_ACK")
    only_b(lambda: b.mav.timesync_send(0, 42), "TIMESYNC")
    only_b(lambda: b.mav.ping_send(7, 3, 0, 0), "PING")
    only_b(lambda: b.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION), "MISSION_COUNT")
    only_b(lambda: b.mav.command_long_send(1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_VFR_HUD,
                                           0, 0, 0, 0, 0, 0), "MESSAGE_INTERVAL")
    # an accepted PARAM_SET is news for everyone
    b.mav.param_set_send(1, 1, b"TRIM_ARSPD", 12.5, M.MAV_PARAM_TYPE_REAL32)
    got_a, got_b = exchange(vehicle, [a, b], time_s=0.0)
    for got in (got_a, got_b):
        assert [m.param_value for m in of_type(got, "PARAM_VALUE")] == [12.5]


def test_unicast_replies_leave_no_sequence_gaps_at_other_stations(vehicle, stations):
    a, b, _ = stations
    for _ in range(20):
        b.mav.param_request_list_send(1, 1)  # 40 replies to B only
    exchange(vehicle, stations, wall_s=0.3)
    count_over(vehicle, [a, b], 0.0, 3.0)
    assert a.mav_count > 50 and a.mav_loss == 0  # pymavlink counts seq gaps as loss
    assert b.mav_loss == 0


# ------------------------------------------------------------- home position
def test_home_position_on_request_and_after_set_home(vehicle, stations):
    a, b, _ = stations
    a.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
    got_a, = exchange(vehicle, [a], time_s=0.0)
    ack = of_type(got_a, "COMMAND_ACK")[0]
    assert (ack.command, ack.result) == (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_RESULT_ACCEPTED)
    home = of_type(got_a, "HOME_POSITION")[-1]
    assert (home.latitude, home.longitude, home.altitude) == (470000000, 80000000, 500000)  # first snapshot
    a.mav.command_long_send(1, 1, M.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0)
    got = latest(vehicle, a, 0.0)
    assert (got["COMMAND_ACK"].command, got["COMMAND_ACK"].result) == \
        (M.MAV_CMD_GET_HOME_POSITION, M.MAV_RESULT_ACCEPTED)
    assert got["HOME_POSITION"].altitude == 500000

    # DO_SET_HOME with coordinates: acked to A, the new home goes to everyone at once
    a.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 46.5, 7.25, 480.0)
    got_a, got_b = exchange(vehicle, [a, b], time_s=0.0)
    assert of_type(got_a, "COMMAND_ACK")[0].result == M.MAV_RESULT_ACCEPTED and not of_type(got_b, "COMMAND_ACK")
    for got in (got_a, got_b):
        h = of_type(got, "HOME_POSITION")[-1]
        assert (h.latitude, h.longitude, h.altitude) == (465000000, 72500000, 480000)
    assert vehicle.home == (46.5, 7.25, 480.0)
    gpi = wait_for(vehicle, a, "GLOBAL_POSITION_INT", time_s=1.0)
    assert gpi.relative_alt == (500 - 480) * 1000 and gpi.alt == 500 * 1000

    # COMMAND_INT in a relative-altitude frame: z is above the current home
    a.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 0,
                           471234567, 81234567, 20.0)
    assert wait_for(vehicle, a, "COMMAND_ACK", time_s=1.0).result == M.MAV_RESULT_ACCEPTED
    h = wait_for(vehicle, b, "HOME_POSITION", time_s=1.0)
    assert (h.latitude, h.longitude, h.altitude) == (471234567, 81234567, 500000)  # 480 + 20 m
    # param1 = 1: the current position
    vehicle.plant.lat, vehicle.plant.alt = 47.5, 700.0
    a.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_HOME, 0, 1, 0, 0, 0, 0, 0, 0)
    h = wait_for(vehicle, a, "HOME_POSITION", time_s=1.0)
    assert (h.latitude, h.longitude, h.altitude) == (475000000, 80000000, 700000)
    # nonsense is refused and changes nothing
    a.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 95.0, 7.0, 480.0)
    assert wait_for(vehicle, a, "COMMAND_ACK", time_s=1.0).result == M.MAV_RESULT_DENIED
    assert vehicle.home == (47.5, 8.0, 700.0)
    # the API call is a broadcast too
    received(b)
    vehicle.set_home(10.0, 20.0, 30.0)
    h = latest(vehicle, b, 1.0)["HOME_POSITION"]
    assert (h.latitude, h.longitude, h.altitude) == (100000000, 200000000, 30000)


# ------------------------------------------------- PROTOCOL_VERSION (id 300)
def crc_extra_from_spec():
    """CRC_EXTRA of PROTOCOL_VERSION from its field list in minimal.xml
    (name, then each field's type and name, array lengths as a byte)."""
    crc = x25crc()
    crc.accumulate_str("PROTOCOL_VERSION ")
    for ftype, name, n in (("uint16_t", "version", 0), ("uint16_t", "min_version", 0),
                           ("uint16_t", "max_version", 0), ("uint8_t", "spec_version_hash", 8),
                           ("uint8_t", "library_version_hash", 8)):
        crc.accumulate_str(ftype + " ")
        crc.accumulate_str(name + " ")
        if n:
            crc.accumulate([n])
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


def parse_v2_frames(datagram):
    """MAVLink 2 frames in a datagram: (msgid, payload, header+payload bytes, crc)."""
    out, i = [], 0
    while i + 12 <= len(datagram):
        if datagram[i] != 0xFD:
            i += 1
            continue
        n = datagram[i + 1]
        signed = datagram[i + 2] & 0x01
        end = i + 10 + n + 2
        body = datagram[i + 1:i + 10 + n]
        msgid = int.from_bytes(datagram[i + 7:i + 10], "little")
        (crc,) = struct.unpack("<H", datagram[end - 2:end])
        out.append((msgid, datagram[i + 10:i + 10 + n], body, crc))
        i = end + (13 if signed else 0)
    return out


def test_protocol_version_answered(vehicle):
    port = vehicle.transport.local_address[1]
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    raw.settimeout(0.02)
    packer = M.MAVLink(None, srcSystem=255, srcComponent=190)
    try:
        for cmd, p1 in ((M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1), (M.MAV_CMD_REQUEST_MESSAGE, 300)):
            raw.sendto(M.MAVLink_command_long_message(1, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0).pack(packer),
                       ("127.0.0.1", port))
            found, acked = [], False
            deadline = time.monotonic() + 2.0
            while not found and time.monotonic() < deadline:
                vehicle.update(0.0, 0.005)
                try:
                    data = raw.recv(65535)
                except socket.timeout:
                    continue
                for msgid, payload, body, crc in parse_v2_frames(data):
                    if msgid == M.MAVLINK_MSG_ID_COMMAND_ACK:
                        command, result = struct.unpack("<HB", payload[:3].ljust(3, b"\0"))
                        acked |= (command, result) == (cmd, M.MAV_RESULT_ACCEPTED)
                    if msgid == 300:
                        check = x25crc(body)
                        check.accumulate([crc_extra_from_spec()])
                        assert check.crc == crc  # a GCS with the real definition accepts it
                        found.append(struct.unpack("<HHH", payload.ljust(22, b"\0")[:6]))
            assert acked and found == [(200, 100, 200)]
    finally:
        raw.close()


# ---------------------------------------------- AUTOPILOT_VERSION, SYS_STATUS
def test_autopilot_version_advertises_c_cast_and_a_stable_uid(vehicle, stations):
    a = stations[0]
    a.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 1, 0, 0, 0, 0, 0, 0)
    ver = wait_for(vehicle, a, "AUTOPILOT_VERSION", time_s=0.0)
    assert ver.capabilities & 0x20000  # MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST (bit 17)
    assert not ver.capabilities & 0x10  # not BYTEWISE
    assert ver.capabilities & 0x2000  # MAVLINK2
    assert ver.uid != 0
    # the integer parameter on the wire is the value cast to float, as advertised
    a.mav.param_request_read_send(1, 1, b"HB_MODE", -1)
    pv = wait_for(vehicle, a, "PARAM_VALUE", time_s=0.0)
    assert (pv.param_type, pv.param_value) == (M.MAV_PARAM_TYPE_INT32, 1.0)
    same = make_vehicle(vehicle_name="hale-sitl")
    other = make_vehicle(vehicle_name="hale-sitl-2")
    try:
        assert same.autopilot_version().uid == ver.uid  # stable: the name decides
        assert other.autopilot_version().uid not in (0, ver.uid)
    finally:
        same.transport.close()
        other.transport.close()


SENSOR_BITS = 0x1 | 0x2 | 0x4 | 0x8 | 0x10 | 0x20 | 0x200000  # gyro accel mag baro pitot GPS AHRS
PREARM = 0x10000000
BATTERY = 0x2000000
RC_RECEIVER = 0x10000


def test_sys_status_battery_unknown_sensors_prearm_rc(vehicle, stations):
    a = stations[0]
    exchange(vehicle, [a], time_s=0.0)
    vehicle.plant.extra = dict(prearm_ok=False)
    st = latest(vehicle, a, 1.0)["SYS_STATUS"]
    assert (st.voltage_battery, st.current_battery, st.battery_remaining) == (65535, -1, -1)  # unknown
    assert st.onboard_control_sensors_present & SENSOR_BITS == SENSOR_BITS
    assert st.onboard_control_sensors_health & SENSOR_BITS == SENSOR_BITS
    assert st.onboard_control_sensors_enabled & SENSOR_BITS == SENSOR_BITS
    assert not st.onboard_control_sensors_present & (BATTERY | RC_RECEIVER)
    assert st.onboard_control_sensors_present & PREARM and st.onboard_control_sensors_enabled & PREARM
    assert not st.onboard_control_sensors_health & PREARM  # not armable

    vehicle.plant.extra = dict(prearm_ok=True, battery_voltage_v=25.2, battery_current_a=3.5,
                               battery_remaining_pct=80)
    a.mav.manual_control_send(1, 0, 0, 500, 0, 0)
    time.sleep(0.05)
    st = latest(vehicle, a, 2.0)["SYS_STATUS"]
    assert (st.voltage_battery, st.current_battery, st.battery_remaining) == (25200, 350, 80)
    assert st.onboard_control_sensors_health & (PREARM | BATTERY | RC_RECEIVER) == PREARM | BATTERY | RC_RECEIVER
    st = latest(vehicle, a, 4.0)["SYS_STATUS"]  # 2 s without manual input
    assert st.onboard_control_sensors_present & RC_RECEIVER and not st.onboard_control_sensors_health & RC_RECEIVER


# --------------------------------------------------------- the new streams
def test_new_streams_rates_and_contents(vehicle, stations):
    a = stations[0]
    vehicle.epoch_s = 1.7e9
    imu = ImuSample(time_s=0.0, abs_pressure_pa=95000.0, diff_pressure_pa=61.25, pressure_alt_m=540.0,
                    temperature_c=11.75)
    nav = NavOutput(nav_roll_rad=0.1, nav_pitch_rad=-0.05, nav_bearing_rad=-math.pi / 2,
                    target_bearing_rad=math.radians(45.4), wp_dist_m=1234.4, alt_error_m=-2.5,
                    aspd_error_m_s=0.75, xtrack_error_m=12.0)
    vehicle.plant.extra = dict(imu=imu, nav=nav, mission_seq=2, landed_state=M.MAV_LANDED_STATE_ON_GROUND,
                               named_values=(("TIPDEF", -1.5), ("TWIST_R", 0.02)), custom_mode=10,
                               system_status=M.MAV_STATE_CRITICAL)
    counts, = count_over(vehicle, [a], 0.0, 10.0)
    assert counts["EXTENDED_SYS_STATE"] == pytest.approx(10, abs=1)
    assert counts["HOME_POSITION"] == pytest.approx(5, abs=1)
    assert counts["NAV_CONTROLLER_OUTPUT"] == pytest.approx(20, abs=1)
    assert counts["MISSION_CURRENT"] == pytest.approx(10, abs=1)
    assert counts["SYSTEM_TIME"] == pytest.approx(10, abs=1)
    assert counts["ALTITUDE"] == pytest.approx(20, abs=1)
    assert counts["SCALED_PRESSURE"] == pytest.approx(20, abs=1)
    assert counts["NAMED_VALUE_FLOAT"] == pytest.approx(2 * 20, abs=2)  # two pairs each time
    assert counts.get("HIGHRES_IMU", 0) == 0  # off by default

    vehicle.plant.time_s = 12.0
    got = latest(vehicle, a, 12.0)
    ess, hb, st = got["EXTENDED_SYS_STATE"], got["HEARTBEAT"], got["SYSTEM_TIME"]
    assert (ess.vtol_state, ess.landed_state) == (M.MAV_VTOL_STATE_UNDEFINED, M.MAV_LANDED_STATE_ON_GROUND)
    assert (hb.custom_mode, hb.system_status) == (10, M.MAV_STATE_CRITICAL)
    assert st.time_unix_usec == 1_700_000_012_000_000 and st.time_boot_ms == 12000
    sp, al, nco, mc = got["SCALED_PRESSURE"], got["ALTITUDE"], got["NAV_CONTROLLER_OUTPUT"], got["MISSION_CURRENT"]
    assert sp.press_abs == pytest.approx(950.0) and sp.press_diff == pytest.approx(0.6125)
    assert sp.temperature == 1175  # cdegC
    assert (al.altitude_amsl, al.altitude_relative, al.altitude_monotonic) == pytest.approx((500.0, 0.0, 540.0))
    assert al.altitude_terrain < -1000  # unknown
    assert nco.nav_roll == pytest.approx(5.729578, rel=1e-5) and nco.nav_pitch == pytest.approx(-2.864789, rel=1e-5)
    assert (nco.nav_bearing, nco.target_bearing, nco.wp_dist) == (270, 45, 1234)
    assert (nco.alt_error, nco.aspd_error, nco.xtrack_error) == (-2.5, 0.75, 12.0)
    assert (mc.seq, mc.total, mc.mission_state) == (2, 65535, M.MISSION_STATE_NO_MISSION)  # no mission stored
    nv = [m for m in exchange(vehicle, [a], time_s=16.0)[0] if m.get_type() == "NAMED_VALUE_FLOAT"]
    assert {(m.name, round(m.value, 6)) for m in nv} == {("TIPDEF", -1.5), ("TWIST_R", 0.02)}

    # HIGHRES_IMU can be switched on; it carries the IMU sample
    a.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_HIGHRES_IMU, 100000,
                            0, 0, 0, 0, 0)
    hi = wait_for(vehicle, a, "HIGHRES_IMU", time_s=17.0)
    assert (hi.zacc, hi.abs_pressure, hi.diff_pressure, hi.pressure_alt, hi.temperature) == \
        pytest.approx((-9.80665, 950.0, 0.6125, 540.0, 11.75))

    # without an IMU sample or nav output those streams are skipped
    vehicle.plant.extra = {}
    counts, = count_over(vehicle, [a], 20.0, 4.0)
    assert "SCALED_PRESSURE" not in counts and "NAV_CONTROLLER_OUTPUT" not in counts and "HIGHRES_IMU" not in counts
    assert counts["ALTITUDE"] == pytest.approx(8, abs=1)


def test_ping_answered_per_ping_protocol(vehicle, stations):
    a = stations[0]
    a.mav.ping_send(123456789, 77, 0, 0)  # request to everyone
    p = wait_for(vehicle, a, "PING", time_s=0.0)
    assert (p.time_usec, p.seq, p.target_system, p.target_component) == (123456789, 77, 255, 190)
    a.mav.ping_send(5, 78, 1, 1)  # a response addressed to us: nothing to answer
    assert wait_for(vehicle, a, "PING", time_s=0.0, timeout_s=0.3) is None


# ------------------------------------------------------------ STATUSTEXT
def reassemble(msgs):
    """Texts per the MAVLink 2 STATUSTEXT rule: id 0 is complete; otherwise
    chunks by chunk_seq until one shorter than 50 characters (NUL-terminated)."""
    texts, parts = [], {}
    for m in msgs:
        if m.id == 0:
            texts.append(m.text)
            continue
        parts.setdefault(m.id, {})[m.chunk_seq] = m.text
        if len(m.text) < 50:
            chunks = parts.pop(m.id)
            texts.append("".join(chunks[k] for k in range(len(chunks))))
    return texts


def test_statustext_to_everyone_with_chunking(vehicle, stations):
    a, b, _ = stations
    short = "Mode AUTO"
    long120 = "".join(chr(ord("a") + k % 26) for k in range(120))
    long100 = "".join(chr(ord("A") + k % 26) for k in range(100))
    vehicle.statustext(short, M.MAV_SEVERITY_WARNING)
    vehicle.statustext(long120)
    vehicle.statustext(long100, M.MAV_SEVERITY_CRITICAL)
    got_a, got_b = exchange(vehicle, [a, b], time_s=0.0)
    for got in (got_a, got_b):
        st = of_type(got, "STATUSTEXT")
        assert len(st) == 1 + 3 + 3  # 120 = 50 + 50 + 20; 100 = 50 + 50 + empty terminator
        assert st[0].id == 0 and st[0].severity == M.MAV_SEVERITY_WARNING
        assert [m.chunk_seq for m in st[1:4]] == [0, 1, 2] and len({m.id for m in st[1:4]}) == 1
        assert st[1].id != 0 and st[4].id not in (0, st[1].id)
        assert st[6].text == "" and st[6].severity == M.MAV_SEVERITY_CRITICAL
        assert reassemble(st) == [short, long120, long100]


# ------------------------------------------------------------ handler hooks
class Recorder:
    """A fake autopilot: records every hook call, answers as configured."""

    def __init__(self):
        self.calls = []
        self.command_result = M.MAV_RESULT_ACCEPTED
        self.mode_ok = True
        self.current_ok = True

    def command(self, command, params, msg):
        self.calls.append(("command", command, params, msg.frame))
        return None if command == M.MAV_CMD_DO_LAND_START else self.command_result

    def set_mode(self, base_mode, custom_mode):
        self.calls.append(("set_mode", base_mode, custom_mode))
        return self.mode_ok

    def guided_item(self, item, current):
        self.calls.append(("guided_item", item.get_type(), item.x, item.y, item.z, current))
        return M.MAV_MISSION_ACCEPTED

    def manual(self, msg):
        self.calls.append(("manual", msg.get_type()))

    def mission_changed(self, mission_type, items):
        self.calls.append(("mission_changed", mission_type, [(i.seq, i.x) for i in items]))

    def set_current(self, seq):
        self.calls.append(("set_current", seq))
        return self.current_ok


def test_handler_commands_and_modes(vehicle, stations):
    a, b, _ = stations
    rec = vehicle.handler = Recorder()
    a.mav.command_long_send(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, 15.0, 0, 0, 0, 0, 0, 300.0)
    ack = wait_for(vehicle, a, "COMMAND_ACK", time_s=0.0)
    assert (ack.command, ack.result) == (M.MAV_CMD_NAV_TAKEOFF, M.MAV_RESULT_ACCEPTED)
    assert rec.calls[-1] == ("command", M.MAV_CMD_NAV_TAKEOFF, (15.0, 0, 0, 0, 0, 0, 300.0), None)
    a.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                           -1, 1, 0, 0, 473977418, 85455939, 120.0)
    assert wait_for(vehicle, a, "COMMAND_ACK", time_s=0.0).result == M.MAV_RESULT_ACCEPTED
    name, cmd, params, frame = rec.calls[-1]
    assert (cmd, frame) == (M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    assert params[:4] == (-1.0, 1.0, 0.0, 0.0) and params[6] == 120.0
    assert params[4] == pytest.approx(47.3977418, abs=1e-9) and params[5] == pytest.approx(8.5455939, abs=1e-9)
    a.mav.command_long_send(1, 1, M.MAV_CMD_DO_LAND_START, 0, 0, 0, 0, 0, 0, 0, 0)  # handler says None
    assert wait_for(vehicle, a, "COMMAND_ACK", time_s=0.0).result == M.MAV_RESULT_UNSUPPORTED
    rec.command_result = M.MAV_RESULT_TEMPORARILY_REJECTED
    a.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert wait_for(vehicle, a, "COMMAND_ACK", time_s=0.0).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    # services keep their own commands: the handler never sees them
    n = len(rec.calls)
    a.mav.command_long_send(1, 1, M.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0)
    assert wait_for(vehicle, a, "COMMAND_ACK", time_s=0.0).result == M.MAV_RESULT_ACCEPTED
    assert len(rec.calls) == n

    # SET_MODE message: COMMAND_ACK for DO_SET_MODE, as ArduPilot; HEARTBEAT shows the mode
    a.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 12)
    ack = wait_for(vehicle, a, "COMMAND_ACK", time_s=0.0)
    assert (ack.command, ack.result) == (M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED)
    assert rec.calls[-1] == ("set_mode", M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 12)
    received(b)
    assert latest(vehicle, b, 1.0)["HEARTBEAT"].custom_mode == 12
    rec.mode_ok = False
    a.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15,
                            0, 0, 0, 0, 0)
    ack = wait_for(vehicle, a, "COMMAND_ACK", time_s=1.0)
    assert (ack.command, ack.result) == (M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_DENIED)
    assert rec.calls[-1] == ("set_mode", M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15)
    assert latest(vehicle, a, 2.0)["HEARTBEAT"].custom_mode == 12  # unchanged

    # manual input addressed to us goes to the handler, to others not
    a.mav.manual_control_send(1, 100, -100, 500, 0, 0)
    a.mav.manual_control_send(42, 100, -100, 500, 0, 0)
    a.mav.rc_channels_override_send(1, 1, 1500, 1500, 1000, 1500, 0, 0, 0, 0)
    exchange(vehicle, [a], time_s=2.0)
    assert [c for c in rec.calls if c[0] == "manual"] == [("manual", "MANUAL_CONTROL"),
                                                           ("manual", "RC_CHANNELS_OVERRIDE")]


def test_handler_missions_guided_and_current(vehicle, stations):
    a, b, _ = stations
    # without a handler a guided item is refused (and not stored)
    a.mav.mission_item_int_send(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 2, 1,
                                0, 0, 0, 0, 471000000, 81000000, 150.0, M.MAV_MISSION_TYPE_MISSION)
    assert wait_for(vehicle, a, "MISSION_ACK", time_s=0.0).type == M.MAV_MISSION_UNSUPPORTED
    rec = vehicle.handler = Recorder()
    a.mav.mission_item_int_send(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 2, 1,
                                0, 0, 0, 0, 471000000, 81000000, 150.0, M.MAV_MISSION_TYPE_MISSION)
    assert wait_for(vehicle, a, "MISSION_ACK", time_s=0.0).type == M.MAV_MISSION_ACCEPTED
    assert rec.calls[-1] == ("guided_item", "MISSION_ITEM_INT", 471000000, 81000000, 150.0, 2)
    a.mav.mission_item_send(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 3, 1,
                            0, 0, 0, 0, 47.25, 8.5, 200.0, M.MAV_MISSION_TYPE_MISSION)  # float lat/lon
    assert wait_for(vehicle, a, "MISSION_ACK", time_s=0.0).type == M.MAV_MISSION_ACCEPTED
    assert rec.calls[-1] == ("guided_item", "MISSION_ITEM_INT", 472500000, 85000000, 200.0, 3)
    assert vehicle.missions[M.MAV_MISSION_TYPE_MISSION] == []  # guided items are not the mission
    a.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    assert wait_for(vehicle, a, "MISSION_COUNT", time_s=0.0).count == 0

    # an upload, then a clear, are reported
    a.mav.mission_count_send(1, 1, 2, M.MAV_MISSION_TYPE_MISSION)
    for seq in (0, 1):
        assert wait_for(vehicle, a, "MISSION_REQUEST_INT", time_s=0.0).seq == seq
        a.mav.mission_item_int_send(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                                    0, 1, 0, 0, 0, 0, 470000000 + seq, 80000000, 100.0, M.MAV_MISSION_TYPE_MISSION)
    assert wait_for(vehicle, a, "MISSION_ACK", time_s=0.0).type == M.MAV_MISSION_ACCEPTED
    assert rec.calls[-1] == ("mission_changed", M.MAV_MISSION_TYPE_MISSION, [(0, 470000000), (1, 470000001)])
    assert [it.x for it in vehicle.missions[M.MAV_MISSION_TYPE_MISSION]] == [470000000, 470000001]

    # set current: by message and by command; accepted -> MISSION_CURRENT to everyone at once
    a.mav.mission_set_current_send(1, 1, 1)
    got_a, got_b = exchange(vehicle, [a, b], time_s=0.0)
    assert rec.calls[-1] == ("set_current", 1)
    for got in (got_a, got_b):
        mc = of_type(got, "MISSION_CURRENT")[-1]
        assert (mc.seq, mc.total) == (1, 2)
    a.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 0, 0, 0, 0, 0, 0, 0)
    assert wait_for(vehicle, a, "COMMAND_ACK", time_s=0.0).result == M.MAV_RESULT_ACCEPTED
    assert rec.calls[-1] == ("set_current", 0)
    rec.current_ok = False
    a.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MISSION_CURRENT, 0, 7, 0, 0, 0, 0, 0, 0)
    assert wait_for(vehicle, a, "COMMAND_ACK", time_s=0.0).result == M.MAV_RESULT_DENIED

    a.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_ALL)
    assert wait_for(vehicle, a, "MISSION_ACK", time_s=0.0).type == M.MAV_MISSION_ACCEPTED
    cleared = [c for c in rec.calls if c[0] == "mission_changed"][-3:]
    assert sorted(c[1] for c in cleared) == [M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE,
                                             M.MAV_MISSION_TYPE_RALLY]
    assert all(c[2] == [] for c in cleared)
    assert vehicle.missions[M.MAV_MISSION_TYPE_MISSION] == []


def test_mission_progress_sent_to_everyone(vehicle, stations):
    a, b, _ = stations
    vehicle.send_mission_item_reached(4)
    vehicle.mission_current_changed(5)
    got_a, got_b = exchange(vehicle, [a, b], time_s=0.0)
    for got in (got_a, got_b):
        assert [m.seq for m in of_type(got, "MISSION_ITEM_REACHED")] == [4]
        assert of_type(got, "MISSION_CURRENT")[0].seq == 5
    # the stream keeps the last seq while the snapshot has none
    assert wait_for(vehicle, a, "MISSION_CURRENT", time_s=3.0).seq == 5


# --------------------------------------------------- tcpin and udpout links
def test_tcpin_single_peer_rates_and_replies():
    veh = make_vehicle("tcpin:127.0.0.1:0")
    port = veh.transport.local_address[1]
    c = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255, dialect="common")
    try:
        deadline = time.monotonic() + 2
        while not veh.transport.peers and time.monotonic() < deadline:
            veh.update(0.0, 0.02)
        c.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE, 40000,
                                0, 0, 0, 0, 0)
        assert wait_for(veh, c, "COMMAND_ACK", time_s=0.0).result == M.MAV_RESULT_ACCEPTED
        counts, = count_over(veh, [c], 1.0, 4.0)
        assert counts["ATTITUDE"] == pytest.approx(25 * 4, abs=1) and counts["HEARTBEAT"] == pytest.approx(4, abs=1)
        c.mav.param_request_read_send(1, 1, b"TRIM_ARSPD", -1)
        assert wait_for(veh, c, "PARAM_VALUE", time_s=5.0).param_value == 10.0
    finally:
        c.close()
        veh.transport.close()


def test_udpout_single_peer_rates_and_replies():
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, dialect="common")
    port = gcs.port.getsockname()[1]
    veh = make_vehicle(f"udpout:127.0.0.1:{port}")
    try:
        assert wait_for(veh, gcs, "HEARTBEAT", time_s=0.0) is not None  # the vehicle speaks first
        gcs.mav.request_data_stream_send(1, 1, M.MAV_DATA_STREAM_EXTRA1, 2, 1)
        exchange(veh, [gcs], time_s=0.0)
        counts, = count_over(veh, [gcs], 1.0, 5.0)
        assert counts["ATTITUDE"] == pytest.approx(2 * 5, abs=1)
        gcs.mav.ping_send(9, 1, 0, 0)
        assert wait_for(veh, gcs, "PING", time_s=6.0).seq == 1
    finally:
        veh.transport.close()
        gcs.close()


# ------------------------------------------------------------------ MAVSDK
def serve_in_thread(veh, stop, max_s=25.0):
    def run():
        t, deadline = 0.0, time.monotonic() + max_s
        while not stop.is_set() and time.monotonic() < deadline:
            t += 0.01
            veh.plant.time_s = t
            veh.update(t, 0.005)
    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


@pytest.mark.parametrize("autopilot", [M.MAV_AUTOPILOT_GENERIC, M.MAV_AUTOPILOT_ARDUPILOTMEGA])
def test_mavsdk_health_home_and_parameters(autopilot):
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry

    veh = make_vehicle(autopilot=autopilot)
    stop = threading.Event()
    th = serve_in_thread(veh, stop)
    drone = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    try:
        port = veh.transport.local_address[1]
        assert drone.add_any_connection(f"udpout://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
        system = drone.first_autopilot(10.0)
        assert system is not None
        tel = Telemetry(system)
        health = wait_until_mavsdk_health(tel, 10.0)
        assert health.is_home_position_ok and health.is_global_position_ok and health.is_armable
        home = tel.home()
        assert (home.latitude_deg, home.longitude_deg, home.absolute_altitude_m) == \
            pytest.approx((LAT, LON, ALT), abs=1e-3)  # float32 inside MAVSDK
        everything = Param(system).get_all_params()
        floats = {p.name: p.value for p in everything.float_params}
        ints = {p.name: p.value for p in everything.int_params}
        assert floats == {"TRIM_ARSPD": pytest.approx(10.0)}
        if autopilot != M.MAV_AUTOPILOT_ARDUPILOTMEGA and ints.get("HB_MODE") == 1065353216:
            pytest.xfail("MAVSDK 4.1 decodes integer parameters C-cast only for ArduPilot "
                         "(HEARTBEAT.autopilot); it ignores PARAM_ENCODE_C_CAST")
        assert ints == {"HB_MODE": 1}
        Param(system).set_param_int("HB_MODE", 7)
        assert veh.params["HB_MODE"] == 7
    finally:
        stop.set()
        th.join(timeout=5)
        drone.destroy()
        veh.transport.close()
