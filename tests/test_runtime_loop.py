"""Real-time pacing and the plant as the vehicle of a ground station."""

import os
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from hale_sitl.runtime.vehicle_link import attach_gcs  # noqa: E402
from hale_sitl.runtime.loop import LinkLostError, RunLoop  # noqa: E402
from hale_sitl.runtime.plant import PlantConfig, make_plant  # noqa: E402


@pytest.mark.parametrize("factor", [1.0, 2.0])
def test_realtime_is_paced_by_the_wall_clock(fa, factor):
    plant = make_plant(PlantConfig(), fa=fa)
    loop = RunLoop(plant, "realtime", speed_factor=factor)
    t0 = time.monotonic()
    stats = loop.run(1.0)
    wall = time.monotonic() - t0
    assert stats.steps == 250 and plant.time_s == pytest.approx(1.0)  # nothing skipped
    assert wall == pytest.approx(1.0 / factor, rel=0.15)
    assert len(stats.lateness_s) == 250 and stats.late_steps == sum(x > 1e-3 for x in stats.lateness_s)


def test_lockstep_without_an_autopilot_gives_up(fa):
    from hale_sitl.mavlink.hil import HilLink

    hil = HilLink("udpin:127.0.0.1:0")
    try:
        loop = RunLoop(make_plant(PlantConfig(), fa=fa), "lockstep", hil=hil, connect_timeout_s=0.3)
        with pytest.raises(LinkLostError, match="no autopilot"):
            loop.run(1.0)
    finally:
        hil.close()


def test_ground_station_sees_the_vehicle_and_parameters_take_effect(fa):
    plant = make_plant(PlantConfig(), fa=fa)
    loop = RunLoop(plant, "realtime", speed_factor=2.0)
    gcs = attach_gcs(loop, "udpin:127.0.0.1:0")
    port = gcs.transport.local_address[1]
    seen = {}

    def station():
        c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, dialect="common")
        end = time.monotonic() + 8.0
        asked = False
        while time.monotonic() < end:
            c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
            m = c.recv_match(blocking=True, timeout=0.1)
            if m is None:
                continue
            seen.setdefault(m.get_type(), m)
            if m.get_type() == "HEARTBEAT" and not asked:
                c.mav.param_set_send(1, 1, b"SIM_WIND_N", 10.0, M.MAV_PARAM_TYPE_REAL32)
                asked = True
            if m.get_type() == "PARAM_VALUE":
                seen["param"] = m
            if "param" in seen and "VFR_HUD" in seen and "GLOBAL_POSITION_INT" in seen:
                break
        c.close()
        loop.stop("station done")

    th = threading.Thread(target=station, daemon=True)
    th.start()
    try:
        stats = loop.run(16.0)
    finally:
        th.join(timeout=10)
        gcs.transport.close()
    hb = seen["HEARTBEAT"]
    assert hb.type == M.MAV_TYPE_FIXED_WING and hb.get_srcSystem() == 1
    assert seen["param"].param_id == "SIM_WIND_N" and seen["param"].param_value == 10.0
    np.testing.assert_array_equal(plant.wind_ned, [10.0, 0.0, 0.0])
    assert plant.env[3] == 10.0
    assert stats.stopped_by == "station done"
    # the wind really acts: airspeed = |ground velocity - wind|
    tr = plant.output.truth
    assert tr.airspeed_true_m_s == pytest.approx(np.linalg.norm(tr.vel_ned_m_s - [10.0, 0, 0]), rel=1e-9)
    assert abs(tr.airspeed_true_m_s - np.linalg.norm(tr.vel_ned_m_s)) > 1.0
    assert seen["GLOBAL_POSITION_INT"].alt == pytest.approx(18000e3, abs=5e3)


def test_status_line_only_on_a_terminal(fa):
    import io

    from hale_sitl.cli_plant import StatusLine

    class Tty(io.StringIO):
        def isatty(self):
            return True

    plant = make_plant(PlantConfig(), fa=fa)
    loop = RunLoop(plant, "batch")
    out = plant.step()
    quiet, tty = StatusLine(io.StringIO()), StatusLine(Tty())
    quiet(loop, out)
    tty(loop, out)
    assert quiet.stream.getvalue() == ""
    line = tty.stream.getvalue()
    assert line.startswith("\r") and "\n" not in line
    for field in ("0.00 s", "real time", "V  50.00 m/s", "h   18000.0 m", "tip"):
        assert field in line


def test_plant_subcommand_is_registered_in_the_main_cli():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "hale_sitl.cli", "plant", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0
    for opt in ("--hil", "--gcs", "--lockstep", "--realtime", "--speed-factor", "--aircraft", "--speed", "--altitude",
                "--duration", "--log-dir", "--seed", "--perturb", "--elastic-rate", "--stall-timeout", "--link-timeout",
                "--ready-file", "--modes"):
        assert opt in r.stdout
    # the usage a user sees names the command they type, run through either entry point
    assert r.stdout.startswith("usage: hale-sitl plant ")
    alone = subprocess.run([sys.executable, "-m", "hale_sitl.cli_plant", "plant", "--help"], capture_output=True,
                           text=True, timeout=60)
    assert alone.returncode == 0 and alone.stdout.startswith("usage: hale-sitl plant ")
    assert "    hale-sitl plant [--hil URL]" in alone.stdout  # the description's usage block too


def test_lockstep_says_the_autopilot_is_silent_then_gives_up_after_the_stall_timeout(fa):
    # an autopilot that connects (HEARTBEAT) and then never answers
    from hale_sitl.mavlink.hil import HilLink

    hil = HilLink("udpin:127.0.0.1:0")
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{hil.transport.local_address[1]}", source_system=1,
                                   dialect="common")
    c.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE)
    notes = []
    try:
        loop = RunLoop(make_plant(PlantConfig(), fa=fa), "lockstep", hil=hil, connect_timeout_s=5.0,
                       lockstep_timeout_s=0.2, stall_timeout_s=1.0, notice=notes.append)
        t0 = time.monotonic()
        with pytest.raises(LinkLostError, match=r"no HIL_ACTUATOR_CONTROLS answering t = 0\.000 s within 1\.0 s"):
            loop.run(1.0)
        waited = time.monotonic() - t0
    finally:
        c.close()
        hil.close()
    assert 1.0 <= waited < 3.0
    assert notes == ["plant: autopilot silent at t = 0.000 s, holding the last command, waiting (lockstep)"]
    assert loop.stats.autopilot_silences == 1 and loop.stats.steps == 0
    assert 3 <= loop.stats.lockstep_resends <= 6  # every 0.2 s during the 0.8 s after the first wait
    assert hil.stats.sensors_sent == 1 + loop.stats.lockstep_resends


def test_loop_timeouts_must_be_positive(fa):
    plant = make_plant(PlantConfig(), fa=fa)
    for kw in ("lockstep_timeout_s", "stall_timeout_s", "link_timeout_s"):
        with pytest.raises(ValueError, match=kw):
            RunLoop(plant, "batch", **{kw: 0.0})
    assert RunLoop(plant, "batch", stall_timeout_s=float("inf")).stall_timeout_s == float("inf")
