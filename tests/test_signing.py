"""MAVLink 2 signing on the GCS link, against real clients on real loopback sockets.

The references are independent of our code: pymavlink's own signing
(``mavutil.setup_signing``, the packer that MAVProxy uses), MAVProxy itself
with ``signing key PASSPHRASE``, and the key definition of MAVProxy's
``mavproxy_signing.passphrase_to_key`` (read from MAVProxy's source).
"""

import hashlib
import json
import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")  # pymavlink clients speak MAVLink 2 (signing needs it)
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from hale_sitl.mavlink import Parameter, ParameterStore, VehicleServices, VehicleSnapshot, open_link  # noqa: E402
from hale_sitl.mavlink.signing import exposure_warning, key_from_file, passphrase_to_key  # noqa: E402
from hale_sitl.records import StateTruth  # noqa: E402

from .helpers import Mavproxy, needs_mavproxy  # noqa: E402

PASS = "correct-horse-battery"
KEY = hashlib.sha256(PASS.encode("ascii")).digest()


def snapshot_at(time_s):
    t = StateTruth(time_s=time_s, lat_deg=47.0, lon_deg=8.0, alt_m=500.0, vel_ned_m_s=np.array([10.0, 0, 0]),
                   quat_wxyz=np.array([1.0, 0, 0, 0]), omega_b_rad_s=np.zeros(3),
                   accel_b_m_s2=np.array([0, 0, -9.80665]), airspeed_true_m_s=10.0, airspeed_indicated_m_s=9.5)
    return VehicleSnapshot(truth=t)


class Vehicle:
    def __init__(self, key=KEY):
        self.effects = []
        self.params = ParameterStore([
            Parameter("TRIM_ARSPD", 10.0, 5.0, 30.0, on_change=lambda n, v: self.effects.append((n, v))),
            Parameter("HB_MODE", 0, 0, 10, is_int=True),
        ])
        self.link = open_link("udpin:127.0.0.1:0", signing_key=key)
        self.vehicle = VehicleServices(self.link, self.params, lambda: snapshot_at(1.0))
        self.port = self.link.local_address[1]
        self.t = 0.0

    def pump(self, wall_s):
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            self.t += 0.01
            self.vehicle.update(self.t, 0.005)

    def close(self):
        self.link.close()


def client(port, key=None, sysid=255):
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid, dialect="common")
    if key is not None:
        c.setup_signing(key, sign_outgoing=True)
    return c


def test_key_is_mavproxys_passphrase_to_key(tmp_path):
    from MAVProxy.modules.mavproxy_signing import SigningModule

    theirs = SigningModule.passphrase_to_key(None, PASS)  # MAVProxy's own function (self unused)
    assert passphrase_to_key(PASS) == theirs == KEY
    f = tmp_path / "pass.txt"
    f.write_text(PASS + "\n")
    assert key_from_file(f) == theirs
    for text, why in (("", "empty"), ("two words", "one word"), ("pässe", "ASCII")):
        f.write_text(text)
        with pytest.raises(ValueError, match=why):
            key_from_file(f)
    with pytest.raises(ValueError, match="cannot read"):
        key_from_file(tmp_path / "missing")


def test_unsigned_and_foreign_key_refused_and_counted_signed_applied():
    v = Vehicle()
    try:
        unsigned = client(v.port)
        stranger = client(v.port, key=hashlib.sha256(b"another-passphrase").digest(), sysid=254)
        owner = client(v.port, key=KEY, sysid=253)
        for c in (unsigned, stranger, owner):
            c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # allowed unsigned
        unsigned.mav.param_set_send(1, 1, b"TRIM_ARSPD", 20.0, M.MAV_PARAM_TYPE_REAL32)
        stranger.mav.param_set_send(1, 1, b"TRIM_ARSPD", 21.0, M.MAV_PARAM_TYPE_REAL32)
        unsigned.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, -1, 0, 0, 0, 0, 0)
        v.pump(0.3)
        sc = v.link.signing.counters
        assert v.effects == [] and v.params["TRIM_ARSPD"] == 10.0
        assert sc.refused_unsigned == 2 and sc.refused_bad_signature == 1
        assert v.vehicle.streams.interval_us(M.MAVLINK_MSG_ID_ATTITUDE) is not None  # stream left on
        owner.mav.param_set_send(1, 1, b"TRIM_ARSPD", 22.0, M.MAV_PARAM_TYPE_REAL32)
        v.pump(0.3)
        assert v.effects == [("TRIM_ARSPD", 22.0)] and v.params["TRIM_ARSPD"] == 22.0
        assert sc.accepted_signed >= 2 and sc.refused == 3
        counters = v.vehicle.link_counters()
        assert counters["gcs_refused_unsigned"] == 2 and counters["gcs_refused_bad_signature"] == 1
        # telemetry is signed with our key: pymavlink's parser with the key accepts it, goodsig counted
        got = owner.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0)
        v.pump(0.2)
        assert got is not None and got._signed and owner.mav.signing.goodsig_count >= 1
        assert owner.mav.signing.badsig_count == 0
    finally:
        v.close()


def test_replayed_signed_frame_refused():
    v = Vehicle()
    try:
        owner = client(v.port, key=KEY)
        packer = M.MAVLink(None, srcSystem=250, srcComponent=190)
        packer.signing.secret_key, packer.signing.sign_outgoing = KEY, True
        from hale_sitl.mavlink.signing import signing_timestamp

        packer.signing.timestamp = signing_timestamp()
        frame = M.MAVLink_param_set_message(1, 1, b"TRIM_ARSPD", 12.0, M.MAV_PARAM_TYPE_REAL32).pack(packer)
        assert frame[2] & M.MAVLINK_IFLAG_SIGNED
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.sendto(frame, ("127.0.0.1", v.port))
        v.pump(0.2)
        assert v.effects == [("TRIM_ARSPD", 12.0)]
        v.params.set("TRIM_ARSPD", 10.0)
        s.sendto(frame, ("127.0.0.1", v.port))  # the same bytes again
        v.pump(0.2)
        assert v.params["TRIM_ARSPD"] == 10.0 and v.link.signing.counters.refused_replay == 1
        # a frame whose signature was made for another timestamp (altered timestamp) is refused
        forged = bytearray(frame)
        forged[-12] ^= 0x01
        s.sendto(bytes(forged), ("127.0.0.1", v.port))
        v.pump(0.2)
        assert v.params["TRIM_ARSPD"] == 10.0 and v.link.signing.counters.refused_bad_signature == 1
        owner.close()
        s.close()
    finally:
        v.close()


def test_setup_signing_unsigned_only_while_no_key():
    v = Vehicle(key=None)
    try:
        c = client(v.port)
        c.mav.setup_signing_send(1, 1, list(KEY), 0)  # unsigned: taken, no key yet
        v.pump(0.2)
        assert v.link.signing is not None and v.link.signing.key == KEY
        other = hashlib.sha256(b"stolen").digest()
        c.mav.setup_signing_send(1, 1, list(other), 0)  # unsigned again: refused now
        c.mav.setup_signing_send(1, 1, [0] * 32, 0)  # nor can it remove signing
        v.pump(0.2)
        assert v.link.signing is not None and v.link.signing.key == KEY
        assert v.link.signing.counters.refused_unsigned == 2
    finally:
        v.close()


def test_exposure_warning_only_beyond_loopback_without_key():
    assert exposure_warning("--gcs", "udpin:127.0.0.1:14550", None) is None
    assert exposure_warning("--gcs", "udpin:0.0.0.0:14550", KEY) is None
    assert "signing" in exposure_warning("--gcs", "udpin:0.0.0.0:14550", None)


@needs_mavproxy
@pytest.mark.parametrize("command, vehicle_key", [("key", KEY), ("setup", None)])
def test_mavproxy_with_signing_key_sets_parameter(tmp_path, command, vehicle_key):
    """`signing key PASSPHRASE` against a vehicle given the passphrase file's key;
    `signing setup PASSPHRASE` (SETUP_SIGNING) against a vehicle without one."""
    v = Vehicle(key=vehicle_key)
    stop = threading.Event()

    def run():
        deadline = time.monotonic() + 40
        while not stop.is_set() and time.monotonic() < deadline:
            v.t += 0.01
            v.vehicle.update(v.t, 0.005)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    mav = Mavproxy(f"udpout:127.0.0.1:{v.port}", tmp_path, "param,signing", cmd=f"signing {command} {PASS}; param fetch")
    try:
        mav.wait_for(r"Setup signing key", timeout_s=15.0)
        mav.wait_for(r"Received 2 parameters", timeout_s=15.0)
        mav.send("param set TRIM_ARSPD 15")
        deadline = time.monotonic() + 8
        while v.params["TRIM_ARSPD"] != 15.0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert v.effects == [("TRIM_ARSPD", 15.0)]
        assert v.link.signing is not None and v.link.signing.key == KEY  # setup: installed by SETUP_SIGNING
        assert v.link.signing.counters.accepted_signed > 0 and v.link.signing.counters.refused == 0
    finally:
        mav.close()
        stop.set()
        th.join(timeout=2)
        v.close()


def test_bundled_autopilot_gcs_link_signed_through_fly(tmp_path):
    """`hale-sitl fly --signing-passphrase-file`: the autopilot's telemetry is
    signed, an unsigned PARAM_SET from the station's own address is refused,
    a signed one applied (pymavlink as the ground station)."""
    pw = tmp_path / "pass.txt"
    pw.write_text(PASS + "\n")
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, dialect="common")
    gcs.setup_signing(KEY, sign_outgoing=True)
    port = gcs.port.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "hale_sitl.cli", "fly", "--duration", "60", "--speed-factor", "1",
                             "--gcs", f"udpout:127.0.0.1:{port}", "--signing-passphrase-file", str(pw),
                             "--log-dir", str(tmp_path / "log")],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=90)
        assert hb is not None and hb._signed and gcs.mav.signing.goodsig_count > 0
        unsigned = M.MAVLink(None, srcSystem=250, srcComponent=190)
        frame = M.MAVLink_param_set_message(1, 1, b"WP_RADIUS", 123.0, M.MAV_PARAM_TYPE_REAL32).pack(unsigned)
        gcs.port.sendto(frame, next(iter(gcs.clients)))
        time.sleep(0.5)
        gcs.mav.param_request_read_send(1, 1, b"WP_RADIUS", -1)
        v = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=10)
        assert v is not None and v.param_value != 123.0
        gcs.mav.param_set_send(1, 1, b"WP_RADIUS", 321.0, M.MAV_PARAM_TYPE_REAL32)
        v = gcs.recv_match(type="PARAM_VALUE", condition="PARAM_VALUE.param_value == 321.0", blocking=True,
                           timeout=10)
        assert v is not None and v._signed and gcs.mav.signing.badsig_count == 0
    finally:
        proc.terminate()
        proc.wait(timeout=60)
        gcs.close()


def test_signed_hil_link_refuses_a_spoofed_autopilot():
    """HIL link with a key: a stranger using the autopilot's own system id,
    unsigned, neither locks the link nor drives the actuators; the signed
    autopilot does."""
    from hale_sitl.mavlink.hil import HilLink

    link = HilLink("udpin:127.0.0.1:0")
    link.transport.set_signing_key(KEY, unsigned_allowed=frozenset())
    port = link.transport.local_address[1]
    spoof, ap = client(port, sysid=1), client(port, key=KEY, sysid=1)

    def pump(pred, timeout_s=3.0):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not pred():
            link.poll(0.01)
        return pred()

    try:
        spoof.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE)
        spoof.mav.hil_actuator_controls_send(1000, [1e30, -1e30] * 8, 0, 1)
        assert pump(lambda: link.transport.signing.counters.refused_unsigned == 2)
        link.poll(0.05)
        assert link.autopilot_sysid is None and link.latest is None
        assert link.transport.signing.counters.refused_unsigned == 2
        ap.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE)
        ap.mav.hil_actuator_controls_send(2000, [0.5] + [0.0] * 15, 0, 1)
        assert pump(lambda: link.latest is not None and link.latest.controls[0] == 0.5)
        assert link.autopilot_sysid == 1
        spoof.mav.hil_actuator_controls_send(3000, [1e30, -1e30] * 8, 0, 1)
        pump(lambda: link.transport.signing.counters.refused_unsigned == 3)
        link.poll(0.05)
        assert link.latest.controls[0] == 0.5 and link.transport.signing.counters.refused_unsigned == 3
    finally:
        link.close()


def test_fly_with_a_signed_hil_link(tmp_path):
    """`hale-sitl fly --hil-signing-passphrase-file`: the lockstep flight runs on
    signed messages only (the plant's summary counts them, refuses none)."""
    pw = tmp_path / "hil.txt"
    pw.write_text("hil-link-passphrase\n")
    r = subprocess.run([sys.executable, "-m", "hale_sitl.cli", "fly", "--duration", "3", "--fast", "--no-gcs",
                        "--hil-signing-passphrase-file", str(pw), "--log-dir", str(tmp_path / "log")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((tmp_path / "log" / "plant-summary.json").read_text())
    assert summary["sim_time_s"] >= 3.0 - 1e-9
    assert summary["hil_signed_accepted"] > 700 and summary["hil_refused_unsigned"] == 0
    assert summary["hil_refused_bad_signature"] == 0
