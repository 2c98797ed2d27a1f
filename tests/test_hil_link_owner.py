"""The HIL link belongs to one autopilot.

The plant locks onto the first system that sends an autopilot's HEARTBEAT
(autopilot type not INVALID, vehicle type not GCS) or onto ``--hil-sysid``;
actuator messages and commands of any other system id never reach the
actuators and are counted.  End to end: ``hale-sitl plant`` flies a PX4-like
client while a second system on another socket sends HIL_ACTUATOR_CONTROLS
of +-1e30 (stamped to pair with each HIL_SENSOR), SERVO_OUTPUT_RAW and
COMMAND_LONG; the truth log's command columns hold the autopilot's values.
"""

import json
import multiprocessing
import os
import subprocess
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from hale_sitl.mavlink import HilLink  # noqa: E402
from hale_sitl.runtime.recorder import read_truth  # noqa: E402
from hale_sitl.records import ImuSample  # noqa: E402
from tests.test_hil_loop import px4_client  # noqa: E402
from tests.test_hil_loop_cli import wait_for_file  # noqa: E402

HUGE = [1e30, -1e30] * 8


def connect(link, sysid):
    return mavutil.mavlink_connection(f"udpout:127.0.0.1:{link.transport.local_address[1]}", source_system=sysid,
                                      source_component=1, dialect="common")


def pump(link, pred, timeout_s=3.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not pred():
        link.poll(0.01)
    return pred()


def actuators(conn, value, time_usec=1000):
    conn.mav.hil_actuator_controls_send(time_usec, [value] + [0.0] * 15, 0, 1)


def test_lock_onto_the_first_autopilot_heartbeat_and_drop_the_others():
    link = HilLink("udpin:127.0.0.1:0")
    gcs, ap, other = connect(link, 255), connect(link, 1), connect(link, 42)
    try:
        # neither a ground station nor a non-autopilot locks the link
        gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
        other.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
        pump(link, lambda: len(link.transport.peers) == 2)
        assert link.autopilot_sysid is None and link.autopilot_heartbeat is None
        # before a lock, actuator messages are taken from anyone (as before)
        actuators(other, 0.75)
        assert pump(link, lambda: link.latest is not None and link.latest.controls[0] == 0.75)
        ap.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE)
        assert pump(link, lambda: link.autopilot_sysid == 1)
        assert link.autopilot_peer is not None and link.autopilot_peer[1] == ap.port.getsockname()[1]
        # the other system cannot take the lock over, nor drive the actuators, nor command the link
        other.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE)
        other.mav.hil_actuator_controls_send(1000, HUGE, 0, 1)
        other.mav.servo_output_raw_send(1000, 0, *([2000] * 16))
        other.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                    M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 1000, 0, 0, 0, 0, 0)
        assert pump(link, lambda: link.stats.foreign_dropped == 3)
        assert link.autopilot_sysid == 1 and link.autopilot_heartbeat.get_srcSystem() == 1
        assert link.latest.controls[0] == 0.75 and link.stats.actuators_received == 1
        assert link.streams.interval_us(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION) is None  # still off
        assert other.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2) is None
        # the autopilot still does
        actuators(ap, 0.25)
        assert pump(link, lambda: link.latest.controls[0] == 0.25)
        assert link.stats.foreign_dropped == 3
    finally:
        for c in (gcs, ap, other):
            c.close()
        link.close()


def test_a_given_sysid_is_locked_from_the_start():
    link = HilLink("udpin:127.0.0.1:0", autopilot_sysid=5)
    first, ap = connect(link, 1), connect(link, 5)
    try:
        first.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE)
        actuators(first, 0.5)
        assert pump(link, lambda: link.stats.foreign_dropped == 1)
        assert link.latest is None and link.autopilot_sysid == 5 and link.autopilot_heartbeat is None
        actuators(ap, 0.125)  # accepted before its HEARTBEAT
        assert pump(link, lambda: link.latest is not None)
        assert link.latest.controls[0] == 0.125
    finally:
        first.close()
        ap.close()
        link.close()
    for bad in (0, 256, 1.5):
        try:
            HilLink("udpin:127.0.0.1:0", autopilot_sysid=bad)
        except ValueError as e:
            assert "1..255" in str(e)
        else:
            raise AssertionError(f"autopilot_sysid={bad} accepted")


def test_a_restarted_autopilot_with_the_same_sysid_is_accepted_at_its_new_address():
    link = HilLink("udpin:127.0.0.1:0")
    old = connect(link, 1)
    try:
        old.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_GENERIC, 0, 0, M.MAV_STATE_ACTIVE)
        assert pump(link, lambda: link.autopilot_sysid == 1)
        old_peer = link.autopilot_peer
    finally:
        old.close()
    new = connect(link, 1)
    try:
        actuators(new, 0.375)  # a fresh autopilot may answer before its first HEARTBEAT
        assert pump(link, lambda: link.latest is not None and link.latest.controls[0] == 0.375)
        new.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_GENERIC, 0, 0, M.MAV_STATE_ACTIVE)
        assert pump(link, lambda: link.autopilot_peer != old_peer)
        assert link.autopilot_peer[1] == new.port.getsockname()[1] and link.stats.foreign_dropped == 0
        # the plant's messages reach it
        link.send_sensors(1.0, ImuSample(time_s=1.0))
        assert new.recv_match(type="HIL_SENSOR", blocking=True, timeout=2.0) is not None
    finally:
        new.close()
        link.close()


def foreign_client(url, max_wall_s=60.0):
    """Another system (id 42): says it is a ground station, then, once the
    plant is past 0.2 s (the autopilot has locked the link), answers every
    HIL_SENSOR with +-1e30 in lockstep, SERVO_OUTPUT_RAW at full PWM and a
    rate command."""
    c = mavutil.mavlink_connection(url, source_system=42, source_component=1, dialect="common")
    c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
    deadline = time.monotonic() + max_wall_s
    idle_since = time.monotonic()
    while time.monotonic() < deadline and time.monotonic() - idle_since < 3.0:
        m = c.recv_match(type="HIL_SENSOR", blocking=True, timeout=0.1)
        if m is None:
            continue
        idle_since = time.monotonic()
        if m.time_usec < 200_000:
            continue
        c.mav.hil_actuator_controls_send(m.time_usec, HUGE, M.MAV_MODE_FLAG_SAFETY_ARMED, 1)
        c.mav.servo_output_raw_send(m.time_usec % (1 << 32), 0, *([2000] * 16))
        c.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 350, -1, 0, 0, 0, 0, 0)
    c.close()


def test_cli_drops_a_foreign_system_and_reports_it(tmp_path):
    log = tmp_path / "run"
    ready = tmp_path / "ready.json"
    cli = subprocess.Popen([sys.executable, "-m", "hale_sitl.cli", "plant", "--hil", "udpin:127.0.0.1:0",
                            "--duration", "2", "--log-dir", str(log), "--no-noise", "--connect-timeout", "40",
                            "--ready-file", str(ready)], stderr=subprocess.PIPE, text=True)
    info = wait_for_file(ready, cli)
    url = f"udpout:127.0.0.1:{info['hil'].split(':')[2]}"
    trim = [0.3, 0.3, 0.3, 0.3, 0.0, -0.3, 0.0]
    ctx = multiprocessing.get_context("fork")
    ap = ctx.Process(target=px4_client, args=(url, str(tmp_path / "client.npz"), trim, 2.0))
    foreign = ctx.Process(target=foreign_client, args=(url,))
    ap.start()
    foreign.start()
    try:
        _, err = cli.communicate(timeout=120)
    finally:
        for proc in (ap, foreign):
            proc.join(timeout=20)
            if proc.is_alive():
                proc.terminate()
    assert cli.returncode == 0, err
    summary = json.loads(err.strip().splitlines()[-1])
    assert summary["hil_autopilot_sysid"] == 1
    # three per answered period from 0.2 s on (some may be late after the plant ended)
    assert summary["hil_foreign_dropped"] >= 3 * 100, summary
    assert summary["clamped_out_of_range"] == 0 and summary["lockstep_timeouts"] == 0
    truth = read_truth(log)
    t, command = truth["t"], truth["command"]
    flying = t > 0.01
    np.testing.assert_array_equal(command[flying], np.tile(np.float32(trim), (flying.sum(), 1)))
    assert np.all(np.abs(command) <= 1.0)
    rec = dict(np.load(tmp_path / "client.npz"))
    assert len(rec["elastic"]) > 0.8 * 2.0 * 50  # the foreign "ELASTIC off" command was not obeyed


def test_a_late_answer_during_a_flood_is_reported_as_a_flood_not_a_silence():
    """The loop names what it sees: a quiet link whose autopilot does not answer is 'autopilot silent';
    a link swamped by other traffic (garbage from another socket) while the answer is late is 'HIL
    link flooded' with the count, the autopilot being still there."""
    import socket

    from hale_sitl.runtime.loop import RunLoop
    from hale_sitl.runtime.plant import PlantConfig, make_plant

    plant = make_plant(PlantConfig())
    link = HilLink("udpin:127.0.0.1:0")
    try:
        loop = RunLoop(plant, "batch", hil=link, notice=lambda line: None)
        before = loop._link_traffic()
        pump(link, lambda: False, timeout_s=0.2)
        assert loop._silence_words(before, 0.2) == "autopilot silent"
        before = loop._link_traffic()
        rng = np.random.default_rng(3)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        addr = ("127.0.0.1", link.transport.local_address[1])
        for _ in range(2000):
            s.sendto(bytes(rng.integers(0, 256, 64, dtype=np.uint8)), addr)
        s.close()
        last = -1
        for _ in range(200):  # drain until nothing more arrives
            link.poll(0.02)
            now = loop._link_traffic()
            if now == last:
                break
            last = now
        words = loop._silence_words(before, 0.2)
        assert words.startswith("HIL link flooded"), words
        assert loop._link_traffic() - before >= 1000
    finally:
        link.close()
