"""``hale-sitl fly``: the plant and the bundled autopilot, two processes, one log folder.

The plant (``hale-sitl plant``) serves the HIL link on loopback in lockstep;
the autopilot (``hale-autopilot``) connects to it as PX4 would, and opens the
ground-station link: by default ``udpout:127.0.0.1:14550``, where
QGroundControl and MAVProxy listen, as PX4 and ArduPilot SITL do.  Paced at
real time by default (``--speed-factor F`` faster, ``--fast`` as fast as
it goes); simulation time never depends on the wall clock.

Without ``--gains`` a gain schedule over 40..60 m/s at the flight altitude
is designed once and cached (``hale_sitl.analysis.schedule.cached_schedule``).

Lockstep waits poll the socket for up to 1000 us before they block (a wake-up costs more than
the poll); ``HALE_SITL_SPIN_US=N`` in the environment (both processes inherit it) sets N us,
``=0`` turns the spin off (docs/runtime.md has the measurements).

At the end one JSON line on stdout: ``exit``, ``sim_time_s``,
``real_time_factor``, ``log_dir`` (and the autopilot's exit).  Exit status
as the plant's: 0, 2 divergence, 3 link lost; 2 also for bad input, 130 on
Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from .cli_common import add_aircraft_args, one_line_errors
from .cli_plant import SUMMARY_NAME

DEFAULT_SPEEDS = (40.0, 45.0, 50.0, 55.0, 60.0)
READY_TIMEOUT_S = 300.0


def add_subcommands(subparsers) -> argparse.ArgumentParser:
    """Register ``fly`` on an argparse subparsers object (bad flags: one line, exit 2)."""
    p = subparsers.add_parser("fly", help="fly the plant with the bundled autopilot (two processes, lockstep)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_aircraft_args(p)
    p.add_argument("--speed", type=float, default=50.0, help="initial trim airspeed [m/s] (50)")
    p.add_argument("--altitude", type=float, default=18000.0, help="initial altitude MSL [m] (18000)")
    p.add_argument("--heading", type=float, default=0.0, help="initial heading [deg] (0)")
    p.add_argument("--lat", type=float, default=47.397742, help="initial latitude [deg]")
    p.add_argument("--lon", type=float, default=8.545594, help="initial longitude [deg]")
    p.add_argument("--duration", type=float, default=math.inf, metavar="S", help="simulated seconds (default: until stopped)")
    p.add_argument("--log-dir", metavar="DIR", help="one folder for both processes' logs (default logs/fly-<UTC time>)")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (0)")
    p.add_argument("--no-noise", action="store_true", help="sensor noise off")
    p.add_argument("--log-decimate", type=int, default=1, metavar="N",
                   help="the autopilot's log: one row every N sensor periods (1)")
    p.add_argument("--lockstep-timeout", type=float, default=None, metavar="S",
                   help="the plant sends a period again when the autopilot has not answered it within S [s] (0.5)")
    p.add_argument("--truth-rate", type=float, default=None, metavar="HZ",
                   help="the plant's truth-log rows per simulated second (default: every physics step; "
                        "docs/runtime.md gives the size per simulated hour)")
    p.add_argument("--no-hil-tlog", action="store_true",
                   help="neither plant-hil.tlog nor autopilot-hil.tlog (every frame of the lockstep link, "
                        "~250 MB each per simulated hour); with --truth-rate and --log-decimate for runs of days")
    p.add_argument("--gains", metavar="FILE", help="gain schedule (default: designed on the fly and cached)")
    p.add_argument("--feedback", choices=("estimated", "full", "rigid"), default="estimated",
                   help="LQR feedback: estimated (default) flies on the sensors alone and runs the plant with "
                        "--no-truth; full / rigid use the plant's ground truth (rigid destabilises)")
    p.add_argument("--mode", default="CRUISE", help="initial flight mode, armed (CRUISE)")
    p.add_argument("--perturb", default=None, metavar="NAME=VALUE,...",
                   help="initial body-velocity deviations from trim (u v w [m/s], p q r [rad/s]), e.g. v=20")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--gcs", default="udpout:127.0.0.1:14550", metavar="URL",
                   help="ground-station link of the autopilot (default udpout:127.0.0.1:14550)")
    g.add_argument("--no-gcs", action="store_true", help="no ground-station link")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speed-factor", type=float, default=1.0, metavar="F", help="pace at F x real time (1)")
    pace.add_argument("--fast", action="store_true", help="as fast as it goes")
    p.add_argument("--signing-passphrase-file", metavar="FILE",
                   help="MAVLink 2 signing on the autopilot's GCS link (MAVProxy: signing key PASSPHRASE)")
    p.add_argument("--hil-signing-passphrase-file", metavar="FILE",
                   help="sign the HIL link between the plant and the autopilot too")
    p.set_defaults(func=run_fly)
    one_line_errors(p, "hale-sitl fly")
    return p


def _check_args(args) -> str | None:
    for name in ("speed", "altitude", "heading", "lat", "lon"):
        if not math.isfinite(getattr(args, name)):
            return f"--{name} must be a finite number"
    if not (args.duration > 0):
        return "--duration must be > 0"
    if not args.fast and not (args.speed_factor > 0 and math.isfinite(args.speed_factor)):
        return "--speed-factor must be a positive number"
    try:
        from autopilot.modes import parse_mode

        parse_mode(args.mode)
    except ValueError as e:
        return str(e)
    from .cli_analyses import flight_condition_problem, writable_folder_problem

    problem = flight_condition_problem(args.speed, args.altitude) or writable_folder_problem(
        "--log-dir", args.log_dir or "logs")
    if problem:
        return problem
    if not (-90.0 <= args.lat <= 90.0 and -180.0 <= args.lon <= 180.0):
        return f"--lat must be -90 .. 90 deg and --lon -180 .. 180 deg (got {args.lat:g}, {args.lon:g})"
    if args.seed < 0:
        return f"--seed must be >= 0 (got {args.seed})"
    if not 1 <= args.log_decimate <= 250:
        return f"--log-decimate must be 1 .. 250 sensor periods (got {args.log_decimate})"
    if args.lockstep_timeout is not None and not args.lockstep_timeout > 0:
        return f"--lockstep-timeout must be > 0 s (got {args.lockstep_timeout})"
    if args.truth_rate is not None and not (math.isfinite(args.truth_rate) and args.truth_rate > 0):
        return f"--truth-rate must be a finite rate > 0 Hz (got {args.truth_rate})"
    from .model.aircraft import aircraft_source_exists  # a file, or a bundled aircraft by name

    if args.aircraft is not None and not aircraft_source_exists(args.aircraft):
        return f"--aircraft {args.aircraft}: no such file"
    from .cli_plant import parse_perturb

    try:
        parse_perturb(args.perturb)
    except ValueError as e:
        return str(e)
    from .inputs import signing_problem

    problem = signing_problem(args.signing_passphrase_file, args.hil_signing_passphrase_file, args.no_gcs,
                              "the autopilot's GCS link")
    if problem:
        return problem
    if args.gains and not Path(args.gains).is_file():
        return f"--gains {args.gains}: no such file"
    if args.gains:  # its content too: the autopilot would refuse it only after the plant's trim
        from autopilot.schedule import GainSchedule, ScheduleError

        try:
            schedule = GainSchedule.load(args.gains)
        except (ScheduleError, ValueError) as e:
            return str(e)
        if args.feedback == "estimated" and schedule.estimator is None:
            return (f"--gains {args.gains}: has no estimator design, which --feedback estimated (the default) "
                    f"needs: redesign it (hale-sitl design --speeds ...) or fly --feedback full")
    return None


def _gains_path(args) -> Path:
    if args.gains:
        return Path(args.gains)
    from .analysis.schedule import cached_schedule
    from .model.model import FlexibleAircraft

    fa = FlexibleAircraft.from_file(args.aircraft, *args.modes)
    print("hale-sitl fly: gain schedule (designed once, then cached)...", file=sys.stderr, flush=True)
    return cached_schedule(fa, DEFAULT_SPEEDS, args.altitude, aircraft_path=args.aircraft)


def run_fly(args) -> int:
    err = _check_args(args)
    if err:
        print(f"hale-sitl fly: error: {err}", file=sys.stderr)
        return 2
    gains = _gains_path(args)
    log_dir = Path(args.log_dir or f"logs/fly-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}")
    log_dir.mkdir(parents=True, exist_ok=True)
    ready = log_dir / "plant-ready.json"
    ready.unlink(missing_ok=True)
    py = sys.executable
    plant_cmd = [py, "-m", "hale_sitl.cli", "plant", "--hil", "udpin:127.0.0.1:0", "--lockstep",
                 "--ready-file", str(ready), "--log-dir", str(log_dir), "--speed", repr(args.speed),
                 "--altitude", repr(args.altitude), "--heading", repr(args.heading), "--lat", repr(args.lat),
                 "--lon", repr(args.lon), "--seed", str(args.seed)]
    if tuple(args.modes) != (2, 2):
        plant_cmd += ["--modes", f"{args.modes[0]},{args.modes[1]}"]
    if math.isfinite(args.duration):
        plant_cmd += ["--duration", repr(args.duration)]
    if args.aircraft:
        plant_cmd += ["--aircraft", args.aircraft]
    if args.no_noise:
        plant_cmd.append("--no-noise")
    if args.truth_rate is not None:
        plant_cmd += ["--truth-rate", repr(args.truth_rate)]
    if args.lockstep_timeout is not None:
        plant_cmd += ["--lockstep-timeout", repr(args.lockstep_timeout)]
    if args.no_hil_tlog:
        plant_cmd.append("--no-hil-tlog")
    if args.feedback == "estimated":  # what flight hardware has: no HIL_STATE_QUATERNION, no ELASTIC
        plant_cmd.append("--no-truth")
    if args.perturb:
        plant_cmd += ["--perturb", args.perturb]
    if args.hil_signing_passphrase_file:
        plant_cmd += ["--hil-signing-passphrase-file", str(Path(args.hil_signing_passphrase_file).absolute())]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    summary_file = log_dir / SUMMARY_NAME
    summary_file.unlink(missing_ok=True)
    # the plant's stderr is ours: its live status line shows on a terminal
    plant = subprocess.Popen(plant_cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, env=env)
    autopilot = None
    interrupted = []

    def on_signal(signum, _frame):
        interrupted.append(signum)
        for proc in (plant, autopilot):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGTERM)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not ready.exists():
            if plant.poll() is not None or interrupted or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        if ready.exists():
            hil = json.loads(ready.read_text())["hil"]
            port = hil.rsplit(":", 1)[1]
            ap_cmd = [py, "-m", "autopilot.main", "--hil", f"udpout:127.0.0.1:{port}", "--gains", str(gains),
                      "--feedback", args.feedback, "--mode", args.mode, "--log-dir", str(log_dir),
                      "--airspeed", repr(args.speed)]
            if args.log_decimate != 1:
                ap_cmd += ["--log-decimate", str(args.log_decimate)]
            if args.no_hil_tlog:
                ap_cmd.append("--no-hil-tlog")
            if not args.fast:
                ap_cmd += ["--pace", repr(args.speed_factor)]
            ap_cmd += ["--no-gcs"] if args.no_gcs else ["--gcs", args.gcs]
            if args.signing_passphrase_file:
                ap_cmd += ["--signing-passphrase-file", str(Path(args.signing_passphrase_file).absolute())]
            if args.hil_signing_passphrase_file:
                ap_cmd += ["--hil-signing-passphrase-file", str(Path(args.hil_signing_passphrase_file).absolute())]
            autopilot = subprocess.Popen(ap_cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, env=env)
        # the plant ends the run; an autopilot that gives up first (bad input, exit 2) ends it too,
        # instead of the plant waiting its connect timeout for nobody
        for _ in range(10**9):
            if plant.poll() is not None:
                break
            if autopilot is not None and autopilot.poll() not in (None, 0):
                plant.send_signal(signal.SIGTERM)
                plant.wait()
                break
            time.sleep(0.05)
    finally:
        if autopilot is not None and autopilot.poll() is None:
            autopilot.send_signal(signal.SIGTERM)
            try:
                autopilot.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                autopilot.kill()
        for s, h in previous.items():
            signal.signal(s, h)
    try:
        summary = json.loads(summary_file.read_text())
    except (OSError, ValueError):
        summary = {}
    code = plant.returncode if plant.returncode is not None else 1
    if interrupted and signal.SIGINT in interrupted:
        code = 130
    result = {"exit": code, "sim_time_s": summary.get("sim_time_s"), "real_time_factor": summary.get("real_time_factor"),
              "log_dir": str(log_dir), "autopilot_exit": autopilot.returncode if autopilot is not None else None,
              "gains": str(gains)}
    for k in ("stopped_by", "lockstep_timeouts", "autopilot_silences", "round_trip_p50_ms", "round_trip_p99_ms"):
        if k in summary:
            result[k] = summary[k]
    print(json.dumps(result), flush=True)
    return code
