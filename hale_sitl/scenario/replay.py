"""Replay of scenarios: lockstep flights, metrics, pass criteria, reports.

One scenario (:func:`replay_scenario`) runs the plant in this process, in
lockstep on a loopback HIL link (``udpin:127.0.0.1:0``, or ``tcpin`` for an
external autopilot that wants PX4's transport), and the autopilot as a
subprocess that connects to it as it would to PX4: the bundled
``hale-autopilot`` (``python -m autopilot.main``, as ``hale-sitl fly``
starts it) or the scenario's external command line.  The loop runs as fast as
the two processes exchange messages; simulation time never depends on the
wall clock, so the same file and seed give the same truth log, bit for bit
(``truth_sha256`` in the summary is a digest of its arrays).

Into ``OUT/<name>/``: ``truth.npz``, ``plant-hil.tlog``,
``autopilot-hil.tlog``, ``autopilot.npz``, ``autopilot.log`` (its stderr),
``disturbance.npz`` (the wind at the body origin, the mean over the wing
strips and over the tail strips, per sensor period), ``summary.json`` and the
PNG plots of :mod:`.plots`.

Several scenarios (:func:`replay_many`) run in ``jobs`` worker processes.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from .build import actuator_faults, link_faults, sensor_faults, sensor_rng, wind_field
from .spec import CRITERIA, Scenario, load_scenario

DEFAULT_SPEEDS = (40.0, 45.0, 50.0, 55.0, 60.0)
SUMMARY_SCHEMA = "hale-sitl/replay-summary/1"
AUTOPILOT_STOP_TIMEOUT_S = 10.0


def versions() -> dict:
    import numba
    import pymavlink
    import scipy

    import hale_sitl

    out = {"hale_sitl": getattr(hale_sitl, "__version__", "?"), "python": platform.python_version(),
           "numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__,
           "pymavlink": getattr(pymavlink, "__version__", "?")}
    try:
        root = Path(__file__).resolve().parents[2]
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=5)
        if rev.returncode == 0:
            out["git"] = rev.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return out


def gains_for(sc: Scenario) -> str | None:
    """The gain schedule the bundled autopilot flies (designed once and cached)."""
    if sc.autopilot.kind != "bundled":
        return None
    if sc.autopilot.gains:
        return sc.autopilot.gains
    from hale_sitl.analysis.schedule import cached_schedule
    from hale_sitl.model.model import FlexibleAircraft

    fa = FlexibleAircraft.from_file(sc.aircraft_file, *sc.modes)
    return str(cached_schedule(fa, DEFAULT_SPEEDS, sc.altitude_m, aircraft_path=sc.aircraft_file))


class DisturbanceLog:
    """Per sensor period: t, wind at the body origin, mean wind over wing and tail strips [m/s NED];
    then the sensor faults (the plant's ``output_filter``)."""

    def __init__(self, plant, faults) -> None:
        self.plant, self.faults = plant, faults
        ns = plant.fa.tensors.n_strips
        n_wing = 2 * plant.fa.aircraft.wing.n_strips
        self.wing, self.tail = slice(0, n_wing), slice(n_wing, ns)
        self.rows: list = []
        self._log(0.0)  # the wind of the first period

    def _log(self, t: float) -> None:
        env = self.plant.env
        w0 = env[3:6]
        if env.shape[0] > 6:
            pw = env[6:].reshape(-1, 3)
            ww, wt = pw[self.wing].mean(axis=0), pw[self.tail].mean(axis=0)
        else:
            ww = wt = w0
        self.rows.append(np.concatenate(([t], w0, ww, wt)))

    def __call__(self, out):
        self._log(out.time_s)  # the wind of the period that starts now
        return self.faults(out) if self.faults is not None else out

    def save(self, path) -> None:
        a = np.array(self.rows).reshape(-1, 10)
        np.savez(path, t=a[:, 0], wind_origin_ned_m_s=a[:, 1:4], wind_wing_mean_ned_m_s=a[:, 4:7],
                 wind_tail_mean_ned_m_s=a[:, 7:10])


def truth_digest(truth: dict) -> str:
    h = hashlib.sha256()
    for k in ("t", "x", "u", "command"):
        h.update(np.ascontiguousarray(truth[k], dtype="<f8").tobytes())
    return h.hexdigest()


def _autopilot_command(sc: Scenario, hil_url: str, port: int, gains: str | None, log_dir: Path,
                       gcs_url: str | None = None) -> list[str]:
    ap = sc.autopilot
    if ap.kind == "bundled":
        cmd = [sys.executable, "-m", "autopilot.main", "--hil", hil_url, "--gains", gains,
               "--feedback", ap.feedback, "--mode", ap.mode, "--log-dir", str(log_dir),
               "--airspeed", repr(ap.airspeed_m_s or sc.speed_m_s)]
        cmd += ["--gcs", gcs_url] if gcs_url else ["--no-gcs"]
        return cmd
    return [c.replace("{hil_url}", hil_url).replace("{port}", str(port)) for c in ap.command]


def scenario_plant(sc: Scenario, log_dir, fa=None, with_sensor_faults: bool = True):
    """The plant of a scenario, logging into ``log_dir`` (created; stale logs removed): its
    aircraft, flight condition, seed, wind field and actuator faults, and (``with_sensor_faults``)
    its sensor faults.  Returns ``(fa, plant, disturbance_log)``; the lockstep replay and a
    campaign's batch case build it here alike."""
    from hale_sitl.model.layout import INPUT_NAMES
    from hale_sitl.model.model import FlexibleAircraft
    from hale_sitl.runtime.faults import SensorFaults
    from hale_sitl.runtime.plant import Plant, PlantConfig
    from hale_sitl.runtime.recorder import TruthRecorder
    from hale_sitl.sensors.models import SensorConfig

    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    for stale in ("truth.npz", "truth.f64", "summary.json"):
        (log_dir / stale).unlink(missing_ok=True)
    if fa is None:
        fa = FlexibleAircraft.from_file(sc.aircraft_file, *sc.modes)
    config = PlantConfig(speed_m_s=sc.speed_m_s, altitude_m=sc.altitude_m, heading_deg=sc.heading_deg,
                         wind_ned_m_s=sc.wind_ned_m_s, seed=sc.seed, sensors=SensorConfig(noise=sc.sensor_noise),
                         perturb_velocity=dict(sc.initial))
    rec = TruthRecorder(log_dir, fa.layout.state_names, INPUT_NAMES)
    plant = Plant(fa, config, rng=sensor_rng(sc), recorder=rec)
    field = wind_field(sc)
    if field is not None:
        plant.set_disturbance(field)
    plant.actuators.set_faults(actuator_faults(sc))
    sf = sensor_faults(sc) if with_sensor_faults else None
    dlog = DisturbanceLog(plant, SensorFaults(sf, sc.seed) if sf else None)
    plant.output_filter = dlog
    return fa, plant, dlog


def replay_scenario(sc: Scenario | str, out_dir, gains: str | None = None, plots: bool = True) -> dict:
    """Fly one scenario in lockstep; returns (and writes) its summary (``plots=False``: no PNGs, as a
    campaign's cases, whose metrics are all they keep)."""
    from hale_sitl.mavlink.hil import HilLink, bound_url
    from hale_sitl.mavlink.link_faults import FaultyTransport
    from hale_sitl.mavlink.tlog import TlogWriter
    from hale_sitl.mavlink.transport import open_link
    from hale_sitl.runtime.loop import LinkLostError, RunLoop
    from hale_sitl.runtime.plant import DivergenceError
    from hale_sitl.runtime.recorder import read_truth

    if not isinstance(sc, Scenario):
        sc = load_scenario(sc)
    if sc.autopilot.kind == "bundled" and gains is None:
        gains = gains_for(sc)
    wall0 = time.monotonic()
    log_dir = Path(out_dir) / sc.name
    fa, plant, dlog = scenario_plant(sc, log_dir)
    epoch = 0.0  # tlogs stamped with simulation time (deterministic files)
    tlog = TlogWriter(log_dir / "plant-hil.tlog", epoch_s=epoch)
    ext = sc.autopilot.kind == "external"
    hil_port = sc.autopilot.hil_port if ext else 0
    url = f"{'tcpin' if ext and sc.autopilot.hil == 'tcp' else 'udpin'}:127.0.0.1:{hil_port}"
    inner = open_link(url, tlog=tlog)
    lf = link_faults(sc)
    transport = FaultyTransport(inner, lf, plant.dt, plant.trim_command) if lf is not None else inner
    # the bundled autopilot's estimated feedback flies on the sensors alone: no ground truth on the link
    # (as hale-sitl fly runs the plant with --no-truth)
    truth_on_link = not (sc.autopilot.kind == "bundled" and sc.autopilot.feedback == "estimated")
    hil = HilLink(url, transport=transport, truth=truth_on_link, wing_channels=plant.sensors.wing_set.names)
    bound = bound_url(inner, url)
    port = int(bound.rsplit(":", 1)[1])
    ap_url = f"udpout:127.0.0.1:{port}" if url.startswith("udpin") else f"tcp:127.0.0.1:{port}"
    gcs = None
    if sc.setpoints or sc.waypoints:  # the replay is the ground station that sends them
        gcs = open_link("udpin:127.0.0.1:0", system_id=255, component_id=190)
        gcs_port = int(bound_url(gcs, "udpin:").rsplit(":", 1)[1])
    cmd = _autopilot_command(sc, ap_url, port, gains, log_dir,
                             f"udpout:127.0.0.1:{gcs_port}" if gcs is not None else None)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    ap_log = open(log_dir / "autopilot.log", "w")
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=ap_log, stderr=subprocess.STDOUT, env=env,
                            cwd=str(log_dir) if sc.autopilot.kind == "external" else None)
    outcome, detail = "completed", ""
    loop = RunLoop(plant, "lockstep", hil=hil, connect_timeout_s=120.0, stall_timeout_s=30.0,
                   notice=lambda line: print(f"{sc.name}: {line}", file=ap_log, flush=True))
    stop_watch = threading.Event()

    def watch():  # an autopilot that exits ends the run (no waiting for the link timeout)
        while not stop_watch.wait(0.2):
            if proc.poll() is not None:
                loop.stop(f"autopilot exited ({proc.returncode})")
                return

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    run_wall0 = time.monotonic()
    try:
        if gcs is None:
            loop.run(sc.duration_s)
        else:
            _run_with_setpoints(sc, plant, loop, gcs, proc)
        if loop.stats.stopped_by.startswith("autopilot exited"):
            outcome, detail = "autopilot_exited", loop.stats.stopped_by
    except DivergenceError as e:
        outcome, detail = "diverged", str(e)
    except LinkLostError as e:
        outcome, detail = "link_lost", str(e)
    except SetpointError as e:
        outcome, detail = "setpoint_refused", str(e)
    finally:
        run_wall = time.monotonic() - run_wall0
        stop_watch.set()
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=AUTOPILOT_STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        ap_log.close()
        if gcs is not None:
            gcs.close()
        plant.close()
        hil.close()
        tlog.close()
        dlog.save(log_dir / "disturbance.npz")
    truth = read_truth(log_dir)
    wind = np.load(log_dir / "disturbance.npz")
    metrics = measure(sc, fa, truth, {k: wind[k] for k in wind.files})
    summary = judge(sc, metrics, outcome, detail)
    summary.update(sim_time_s=float(plant.time_s), wall_time_s=round(time.monotonic() - wall0, 3),
                   truth_sha256=truth_digest(truth), seed=sc.seed, versions=versions(), log_dir=str(log_dir),
                   autopilot={"kind": sc.autopilot.kind, "command": shlex.join(cmd),
                              "exit": proc.returncode},
                   real_time_factor=round(plant.time_s / run_wall, 3) if run_wall > 0 else None)
    if lf is not None:
        c = transport.counters_faults
        summary["link"] = {k: getattr(c, k) for k in ("down_sent", "down_lost", "up_received", "up_lost", "up_stale",
                                                      "resends_held", "outage_dropped", "answers_synthesized",
                                                      "delay_periods_max")}
    (log_dir / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    if not plots:
        return summary
    try:
        from .plots import plot_replay

        plot_replay(sc, fa, truth, {k: wind[k] for k in wind.files}, metrics, log_dir)
    except Exception as e:  # plots are a convenience; the verdict stands without them
        summary["plots_error"] = f"{type(e).__name__}: {e}"
    return summary


class SetpointError(RuntimeError):
    """The autopilot did not acknowledge a setpoint command."""


def _setpoint_message(sp):
    from pymavlink.dialects.v20 import common as M

    if sp.altitude_m is not None:
        return M.MAV_CMD_DO_CHANGE_ALTITUDE, (sp.altitude_m, M.MAV_FRAME_GLOBAL, 0, 0, 0, 0, 0)
    if sp.airspeed_m_s is not None:
        return M.MAV_CMD_DO_CHANGE_SPEED, (0, sp.airspeed_m_s, -1, 0, 0, 0, 0)
    from autopilot.modes import parse_mode

    return M.MAV_CMD_DO_SET_MODE, (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, parse_mode(sp.mode), 0, 0, 0, 0, 0)


def _upload_mission(gcs, plant, waypoints, timeout_s: float) -> None:
    """The mission protocol as a ground station runs it: MISSION_COUNT, then a MISSION_ITEM_INT
    (NAV_WAYPOINT, MAV_FRAME_GLOBAL, altitude MSL) for every MISSION_REQUEST_INT, until MISSION_ACK.
    Item 0 is home (the start point), as ArduPilot and MAVProxy number missions."""
    from pymavlink.dialects.v20 import common as M

    from ..mavlink.codec import deg_e7

    o = plant.origin
    items = [(0.0, 0.0, o.alt_m)] + [(float(n), float(e), float(h)) for n, e, h in waypoints]
    latlon = [(*o.to_geodetic(n, e, 0.0)[:2], h) for n, e, h in items]
    gcs.send(M.MAVLink_mission_count_message(1, 1, len(items), M.MAV_MISSION_TYPE_MISSION))
    end = time.monotonic() + timeout_s * (1 + len(items))
    while time.monotonic() < end:
        for m in gcs.recv(0.02):
            kind = m.get_type()
            if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and m.seq < len(items):
                lat, lon, h = latlon[m.seq]
                gcs.send(M.MAVLink_mission_item_int_message(
                    1, 1, m.seq, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                    deg_e7(lat), deg_e7(lon), h, M.MAV_MISSION_TYPE_MISSION))
            elif kind == "MISSION_ACK":
                if m.type != M.MAV_MISSION_ACCEPTED:
                    raise SetpointError(f"mission upload refused: MISSION_ACK type {m.type}")
                return
    raise SetpointError(f"mission upload of {len(items)} items: no MISSION_ACK within the timeout")


def _run_with_setpoints(sc: Scenario, plant, loop, gcs, proc, ack_timeout_s: float = 5.0) -> None:
    """The lockstep loop in segments: at each setpoint's time the plant holds (the
    autopilot has answered the last HIL_SENSOR and waits for the next), the
    command goes over the autopilot's GCS link and the run goes on once it is
    acknowledged -- so it takes effect between the same two sensor periods every
    time (deterministic)."""
    from pymavlink.dialects.v20 import common as M

    deadline = time.monotonic() + 120.0
    while not gcs.peers:  # the autopilot's first GCS HEARTBEAT tells where it is
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SetpointError("the autopilot never appeared on its GCS link")
        gcs.recv(0.05)
    if sc.waypoints:  # before the first sensor period: the same mission at the same time every run
        _upload_mission(gcs, plant, sc.waypoints, ack_timeout_s)
    for sp in sc.setpoints:
        steps = int(round(sp.at_s / plant.dt)) - plant.step_index
        if steps > 0:
            loop.run(steps * plant.dt)
        if loop._stop:
            return
        command, params = _setpoint_message(sp)
        gcs.recv(0.0)  # what queued up meanwhile (streams)
        gcs.send(M.MAVLink_command_long_message(1, 1, command, 0, *[float(v) for v in params]))
        end = time.monotonic() + ack_timeout_s
        acked = None
        while acked is None and time.monotonic() < end:
            for m in gcs.recv(0.02):
                if m.get_type() == "COMMAND_ACK" and m.command == command:
                    acked = m.result
        if acked != M.MAV_RESULT_ACCEPTED:
            raise SetpointError(f"setpoint at {sp.at_s:g} s ({sp}): COMMAND_ACK "
                                f"{'missing' if acked is None else acked}")
    remaining = int(round(sc.duration_s / plant.dt)) - plant.step_index
    if remaining > 0:
        loop.run(remaining * plant.dt)


# ------------------------------------------------------------------ metrics and criteria
def _dcm_rows(euler):
    """C (NED -> body) of each row of 3-2-1 Euler angles (N, 3) -> (N, 3, 3)."""
    f, t, p = euler[:, 0], euler[:, 1], euler[:, 2]
    cf, sf, ct, st, cp, sp = np.cos(f), np.sin(f), np.cos(t), np.sin(t), np.cos(p), np.sin(p)
    return np.stack([
        np.stack([ct * cp, ct * sp, -st], axis=1),
        np.stack([sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct], axis=1),
        np.stack([cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct], axis=1)], axis=1)


def time_series(sc: Scenario, fa, truth: dict, wind: dict) -> dict:
    """The quantities the criteria and the plots use, per truth-log row."""
    L = fa.layout
    x, t = truth["x"], truth["t"]
    eul = x[:, L.theta]
    ac = fa.aircraft
    U2 = np.asarray(fa.shapes.bending_d2([0.0])[0], float)
    EI0 = float(ac.wing.stations.EI_Nm2[0])
    root = np.stack([EI0 * (x[:, L.q_r] @ U2), EI0 * (x[:, L.q_l] @ U2)], axis=1)  # M = EI(0) U''(0) q
    # the wind each row was integrated with: the sensor period's (zero-order hold), at the body origin
    tw = wind["t"]
    k = np.clip(np.searchsorted(tw, t, side="left") - 1, 0, max(len(tw) - 1, 0))
    w = wind["wind_origin_ned_m_s"][k] if len(tw) else np.zeros((len(t), 3))
    air_b = truth["v_body_m_s"] - np.einsum("nij,nj->ni", _dcm_rows(eul), w)
    tas = np.sqrt(np.sum(air_b * air_b, axis=1))
    return {"t": t, "phi": eul[:, 0], "theta": eul[:, 1], "psi": eul[:, 2], "alt": sc.altitude_m - x[:, L.index("Z")],
            "tas": tas, "tip_deflection": truth["tip_deflection_m"], "tip_twist": truth["tip_twist_rad"],
            "root_moment": root, "wind_t": tw, "wind": wind}


def measure(sc: Scenario, fa, truth: dict, wind: dict) -> dict:
    """Every criterion's measured value (whether or not the scenario bounds it)."""
    s = time_series(sc, fa, truth, wind)
    t = s["t"]
    theta0, alt0 = s["theta"][0], sc.altitude_m
    m = {
        "tip_deflection_max_m": float(np.max(np.abs(s["tip_deflection"]))),
        "tip_twist_max_deg": float(np.degrees(np.max(np.abs(s["tip_twist"])))),
        "root_bending_moment_max_nm": float(np.max(np.abs(s["root_moment"]))),
        "bank_max_deg": float(np.degrees(np.max(np.abs(s["phi"])))),
        "pitch_deviation_max_deg": float(np.degrees(np.max(np.abs(s["theta"] - theta0)))),
        "altitude_deviation_max_m": float(np.max(np.abs(s["alt"] - alt0))),
        "airspeed_deviation_max_m_s": float(np.max(np.abs(s["tas"] - sc.speed_m_s))),
    }
    # recovery: after the last disturbance, the last time the aircraft was outside the band
    band = sc.criteria.recovery_band
    t_on = sc.last_disturbance_s
    twist_rate = np.gradient(np.degrees(s["tip_twist"]), t, axis=0) if len(t) > 2 else np.zeros((len(t), 2))
    outside = ((np.degrees(np.abs(s["phi"])) > band["bank_deg"]) | (np.abs(s["tas"] - sc.speed_m_s) > band["airspeed_m_s"])
               | (np.max(np.abs(twist_rate), axis=1) > band["tip_twist_rate_deg_s"]))
    after = t >= t_on
    idx = np.flatnonzero(outside & after)
    if idx.size == 0:
        rec = 0.0
    elif idx[-1] == len(t) - 1:
        rec = math.inf  # still outside at the end
    else:
        rec = float(t[idx[-1] + 1] - t_on)
    m["recovery_time_max_s"] = rec
    xy = np.asarray(truth["x"])[:, :2]  # X, Y of Eq. (29): north, east from the start point
    m["waypoint_miss_max_m"] = max((float(np.min(np.hypot(xy[:, 0] - n, xy[:, 1] - e))) for n, e, _h in sc.waypoints),
                                   default=0.0)
    m["last_disturbance_s"] = t_on
    i_peak = int(np.argmax(np.max(np.abs(s["root_moment"]), axis=1)))
    m["root_bending_moment_peak_time_s"] = float(t[i_peak])
    return m


def judge(sc: Scenario, metrics: dict, outcome: str, detail: str) -> dict:
    crit = []
    for key, bound in sc.criteria.bounds.items():
        value = metrics[key]
        ok = outcome == "completed" and math.isfinite(value) and value <= bound
        crit.append({"name": key, "unit": CRITERIA[key][0], "measured": value if math.isfinite(value) else None,
                     "bound": bound, "passed": bool(ok), "what": CRITERIA[key][1]})
    passed = outcome == "completed" and all(c["passed"] for c in crit)
    expected = sc.criteria.expect == ("pass" if passed else "fail")
    return {"schema": SUMMARY_SCHEMA, "scenario": sc.name, "file": sc.path, "description": sc.description,
            "outcome": outcome, "detail": detail, "passed": passed, "expect": sc.criteria.expect,
            "as_expected": expected, "criteria": crit,
            "measured": {k: (v if isinstance(v, float) and math.isfinite(v) else None) for k, v in metrics.items()},
            "duration_s": sc.duration_s}


# ------------------------------------------------------------------ many
def _worker(args):
    path, out_dir, gains = args
    try:
        return replay_scenario(load_scenario(path), out_dir, gains)
    except Exception as e:  # one broken run does not take the others down
        sc = load_scenario(path)
        return {"schema": SUMMARY_SCHEMA, "scenario": sc.name, "file": path, "outcome": "error",
                "detail": f"{type(e).__name__}: {e}", "passed": False, "expect": sc.criteria.expect,
                "as_expected": False, "criteria": [], "wall_time_s": None}


def replay_many(paths, out_dir, jobs: int = 1, progress=None) -> list[dict]:
    """Replay scenario files (validated first, all of them), ``jobs`` at a time; summaries in input order."""
    scenarios = [load_scenario(p) for p in paths]
    names = [s.name for s in scenarios]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        from .spec import ScenarioError

        raise ScenarioError(f"{sorted(dup)[0]}: two scenarios have this name (they would share a folder)")
    gains = {}
    for sc in scenarios:
        if sc.autopilot.kind == "bundled":
            key = (sc.aircraft_file, sc.modes, sc.altitude_m, sc.autopilot.gains)
            if key not in gains:
                gains[key] = gains_for(sc)
    work = [(str(p), str(out_dir), gains.get((s.aircraft_file, s.modes, s.altitude_m, s.autopilot.gains)))
            for p, s in zip(paths, scenarios)]
    results: list = [None] * len(work)
    if jobs <= 1 or len(work) == 1:
        for i, w in enumerate(work):
            results[i] = _worker(w)
            if progress:
                progress(i, len(work), results[i])
        return results
    import concurrent.futures as cf
    import multiprocessing as mp

    with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(_worker, w): i for i, w in enumerate(work)}
        for done, fut in enumerate(cf.as_completed(futures)):
            i = futures[fut]
            results[i] = fut.result()
            if progress:
                progress(done, len(work), results[i])
    return results


def junit_xml(summaries: list[dict], name: str = "hale-sitl replay") -> str:
    """JUnit XML: one testcase per scenario; a failure when its outcome is not the expected one."""
    from xml.sax.saxutils import escape, quoteattr

    fails = sum(not s.get("as_expected") for s in summaries)
    total = sum(s.get("wall_time_s") or 0.0 for s in summaries)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f'<testsuite name={quoteattr(name)} tests="{len(summaries)}" failures="{fails}" errors="0" '
             f'time="{total:.3f}">']
    for s in summaries:
        lines.append(f'  <testcase classname="scenarios" name={quoteattr(s["scenario"])} '
                     f'time="{(s.get("wall_time_s") or 0.0):.3f}">')
        body = [f'{c["name"]}: measured {c["measured"]} {c["unit"]}, bound {c["bound"]} -> '
                f'{"pass" if c["passed"] else "FAIL"}' for c in s.get("criteria", [])]
        body.insert(0, f'outcome {s["outcome"]} {s.get("detail", "")}; passed={s["passed"]}, expected {s["expect"]}')
        text = escape("\n".join(body))
        if not s.get("as_expected"):
            failing = [c["name"] for c in s.get("criteria", []) if not c["passed"]]
            msg = (f'expected {s["expect"]}, got {"pass" if s["passed"] else "fail"}'
                   + (f' ({", ".join(failing)})' if failing else f' ({s["outcome"]})'))
            lines.append(f'    <failure message={quoteattr(msg)}>{text}</failure>')
        lines.append(f'    <system-out>{text}</system-out>')
        lines.append('  </testcase>')
    lines.append('</testsuite>')
    return "\n".join(lines) + "\n"
