"""Where the bundled autopilot's time goes, per sensor period (issue 9).

Two measurements:

* ``live``: the plant in lockstep over UDP loopback (as ``hale-sitl fly --fast --no-gcs`` starts it)
  and the autopilot in this process, optionally under cProfile; prints the autopilot's CPU per
  period (``time.process_time`` over the steady part: the first seconds, imports, trim and the
  first GPS fix excluded), the real-time factor, and with ``--profile`` the cumulative time of the
  autopilot's components per period.
* ``replay``: the periods a flight's autopilot received (its ``autopilot-hil.tlog``) fed again,
  without sockets, to a fresh autopilot: CPU per period of decode + step + encode alone, and the
  component breakdown with ``--profile``.

    python tools/bench_autopilot.py live --feedback full --duration 20 [--profile]
    hale-sitl fly --fast --no-gcs --duration 20 --feedback full --log-dir /tmp/rec   # a recording
    python tools/bench_autopilot.py replay /tmp/rec --feedback full [--profile] \
        [--packages autopilot,tests.test_autopilot_speed_reference]

On a loaded machine (CPU time moves with the load), ``instructions`` counts the replay's machine
instructions per period under valgrind (deterministic; ~1 min of setup)::

    python tools/bench_autopilot.py instructions /tmp/rec --feedback full [--periods 1000]

``--packages`` times several copies of the autopilot on the same recording, alternated: the
package ``autopilot`` and the frozen copy of it as it was before issue 9's changes
(tests/test_autopilot_speed_reference) give the before/after of one session.  With ``--profile``
the breakdown is given as cProfile measured it (inflated by its per-call overhead) and scaled to
the un-profiled median CPU per period (each component's share times that).

The machine is shared: compare figures of one run, and read the load average printed with them.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

COMPONENTS = {
    # label: (file suffix, function name) whose cumulative time is that component's
    "receive + decode (transport.recv, HilClient.poll)": ("autopilot/hil_client.py", "poll"),
    "estimator (Estimator.update)": ("autopilot/estimator.py", "update"),
    "  nav EKF predict": ("autopilot/nav_ekf.py", "predict"),
    "  nav EKF fuse_baro": ("autopilot/nav_ekf.py", "fuse_baro"),
    "  nav EKF fuse_gps": ("autopilot/nav_ekf.py", "fuse_gps"),
    "  nav EKF fuse_mag_heading": ("autopilot/nav_ekf.py", "fuse_mag_heading"),
    "  modal KF step": ("autopilot/modal_kf.py", "step"),
    "estimator.applied (actuator model)": ("autopilot/estimator.py", "applied"),
    "measurement from truth (MeasurementBuilder.build)": ("autopilot/measure.py", "build"),
    "guidance/modes (FlightManager.targets)": ("autopilot/flight.py", "targets"),
    "control law (Controller.update)": ("autopilot/control.py", "update"),
    "  schedule lookup (GainSchedule.at)": ("autopilot/schedule.py", "at"),
    "encode + send (HilClient.send_controls)": ("autopilot/hil_client.py", "send_controls"),
    "log (AutopilotLog.append)": ("autopilot/log.py", "append"),
    "log (AutopilotLog.slot + commit)": ("autopilot/log.py", "slot|commit"),
    "step total (Autopilot.step)": ("autopilot/main.py", "step"),
    "GCS services (VehicleServices.update)": ("hale_sitl/mavlink/vehicle.py", "update"),
}


def load_average() -> list:
    return [round(x, 2) for x in os.getloadavg()]


def gains_path() -> Path:
    from hale_sitl.analysis.schedule import cached_schedule
    from hale_sitl.cli_fly import DEFAULT_SPEEDS
    from hale_sitl.model.model import FlexibleAircraft

    return cached_schedule(FlexibleAircraft.from_file(), DEFAULT_SPEEDS, 18000.0)


def breakdown(prof: cProfile.Profile, periods: int, package: str = "autopilot") -> dict:
    """Cumulative time [us per period] of each component (cProfile's own overhead included: read
    the shares, the absolute CPU is the un-profiled run's).  ``package``: which copy of the
    autopilot the files ``autopilot/...`` of :data:`COMPONENTS` are (e.g. the frozen reference)."""
    st = pstats.Stats(prof)
    pkg_dir = package.replace(".", "/")
    out = {}
    for label, (suffix, names) in COMPONENTS.items():
        if suffix.startswith("autopilot/"):
            suffix = pkg_dir + suffix[len("autopilot"):]
        total = 0.0
        for (fname, _line, func), (_cc, _nc, _tt, ct, _callers) in st.stats.items():
            if func in names.split("|") and fname.replace(os.sep, "/").endswith(suffix):
                total += ct
        out[label] = round(total / max(periods, 1) * 1e6, 1)
    return out


def live(args) -> dict:
    """Plant subprocess (lockstep, UDP loopback) + the autopilot in this process."""
    import autopilot.main as apm

    gains = Path(args.gains) if args.gains else gains_path()
    with tempfile.TemporaryDirectory() as d:
        log_dir = Path(args.log_dir) if args.log_dir else Path(d)
        log_dir.mkdir(parents=True, exist_ok=True)
        ready = log_dir / "plant-ready.json"
        ready.unlink(missing_ok=True)
        plant_cmd = [sys.executable, "-m", "hale_sitl.cli", "plant", "--hil", "udpin:127.0.0.1:0", "--lockstep",
                     "--ready-file", str(ready), "--log-dir", str(log_dir), "--speed", "50.0", "--altitude",
                     "18000.0", "--seed", str(args.seed), "--duration", repr(args.duration)]
        if args.feedback == "estimated":
            plant_cmd.append("--no-truth")
        if args.perturb:
            plant_cmd += ["--perturb", args.perturb]
        pin = None
        if args.pin:  # the plant on the first CPU, this process (the autopilot) on the second
            cpus = sorted(os.sched_getaffinity(0))
            if len(cpus) < 2:
                raise SystemExit("--pin needs two CPUs")
            pin = (cpus[0], cpus[1])
        plant = subprocess.Popen(plant_cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, cwd=ROOT,
                                 preexec_fn=(lambda: os.sched_setaffinity(0, {pin[0]})) if pin else None)
        if pin:
            os.sched_setaffinity(0, {pin[1]})
        try:
            while not ready.exists():
                if plant.poll() is not None:
                    raise SystemExit(f"plant exited {plant.returncode}")
                time.sleep(0.05)
            port = json.loads(ready.read_text())["hil"].rsplit(":", 1)[1]
            argv = ["--hil", f"udpout:127.0.0.1:{port}", "--gains", str(gains), "--feedback", args.feedback,
                    "--mode", "CRUISE", "--log-dir", str(log_dir), "--airspeed", "50.0",
                    "--duration", repr(args.duration)] + (["--gcs", args.gcs] if args.gcs else ["--no-gcs"])
            a = apm.build_parser().parse_args(argv)
            ap = apm.Autopilot(a, apm.GainSchedule.load(gains), log_dir)
            marks = []  # (steps, cpu, wall) at each step
            step = ap.step

            usage = {}  # steps -> resource usage (user/system CPU, context switches) at the warm-up's end and later

            def timed_step(fr):
                step(fr)
                marks.append((time.process_time(), time.perf_counter()))
                if len(marks) == warm + 1 or len(marks) % 250 == 0:
                    usage[len(marks)] = resource.getrusage(resource.RUSAGE_SELF)

            ap.step = timed_step
            prof = cProfile.Profile(time.process_time) if args.profile else None  # CPU, not the waits
            warm = int(args.warmup_s * 250)
            split = _Split(ap, lambda: len(marks) >= warm) if args.split else None
            if prof is not None:
                # profile only the steady part: enable after the warm-up steps
                def prof_step(fr, _inner=timed_step):
                    if len(marks) == warm:
                        prof.enable()
                    _inner(fr)

                ap.step = prof_step
            import threading

            def watch():  # the plant ends the run (its duration): stop the autopilot then
                plant.wait()
                ap.stop_reason = ap.stop_reason or "plant exited"

            threading.Thread(target=watch, daemon=True).start()
            try:
                ap.run()
            finally:
                if prof is not None:
                    prof.disable()
                ap.close()
            plant.wait(timeout=60)
        finally:
            if plant.poll() is None:
                plant.terminate()
                plant.wait()
        summary = json.loads((log_dir / "plant-summary.json").read_text()) if (log_dir / "plant-summary.json").exists() else {}
    n = len(marks) - warm - 1
    out = {"feedback": args.feedback, "periods_measured": n, "load": load_average(),
           "plant_real_time_factor": summary.get("real_time_factor")}
    if n > 0:
        (c0, w0), (c1, w1) = marks[warm], marks[-1]
        out["autopilot_cpu_us_per_period"] = round((c1 - c0) / n * 1e6, 1)
        out["wall_us_per_period"] = round((w1 - w0) / n * 1e6, 1)
        out["steady_real_time_factor"] = round(n / 250.0 / (w1 - w0), 2)
        k0, k1 = warm + 1, max(usage)
        if k1 > k0:  # user / system CPU and context switches per period (the kernel's share of the receive)
            u0, u1, m = usage[k0], usage[k1], k1 - k0
            out["rusage_per_period"] = {"user_us": round((u1.ru_utime - u0.ru_utime) / m * 1e6, 1),
                                        "system_us": round((u1.ru_stime - u0.ru_stime) / m * 1e6, 1),
                                        "voluntary_switches": round((u1.ru_nvcsw - u0.ru_nvcsw) / m, 2),
                                        "involuntary_switches": round((u1.ru_nivcsw - u0.ru_nivcsw) / m, 2)}
        if split is not None:
            out["split_cpu_us_per_period (un-profiled)"] = split.per_period(n)
        if prof is not None:
            out["profile_us_per_period (cProfile, inflated)"] = breakdown(prof, n)
            if args.pstats:
                prof.dump_stats(args.pstats)
    return out


class _Split:
    """``live --split``: the autopilot's CPU (``time.process_time``) per period accumulated in its
    parts, without cProfile's per-call overhead: the socket reads (the transport's ``_read``: the
    waits' system calls and the wake-ups), the rest of the receive (framing, decode, tlog: what
    ``HilClient.poll`` costs beyond the reads), the answer (``HilClient.send_controls``: encode,
    tlog, ``sendto``), and the step less the answer (estimator, control, log)."""

    def __init__(self, ap, measuring) -> None:
        self.t = {"socket reads (transport._read)": 0.0, "receive less reads (framing, decode, tlog)": 0.0,
                  "answer (send_controls: encode, tlog, sendto)": 0.0, "step less answer": 0.0}
        self.measuring = measuring
        hil, tr = ap.hil, ap.hil.transport
        clock = time.process_time
        keys = list(self.t)
        acc = self.t
        read, poll, send, step = tr._read, hil.poll, hil.send_controls, ap.step
        inner = {"read": 0.0, "send": 0.0}

        def timed_read(wait_s):
            c = clock()
            try:
                return read(wait_s)
            finally:
                inner["read"] += clock() - c

        def timed_poll(*a, **k):
            inner["read"] = 0.0
            c = clock()
            try:
                return poll(*a, **k)
            finally:
                if measuring():
                    total = clock() - c
                    acc[keys[0]] += inner["read"]
                    acc[keys[1]] += total - inner["read"]

        def timed_send(*a, **k):
            c = clock()
            try:
                return send(*a, **k)
            finally:
                inner["send"] += clock() - c

        def timed_step(fr):
            inner["send"] = 0.0
            c = clock()
            try:
                return step(fr)
            finally:
                if measuring():
                    total = clock() - c
                    acc[keys[2]] += inner["send"]
                    acc[keys[3]] += total - inner["send"]

        tr._read, hil.poll, hil.send_controls, ap.step = timed_read, timed_poll, timed_send, timed_step

    def per_period(self, n: int) -> dict:
        return {k: round(v / n * 1e6, 1) for k, v in self.t.items()}


# ------------------------------------------------------------------ replay
_AUTOPILOT_SENDS = ("HIL_ACTUATOR_CONTROLS", "COMMAND_LONG", "HEARTBEAT")
"""What the autopilot's end of a HIL tlog holds that it sent (and heartbeats, of either side, which
only count): left out of a replay."""


def tlog_periods(path) -> list[bytes]:
    """The plant's datagrams of a flight from the autopilot's HIL tlog: the frames it received,
    one ``bytes`` per sensor period (everything up to and including each HIL_SENSOR)."""
    from hale_sitl.mavlink.framing import FrameParser, LinkCounters

    data = Path(path).read_bytes()
    parser = FrameParser(LinkCounters())
    periods, current, i = [], [], 0
    while i + 8 + 3 <= len(data):
        j = i + 8
        if data[j] == 0xFD:
            n = 10 + data[j + 1] + 2 + (13 if data[j + 2] & 1 else 0)
        else:
            n = 6 + data[j + 1] + 2
        frame = data[j:j + n]
        i = j + n
        msgs = parser.feed(frame)
        if not msgs:
            continue
        kind = msgs[0][0].get_type()
        if kind in _AUTOPILOT_SENDS:
            continue
        current.append(frame)
        if kind == "HIL_SENSOR":
            periods.append(b"".join(current))
            current = []
    return periods


class ReplayTransport:
    """Stands for the autopilot's HIL transport: each ``recv`` parses the next recorded period's
    datagram (the framing and decoding of the real link); ``send`` packs and keeps what is sent."""

    def __init__(self, periods, system_id=1, component_id=1, light_messages: bool = False) -> None:
        from pymavlink.dialects.v20 import common as M

        from hale_sitl.mavlink.framing import FrameParser, LinkCounters

        self.counters = LinkCounters()
        self.light_messages = light_messages
        self._parser = FrameParser(self.counters, light=light_messages)
        self._periods = iter(periods)
        self._mav = M.MAVLink(self, srcSystem=system_id, srcComponent=component_id)
        self.sent: list[bytes] = []
        self.time_s = 0.0

    def write(self, packet) -> None:  # pymavlink's file API
        self.sent.append(bytes(packet))

    def send(self, msg, time_s=None, peer=None) -> None:
        self._mav.send(msg)

    def recv(self, timeout_s=0.0, time_s=None, max_messages=4096) -> list:
        data = next(self._periods, None)
        return [] if data is None else [m for m, _ in self._parser.feed(data)]

    def close(self) -> None:
        pass


def replay_setup(package, periods, gains, feedback: str, log_dir):
    """``package``'s autopilot with the recorded periods as its HIL link (:class:`ReplayTransport`,
    light records when the link it opened gives them): ``(autopilot, transport)``."""
    import importlib

    apm = importlib.import_module(f"{package}.main")
    argv = ["--hil", "udpout:127.0.0.1:9", "--gains", str(gains), "--feedback", feedback, "--mode", "CRUISE",
            "--log-dir", str(log_dir), "--airspeed", "50.0", "--no-gcs"]
    args = apm.build_parser().parse_args(argv)
    ap = apm.Autopilot(args, apm.GainSchedule.load(gains), Path(log_dir))
    ap.hil.transport.close()
    fake = ReplayTransport(periods, light_messages=getattr(ap.hil.transport, "light_messages", False))
    ap.hil.transport = fake
    return ap, fake


def replay_autopilot(package, periods, gains, feedback: str, log_dir, timer=None, answers=None) -> list[bytes]:
    """Fly ``package``'s autopilot (``autopilot``, or a copy of it) through the recorded periods
    without sockets; returns every frame it sent (HIL_ACTUATOR_CONTROLS and the rest), in order.
    ``timer(n_steps)`` is called after each step when given; ``answers`` (a list), when given,
    gets each period's time [s, perf_counter] from the start of its receive to the end of its
    answer (``HilClient.send_controls``): the autopilot's share of the lockstep's critical path."""
    ap, fake = replay_setup(package, periods, gains, feedback, log_dir)
    if answers is not None:
        clock, started = time.perf_counter, [0.0]
        poll, send = ap.hil.poll, ap.hil.send_controls

        def timed_poll(*a, **k):
            started[0] = clock()
            return poll(*a, **k)

        def timed_send(*a, **k):
            send(*a, **k)
            answers.append(clock() - started[0])

        ap.hil.poll, ap.hil.send_controls = timed_poll, timed_send
    n = 0
    try:
        for _ in range(len(periods)):
            for fr in ap.hil.poll(0.0, armed=ap.flight.armed):
                if fr.time_usec <= ap._last_time_usec:
                    # a period the plant sent again (its lockstep timeout, on a loaded machine): answered
                    # again and never stepped twice, as Autopilot.run does
                    ap.hil.send_controls(fr.time_usec, ap.controls, armed=ap.flight.armed)
                    continue
                ap._last_time_usec = fr.time_usec
                ap.step(fr)
                n += 1
                if timer is not None:
                    timer(n)
    finally:
        ap.close()
    return fake.sent


def replay(args) -> dict:
    """CPU per period of each package's autopilot on the recorded periods (``--repeats`` runs,
    alternating the packages), and with ``--profile`` each component's share from one cProfile
    run, also scaled to the un-profiled median (us per period: what the component costs)."""
    import time as _time

    periods = tlog_periods(Path(args.log_dir) / "autopilot-hil.tlog")
    gains = Path(args.gains) if args.gains else gains_path()
    warm = int(args.warmup_s * 250)
    packages = args.packages.split(",")
    out = {"feedback": args.feedback, "periods": len(periods), "load_before": load_average()}
    blocks = {p: [] for p in packages}  # CPU per period of each block of 250 periods, every run

    answer_blocks = {p: [] for p in packages}  # median receive-to-answer time of each block

    def run(package, prof=None, answers=None):
        marks = []

        def timer(n):
            if n == warm and prof is not None:
                prof.enable()
            marks.append(_time.process_time())

        with tempfile.TemporaryDirectory() as d:
            try:
                replay_autopilot(package, periods, gains, args.feedback, d, timer, answers)
            finally:
                if prof is not None:
                    prof.disable()
        return marks

    for _ in range(args.repeats):
        for package in packages:
            answers = []
            marks = run(package, answers=answers)
            blocks[package] += [(marks[k + 250] - marks[k]) / 250 * 1e6 for k in range(warm, len(marks) - 250, 250)]
            answer_blocks[package] += [sorted(answers[k:k + 250])[125] * 1e6 for k in range(warm, len(answers) - 250, 250)]
    for package in packages:
        b = sorted(blocks[package])
        a = sorted(answer_blocks[package])
        res = {"cpu_us_per_period_best_block": round(b[0], 1), "cpu_us_per_period_median_block": round(b[len(b) // 2], 1),
               "receive_to_answer_us_best_block": round(a[0], 1), "receive_to_answer_us_median_block": round(a[len(a) // 2], 1)}
        if args.profile:
            prof = cProfile.Profile(_time.process_time)
            marks = run(package, prof)
            n = len(marks) - warm - 1
            raw = breakdown(prof, n, package)
            total = raw["receive + decode (transport.recv, HilClient.poll)"] + raw["step total (Autopilot.step)"]
            res["profile_us_per_period (cProfile, inflated)"] = raw
            res["profile_scaled_to_median_us_per_period"] = {
                k: round(v / total * res["cpu_us_per_period_median_block"], 1) for k, v in raw.items() if total}
            if args.pstats:
                prof.dump_stats(f"{args.pstats}.{package}")
        out[package] = res
    out["load_after"] = load_average()
    return out


def instructions(args) -> dict:
    """Machine instructions per period of the replay (``instructions``): the periods after the
    warm-up replayed inside ``functools.reduce``, run under valgrind's callgrind collecting only
    within that call (``--toggle-collect=functools_reduce``).  Deterministic (``PYTHONHASHSEED=0``):
    a figure a loaded machine does not move, for comparing two trees; it counts work, not time
    (a numpy call or a cache miss costs more time per instruction than the interpreter)."""
    if args.inner:
        import functools

        periods = tlog_periods(Path(args.log_dir) / "autopilot-hil.tlog")
        warm = int(args.warmup_s * 250)
        with tempfile.TemporaryDirectory() as d:
            ap, _fake = replay_setup(args.package, periods[:warm + args.periods], args.gains or gains_path(),
                                     args.feedback, d)

            def one(_acc, _k):
                for fr in ap.hil.poll(0.0, armed=ap.flight.armed):
                    ap._last_time_usec = fr.time_usec
                    ap.step(fr)

            for k in range(warm):
                one(None, k)
            functools.reduce(one, range(args.periods), None)
            ap.close()
        return {}
    gains = args.gains or str(gains_path())
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "callgrind.out"
        cmd = ["valgrind", "--tool=callgrind", "--collect-atstart=no", "--toggle-collect=functools_reduce",
               f"--callgrind-out-file={out}", sys.executable, str(Path(__file__).resolve()), "instructions",
               args.log_dir, "--inner", "--feedback", args.feedback, "--periods", str(args.periods),
               "--warmup-s", str(args.warmup_s), "--package", args.package, "--gains", gains]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       env={**os.environ, "PYTHONHASHSEED": "0"})
        total = next(int(line.split()[-1]) for line in out.read_text().splitlines() if line.startswith("totals:"))
    return {"feedback": args.feedback, "package": args.package, "periods": args.periods,
            "instructions_per_period": round(total / args.periods)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    lv = sub.add_parser("live", help="plant over UDP + the autopilot in this process")
    lv.add_argument("--feedback", choices=("full", "rigid", "estimated"), default="full")
    lv.add_argument("--duration", type=float, default=20.0, help="simulated seconds (20)")
    lv.add_argument("--warmup-s", type=float, default=3.0, help="simulated seconds not measured at the start (3)")
    lv.add_argument("--seed", type=int, default=0)
    lv.add_argument("--perturb", default=None)
    lv.add_argument("--gains", default=None)
    lv.add_argument("--log-dir", default=None, help="keep the logs here (default: a temporary folder)")
    lv.add_argument("--gcs", default=None, metavar="URL",
                    help="the autopilot's GCS link (as fly's default udpout:127.0.0.1:14550; default: none)")
    lv.add_argument("--pin", action="store_true",
                    help="the plant pinned to one CPU and the autopilot to another (sched_setaffinity)")
    lv.add_argument("--profile", action="store_true", help="cProfile the steady part, breakdown per component")
    lv.add_argument("--split", action="store_true",
                    help="un-profiled CPU per period of the socket reads, the rest of the receive, the answer "
                         "and the step")
    lv.add_argument("--pstats", default=None, help="write the cProfile statistics to this file")
    rp = sub.add_parser("replay", help="a recorded flight's periods fed again to the autopilot, no sockets")
    rp.add_argument("log_dir", help="a flight's log folder (its autopilot-hil.tlog)")
    rp.add_argument("--feedback", choices=("full", "rigid", "estimated"), default="full")
    rp.add_argument("--warmup-s", type=float, default=3.0)
    rp.add_argument("--gains", default=None)
    rp.add_argument("--packages", default="autopilot",
                    help="comma-separated autopilot packages to time (e.g. autopilot,tests.test_autopilot_speed_reference)")
    rp.add_argument("--repeats", type=int, default=2, help="un-profiled runs of each package (2)")
    rp.add_argument("--profile", action="store_true", help="and one cProfile run each: the breakdown per component")
    rp.add_argument("--pstats", default=None)
    ic = sub.add_parser("instructions", help="machine instructions per period of the replay (valgrind callgrind)")
    ic.add_argument("log_dir", help="a flight's log folder (its autopilot-hil.tlog)")
    ic.add_argument("--feedback", choices=("full", "rigid", "estimated"), default="full")
    ic.add_argument("--periods", type=int, default=1000, help="periods counted after the warm-up (1000)")
    ic.add_argument("--warmup-s", type=float, default=3.0)
    ic.add_argument("--gains", default=None)
    ic.add_argument("--package", default="autopilot")
    ic.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.cmd == "live":
        res = live(args)
    elif args.cmd == "instructions":
        res = instructions(args)
        if args.inner:
            return 0
    else:
        res = replay(args)
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
