"""The plant's lockstep loop against a PX4-like pymavlink client on loopback.

The client runs in its own process (as PX4 would): it connects as a TCP
client (PX4's simulator default; the plant is the server) or over UDP,
sends HEARTBEAT, asks for HIL_STATE_QUATERNION at 200 Hz with
MAV_CMD_SET_MESSAGE_INTERVAL and answers each HIL_SENSOR with
HIL_ACTUATOR_CONTROLS stamped with that sensor's time_usec, lockstep flag
set.  Everything it receives is saved and checked against the plant's truth
log with conversions written out here (WGS-84 through ECEF, ISA from
ambiance, finite differences of the logged position).  Further clients: one
that changes the ELASTIC rate, two successive autopilots (the first killed)
and one that goes silent in real time.
"""

import math
import multiprocessing
import os
import re
import signal
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from ambiance import Atmosphere  # noqa: E402

from hale_sitl.mavlink.hil import HilLink  # noqa: E402
from hale_sitl.mavlink.tlog import TlogWriter  # noqa: E402
from hale_sitl.runtime.loop import RunLoop  # noqa: E402
from hale_sitl.runtime.plant import PlantConfig, make_plant  # noqa: E402
from hale_sitl.runtime.recorder import read_truth  # noqa: E402
from hale_sitl.sensors.models import SensorConfig  # noqa: E402

SHARED = pytest.mark.xdist_group("hil_loop_flight")
"""The tests of the 60 s lockstep flight (``flight``, a module fixture) run on one xdist worker
(``--dist loadgroup``): split, it would be flown once in each worker.  The other tests go to either."""

G = 9.80665
DT = 0.004
FLIGHT_S = 60.0
MAV_CMD_SET_MESSAGE_INTERVAL, MAV_RESULT_ACCEPTED = 511, 0  # MAVLink common.xml
EPOCH_S = 1.7e9  # tlog stamps = simulation time + this (a date in 2023)
ORDER_CODES = {"HIL_GPS": 1, "HIL_STATE_QUATERNION": 2, "DEBUG_FLOAT_ARRAY": 3, "WINGSENS": 4, "HIL_SENSOR": 5}
"""Order of a period's messages; DEBUG_FLOAT_ARRAY is the ELASTIC one, WINGSENS the wing sensors'."""


# ------------------------------------------------------------------ client
def px4_client(url, out_path, trim, duration_s, doublet=False, bad_packets=False, max_wall_s=600.0, requests=()):
    """PX4-simulator-like autopilot stand-in (runs in a child process).

    ``max_wall_s`` only bounds a run that keeps going (a silent plant ends it after 3 s): the 60 s
    flight reached only t = 42 s in 120 s of wall time at load ~10 on the two shared cores; the client stopped
    there and every test of the flight errored (LinkLostError, 30 s later).

    ``requests``: (t_s, message id, interval us) -- a SET_MESSAGE_INTERVAL sent
    on receiving the HIL_SENSOR of time t_s, before answering it.  Records
    every message of interest, and in ``order`` the (kind code, time_usec) of
    the time-stamped ones in arrival order."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as M

    c = None
    for _ in range(1500):  # the plant's server may not listen yet (30 s)
        try:
            c = mavutil.mavlink_connection(url, source_system=1, source_component=1, dialect="common")
            break
        except OSError:
            time.sleep(0.02)
    c.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE)
    c.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
                            5000, 0, 0, 0, 0, 0)
    raw = getattr(c, "port", None)
    rec = {k: [] for k in ("sensor", "gps", "state", "elastic", "wingsens", "ack", "order")}
    pending = sorted(requests)
    last = 0
    deadline = time.monotonic() + max_wall_s
    idle_since = time.monotonic()
    while time.monotonic() < deadline and time.monotonic() - idle_since < 3.0:
        m = c.recv_match(blocking=True, timeout=0.1)
        if m is None:
            continue
        idle_since = time.monotonic()
        kind = m.get_type()
        if kind == "DEBUG_FLOAT_ARRAY" and m.name.rstrip("\x00") == "WINGSENS":
            kind = "WINGSENS"
        if kind in ORDER_CODES:
            rec["order"].append([ORDER_CODES[kind], m.time_usec])
        if kind == "HIL_SENSOR":
            while pending and m.time_usec >= round(pending[0][0] * 1e6):
                _, msg_id, interval = pending.pop(0)
                c.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval, 0, 0, 0, 0, 0)
            rec["sensor"].append([m.time_usec, m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro, m.xmag, m.ymag,
                                  m.zmag, m.abs_pressure, m.diff_pressure, m.pressure_alt, m.temperature])
            t = m.time_usec * 1e-6
            u = list(trim) + [0.0] * (16 - len(trim))
            if doublet:
                u[4] = 0.3 if 0.4 <= t < 0.8 else (-0.3 if 0.8 <= t < 1.2 else 0.0)
            k = int(round(t / DT))
            if bad_packets and k % 10 == 5:
                good = c.mav.hil_actuator_controls_encode(m.time_usec, u, 0, 1).pack(c.mav)
                bad_crc = bytearray(good)
                bad_crc[-1] ^= 0xFF
                for junk in (bytes(bad_crc), good[: len(good) // 2], b"\x00\x01garbage\xfe\xfd", b"\xfd\x05"):
                    raw.sendto(junk, c.destination_addr)
            c.mav.hil_actuator_controls_send(m.time_usec, u, M.MAV_MODE_FLAG_SAFETY_ARMED, 1)
            if m.time_usec * 1e-6 - last >= 1.0:
                c.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE)
                last = m.time_usec * 1e-6
            if t >= duration_s - DT / 2:
                break
        elif kind == "HIL_GPS":
            rec["gps"].append([m.time_usec, m.lat, m.lon, m.alt, m.vn, m.ve, m.vd, m.vel, m.cog, m.fix_type])
        elif kind == "HIL_STATE_QUATERNION":
            rec["state"].append([m.time_usec, *m.attitude_quaternion, m.rollspeed, m.pitchspeed, m.yawspeed,
                                 m.lat, m.lon, m.alt, m.vx, m.vy, m.vz, m.true_airspeed, m.xacc, m.yacc, m.zacc])
        elif kind == "DEBUG_FLOAT_ARRAY":
            rec["elastic"].append([m.time_usec, *m.data[:10]])
        elif kind == "WINGSENS":
            rec["wingsens"].append([m.time_usec, *m.data[:12]])
        elif kind == "COMMAND_ACK":
            rec["ack"].append([m.command, m.result])
    np.savez(out_path, **{k: np.array(v, dtype=float) for k, v in rec.items()})
    c.close()


def fly(tmp_path, name, fa, duration_s, *, transport="tcpin", noise=False, doublet=False, bad_packets=False, seed=1,
        mode="lockstep", requests=()):
    """One lockstep flight; returns (client record, truth log, plant, hil)."""
    log_dir = tmp_path / name
    plant = make_plant(PlantConfig(sensors=SensorConfig(noise=noise), seed=seed), log_dir=log_dir, fa=fa)
    tlog = TlogWriter(log_dir / "plant-hil.tlog", epoch_s=EPOCH_S)
    hil = HilLink(f"{transport}:127.0.0.1:0", tlog=tlog)
    port = hil.transport.local_address[1]
    url = f"tcp:127.0.0.1:{port}" if transport == "tcpin" else f"udpout:127.0.0.1:{port}"
    out = tmp_path / f"{name}_client.npz"
    proc = multiprocessing.get_context("fork").Process(
        target=px4_client, args=(url, str(out), [float(v) for v in plant.trim_command], duration_s, doublet, bad_packets),
        kwargs=dict(requests=requests))
    proc.start()
    try:
        # lockstep_timeout_s: these flights count messages exactly, and a period sent again is one more
        # HIL_SENSOR; the default 0.5 s of wall time without an answer was reached at load 7 on the two
        # shared cores (15004 sensor messages instead of 15000).  A lost answer still shows: it waits 5 s,
        # then counts a resend.  Sending again is tested in test_fly.py and test_runtime_loop.py.
        loop = RunLoop(plant, mode, hil=hil, connect_timeout_s=20.0, lockstep_timeout_s=5.0, stall_timeout_s=30.0)
        if mode == "realtime":  # start when the autopilot is there, as in lockstep
            loop.wait_for_autopilot()
        stats = loop.run(duration_s)
    finally:
        plant.close()
        proc.join(timeout=30.0)
        if proc.is_alive():
            proc.terminate()
        hil.close()
        tlog.close()
    assert proc.exitcode == 0
    return dict(np.load(out)), read_truth(log_dir), plant, hil, stats


@pytest.fixture(scope="module")
def flight(tmp_path_factory, fa):
    return fly(tmp_path_factory.mktemp("hil"), "flight", fa, FLIGHT_S)


# ------------------------------------------------------- independent checks
A, F = 6378137.0, 1 / 298.257223563
E2 = F * (2 - F)


def ecef(lat_deg, lon_deg, h):
    la, lo = np.radians(lat_deg), np.radians(lon_deg)
    n = A / np.sqrt(1 - E2 * np.sin(la) ** 2)
    return np.array([(n + h) * np.cos(la) * np.cos(lo), (n + h) * np.cos(la) * np.sin(lo), (n * (1 - E2) + h) * np.sin(la)])


def enu_offset(lat0, lon0, h0, lat, lon, h):
    """North and east offset [m] of (lat, lon, h) from the origin, via ECEF."""
    d = ecef(lat, lon, h0) - ecef(lat0, lon0, h0)
    la, lo = math.radians(lat0), math.radians(lon0)
    north = -math.sin(la) * math.cos(lo) * d[0] - math.sin(la) * math.sin(lo) * d[1] + math.cos(la) * d[2]
    east = -math.sin(lo) * d[0] + math.cos(lo) * d[1]
    return north, east


def truth_at(truth, time_usec):
    """Row index of the truth log at a message's time (rows every 2 ms)."""
    i = np.rint(np.asarray(time_usec) * 1e-6 / (truth["t"][1] - truth["t"][0])).astype(int)
    np.testing.assert_allclose(truth["t"][i], np.asarray(time_usec) * 1e-6, atol=1e-9)
    return i


def col(truth, name):
    return truth["x"][:, list(truth["state_names"]).index(name)]


# ------------------------------------------------------------------ tests
@SHARED
def test_flight_holds_trim_for_60_s(flight, fa):
    rec, truth, plant, hil, stats = flight
    assert stats.steps == int(FLIGHT_S / DT) and stats.lockstep_resends == 0
    assert hil.stats.lockstep_timeouts == 0
    x0, x1 = truth["x"][0], truth["x"][-1]
    L = fa.layout
    # stated drift bounds over 60 s with the trim commands held (rounded to
    # float32 on the wire; measured: |dZ| ~ 2e-5 m, |d theta| ~ 3e-8 rad)
    assert np.max(np.abs(col(truth, "Z"))) < 1e-3  # altitude [m]
    assert np.max(np.abs(col(truth, "theta") - x0[L.theta][1])) < 1e-6  # pitch [rad]
    assert np.max(np.abs(truth["x"][:, L.theta][:, [0, 2]])) < 1e-9  # roll, yaw [rad]
    assert np.max(np.abs(truth["x"][:, L.q] - x0[L.q])) < 1e-6  # bending [m]
    assert np.max(np.abs(truth["x"][:, L.xi] - x0[L.xi])) < 1e-6  # torsion [rad]
    # the truth log advances at 500 Hz with the trim speed
    assert truth["t"][-1] == pytest.approx(FLIGHT_S) and len(truth["t"]) == int(FLIGHT_S * 500) + 1
    assert col(truth, "X")[-1] == pytest.approx(50.0 * FLIGHT_S, rel=1e-4)


@SHARED
def test_message_rates_and_times(flight):
    rec = flight[0]
    n = int(FLIGHT_S / DT)
    assert len(rec["sensor"]) == n
    np.testing.assert_array_equal(rec["sensor"][:, 0], np.arange(n) * 4000)  # time_usec = simulation time
    assert len(rec["gps"]) == int(FLIGHT_S * 10)  # 10 Hz
    assert len(rec["state"]) == pytest.approx(FLIGHT_S * 200, rel=0.01)  # 200 Hz as requested
    assert len(rec["elastic"]) == pytest.approx(FLIGHT_S * 50, rel=0.01)
    acks = rec["ack"]
    asked = acks[acks[:, 0] == MAV_CMD_SET_MESSAGE_INTERVAL]
    assert len(asked) >= 1 and np.all(asked[:, 1] == MAV_RESULT_ACCEPTED)  # SET_MESSAGE_INTERVAL accepted


@SHARED
def test_gps_advances_at_flight_speed_and_matches_truth(flight):
    rec, truth, plant = flight[:3]
    o = plant.origin
    g = rec["gps"]
    lat, lon, alt = g[:, 1] * 1e-7, g[:, 2] * 1e-7, g[:, 3] * 1e-3
    i = truth_at(truth, g[:, 0])
    for k in range(0, len(g), 50):
        north, east = enu_offset(o.lat_deg, o.lon_deg, o.alt_m, lat[k], lon[k], o.alt_m)
        assert north == pytest.approx(col(truth, "X")[i[k]], abs=0.03)  # degE7 ~ 1.1 cm
        assert east == pytest.approx(col(truth, "Y")[i[k]], abs=0.03)
    np.testing.assert_allclose(alt, o.alt_m - col(truth, "Z")[i], atol=2e-3)  # mm
    # ground track: 50 m/s north
    north_end, _ = enu_offset(o.lat_deg, o.lon_deg, o.alt_m, lat[-1], lon[-1], o.alt_m)
    assert north_end / (g[-1, 0] * 1e-6) == pytest.approx(50.0, rel=1e-3)
    # velocity [cm/s] against finite differences of the logged position
    t, X = truth["t"], col(truth, "X")
    j = i[1:-1]
    vn_fd = (X[j + 1] - X[j - 1]) / (t[j + 1] - t[j - 1])
    np.testing.assert_allclose(g[1:-1, 4] * 1e-2, vn_fd, atol=0.011)
    np.testing.assert_allclose(g[:, 5:7] * 1e-2, 0.0, atol=0.011)
    assert np.all(g[:, 9] == 3)


@SHARED
def test_air_data_and_imu_units(flight):
    rec, truth, plant = flight[:3]
    s = rec["sensor"][::250]  # one a second
    i = truth_at(truth, s[:, 0])
    alt = plant.origin.alt_m - col(truth, "Z")[i]
    atm = Atmosphere(alt)
    np.testing.assert_allclose(s[:, 10], atm.pressure / 100.0, rtol=2e-6)  # hPa
    np.testing.assert_allclose(s[:, 13], atm.temperature - 273.15, atol=1e-3)  # degC
    np.testing.assert_allclose(s[:, 12], alt, atol=0.05)  # pressure altitude [m]
    # airspeed from the differential pressure vs |dR/dt| (no wind)
    t = truth["t"]
    R = truth["x"][:, :3]
    speed = np.linalg.norm((R[i + 1] - R[i - 1]) / (t[i + 1] - t[i - 1])[:, None], axis=1)
    np.testing.assert_allclose(np.sqrt(2 * s[:, 11] * 100.0 / atm.density), speed, rtol=1e-5)
    # level flight at trim: the IMU reads -g rotated into the pitched body axes
    th = col(truth, "theta")[i]
    np.testing.assert_allclose(s[:, 1], G * np.sin(th), atol=1e-4)
    np.testing.assert_allclose(s[:, 2], 0.0, atol=1e-4)
    np.testing.assert_allclose(s[:, 3], -G * np.cos(th), atol=1e-4)
    np.testing.assert_allclose(s[:, 4:7], 0.0, atol=1e-5)
    # magnetometer: the NED field (0.21, 0, 0.42) G rotated by the pitch
    np.testing.assert_allclose(s[:, 7], 0.21 * np.cos(th) - 0.42 * np.sin(th), atol=1e-6)
    np.testing.assert_allclose(s[:, 9], 0.21 * np.sin(th) + 0.42 * np.cos(th), atol=1e-6)


@SHARED
def test_state_quaternion_and_elastic_match_truth(flight, fa):
    rec, truth = flight[:2]
    q = rec["state"][::100]
    i = truth_at(truth, q[:, 0])
    th = col(truth, "theta")[i]
    np.testing.assert_allclose(q[:, 1], np.cos(th / 2), atol=1e-6)
    np.testing.assert_allclose(q[:, 3], np.sin(th / 2), atol=1e-6)
    np.testing.assert_allclose(q[:, 11:14] * 1e-2, np.c_[50.0 + 0 * th, 0 * th, 0 * th], atol=0.011)  # NED cm/s
    np.testing.assert_allclose(q[:, 14] * 1e-2, 50.0, atol=0.011)  # true airspeed cm/s
    np.testing.assert_allclose(q[:, 15:18] * G / 1000, np.c_[G * np.sin(th), 0 * th, -G * np.cos(th)], atol=0.011)
    e = rec["elastic"][::10]
    i = truth_at(truth, e[:, 0])
    assert np.all(e[:, 1] == 2) and np.all(e[:, 2] == 2)  # mode counts
    l = fa.aircraft.wing.half_length_m
    U = fa.shapes.bending([l])[0]
    L = fa.layout
    np.testing.assert_allclose(e[:, 3], truth["x"][i][:, L.q_r] @ U, rtol=1e-6)  # tip deflection [m]
    np.testing.assert_allclose(e[:, 4], truth["x"][i][:, L.q_l] @ U, rtol=1e-6)
    assert np.all(e[:, 3] < 0)  # lift bends the wing up (z down)
    for c in (7, 8):  # tip accelerometers, body z: -g cos(theta) in steady flight
        np.testing.assert_allclose(e[:, c], -G * np.cos(col(truth, "theta")[i]), atol=2e-3)


def test_lockstep_runs_are_bit_for_bit_deterministic(tmp_path, fa):
    runs = [fly(tmp_path, f"det{k}", fa, 2.0, transport="udpin", noise=True, doublet=True, seed=7) for k in range(2)]
    (r1, t1, *_), (r2, t2, *_) = runs
    assert t1["x"].shape == (1001, fa.layout.n_state)
    assert np.array_equal(t1["x"], t2["x"]) and np.array_equal(t1["u"], t2["u"])
    assert np.array_equal(r1["sensor"], r2["sensor"]) and np.array_equal(r1["gps"], r2["gps"])
    # and the doublet did something: roll rate positive during the positive aileron
    p_ail = t1["u"][:, 4]
    assert p_ail.max() > 0.05 and p_ail.min() < -0.05
    t = t1["t"]
    p = np.array([fa.velocities(x)[fa.layout.V_omega][0] for x in t1["x"]])  # truth roll rate [rad/s]
    assert np.all(p[(t >= 0.6) & (t < 0.8)] > 0) and np.all(p[(t >= 1.1) & (t < 1.3)] < 0)
    # and the autopilot received it: HIL_STATE_QUATERNION rollspeed (float32) against the truth
    st = r1["state"]
    np.testing.assert_allclose(st[:, 5], p[truth_at(t1, st[:, 0])], atol=1e-6)


def test_bad_datagrams_on_the_hil_port_are_dropped_and_counted(tmp_path, fa):
    rec, truth, plant, hil, stats = fly(tmp_path, "bad", fa, 1.0, transport="udpin", bad_packets=True)
    assert stats.steps == 250 and len(rec["sensor"]) == 250
    c = hil.counters
    assert c.dropped_bad_crc >= 25
    assert c.dropped_malformed >= 25
    assert hil.stats.lockstep_timeouts == 0
    assert abs(col(truth, "Z")[-1]) < 0.01  # the garbage never reached the actuators


@SHARED
def test_tlog_records_both_directions(flight):
    from pymavlink import mavutil

    plant = flight[2]
    log = mavutil.mavlink_connection(str(plant.recorder.dir / "plant-hil.tlog"), dialect="common")
    counts, stamps = {}, []
    for _ in range(200000):
        m = log.recv_match()
        if m is None:
            break
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
        if m.get_type() == "HIL_SENSOR":
            stamps.append((m._timestamp, m.time_usec))
    n = int(FLIGHT_S / DT)
    assert counts["HIL_SENSOR"] == n and counts["HIL_ACTUATOR_CONTROLS"] == n  # sent and received
    assert counts["COMMAND_LONG"] == 1 and counts["COMMAND_ACK"] == 1
    # tlog stamps are simulation time + the epoch (a real date for mavlogdump)
    assert all(abs(ts - EPOCH_S - us * 1e-6) < 1e-6 for ts, us in stamps[::500])
    assert time.gmtime(stamps[0][0]).tm_year == 2023


def test_realtime_over_hil_uses_the_newest_command(tmp_path, fa):
    rec, truth, plant, hil, stats = fly(tmp_path, "rt", fa, 2.0, transport="udpin", doublet=True, mode="realtime")
    assert stats.steps == 500 and stats.wall_time_s == pytest.approx(2.0, rel=0.15)
    assert len(rec["sensor"]) >= 490  # the client may stop listening a little early
    ail = truth["command"][:, 4]
    t = truth["t"]
    # the doublet arrives with at most a few steps of delay (no lockstep)
    on = t[np.flatnonzero(np.float32(ail) == np.float32(0.3))]
    assert on.size and 0.4 < on[0] < 0.45 and on[-1] < 0.85
    assert np.any(np.float32(ail[(t > 0.85) & (t < 1.2)]) == np.float32(-0.3))


def periods(rec):
    """Group the time-stamped messages by period: for each HIL_SENSOR, the
    codes of the messages that arrived since the previous HIL_SENSOR, and
    their time_usec."""
    out, codes, stamps = [], [], []
    for code, t_us in rec["order"]:
        if code == ORDER_CODES["HIL_SENSOR"]:
            out.append((int(t_us), codes, stamps))
            codes, stamps = [], []
        else:
            codes.append(int(code))
            stamps.append(int(t_us))
    assert not codes  # nothing of a period arrives after its HIL_SENSOR
    return out


@SHARED
def test_hil_sensor_is_the_last_message_of_its_period(flight):
    rec = flight[0]
    per = periods(rec)
    assert len(per) == int(FLIGHT_S / DT)
    gps, state, ela = ORDER_CODES["HIL_GPS"], ORDER_CODES["HIL_STATE_QUATERNION"], ORDER_CODES["DEBUG_FLOAT_ARRAY"]
    for k, (t_us, codes, stamps) in enumerate(per):
        assert t_us == k * 4000
        assert all(s == t_us for s in stamps), f"period {k}: a message stamped {stamps} before HIL_SENSOR({t_us})"
        # GPS, then ground truth, then the elastic state, then HIL_SENSOR
        assert codes == sorted(codes) and len(set(codes)) == len(codes), f"period {k}: order {codes}"
        assert (gps in codes) == (k % 25 == 0)  # 10 Hz
        assert (ela in codes) == (k % 5 == 0)  # 50 Hz default
        assert ORDER_CODES["WINGSENS"] in codes  # the wing sensors every period
    # 200 Hz ground truth on a 250 Hz period: 4 periods in 5 carry one
    assert sum(state in codes for _, codes, _ in per) == pytest.approx(FLIGHT_S * 200, abs=1)


def test_elastic_rate_is_set_by_the_autopilot(tmp_path, fa):
    # the client asks, on receiving HIL_SENSOR(t) and before answering it:
    # t = 1 s: 250 Hz (one per period), t = 2 s: 1000 Hz (more than the sensor
    # rate: still one per period), t = 3 s: off, t = 4 s: back to the default;
    # and an id the HIL link does not schedule (GLOBAL_POSITION_INT, 33)
    from pymavlink.dialects.v20 import common as M

    reqs = [(0.0, 33, 10000), (1.0, 350, 4000), (2.0, 350, 1000), (3.0, 350, -1), (4.0, 350, 0)]
    rec, truth, plant, hil, stats = fly(tmp_path, "ela", fa, 5.0, transport="udpin", requests=reqs)
    per = periods(rec)
    assert len(per) == 1250
    n_ela = np.array([codes.count(ORDER_CODES["DEBUG_FLOAT_ARRAY"]) for _, codes, _ in per])
    k = np.arange(1250)
    # a request made while answering period k takes effect from period k + 1
    a, b, c, d, e = k <= 250, (k > 250) & (k <= 500), (k > 500) & (k <= 750), (k > 750) & (k <= 1000), k > 1000
    np.testing.assert_array_equal(n_ela[a], (k[a] % 5 == 0).astype(int))  # 50 Hz default
    assert np.all(n_ela[b] == 1) and np.all(n_ela[c] == 1)  # 250 Hz; 1 kHz -> every period, once
    assert np.all(n_ela[d] == 0)  # off
    on = k[e][n_ela[e] == 1]  # default again: every 5th period from the first one
    assert np.all(n_ela[e] <= 1) and on[0] == 1001 and np.all(np.diff(on) == 5)
    acks = [(int(cmd), int(res)) for cmd, res in rec["ack"]]
    assert acks.count((M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_RESULT_ACCEPTED)) == 5  # 4 x 350 + HIL_STATE_QUATERNION
    assert acks.count((M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_RESULT_DENIED)) == 1  # id 33
    # the 250 Hz ELASTIC carries the truth of its own period
    e_rec = rec["elastic"]
    i = truth_at(truth, e_rec[:, 0])
    U = fa.shapes.bending([fa.aircraft.wing.half_length_m])[0]
    np.testing.assert_allclose(e_rec[:, 3], truth["x"][i][:, fa.layout.q_r] @ U, rtol=1e-6)


# -------------------------------------------------- restarted autopilot
def restart_client(url, out_path, command, duration_s, wait_flag=None, die_flag=None, die_at_s=None,
                   stale_first=False, max_wall_s=90.0):
    """Lockstep autopilot stand-in that answers every HIL_SENSOR with ``command``.

    With ``wait_flag``: starts only once that file exists (and 0.6 s later).
    With ``die_at_s``: on the first HIL_SENSOR at or after that time it
    creates ``die_flag`` and SIGKILLs itself without answering.  With
    ``stale_first``: sends a lockstep answer stamped 0 first, as a freshly
    booted autopilot might.
    """
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as M

    deadline = time.monotonic() + max_wall_s
    if wait_flag is not None:
        while not os.path.exists(wait_flag) and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.6)
    c = mavutil.mavlink_connection(url, source_system=1, source_component=1, dialect="common")
    u = list(command) + [0.0] * (16 - len(command))
    if stale_first:
        c.mav.hil_actuator_controls_send(0, [1.0] * 16, 0, 1)
    c.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE)
    seen = []
    idle_since = time.monotonic()
    while time.monotonic() < deadline and time.monotonic() - idle_since < 3.0:
        m = c.recv_match(type="HIL_SENSOR", blocking=True, timeout=0.1)
        if m is None:
            continue
        idle_since = time.monotonic()
        seen.append(m.time_usec)
        if die_at_s is not None and m.time_usec >= round(die_at_s * 1e6):
            np.save(out_path, np.array(seen, dtype=float))
            open(die_flag, "w").close()
            os.kill(os.getpid(), signal.SIGKILL)
        c.mav.hil_actuator_controls_send(m.time_usec, u, M.MAV_MODE_FLAG_SAFETY_ARMED, 1)
        if m.time_usec * 1e-6 >= duration_s - DT / 2:
            break
    np.save(out_path, np.array(seen, dtype=float))
    c.close()


@pytest.mark.parametrize("transport", ["tcpin", "udpin"])
def test_a_restarted_autopilot_closes_the_loop_again(tmp_path, fa, transport):
    plant = make_plant(PlantConfig(sensors=SensorConfig(noise=False)), log_dir=tmp_path / "log", fa=fa)
    hil = HilLink(f"{transport}:127.0.0.1:0")
    port = hil.transport.local_address[1]
    url = f"tcp:127.0.0.1:{port}" if transport == "tcpin" else f"udpout:127.0.0.1:{port}"
    cmd1 = [float(v) for v in plant.trim_command]
    cmd2 = list(cmd1)
    cmd2[5] += 0.01  # the second autopilot's elevator
    flag = str(tmp_path / "first-died")
    ctx = multiprocessing.get_context("fork")
    first = ctx.Process(target=restart_client, args=(url, str(tmp_path / "c1.npy"), cmd1, 2.0),
                        kwargs=dict(die_flag=flag, die_at_s=1.004))
    second = ctx.Process(target=restart_client, args=(url, str(tmp_path / "c2.npy"), cmd2, 2.0),
                         kwargs=dict(wait_flag=flag, stale_first=True))
    notes = []
    first.start()
    second.start()
    try:
        # lockstep_timeout_s 1 s: the first autopilot's death is noticed 1 s after it; 0.3 s was also reached
        # by the live first autopilot when a loaded machine did not run it that long (a silence and a return
        # more in the notes).  The second joins 0.6 s after the death, before the notice, and gets the
        # unanswered period as the silence begins (the plant re-sends at once, then to every peer).
        loop = RunLoop(plant, "lockstep", hil=hil, connect_timeout_s=30.0, lockstep_timeout_s=1.0,
                       stall_timeout_s=30.0, notice=notes.append)
        stats = loop.run(2.0)
    finally:
        plant.close()
        for proc in (first, second):
            proc.join(timeout=30.0)
            if proc.is_alive():
                proc.terminate()
        hil.close()
    assert first.exitcode == -signal.SIGKILL and second.exitcode == 0
    assert stats.steps == 500 and stats.autopilot_silences == 1
    assert len(notes) == 2, notes
    assert notes[0] == "plant: autopilot silent at t = 1.004 s, holding the last command, waiting (lockstep)"
    back = re.fullmatch(r"plant: autopilot back after (\d+\.\d) s wall", notes[1])
    assert back and 0.5 <= float(back.group(1)) < 10.0
    # the second autopilot got the period the first one left unanswered, and went on from there
    seen2 = np.load(tmp_path / "c2.npy")
    assert seen2[0] == 1_004_000 and seen2[-1] == 1_996_000
    assert hil.stats.stale_actuators >= 1  # its stale answer (time_usec 0) was skipped
    truth = read_truth(tmp_path / "log")
    t, c = truth["t"], truth["command"]
    first_rows, second_rows = (t > 0) & (t <= 1.004 + 1e-9), t > 1.004 + 1e-9
    np.testing.assert_array_equal(c[first_rows], np.tile(np.float32(cmd1[:7]), (first_rows.sum(), 1)))
    np.testing.assert_array_equal(c[second_rows], np.tile(np.float32(cmd2[:7]), (second_rows.sum(), 1)))


def silent_client(url, command, talk_s=0.8, silent_s=1.0, max_wall_s=30.0):
    """Real-time autopilot stand-in: answers (no lockstep flag) for ``talk_s``
    of wall time, is silent for ``silent_s`` (still connected), then answers
    again until the plant stops."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as M

    c = mavutil.mavlink_connection(url, source_system=1, source_component=1, dialect="common")
    c.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE)
    u = list(command) + [0.0] * (16 - len(command))
    start = None
    end = time.monotonic() + max_wall_s
    idle_since = time.monotonic()
    while time.monotonic() < end and time.monotonic() - idle_since < 1.0:
        m = c.recv_match(type="HIL_SENSOR", blocking=True, timeout=0.1)
        if m is None:
            continue
        idle_since = time.monotonic()
        start = start or time.monotonic()
        if not talk_s <= time.monotonic() - start < talk_s + silent_s:
            c.mav.hil_actuator_controls_send(m.time_usec, u, M.MAV_MODE_FLAG_SAFETY_ARMED, 0)
    c.close()


def test_realtime_holds_the_trim_while_the_autopilot_is_silent(tmp_path, fa):
    plant = make_plant(PlantConfig(sensors=SensorConfig(noise=False)), log_dir=tmp_path / "log", fa=fa)
    hil = HilLink("udpin:127.0.0.1:0")
    trim = np.array(plant.trim_command)
    cmd = trim.copy()
    cmd[5] += 0.02
    proc = multiprocessing.get_context("fork").Process(
        target=silent_client, args=(f"udpout:127.0.0.1:{hil.transport.local_address[1]}", [float(v) for v in cmd]))
    proc.start()
    notes = []
    try:
        loop = RunLoop(plant, "realtime", hil=hil, link_timeout_s=0.3, connect_timeout_s=20.0, notice=notes.append)
        loop.wait_for_autopilot()
        stats = loop.run(3.0)
    finally:
        plant.close()
        proc.join(timeout=20.0)
        if proc.is_alive():
            proc.terminate()
        hil.close()
    assert stats.autopilot_silences == 1 and len(notes) == 2, notes
    assert re.fullmatch(r"plant: autopilot silent at t = \d+\.\d{3} s \(no actuator message for 0\.3 s wall\), "
                        r"holding the trim command \(real time\)", notes[0])
    assert re.fullmatch(r"plant: autopilot back after \d+\.\d s wall", notes[1])
    truth = read_truth(tmp_path / "log")
    t, c = truth["t"], truth["command"]
    is_cmd = np.all(c == np.float32(cmd), axis=1)
    is_trim = np.all(c == trim, axis=1)
    assert np.all(is_cmd | is_trim)
    # trim, the autopilot's command, the trim again (silence: 1 s minus the 0.3 s
    # the plant waits before it calls the autopilot silent), the command again
    runs = np.flatnonzero(np.diff(is_cmd.astype(int))) + 1
    assert len(runs) == 3, runs
    held = t[runs[2]] - t[runs[1]]
    assert 0.4 < held < 0.95
    assert is_cmd[-1]


def test_get_message_interval_reports_the_hil_rates():
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as M

    hil = HilLink("udpin:127.0.0.1:0", elastic_rate_hz=25.0)
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{hil.transport.local_address[1]}", source_system=1,
                                   dialect="common")
    got, acks = {}, []
    try:
        for mid in (350, 115, 33):
            c.mav.command_long_send(1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, mid, 0, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + 5.0
        while len(acks) < 3 and time.monotonic() < deadline:
            hil.poll(0.02)
            m = c.recv_match(blocking=True, timeout=0.02)
            if m is not None and m.get_type() == "MESSAGE_INTERVAL":
                got[m.message_id] = m.interval_us
            elif m is not None and m.get_type() == "COMMAND_ACK":
                acks.append(m.result)
    finally:
        c.close()
        hil.close()
    assert got == {350: 40000, 115: -1}  # 25 Hz; HIL_STATE_QUATERNION off until asked
    assert acks == [M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED]
