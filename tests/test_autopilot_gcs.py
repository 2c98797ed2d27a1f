"""The bundled autopilot as a ground station sees it: a pymavlink client on the
autopilot's GCS link (real sockets), the real plant on the HIL link."""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from .helpers import bundled_schedule  # noqa: E402


pytestmark = pytest.mark.xdist_group("autopilot_gcs")
"""One xdist worker runs this module (``--dist loadgroup``): both tests use one flight (``flight``)."""


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("apgcs")
    gains = tmp / "gains.json"
    gains.write_text(json.dumps(bundled_schedule([40.0, 50.0, 60.0], 18000.0)))  # designed once per session
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    gcs_port = s.getsockname()[1]
    s.close()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190,
                                     dialect="common")
    ready = tmp / "ready.json"
    plant = subprocess.Popen(
        [sys.executable, "-m", "hale_sitl.cli", "plant", "--hil", "udpin:127.0.0.1:0", "--lockstep", "--ready-file",
         str(ready), "--log-dir", str(tmp), "--duration", "600", "--stall-timeout", "60", "--no-noise"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not ready.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    port = json.loads(ready.read_text())["hil"].rsplit(":", 1)[1]
    ap = subprocess.Popen(
        [sys.executable, "-m", "autopilot.main", "--hil", f"udpout:127.0.0.1:{port}", "--gains", str(gains),
         "--gcs", f"udpout:127.0.0.1:{gcs_port}", "--log-dir", str(tmp / "ap"), "--pace", "2"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    yield gcs, plant, ap
    for p in (ap, plant):
        if p.poll() is None:
            p.send_signal(signal.SIGCONT)
            p.terminate()
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    gcs.close()


def wait_msg(gcs, kind, cond=lambda m: True, timeout_s=30.0, texts=None):
    """The first ``kind`` message from now on for which ``cond`` holds (AssertionError after
    ``timeout_s``); ``texts``: a list that receives every STATUSTEXT read meanwhile."""
    deadline = time.monotonic() + timeout_s
    want = kind if texts is None else [kind, "STATUSTEXT"]
    while time.monotonic() < deadline:
        m = gcs.recv_match(type=want, blocking=True, timeout=0.2)
        if m is None:
            continue
        if texts is not None and m.get_type() == "STATUSTEXT":
            texts.append(m.text)
        if m.get_type() == kind and cond(m):
            return m
    raise AssertionError(f"no {kind} within {timeout_s} s" + (f" (STATUSTEXT seen: {texts})" if texts else ""))


def wait_text(gcs, needle, texts, timeout_s):
    """A STATUSTEXT holding ``needle``: one already in ``texts`` (read by an earlier wait), or the next."""
    if not any(needle in x for x in texts):
        wait_msg(gcs, "STATUSTEXT", lambda m: needle in m.text, timeout_s=timeout_s, texts=texts)


def command(gcs, cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    gcs.mav.command_long_send(1, 1, cmd, 0, *p)
    return wait_msg(gcs, "COMMAND_ACK", lambda m: m.command == cmd).result


def test_heartbeat_names_the_mode_and_commands_are_acknowledged(flight):
    gcs, _, _ = flight
    wait_msg(gcs, "STATUSTEXT", lambda m: "Autopilot flying" in m.text, timeout_s=90.0)
    hb = wait_msg(gcs, "HEARTBEAT", lambda m: m.get_srcSystem() == 1)
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_GENERIC)
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == M.MAV_STATE_ACTIVE
    assert mavutil.mode_mapping_bynumber(hb.type)[hb.custom_mode] == "CRUISE"
    assert command(gcs, M.MAV_CMD_DO_CHANGE_SPEED, 0, 80.0) == M.MAV_RESULT_DENIED  # beyond the schedule
    assert command(gcs, M.MAV_CMD_DO_CHANGE_SPEED, 0, 55.0) == M.MAV_RESULT_ACCEPTED
    assert command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_FAILED  # in flight, not forced
    assert command(gcs, M.MAV_CMD_MISSION_START) == M.MAV_RESULT_FAILED  # no mission
    assert command(gcs, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3) == M.MAV_RESULT_DENIED
    gcs.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15)  # GUIDED, as pymavlink's set_mode
    assert wait_msg(gcs, "COMMAND_ACK", lambda m: m.command == M.MAV_CMD_DO_SET_MODE).result == M.MAV_RESULT_ACCEPTED
    wait_msg(gcs, "HEARTBEAT", lambda m: m.get_srcSystem() == 1 and m.custom_mode == 15)
    gcs.mav.command_long_send(1, 1, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0, 0)
    wait_msg(gcs, "STATUSTEXT", lambda m: "Mode RTL" in m.text)  # sent before the ack
    wait_msg(gcs, "HEARTBEAT", lambda m: m.get_srcSystem() == 1 and m.custom_mode == 11)
    nv = wait_msg(gcs, "NAMED_VALUE_FLOAT", lambda m: m.name.rstrip("\x00") == "TIPDEF_R")
    assert -3.0 < nv.value < 0.0  # the lift bends the tip up (+ down convention)
    home = wait_msg(gcs, "HOME_POSITION")
    assert home.altitude == pytest.approx(18000e3, abs=5e3)
    nav = wait_msg(gcs, "NAV_CONTROLLER_OUTPUT")
    assert abs(nav.nav_roll) <= 12.0 + 1e-3  # the bank limit [deg]


def test_sensor_silence_is_a_failsafe_and_control_resumes(flight):
    gcs, plant, _ = flight
    # Flying first: NAV_CONTROLLER_OUTPUT comes only once the autopilot has a measurement, so sensor data
    # flowed and can be lost.  (A HEARTBEAT came before the plant's first HIL_SENSOR: when this test was
    # the first of the module to run -- alone on an xdist worker -- the plant was stopped before it ever
    # sent data, and "HIL sensor data lost" never came.)
    wait_msg(gcs, "NAV_CONTROLLER_OUTPUT", timeout_s=90.0)
    # The one-off STATUSTEXTs are kept from here on, whatever the wait that reads them: on a loaded
    # machine the autopilot may call the data lost (and say so) before the test waits for the words;
    # the repeated HEARTBEAT state is what the test waits on.  Control runs (ACTIVE) before the stop.
    texts = []
    wait_msg(gcs, "HEARTBEAT", lambda m: m.get_srcSystem() == 1 and m.system_status == M.MAV_STATE_ACTIVE,
             timeout_s=30.0, texts=texts)
    del texts[:]
    plant.send_signal(signal.SIGSTOP)
    try:
        wait_msg(gcs, "HEARTBEAT", lambda m: m.get_srcSystem() == 1 and m.system_status == M.MAV_STATE_CRITICAL,
                 timeout_s=20.0, texts=texts)
        wait_text(gcs, "HIL sensor data lost", texts, timeout_s=10.0)
    finally:
        plant.send_signal(signal.SIGCONT)
    # no sensor data while the plant is stopped, so no "back" before SIGCONT: the one that comes is this
    texts = []
    wait_msg(gcs, "HEARTBEAT", lambda m: m.get_srcSystem() == 1 and m.system_status == M.MAV_STATE_ACTIVE,
             timeout_s=20.0, texts=texts)
    wait_text(gcs, "HIL sensor data back", texts, timeout_s=10.0)
