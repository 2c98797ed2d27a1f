"""Benchmark of the plant, its link and the closed loop (not a test): where the time goes.

Prints the machine (CPU model, cores, load average before and after) and, measured in this one
run (compare figures as ratios within a run: the machine is shared):

* one rhs call: compiled from Python, compiled inside numba (many evaluations in one call: the
  physics alone, without the crossing), plain numpy;
* one sensor period split into its stages, as us and as a share of the sum: physics (the RK4
  sub-steps), truth row (V of every state and the recorder), actuators, checks, environment,
  auxiliary (V, x_dot, V_dot of the new state), sensors; then the link: encode (the period's HIL
  messages to bytes through ``HilLink``), socket (one datagram each way on UDP loopback), decode
  (the autopilot's parse of the period's datagram and the plant's of the answer), and autopilot
  (its CPU per period in the closed loop, from ``/proc``);
* the same period with a disturbance (the wind at every aerodynamic point);
* ``Plant.step`` (the lockstep / real-time path) per period, per-period path against the compiled
  one-period kernel, with and without a truth log;
* real-time factors: batch (plant alone, sensors on; with and without a truth log) one step per
  period (``RunLoop`` batch) and in compiled periods (``Plant.run``, two runs each, with the cost
  of a compiled period split into its parts inside numba), lockstep over
  UDP against a trivial pymavlink controller, and ``hale-sitl fly --fast`` with the bundled
  autopilot in each feedback mode (full, rigid, estimated), each with the plant's and the
  autopilot's CPU per period;
* real-time mode step lateness p50 / p99 at 250 Hz over ``--span`` seconds.

Usage: ``python tools/bench.py [--span 60] [--batch-s 20] [--lockstep-s 20] [--fly-s 20]
[--modes full,rigid,estimated] [--json]``; ``--fly-only [--two-at-once]``: only the closed loops
(two at the same time with ``--two-at-once``), each with its overlap (plant + autopilot CPU -
wall per period: > 0 when the lockstep pipeline lets them compute at once) and the plant's waits
caught by the spin / blocked (on by default; ``HALE_SITL_SPIN_US=0``: the loop without the spin) (``--span 0 --lockstep-s 0 --fly-s 0``: skip those);
``--batch-only``: the rhs and the batch plant alone, one JSON line, also of another tree
(``PYTHONPATH=TREE python tools/bench.py --batch-only``: before / after in one session).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import multiprocessing
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")


# ------------------------------------------------------------------ machine
def machine() -> dict:
    import numba
    import numpy as np

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"platform": platform.platform(), "cpu": cpu, "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "numpy": np.__version__, "numba": numba.__version__}


def load_average() -> list:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return []


# ------------------------------------------------------------------ timing helpers
def per_call_us(f, args=(), n=1000, repeats=5):
    """Best of ``repeats`` of the mean cost [us] of ``f(*args)`` over ``n`` calls, in CPU time of
    this thread (``time.thread_time``: on a shared machine the time this process is descheduled
    does not count, so the stages compare across runs better than with wall time)."""
    f(*args)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.thread_time()
        for _ in range(n):
            f(*args)
        best = min(best, (time.thread_time() - t0) / n * 1e6)
    return best


def rhs_in_kernel_us(k, x, u, env, mt, n=20000):
    """One rhs evaluation inside numba (a compiled loop of ``n``): the physics without the crossing."""
    import numba

    rhs = k.rhs

    @numba.njit
    def many(x, u, env, mt, n):
        s = 0.0
        for _ in range(n):
            s += rhs(0.0, x, u, env, mt)[0]
        return s

    many(x, u, env, mt, 10)
    best = float("inf")
    for _ in range(5):
        t0 = time.thread_time()
        many(x, u, env, mt, n)
        best = min(best, (time.thread_time() - t0) / n * 1e6)
    return best


def in_kernel_us(f, args, n=2000):
    """One call of the compiled ``f(*args)`` inside numba (a compiled loop of ``n``), best of 5."""
    import numba

    @numba.njit
    def many(args, n):
        for _ in range(n):
            f(*args)
        return n

    many(args, 2)
    best = float("inf")
    for _ in range(5):
        t0 = time.thread_time()
        many(args, n)
        best = min(best, (time.thread_time() - t0) / n * 1e6)
    return best


def compiled_period_us(plant, sim_s=2.0) -> dict:
    """us per sensor period of ``Plant.run``'s compiled periods (hale_sitl/runtime/period.py) and
    of its parts inside numba: the RK4 sub-steps, the auxiliary stage (which also gives the truth
    log's V rows and the next period's first solve), and the rest (actuators, checks, environment,
    sensors with their noise, the truth rows, the Python around the calls) as the remainder.
    Thread CPU time, best of two runs."""
    import numpy as np

    from hale_sitl.model import dynamics

    k, mt, n = dynamics.compiled(), plant.fa.tensors, plant.config.substeps
    plant.run(0.2)
    periods = int(round(sim_s / plant.dt))
    total = float("inf")
    for _ in range(2):
        t0 = time.thread_time()
        plant.run(sim_s)
        total = min(total, (time.thread_time() - t0) / periods * 1e6)
    x, u, env, h = plant.x, plant.actuators.u, plant.env, plant.h
    traj, V_rows = np.empty((n, x.size)), np.empty((n, mt.nV))
    # the period's RK4 steps start from the velocities (and, inputs held, the x_dot) of the previous
    # auxiliary stage
    xdot = k.rhs(0.0, x, u, env, mt)  # with held inputs the first stage is the auxiliary stage's x_dot
    out = {"physics_rk4": in_kernel_us(k.rk4_steps, (0.0, x, k.velocities(x, mt), u, env, mt, h, n, traj, V_rows,
                                                     xdot, True)),
           "auxiliary": in_kernel_us(k.auxiliary, (0.0, x, u, env, mt))}
    out["rest"] = max(total - sum(out.values()), 0.0)
    return {"total": total, **out}


def step_paths_us(fa, n=500) -> dict:
    """us of thread CPU per ``Plant.step`` (the lockstep / real-time path): the per-period path
    (``compiled_period=False``: the stages one Python call each) against the compiled one-period
    kernel (stages 2-6 in one call, the records built in Python), without and with a truth log, a
    held command and a command every period (the first RK4 stage recomputed).  Best of 5 blocks."""
    from hale_sitl.runtime.plant import PlantConfig, make_plant

    out = {}
    for log in (False, True):
        with tempfile.TemporaryDirectory() as d:
            for compiled in (False, True):
                plant = make_plant(PlantConfig(), fa=fa, log_dir=d + f"/{compiled}" if log else None)
                plant.compiled_period = compiled
                cmd = plant.trim_command.copy()
                plant.step(cmd)
                cmds = [cmd + 1e-4 * (i % 2) for i in range(2)]
                i = [0]

                def changing():
                    i[0] += 1
                    plant.step(cmds[i[0] % 2])

                key = ("compiled_step" if compiled else "per_period_path") + ("_truth_log" if log else "")
                out[key] = {"held": round(per_call_us(plant.step, (None,), n=n), 1),
                            "command_each_period": round(per_call_us(changing, n=n), 1)}
                plant.close()
    return out


def lockstep_run(fa, sim_s: float, compiled_step: bool) -> dict:
    """Lockstep over UDP loopback against the trivial controller process: the real-time factor and
    this process's CPU per sensor period (plant, HIL encode / decode, loop; the controller is the
    other process)."""
    from hale_sitl.mavlink.hil import HilLink
    from hale_sitl.runtime.loop import RunLoop
    from hale_sitl.runtime.plant import PlantConfig, make_plant

    plant = make_plant(PlantConfig(), fa=fa)
    plant.compiled_period = compiled_step
    hil = HilLink("udpin:127.0.0.1:0")
    url = f"udpout:127.0.0.1:{hil.transport.local_address[1]}"
    proc = multiprocessing.get_context("fork").Process(
        target=trivial_controller, args=(url, [float(v) for v in plant.trim_command], sim_s * 10 + 30))
    proc.start()
    try:
        loop = RunLoop(plant, "lockstep", hil=hil, connect_timeout_s=20.0)
        loop.wait_for_autopilot()
        c0 = time.process_time()
        st = loop.run(sim_s)
        cpu = time.process_time() - c0
    finally:
        proc.join(timeout=10)
        if proc.is_alive():
            proc.terminate()
        hil.close()
    return {"real_time_factor": round(st.real_time_factor, 2),
            "plant_process_cpu_us_per_period": round(cpu / max(st.steps, 1) * 1e6, 1)}


# ------------------------------------------------------------------ the period, stage by stage
class _NullTransport:
    """What HilLink needs of a transport to encode and count, sending nowhere (the encode stage)."""

    def __new__(cls):
        from hale_sitl.mavlink.transport import Transport

        class Null(Transport):
            def _targets(self, peer):
                return [None]

            def _send_to(self, data, peer):
                self.bytes_out.append(data)

            def _read(self, wait_s):
                return []

        t = Null()
        t.bytes_out = []
        return t


def period_stages_us(plant, n=400, truth_state=True, elastic_every=1):
    """us per sensor period of each stage of Plant.step, measured one stage at a time on the plant
    held at its current state (best of a few blocks), and the period's HIL datagram."""
    import numpy as np

    from hale_sitl.mavlink.hil import HilLink

    k, mt, act = plant.kernel, plant.fa.tensors, plant.actuators
    cmd = plant.trim_command.copy()
    for _ in range(50):
        plant.step(cmd)
    x, u, env, h, ns, t = plant.x, act.u, plant.env, plant.h, plant.config.substeps, plant.time_s
    out = {}
    out["actuators"] = per_call_us(lambda: (act.set_command(cmd), act.advance(plant.dt, t)), n=n)
    out["physics_rk4"] = per_call_us(k.rk4_trajectory, (t, x, u, env, mt, h, ns), n=n)
    if plant.recorder is not None:
        rec = plant.recorder

        def truth_rows():
            traj, V = k.rk4_trajectory_velocities(t, x, u, env, mt, h, ns, ns)
            d, _ = plant._derived(traj, V)
            for i in range(ns):
                rec.append(t + (i + 1) * h, traj[i], u, act.command, d[i])

        out["truth_row"] = max(per_call_us(truth_rows, n=n) - out["physics_rk4"], 0.0)
    aux = plant.aux
    out["checks"] = per_call_us(lambda: (plant._check_state(), plant._check_air(aux)), n=n)
    alt = plant.altitude_m()
    out["environment"] = per_call_us(lambda: (plant.isa(alt), plant._env()), n=n)
    tips = plant._check_state()[1]
    out["auxiliary"] = per_call_us(plant._auxiliary, (tips,), n=n)
    step0 = plant.step_index

    def measure():
        plant.step_index += 1  # a GPS fix every gps_every periods, as in the run
        return plant._measure(aux)

    out["sensors"] = per_call_us(measure, n=n)
    plant.step_index = step0
    # encode: the period's messages through the HIL link, to bytes (no socket)
    hil = HilLink(transport=_NullTransport(), wing_channels=plant.sensors.wing_set.names, truth=truth_state,
                  elastic_rate_hz=250.0 / elastic_every if truth_state else None)
    if truth_state:
        hil.streams.set_interval(115, 4000.0)  # HIL_STATE_QUATERNION (id 115) at 250 Hz, as --state-rate asks
    o = plant.output
    i = [0]

    def encode():
        i[0] += 1
        ts = i[0] * plant.dt
        with hil.coalesced():
            if i[0] % plant.gps_every == 0:
                hil.send_gps(ts, o.gps if o.gps is not None else _gps_of(plant))
            hil.send_state(ts, o.truth)
            hil.send_elastic(ts, o.elastic)
            hil.send_wing(ts, o.wing)
            hil.send_sensors(ts, o.imu)

    out["encode"] = per_call_us(encode, n=n)
    hil.transport.bytes_out.clear()
    i[0] = plant.gps_every - 1
    encode()  # one period with a GPS fix: the datagram the socket and decode stages move
    datagram = hil.transport.bytes_out[-1]
    return out, datagram


def _gps_of(plant):
    from hale_sitl.records import GpsSample

    tr = plant.output.truth
    return GpsSample(tr.time_s, tr.lat_deg, tr.lon_deg, tr.alt_m, tr.vel_ned_m_s)


def link_stages_us(datagram: bytes, n=2000) -> dict:
    """socket: one datagram plant -> autopilot and the 58-byte answer back on loopback; decode:
    the autopilot's parse of the datagram into SI records and the plant's of the answer."""
    from hale_sitl.mavlink import channels, codec, elastic, wingsens
    from hale_sitl.mavlink.framing import FrameParser, LinkCounters
    from pymavlink.dialects.v20 import common as M

    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    b.bind(("127.0.0.1", 0))
    mav = M.MAVLink(None, 1, 1)
    answer = channels.encode_hil_actuator_controls(1.0, [0.5] * 7, lockstep=True).pack(mav)
    pa, pb = a.getsockname(), b.getsockname()

    def round_trip():
        a.sendto(datagram, pb)
        b.recvfrom(65536)
        b.sendto(answer, pa)
        a.recvfrom(65536)

    out = {"socket": per_call_us(round_trip, n=n)}  # both ends in this thread: its CPU is the system calls
    a.close()
    b.close()
    parser_ap, parser_plant = FrameParser(LinkCounters()), FrameParser(LinkCounters())
    dec = elastic.ElasticDecoder()

    def decode():
        for msg, _frame in parser_ap.feed(datagram):
            kind = msg.get_type()
            if kind == "HIL_SENSOR":
                codec.decode_hil_sensor(msg)
            elif kind == "HIL_GPS":
                codec.decode_hil_gps(msg)
            elif kind == "HIL_STATE_QUATERNION":
                codec.decode_hil_state_quaternion(msg)
            elif kind == "DEBUG_FLOAT_ARRAY":
                if wingsens.is_wingsens(msg):
                    wingsens.decode_wingsens(msg)
                else:
                    dec.feed(msg)
        for msg, _frame in parser_plant.feed(answer):
            channels.decode_actuators(msg)

    out["decode"] = per_call_us(decode, n=n)
    return out


# ------------------------------------------------------------------ loops
def trivial_controller(url: str, trim, max_wall_s: float) -> None:
    """Answer every HIL_SENSOR with the trim command (lockstep flag set)."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as M

    c = mavutil.mavlink_connection(url, source_system=1, source_component=1, dialect="common")
    c.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_GENERIC, 0, 0, M.MAV_STATE_ACTIVE)
    u = list(trim) + [0.0] * (16 - len(trim))
    end = time.monotonic() + max_wall_s
    idle = time.monotonic()
    while time.monotonic() < end and time.monotonic() - idle < 2.0:
        m = c.recv_match(type="HIL_SENSOR", blocking=True, timeout=0.1)
        if m is None:
            continue
        idle = time.monotonic()
        c.mav.hil_actuator_controls_send(m.time_usec, u, 0, 1)
    c.close()


def _cpu_s(pid: int) -> float:
    """User + system CPU time of a process [s] (/proc/PID/stat), NaN if gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def _children(pid: int) -> dict:
    """{pid: command line} of the processes whose parent is ``pid``."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            if ppid == pid:
                out[int(d.name)] = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError, ValueError):
            continue
    return out


def _truth_rows(log_dir: Path, n_state_cols: int = 53) -> int:
    try:
        return (log_dir / "truth.f64").stat().st_size // (8 * n_state_cols)
    except OSError:
        return 0


def closed_loop(feedback: str, sim_s: float, sensor_rate_hz: float = 250.0) -> dict:
    """``hale-sitl fly --fast --no-gcs`` for ``sim_s`` simulated seconds: its real-time factor,
    and the plant's and the autopilot's CPU per sensor period over the steady part of the run
    (from the truth log's growth: the start-up, trim and gain loading excluded)."""
    with tempfile.TemporaryDirectory() as d:
        log_dir = Path(d) / "fly"
        cmd = [sys.executable, "-m", "hale_sitl.cli", "fly", "--fast", "--no-gcs", "--duration", repr(sim_s),
               "--feedback", feedback, "--log-dir", str(log_dir)]
        import hale_sitl

        root = Path(hale_sitl.__file__).resolve().parents[1]  # the tree under test: its autopilot too
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=root)
        plant_pid = ap_pid = None
        samples = []  # (wall, truth rows, plant cpu, autopilot cpu)
        while p.poll() is None:
            if plant_pid is None or ap_pid is None:
                for pid, line in _children(p.pid).items():
                    if "hale_sitl.cli plant" in line:
                        plant_pid = pid
                    elif "autopilot.main" in line:
                        ap_pid = pid
            if plant_pid and ap_pid:
                samples.append((time.monotonic(), _truth_rows(log_dir), _cpu_s(plant_pid), _cpu_s(ap_pid)))
            time.sleep(0.1)
        res = json.loads((p.stdout.read().strip().splitlines() or ["{}"])[-1])
        try:
            summary = json.loads((log_dir / "plant-summary.json").read_text())
        except (OSError, ValueError):
            summary = {}
    out = {"real_time_factor": res.get("real_time_factor"), "exit": res.get("exit"),
           "round_trip_p50_ms": res.get("round_trip_p50_ms")}
    if "hil_spin_caught" in summary:  # the plant's lockstep waits: answered while polling / blocked
        out["plant_spin_caught"], out["plant_spin_blocked"] = summary["hil_spin_caught"], summary["hil_spin_blocked"]
    good = [s for s in samples if s[1] > 0 and s[2] == s[2] and s[3] == s[3]]
    if len(good) >= 2:
        (w0, r0, p0, a0), (w1, r1, p1, a1) = good[0], good[-1]
        periods = (r1 - r0) / 2.0  # two truth rows (physics steps) per sensor period
        if periods > 0:
            out["plant_cpu_us_per_period"] = round((p1 - p0) / periods * 1e6, 1)
            out["autopilot_cpu_us_per_period"] = round((a1 - a0) / periods * 1e6, 1)
            out["wall_us_per_period"] = round((w1 - w0) / periods * 1e6, 1)
            # > 0: the two processes computed at the same time (the lockstep pipeline: the plant's
            # truth log and GCS while the autopilot computes, the autopilot's log while the plant
            # steps); < 0: neither ran (wake-ups, a busy machine); the spin's polling counts as CPU
            out["overlap_us_per_period"] = round(out["plant_cpu_us_per_period"] + out["autopilot_cpu_us_per_period"]
                                                 - out["wall_us_per_period"], 1)
            out["steady_real_time_factor"] = round(periods / sensor_rate_hz / (w1 - w0), 2)
    return out


class _StageTimer:
    """Thread CPU [us] spent inside wrapped methods, inclusive, summed per stage (one process)."""

    def __init__(self) -> None:
        self.cpu, self.wall, self.calls = {}, {}, {}

    def wrap(self, owner, name: str, stage: str) -> None:
        f = getattr(owner, name)
        cpu, wall, calls = self.cpu, self.wall, self.calls
        cpu[stage], wall[stage], calls[stage] = 0.0, 0.0, 0
        tt, mono = time.thread_time, time.monotonic

        def timed(*a, **k):
            c0, w0 = tt(), mono()
            try:
                return f(*a, **k)
            finally:
                cpu[stage] += tt() - c0
                wall[stage] += mono() - w0
                calls[stage] += 1

        setattr(owner, name, timed)


def live_plant(feedback: str, sim_s: float, argv_extra=()) -> tuple[int, dict]:
    """Run the plant of ``fly --fast --no-gcs --feedback FEEDBACK`` in this process (``hale-sitl plant
    --lockstep``, as ``fly`` starts it) for ``sim_s`` simulated seconds against the bundled autopilot
    in a subprocess, as ``fly`` starts it: (exit code, the plant's summary).  Wrap what is to be
    measured before calling."""
    import threading

    from hale_sitl import cli, cli_fly

    gains = cli_fly._gains_path(argparse.Namespace(gains=None, aircraft=None, modes=(2, 2), altitude=18000.0))
    with tempfile.TemporaryDirectory() as d:
        ready = Path(d) / "ready.json"
        argv = ["plant", "--hil", "udpin:127.0.0.1:0", "--lockstep", "--ready-file", str(ready), "--log-dir", d,
                "--duration", repr(sim_s)] + (["--no-truth"] if feedback == "estimated" else []) + list(argv_extra)
        procs = []

        def autopilot():
            for _ in range(6000):
                if ready.exists():
                    break
                time.sleep(0.05)
            port = json.loads(ready.read_text())["hil"].rsplit(":", 1)[1]
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "autopilot.main", "--hil", f"udpout:127.0.0.1:{port}", "--gains", str(gains),
                 "--feedback", feedback, "--log-dir", d, "--airspeed", "50.0", "--no-gcs"],
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))

        th = threading.Thread(target=autopilot, daemon=True)
        th.start()
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = cli.main(argv)
        th.join()
        for p in procs:  # as fly: the plant ends the run, the autopilot is told to stop
            p.terminate()
            p.wait(timeout=30)
        if code != 0:
            raise RuntimeError(f"the plant exited {code}: {err.getvalue()[-2000:]}")
        summary = json.loads((Path(d) / "plant-summary.json").read_text())
    return code, summary


def plant_live_stages(feedback: str, sim_s: float) -> dict:
    """The plant's per-period cost in a live ``fly --fast`` (this process is the plant: the
    ``hale-sitl plant --lockstep`` of ``fly``; the bundled autopilot a subprocess as ``fly``
    starts it), split by the run loop's stages in thread CPU time [us per period]: ``step``
    (Plant.step), ``send`` (the period's messages built, encoded, the datagram sent, the sent
    frames' tlog records), of it ``sendto`` and ``tlog_sent``, ``truth_rows`` (the previous
    step's rows, written while the autopilot computes), ``wait`` (the lockstep wait: spin, receive,
    parse, decode; its wall time too), of it ``handle`` (the answer to an ActuatorCommand) and
    ``tlog_received``.  ``critical`` = step + send - tlog_sent + handle: what the autopilot waits
    for besides its own work and the socket; ``off_path`` = truth rows + tlog.  (The window from
    the answer to the next datagram, stage by stage: tools/bench_plant_side.py.)"""
    from hale_sitl.mavlink import hil as hil_mod, tlog as tlog_mod, transport as tr_mod
    from hale_sitl.runtime import loop as loop_mod, plant as plant_mod

    timer = _StageTimer()
    timer.wrap(plant_mod.Plant, "step", "step")
    timer.wrap(plant_mod.Plant, "commit_truth", "truth_rows")
    timer.wrap(loop_mod.RunLoop, "_send", "send")
    timer.wrap(loop_mod.RunLoop, "_lockstep_command", "wait")
    timer.wrap(loop_mod.RunLoop, "run", "run")
    timer.wrap(hil_mod.HilLink, "_handle", "handle")
    timer.wrap(tr_mod.UdpServerTransport, "_send_to", "sendto")
    timer.wrap(tlog_mod.TlogWriter, "write", "tlog_write")
    timer.wrap(tlog_mod.TlogWriter, "write_many", "tlog_write_many")
    timer.wrap(tlog_mod.TlogWriter, "write_received_many", "tlog_received")
    code, summary = live_plant(feedback, sim_s)
    n = max(timer.calls["step"], 1)
    us = {k: round(v / n * 1e6, 1) for k, v in timer.cpu.items()}
    us["tlog_sent"] = round(us.pop("tlog_write") + us.pop("tlog_write_many"), 1)
    us["wait_wall"] = round(timer.wall["wait"] / n * 1e6, 1)
    us["critical"] = round(us["step"] + us["send"] - us["tlog_sent"] + us["handle"], 1)
    us["off_path"] = round(us["truth_rows"] + us["tlog_sent"] + us["tlog_received"], 1)
    us["loop_rest"] = round(us["run"] - us["step"] - us["send"] - us["wait"] - us["truth_rows"], 1)
    return {"feedback": feedback, "exit": code, "periods": n, "real_time_factor": summary.get("real_time_factor"),
            "plant_us_per_period": us}


def batch_only(sim_s: float) -> dict:
    """The rhs inside numba and ``Plant.run`` (sensors on; compiled periods where the tree has
    them) for ``sim_s`` simulated seconds, two runs each without and with a truth log: real-time
    factors per wall second and per CPU second of this process."""
    import hale_sitl
    from hale_sitl.model import dynamics
    from hale_sitl.model.model import FlexibleAircraft
    from hale_sitl.runtime.plant import PlantConfig, make_plant

    fa = FlexibleAircraft.from_file()
    plant = make_plant(PlantConfig(), fa=fa)
    k = dynamics.compiled()
    res = {"tree": str(Path(hale_sitl.__file__).resolve().parents[1]), "load_before": load_average(),
           "rhs_in_kernel_us": round(rhs_in_kernel_us(k, plant.x, plant.trim.u0, plant.env, fa.tensors), 2)}
    for key in ("no_truth_log", "truth_log"):
        res[key] = {"wall": [], "cpu": []}
    for _ in range(2):
        for key in ("no_truth_log", "truth_log"):
            with tempfile.TemporaryDirectory() as log_dir:
                plant = make_plant(PlantConfig(), fa=fa, log_dir=log_dir if key == "truth_log" else None)
                plant.run(0.2)
                w0, c0 = time.monotonic(), time.process_time()
                plant.run(sim_s)
                res[key]["wall"].append(round(sim_s / (time.monotonic() - w0), 2))
                res[key]["cpu"].append(round(sim_s / (time.process_time() - c0), 2))
                plant.close()
    res["load_after"] = load_average()
    return res


# ------------------------------------------------------------------ main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--span", type=float, default=60.0, help="real-time lateness span [s] (60)")
    ap.add_argument("--batch-s", type=float, default=20.0, help="simulated seconds of the batch runs (20)")
    ap.add_argument("--lockstep-s", type=float, default=20.0, help="simulated seconds of the lockstep run (20)")
    ap.add_argument("--fly-s", type=float, default=20.0, help="simulated seconds of each closed-loop run (20)")
    ap.add_argument("--modes", default="full,rigid,estimated", help="feedback modes of the closed loop")
    ap.add_argument("--json", action="store_true", help="print one JSON document instead of a table")
    ap.add_argument("--fly-only", action="store_true",
                    help="only the closed-loop runs (e.g. of another tree: PYTHONPATH=TREE python tools/bench.py --fly-only)")
    ap.add_argument("--two-at-once", action="store_true",
                    help="with --fly-only: two closed loops at the same time per mode (an oversubscribed "
                         "machine, as CI's two test workers; HALE_SITL_SPIN_US=0 for the loop without the spin)")
    ap.add_argument("--step-only", action="store_true",
                    help="only Plant.step's two paths (per-period, compiled one-period kernel) and the lockstep "
                         "run with each (--lockstep-s): one JSON document")
    ap.add_argument("--batch-only", action="store_true",
                    help="only the rhs and the batch plant (Plant.run, two runs each, wall and CPU): one JSON line; "
                         "e.g. of another tree, for a before/after in one session: PYTHONPATH=TREE python "
                         "tools/bench.py --batch-only")
    ap.add_argument("--plant-live", action="store_true",
                    help="only the plant's stages in a live fly --fast per --modes (this process is the plant, "
                         "the bundled autopilot a subprocess; --fly-s simulated seconds): one JSON document")
    args = ap.parse_args(argv)
    if args.plant_live:
        res = {"load_before": load_average(),
               "plant_live": [plant_live_stages(m, args.fly_s) for m in args.modes.split(",") if m],
               "load_after": load_average()}
        print(json.dumps(res, indent=1))
        return 0
    if args.batch_only:
        print(json.dumps(batch_only(args.batch_s)))
        return 0
    if args.step_only:
        from hale_sitl.model.model import FlexibleAircraft

        fa = FlexibleAircraft.from_file()
        res = {"load_before": load_average(), "step_us": step_paths_us(fa)}
        if args.lockstep_s > 0:
            res["lockstep"] = {key: lockstep_run(fa, args.lockstep_s, compiled)
                               for key, compiled in (("per_period_path", False), ("compiled_step", True))}
        res["load_after"] = load_average()
        print(json.dumps(res, indent=1))
        return 0
    if args.fly_only:
        res = {"machine": machine(), "load_before": load_average(), "fly_fast": {}}
        for mode in [m for m in args.modes.split(",") if m]:
            if args.two_at_once:  # two flies at the same time: 4 processes on the machine's cores
                from concurrent.futures import ThreadPoolExecutor

                with ThreadPoolExecutor(2) as pool:
                    res["fly_fast"][mode] = list(pool.map(lambda _i: closed_loop(mode, args.fly_s), range(2)))
            else:
                res["fly_fast"][mode] = closed_loop(mode, args.fly_s)
        res["load_after"] = load_average()
        print(json.dumps(res, indent=1))
        return 0

    from hale_sitl.mavlink.hil import HilLink
    from hale_sitl.model import dynamics
    from hale_sitl.model.model import FlexibleAircraft
    from hale_sitl.runtime.loop import RunLoop
    from hale_sitl.runtime.plant import PlantConfig, make_plant

    res = {"machine": machine(), "load_before": load_average()}
    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731

    fa = FlexibleAircraft.from_file()
    log("compiling / loading the kernel ...")
    plant = make_plant(PlantConfig(), fa=fa)
    k = dynamics.compiled()
    a = (0.0, plant.x, plant.trim.u0, plant.env, fa.tensors)
    c_us = per_call_us(k.rhs, a, 20000)
    in_us = rhs_in_kernel_us(k, *a[1:])
    n_us = per_call_us(dynamics.rhs, a, 200, repeats=3)
    res["rhs_call_us"] = {"compiled_from_python": round(c_us, 2), "compiled_in_kernel": round(in_us, 2),
                          "numpy": round(n_us, 1)}

    log("sensor period, stage by stage ...")
    with tempfile.TemporaryDirectory() as log_dir:
        plant = make_plant(PlantConfig(), fa=fa, log_dir=log_dir)
        stages, datagram = period_stages_us(plant)
        plant.close()
    stages.update(link_stages_us(datagram))
    res["period_datagram_bytes"] = len(datagram)

    log("sensor period with per-point wind ...")
    from hale_sitl.environment.disturbances import OneMinusCosineGust

    plant = make_plant(PlantConfig(), fa=fa)
    plant.set_disturbance(OneMinusCosineGust.of_kind("vertical", 1e6, 1.0, front_position_ned_m=(-1e3, 0, 0)))
    g_stages, _ = period_stages_us(plant, n=200)
    res["period_gust_us"] = {k_: round(v, 1) for k_, v in g_stages.items() if k_ in ("physics_rk4", "environment")}

    log(f"batch: {args.batch_s} s simulated, without and with a truth log ...")
    plant = make_plant(PlantConfig(), fa=fa)
    st = RunLoop(plant, "batch").run(args.batch_s)
    res["batch_real_time_factor"] = round(st.real_time_factor, 2)
    with tempfile.TemporaryDirectory() as log_dir:
        plant = make_plant(PlantConfig(), fa=fa, log_dir=log_dir)
        st = RunLoop(plant, "batch").run(args.batch_s)
        plant.close()
    res["batch_truth_log_real_time_factor"] = round(st.real_time_factor, 2)
    res["physics_rate_hz"], res["sensor_rate_hz"] = plant.config.physics_rate_hz, plant.config.sensor_rate_hz

    log(f"batch, compiled periods (Plant.run): {args.batch_s} s simulated, two runs each, without and with "
        f"a truth log ...")
    compiled_rtf = {"no_truth_log": [], "truth_log": []}
    compiled_cpu = {"no_truth_log": [], "truth_log": []}  # simulated s per s of this thread's CPU
    for _ in range(2):
        for key in compiled_rtf:
            with tempfile.TemporaryDirectory() as log_dir:
                plant = make_plant(PlantConfig(), fa=fa, log_dir=log_dir if key == "truth_log" else None)
                w0, c0 = time.monotonic(), time.thread_time()
                plant.run(args.batch_s)
                compiled_rtf[key].append(round(args.batch_s / (time.monotonic() - w0), 2))
                compiled_cpu[key].append(round(args.batch_s / (time.thread_time() - c0), 2))
                plant.close()
    res["batch_compiled_real_time_factor"] = compiled_rtf
    res["batch_compiled_cpu_real_time_factor"] = compiled_cpu
    with tempfile.TemporaryDirectory() as log_dir:
        res["compiled_period_us"] = {
            "no_truth_log": {k_: round(v, 2) for k_, v in compiled_period_us(make_plant(PlantConfig(), fa=fa)).items()},
            "truth_log": {k_: round(v, 2) for k_, v in
                          compiled_period_us(make_plant(PlantConfig(), fa=fa, log_dir=log_dir)).items()}}

    log("Plant.step: per-period path and compiled one-period kernel ...")
    res["step_us"] = step_paths_us(fa)
    if args.lockstep_s > 0:
        log(f"lockstep over UDP, trivial controller: {args.lockstep_s} s simulated, per-period path and "
            f"compiled step ...")
        res["lockstep"] = {key: lockstep_run(fa, args.lockstep_s, compiled)
                           for key, compiled in (("per_period_path", False), ("compiled_step", True))}
        res["lockstep_trivial_real_time_factor"] = res["lockstep"]["compiled_step"]["real_time_factor"]

    if args.fly_s > 0:
        res["fly_fast"] = {}
        for mode in [m for m in args.modes.split(",") if m]:
            log(f"hale-sitl fly --fast --feedback {mode}: {args.fly_s} s simulated ...")
            res["fly_fast"][mode] = closed_loop(mode, args.fly_s)
        ap_us = [v.get("autopilot_cpu_us_per_period") for v in res["fly_fast"].values()]
        ap_us = [v for v in ap_us if v is not None]
        if ap_us:
            stages["autopilot"] = max(ap_us)  # the costliest mode's autopilot CPU per period

    total = sum(stages.values())
    res["period_us"] = {name: {"us": round(v, 1), "share": round(v / total, 3)} for name, v in stages.items()}
    res["period_us_total"] = round(total, 1)

    if args.span > 0:
        log(f"real time at 250 Hz: {args.span} s ...")
        plant = make_plant(PlantConfig(), fa=fa)
        st = RunLoop(plant, "realtime").run(args.span)
        p50, p99 = st.lateness_percentiles_ms((50, 99))
        res["realtime"] = {"span_s": args.span, "steps": st.steps, "late_steps_over_1ms": st.late_steps,
                           "lateness_p50_ms": round(p50, 3), "lateness_p99_ms": round(p99, 3),
                           "lateness_max_ms": round(max(st.lateness_s) * 1e3, 3),
                           "real_time_factor": round(st.real_time_factor, 4)}
    res["load_after"] = load_average()
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    m = res["machine"]
    print(f"machine   {m['platform']} | {m['cpu']} | {m['cpu_count']} CPUs | Python {m['python']} "
          f"| numpy {m['numpy']} | numba {m['numba']} | load {res['load_before']} -> {res['load_after']}")
    r = res["rhs_call_us"]
    print(f"rhs       compiled {r['compiled_from_python']:.1f} us from Python, {r['compiled_in_kernel']:.2f} us inside "
          f"numba; numpy {r['numpy']:.0f} us")
    print(f"period    {res['period_us_total']:.0f} us per sensor period (stages measured one at a time; "
          f"autopilot: its CPU in the closed loop):")
    for name, v in res["period_us"].items():
        print(f"  {name:14s} {v['us']:8.1f} us  {100 * v['share']:5.1f} %")
    pg = res["period_gust_us"]
    print(f"gust      physics (RK4) {pg['physics_rk4']:.1f} us, environment {pg['environment']:.1f} us "
          f"(wind at every aerodynamic point)")
    print(f"batch     real-time factor {res['batch_real_time_factor']:.2f} (sensors on, no truth log), "
          f"{res['batch_truth_log_real_time_factor']:.2f} with a truth log "
          f"(physics {res['physics_rate_hz']:.0f} Hz, sensors {res['sensor_rate_hz']:.0f} Hz)")
    c = res["batch_compiled_real_time_factor"]
    cc = res["batch_compiled_cpu_real_time_factor"]
    print(f"batch     compiled periods (Plant.run, sensors on): real-time factor {c['no_truth_log']} (two runs, no "
          f"truth log), {c['truth_log']} with a truth log; per CPU second (load-independent): {cc['no_truth_log']}, "
          f"{cc['truth_log']}")
    for key, v in res["compiled_period_us"].items():
        parts = ", ".join(f"{name} {us:.1f}" for name, us in v.items() if name != "total")
        print(f"  {key:14s} {v['total']:6.1f} us per period: {parts} us (inside numba; rest = actuators, checks, "
              f"environment, sensors, truth rows, Python)")
    for key, v in res["step_us"].items():
        print(f"step      {key:30s} {v['held']:7.1f} us held command, {v['command_each_period']:7.1f} us a new "
              f"command each period (thread CPU per Plant.step)")
    for key, v in res.get("lockstep", {}).items():
        print(f"lockstep  {key:16s} real-time factor {v['real_time_factor']:.2f}, plant process CPU "
              f"{v['plant_process_cpu_us_per_period']:.1f} us per period (UDP loopback, trivial pymavlink "
              f"controller process)")
    for mode, v in res.get("fly_fast", {}).items():
        print(f"fly       --fast --feedback {mode:9s} real-time factor {v.get('real_time_factor')}  (steady "
              f"{v.get('steady_real_time_factor')}; per period: wall {v.get('wall_us_per_period')} us, plant CPU "
              f"{v.get('plant_cpu_us_per_period')} us, autopilot CPU {v.get('autopilot_cpu_us_per_period')} us, "
              f"overlap {v.get('overlap_us_per_period')} us; plant waits caught by the spin "
              f"{v.get('plant_spin_caught')}, blocked {v.get('plant_spin_blocked')})")
    if "realtime" in res:
        rt = res["realtime"]
        print(f"realtime  {rt['steps']} steps over {rt['span_s']:.0f} s: lateness p50 {rt['lateness_p50_ms']:.3f} ms, "
              f"p99 {rt['lateness_p99_ms']:.3f} ms, max {rt['lateness_max_ms']:.3f} ms, late (> 1 ms) {rt['late_steps_over_1ms']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
