"""``hale-sitl fly``: plant and bundled autopilot as separate processes on loopback.

Checked against the truth log (the plant's state, which the autopilot never
sees) and against linear predictions computed here with scipy; a real
ground station (MAVProxy, subprocess) commands the autopilot.
"""

import json
import math
import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from hale_sitl.model.model import FlexibleAircraft
from hale_sitl.runtime.recorder import read_truth

from .helpers import Mavproxy, bundled_schedule, end_process, free_udp_port, needs_mavproxy, wait_until_mavsdk_health

ALT = 18000.0


@pytest.fixture(scope="module")
def gains(tmp_path_factory):
    path = tmp_path_factory.mktemp("gains") / "gains.json"
    path.write_text(json.dumps(bundled_schedule([40.0, 45.0, 50.0, 55.0, 60.0], ALT)))  # designed once per session
    return path


@pytest.fixture(scope="module")
def coupled_gains(tmp_path_factory):
    """shampo_coupled's schedule: the aircraft on which the quasi-rigid design destabilises the wing."""
    path = tmp_path_factory.mktemp("coupled_gains") / "gains.json"
    path.write_text(json.dumps(bundled_schedule([45.0, 50.0, 55.0], ALT, "shampo_coupled")))
    return path


def fly(gains, log_dir, *extra, timeout_s=900.0, env=None):
    """`hale-sitl fly --fast` to its end; ``timeout_s`` only bounds a hung run (a 40 s flight took 150 s
    of wall time at load ~10 on the two shared cores, 240 s was the bound before); ``env``: variables
    set for it (on top of this process's)."""
    cmd = [sys.executable, "-m", "hale_sitl.cli", "fly", "--fast", "--gains", str(gains), "--log-dir", str(log_dir),
           *extra]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, stdin=subprocess.DEVNULL,
                       env=dict(os.environ, **(env or {})))
    lines = [x for x in p.stdout.splitlines() if x.startswith("{")]
    assert lines, p.stdout + p.stderr
    return json.loads(lines[-1]), p


def end_when(proc, log_dir, reached, then_s, poll_s=0.5):
    """Let `hale-sitl fly` (``proc``) fly on for ``then_s`` seconds of simulation time after
    ``reached(truth)`` first holds on the truth log written so far, then SIGTERM it (it ends both
    processes and closes the logs); a flight where it never holds ends at its ``--duration``.
    Returns the whole truth log."""
    t_end = None
    while proc.poll() is None:
        time.sleep(poll_s)
        try:
            d = read_truth(log_dir, mmap=True)
        except (OSError, ValueError, KeyError):  # not written yet
            continue
        if not len(d["t"]):
            continue
        if t_end is None and reached(d):
            t_end = float(d["t"][-1]) + then_s
        if t_end is not None and d["t"][-1] >= t_end:
            proc.terminate()
            break
    proc.wait(timeout=60)
    return read_truth(log_dir)


def test_autopilot_imports_nothing_of_the_plant():
    """Flight software: the model, the plant, the analyses and the sensor models stay out."""
    code = ("import sys, autopilot.main as m, autopilot.estimator; "
            "m.check_args(m.build_parser().parse_args(['--gains', 'x', '--no-gcs'])); "
            "print(sorted(m for m in sys.modules if m.startswith(('hale_sitl', 'numba', 'scipy', 'control'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    loaded = eval(out)
    forbidden = [m for m in loaded if not (m in ("hale_sitl", "hale_sitl.chunked", "hale_sitl.inputs")
                                            or m.startswith("hale_sitl.mavlink")
                                            or m == "hale_sitl.records")]
    assert forbidden == [], forbidden
    assert "hale_sitl.mavlink.vehicle" in loaded  # the test can see what is imported


def test_paper_sideslip_full_feedback_recovers_and_replays_bit_for_bit(gains, tmp_path):
    # the replay is the first 10 s again (a run's duration only ends it; 10 s hold the largest
    # motion of the recovery): the same rows, bit for bit.  The first flight with the lockstep spin on
    # (the default outside the tests, 1000 us; tests/conftest.py turns it off), the replay without it.
    runs = []
    for k, (duration, spin_us) in enumerate((("40", "1000"), ("10", "0"))):
        res, p = fly(gains, tmp_path / f"run{k}", "--duration", duration, "--perturb", "v=20", "--no-gcs", "--seed",
                     "7", "--feedback", "full", env={"HALE_SITL_SPIN_US": spin_us})
        assert res["exit"] == 0, p.stderr[-3000:]
        plant_summary = json.loads((tmp_path / f"run{k}" / "plant-summary.json").read_text())
        assert ("hil_spin_caught" in plant_summary) == (spin_us != "0"), plant_summary  # the spin on, then off
        # the HIL_SENSOR -> HIL_ACTUATOR_CONTROLS round trip is measured (figures in the notes)
        assert 0 < res["round_trip_p50_ms"] <= res["round_trip_p99_ms"] < math.inf
        runs.append(read_truth(tmp_path / f"run{k}"))
    a, b = runs
    n = b["x"].shape[0]
    assert a["x"].shape[0] >= 40 * 500 and n >= 10 * 500
    assert np.array_equal(a["x"][:n], b["x"]) and np.array_equal(a["command"][:n], b["command"])
    assert np.ptp(b["v_body_m_s"][:, 1]) > 10.0  # the replayed part holds the recovery, not a steady flight
    t, v = a["t"], a["v_body_m_s"][:, 1]
    assert v[0] == pytest.approx(20.0, abs=1e-9)
    late = t > 30.0
    assert np.max(np.abs(v[late])) < 1.0
    tip0 = a["tip_deflection_m"][0, 0]  # trim deflection (v does not change q at t = 0)
    assert np.max(np.abs(a["tip_deflection_m"][late] - tip0)) < 0.05
    for name in ("autopilot-hil.tlog", "plant-hil.tlog", "autopilot.npz"):
        assert (tmp_path / "run0" / name).exists()


def test_a_plant_that_sends_periods_again_does_not_change_the_flight(gains, tmp_path):
    """Lockstep determinism whatever the wall clock: a plant that re-sends every period the
    autopilot has not answered within 10 µs (a loaded machine does it at the default 0.5 s) flies
    the same truth, bit for bit, as one that never does: the autopilot answers a repeated
    HIL_SENSOR again without stepping twice."""
    runs = []
    for k, extra in enumerate(((), ("--lockstep-timeout", "0.00001"))):
        res, p = fly(gains, tmp_path / f"run{k}", "--duration", "4", "--perturb", "v=20", "--no-gcs", "--seed", "7",
                     "--feedback", "estimated", *extra)
        assert res["exit"] == 0, p.stderr[-3000:]
        runs.append((json.loads((tmp_path / f"run{k}" / "plant-summary.json").read_text()),
                     read_truth(tmp_path / f"run{k}")))
    (_, a), (plant_b, b) = runs
    # the periods really were sent again, many times (84 of 1,000 at load 5 once the autopilot's step got
    # faster: how many depends on the machine, that there are some does not)
    assert plant_b["lockstep_resends"] > 10, plant_b
    assert a["x"].shape == b["x"].shape and np.array_equal(a["x"], b["x"])
    assert np.array_equal(a["command"], b["command"])


def test_paper_sideslip_recovers_on_sensors_alone(gains, tmp_path):
    """The default: the autopilot estimates rigid and elastic state from IMU, GPS, air data and the
    wing sensors; the plant runs with --no-truth, so its HIL tlog holds no HIL_STATE_QUATERNION and
    no ELASTIC.  Same criteria as full feedback."""
    from collections import Counter

    from pymavlink import mavutil

    res, p = fly(gains, tmp_path, "--duration", "40", "--perturb", "v=20", "--no-gcs", "--seed", "7")
    assert res["exit"] == 0, p.stderr[-3000:]
    assert "Estimated feedback" in p.stderr
    a = read_truth(tmp_path)
    t, v = a["t"], a["v_body_m_s"][:, 1]
    assert v[0] == pytest.approx(20.0, abs=1e-9)
    late = t > 30.0
    assert np.max(np.abs(v[late])) < 1.0
    tip0 = a["tip_deflection_m"][0, 0]
    assert np.max(np.abs(a["tip_deflection_m"][late] - tip0)) < 0.05
    seen = Counter()
    stamps = {"HIL_SENSOR": [], "DEBUG_FLOAT_ARRAY:WINGSENS": []}
    log = mavutil.mavlink_connection(str(tmp_path / "plant-hil.tlog"))
    while (msg := log.recv_match()) is not None:
        kind = msg.get_type()
        kind += ":" + msg.name if kind == "DEBUG_FLOAT_ARRAY" else ""
        seen[kind] += 1
        if kind in stamps:
            stamps[kind].append(msg.time_usec)
    assert seen["HIL_STATE_QUATERNION"] == 0 and seen["DEBUG_FLOAT_ARRAY:ELASTIC"] == 0, seen
    # one WINGSENS with every period's HIL_SENSOR; a lockstep re-send of a period (a loaded machine,
    # the autopilot late by the plant's re-send timeout) repeats HIL_GPS and HIL_SENSOR only
    wing, sensor = stamps["DEBUG_FLOAT_ARRAY:WINGSENS"], stamps["HIL_SENSOR"]
    assert len(wing) == len(set(wing)) == len(set(sensor)) > 9000 and set(wing) == set(sensor), seen
    # the autopilot logged its estimate and the innovations of every sensor
    from autopilot.log import read_autopilot_log

    log = read_autopilot_log(tmp_path)
    assert "nu_acc_tip_le_r" in log and "wind_n_m_s" in log
    assert np.all(np.isfinite(log["nu_acc_tip_le_r"])) and log["sensors_in_use"][-1] == 19
    # the report tool compares that estimate with the truth log (modal coordinates from M(q)^-1 p)
    rep = subprocess.run([sys.executable, os.path.join(os.path.dirname(__file__), "..", "tools",
                                                       "estimation_report.py"), str(tmp_path), "--json", "--no-plots"],
                         capture_output=True, text=True, timeout=120)
    assert rep.returncode == 0, rep.stderr
    states = json.loads(rep.stdout)["states"]
    assert states["q_r1"]["rms"] < 0.02  # metres of modal bending (its trim value is 1.6 m)
    assert states["phi"]["rms"] < math.radians(0.5) and states["xi_r1"]["rms"] < math.radians(0.2)


def test_small_sideslip_follows_the_linear_closed_loop_of_respond(gains, tmp_path):
    """v1(0) = 0.5 m/s through MAVLink agrees with `hale-sitl respond`'s linear closed loop
    (Eq. 41, continuous, ideal inputs, computed here from the linear model): the
    differences are the sampling, the servos and the autopilot's outer loops."""
    from hale_sitl.analysis import lqr, response
    from hale_sitl.analysis.schedule import linear_models
    from hale_sitl.environment.atmosphere import environment_vector

    res, p = fly(gains, tmp_path, "--duration", "15", "--perturb", "v=0.5", "--no-gcs", "--no-noise", "--feedback", "full")
    assert res["exit"] == 0, p.stderr[-3000:]
    fa = FlexibleAircraft.from_file()
    lc, _ = linear_models(fa, 50.0, environment_vector(ALT))
    t = np.arange(0.0, 15.0, 0.01)
    lin = response.linear_response(fa, lc.A, lc.B, lqr.lqr_design(lc, fa).G, lc.trim,
                                   response.initial_state(fa, lc.trim, {"v": 0.5}), t).series
    d = read_truth(tmp_path)
    flown = {"v": d["v_body_m_s"][:, 1], "p": d["omega_body_rad_s"][:, 0], "r": d["omega_body_rad_s"][:, 2],
             "tip_deflection_r_m": d["tip_deflection_m"][:, 0] - d["tip_deflection_m"][0, 0]}
    for name, rel in (("v", 0.12), ("p", 0.12), ("tip_deflection_r_m", 0.12), ("r", 0.2)):
        y = np.interp(t, d["t"], flown[name])
        scale = np.max(np.abs(lin[name]))
        assert scale > 0 and np.max(np.abs(y - lin[name])) < rel * scale, name


def test_rigid_feedback_destabilises_the_flexible_aircraft(coupled_gains, tmp_path):
    """Through MAVLink, on shampo_coupled (pods off the elastic axis), the quasi-rigid design grows the
    ~67 rad/s torsion oscillation (the rate and frequency are checked against the sampled linear loop in
    test_autopilot_control.py); here: it grows tenfold within 10 s, while full feedback from the same
    start decays."""
    amps = {}
    for fb in ("rigid", "full"):
        res, p = fly(coupled_gains, tmp_path / fb, "--duration", "12", "--perturb", "v=0.5", "--no-gcs",
                     "--feedback", fb, "--aircraft", "shampo_coupled")
        assert res["exit"] == 0, p.stderr[-3000:]
        d = read_truth(tmp_path / fb)
        t, tw = d["t"], d["tip_twist_rad"][:, 0]
        def amp(t0, t1):
            seg = tw[(t >= t0) & (t < t1)]
            return 0.5 * np.ptp(seg - np.polyval(np.polyfit(np.arange(seg.size), seg, 1), np.arange(seg.size)))
        amps[fb] = (amp(2.0, 3.0), amp(10.0, 11.0))
    assert amps["rigid"][1] > 5.0 * amps["rigid"][0], amps
    assert amps["full"][1] < amps["full"][0], amps


class MavproxySession:
    """`hale-sitl fly` with its GCS link to a real MAVProxy subprocess, commands typed on its stdin."""

    def __init__(self, gains, tmp_path, duration_s, speed_factor=8.0):
        port = free_udp_port()
        self.log_dir = tmp_path / "fly"
        self.fly = subprocess.Popen(
            [sys.executable, "-m", "hale_sitl.cli", "fly", "--speed-factor", str(speed_factor), "--gains", str(gains),
             "--log-dir", str(self.log_dir), "--duration", str(duration_s), "--gcs", f"udpout:127.0.0.1:{port}",
             "--no-noise"], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.mav = Mavproxy(f"udpin:127.0.0.1:{port}", tmp_path, "mode,misc,cmdlong,wp")

    def wait_for(self, text, timeout_s=120.0):
        return self.mav.wait_for(re.escape(text), timeout_s)

    def send(self, cmd):
        self.mav.send(cmd)

    def finish_when(self, reached, then_s):
        """The flight's truth log, ended ``then_s`` seconds of simulation time after ``reached(truth)``
        first holds (:func:`end_when`), or at its duration."""
        try:
            return end_when(self.fly, self.log_dir, reached, then_s)
        finally:
            self.close()

    def finish(self, timeout_s=300):
        try:
            self.fly.wait(timeout=timeout_s)
        finally:
            self.close()
        return read_truth(self.log_dir)

    def finish_on(self, text, then_s):
        """The flight's truth log, ended ``then_s`` seconds of simulation time after MAVProxy prints
        ``text`` (SIGTERM: `fly` ends both processes and closes the logs), or at its duration."""
        while self.fly.poll() is None:
            try:
                self.mav.wait_for(re.escape(text), timeout_s=1.0)
            except AssertionError:
                continue
            t_end = self._sim_time_s() + then_s
            while self.fly.poll() is None and self._sim_time_s() < t_end:
                time.sleep(0.2)
            self.fly.terminate()
            break
        return self.finish(timeout_s=60)

    def _sim_time_s(self):
        """Simulation time of the truth log written so far (its raw chunks, one a second)."""
        try:
            t = read_truth(self.log_dir, mmap=True)["t"]  # a page or two, not the whole log
        except (OSError, ValueError, KeyError):
            return 0.0
        return float(t[-1]) if len(t) else 0.0

    def close(self):
        self.mav.close()
        end_process(self.fly, 20.0)


def _ne_to_latlon(north_m, east_m, lat0=47.397742, lon0=8.545594):
    # spherical small-offset conversion, accurate to ~0.5 % at 3 km (tolerances below are 100s of m)
    r = 6371000.0 + ALT
    return lat0 + math.degrees(north_m / r), lon0 + math.degrees(east_m / (r * math.cos(math.radians(lat0))))


def _at_altitude_and_loiter_circle(d):
    """The guided flight's two goals reached: within 5 m of the new altitude, and the loiter circle."""
    h = ALT - d["x"][-1, 2]
    return abs(h - (ALT + 100.0)) < 5.0 and np.hypot(d["x"][:, 0], d["x"][:, 1] - 2500.0).min() < 1700.0


@needs_mavproxy
def test_mavproxy_names_the_mode_arms_climbs_and_flies_a_guided_target(gains, tmp_path):
    """MAVProxy names the mode (ArduPlane's numbers, GENERIC autopilot), arms, switches to
    GUIDED; `changealt_abs` 100 m up is flown within the climb limit without overshoot, and
    `guided LAT LON ALT` 2.5 km east is flown to (then loitered around).

    The flight ends 15 s of simulation time after both are reached (the altitude within 5 m of the
    target at t ~ 120 s, the loiter circle at ~ 45 s; the fixed 160 s it flew before ran ~25 s more of
    loitering at the new altitude), or at 160 s if they never are: the checks below see the whole
    climb, its approach to the target altitude and 15 s held there."""
    lat, lon = _ne_to_latlon(0.0, 2500.0)
    s = MavproxySession(gains, tmp_path, 160)
    try:
        s.wait_for("CRUISE>")
        s.send("arm throttle")
        s.send("mode GUIDED")
        s.wait_for("GUIDED>")
        s.send(f"changealt_abs {ALT + 100.0}")  # DO_CHANGE_ALTITUDE and MISSION_ITEM current=3
        s.wait_for("Altitude target")
        s.send(f"guided {lat:.7f} {lon:.7f} 100")  # MISSION_ITEM_INT current=2, altitude above home
        s.wait_for("Guided target")
    except BaseException:
        s.close()
        raise
    d = s.finish_when(_at_altitude_and_loiter_circle, then_s=15.0)
    h = ALT - d["x"][:, 2]
    assert h.max() < ALT + 110.0  # no overshoot beyond 10 m
    held = d["t"] >= d["t"][-1] - 15.0  # the last 15 s: at the target altitude, and staying there
    assert np.all(np.abs(h[held] - (ALT + 100.0)) < 5.0), (h[held].min(), h[held].max(), d["t"][-1])
    climb_1s = np.diff(h[::500])  # truth at 500 Hz: metres per second of flight
    # CLMB_MAX 1.5 m/s; catching up a lag of the reference and the roll reversal at the loiter entry
    # (less lift needed as the bank comes off) add < 0.5 m/s on truth feedback (1.83 measured) and
    # 0.6 on the estimated feedback flown here (2.09 measured: the estimate's pitch and w lag)
    assert climb_1s.max() < 1.5 + 0.75
    dist = np.hypot(d["x"][:, 0], d["x"][:, 1] - 2500.0)
    assert dist.min() < 1700.0  # reached the 1.5 km loiter circle around the target (WP_LOITER_RAD)


@needs_mavproxy
def test_mavproxy_three_waypoint_mission_is_flown_in_auto(gains, tmp_path):
    wps = [(2000.0, 0.0), (2000.0, 2000.0), (0.0, 2000.0)]
    lines = ["QGC WPL 110", "0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t18000\t1"]
    for i, (n, e) in enumerate(wps, start=1):
        la, lo = _ne_to_latlon(n, e)
        lines.append(f"{i}\t0\t3\t16\t0\t0\t0\t0\t{la:.7f}\t{lo:.7f}\t0\t1")
    (tmp_path / "mission.txt").write_text("\n".join(lines) + "\n")
    s = MavproxySession(gains, tmp_path, 230)
    try:
        s.wait_for("CRUISE>")
        s.send(f"wp load {tmp_path / 'mission.txt'}")
        s.wait_for("Mission: 3 items")
        s.send("mode AUTO")
        s.wait_for("AUTO>")
        # The flight ends 10 s of simulation time after the autopilot says the mission is complete (its
        # STATUSTEXT "Mode RTL (mission complete)", at t ~ 156 s): WP3 counts as reached at its 200 m
        # radius and the closest approach comes ~4 s later, as RTL turns; what follows is RTL flight that
        # nothing below checks (the 230 s duration flew ~65 s more of it).  A mission that is never
        # completed still flies to 230 s and fails the checks as before.
        d = s.finish_on("mission complete", then_s=10.0)
    except BaseException:
        s.close()
        raise
    n, e = d["x"][:, 0], d["x"][:, 1]
    miss = [np.hypot(n - wn, e - we).min() for wn, we in wps]
    # WP1 lies straight ahead, WP3 at the end of a leg long enough to settle on; WP2 follows a
    # 90 deg corner at WP1 that a 1.2 km turn radius (12 deg bank) cannot fly tightly:
    # the aircraft reaches WP2's leg only after about 0.6 turn radii (docs/autopilot.md)
    assert miss[0] < 100.0 and miss[2] < 150.0, miss
    assert miss[1] < 800.0, miss
    from autopilot.log import read_autopilot_log

    mode = read_autopilot_log(s.log_dir)["mode"]
    assert 10 in mode and mode[-1] == 11  # AUTO, then RTL once the mission is complete (as ArduPlane)


def test_killed_autopilot_restarts_and_closes_the_loop_again(gains, tmp_path):
    """SIGKILL the autopilot mid-flight: the plant says so and holds (lockstep waits);
    a new autopilot process joins the flight in progress and the run completes."""
    ready = tmp_path / "ready.json"
    plant = subprocess.Popen(
        [sys.executable, "-m", "hale_sitl.cli", "plant", "--hil", "udpin:127.0.0.1:0", "--lockstep", "--ready-file",
         str(ready), "--log-dir", str(tmp_path), "--duration", "12", "--stall-timeout", "60", "--no-noise"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not ready.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    port = json.loads(ready.read_text())["hil"].rsplit(":", 1)[1]
    ap_cmd = [sys.executable, "-m", "autopilot.main", "--hil", f"udpout:127.0.0.1:{port}", "--gains", str(gains),
              "--no-gcs", "--airspeed", "50"]
    first = subprocess.Popen(ap_cmd + ["--log-dir", str(tmp_path / "ap1")], stdin=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    try:
        raw = tmp_path / "ap1" / "autopilot.f64"
        while time.monotonic() < deadline and (not raw.exists() or raw.stat().st_size < 8 * 40 * 1000):
            time.sleep(0.05)  # about 4 s of flight logged
        first.kill()
        first.wait(timeout=10)
        time.sleep(1.5)  # the plant waits meanwhile
        second = subprocess.Popen(ap_cmd + ["--log-dir", str(tmp_path / "ap2")], stdin=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True)
        _, err = plant.communicate(timeout=120)
        second.terminate()
        _, second_err = second.communicate(timeout=20)
    finally:
        for p in (first, plant, locals().get("second")):
            if p is not None and p.poll() is None:
                p.kill()
    assert plant.returncode == 0, err[-2000:]
    assert "autopilot silent" in err and "autopilot back" in err
    assert "joined a flight in progress" in second_err
    d = read_truth(tmp_path)
    assert d["t"][-1] == pytest.approx(12.0)
    v = d["v_body_m_s"]
    assert np.all(np.abs(v[:, 1]) < 0.5)  # no upset through the hand-over


LOITER_CHECKED_S = 30.0
"""Loitering flown after the goto target's circle is reached: 30 s are ~55 deg of the 1.5 km circle at
50 m/s (it was 70 s, checked by the last row's distance only, which an aircraft flying straight over
the target instead of circling it also passed: 1853 m at 70 s with the loiter turned off).  Measured:
1.06-1.80 km from the target over those 30 s, 56 deg turned."""


def _assert_loiters(d, dist, centre_ne):
    """Over the :data:`LOITER_CHECKED_S` after the circle is first reached (1.8 km): the aircraft stays
    within 0.6-2.0 km of the target (WP_LOITER_RAD 1.5 km) and goes round it clockwise (its bearing from
    the target turns right by at least 30 deg).  Flying on straight, over the target or past it, fails
    the first; an orbit the wrong way round or none the second."""
    k0 = int(np.argmax(dist < 1800.0))
    after = slice(k0, None)
    assert d["t"][-1] - d["t"][k0] >= LOITER_CHECKED_S - 1.0, (d["t"][k0], d["t"][-1])
    assert 600.0 < dist[after].min() and dist[after].max() < 2000.0, (dist[after].min(), dist[after].max())
    bearing = np.unwrap(np.arctan2(d["x"][after, 1] - centre_ne[1], d["x"][after, 0] - centre_ne[0]))
    turned_deg = np.degrees(bearing[-1] - bearing[0])
    assert turned_deg > 30.0, turned_deg


def test_mavsdk_sees_home_in_air_arms_and_flies_goto(gains, tmp_path):
    """MAVSDK-Python (its bundled core, real sockets) against `hale-sitl fly`."""
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry

    port = free_udp_port()
    log_dir = tmp_path / "fly"
    drone = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    assert drone.add_any_connection(f"udpin://127.0.0.1:{port}") == mavsdk.ConnectionResult.SUCCESS
    fly_proc = subprocess.Popen(
        [sys.executable, "-m", "hale_sitl.cli", "fly", "--speed-factor", "8", "--gains", str(gains), "--log-dir",
         str(log_dir), "--duration", "150", "--gcs", f"udpout:127.0.0.1:{port}", "--no-noise"],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # 8x real time, as the MAVProxy flights (was 6x: MAVSDK's requests all come within the first ~2 s of
    # simulation time either way; a quiet machine flies ~7-8x, a loaded one is slower than both)
    target = None
    try:
        system = drone.first_autopilot(120.0)
        assert system is not None
        tel = Telemetry(system)
        health = wait_until_mavsdk_health(tel, 30.0)
        assert health.is_home_position_ok and health.is_global_position_ok
        in_air_by = time.monotonic() + 10.0  # EXTENDED_SYS_STATE comes at 1 Hz: at load ~11 the health
        while not tel.in_air() and time.monotonic() < in_air_by:  # was known first (in_air() False, once)
            time.sleep(0.1)
        assert tel.in_air()
        home = tel.home()
        assert home.absolute_altitude_m == pytest.approx(ALT, abs=5.0)
        params = Param(system).get_all_params()
        floats = {p.name: p.value for p in params.float_params}
        assert floats["AIRSPEED_CRUISE"] == pytest.approx(50.0, abs=1e-3)
        Action(system).arm()  # raises ActionError unless ACCEPTED
        # 3 km east of home, 50 m up: the aircraft heads north at the start
        lat = home.latitude_deg
        target = (lat, home.longitude_deg + 3000.0 / (111320.0 * math.cos(math.radians(lat))), ALT + 50.0)
        Action(system).goto_location(target[0], target[1], target[2], 0.0)
        ints = {p.name: p.value for p in params.int_params}
        # on for LOITER_CHECKED_S of simulation time after the loiter circle is reached (at t ~ 51 s), or
        # to the 150 s if it never is
        end_when(fly_proc, log_dir, lambda d: np.hypot(d["x"][:, 0], d["x"][:, 1] - 3000.0).min() < 1800.0,
                 then_s=LOITER_CHECKED_S)
    finally:
        if fly_proc.poll() is None:
            fly_proc.terminate()
            fly_proc.wait(timeout=20)
        drone.destroy()
    d = read_truth(log_dir)
    north, east = d["x"][:, 0], d["x"][:, 1]
    dist = np.hypot(north - 0.0, east - 3000.0)
    assert dist.min() < 1800.0  # reached the 1.5 km loiter circle around the target
    _assert_loiters(d, dist, (0.0, 3000.0))
    # LOG_DECIMATE = 1: C-cast on the wire is 1.0f, whose bytes read as an int are 1065353216
    if ints.get("LOG_DECIMATE") == 1065353216:
        pytest.xfail("MAVSDK 4.1 decodes integer parameters C-cast only for ArduPilot autopilots; it ignores "
                     "PARAM_ENCODE_C_CAST with MAV_AUTOPILOT_GENERIC (docs/autopilot.md)")
    assert ints["LOG_DECIMATE"] == 1 and ints["AP_FEEDBACK"] == 0
