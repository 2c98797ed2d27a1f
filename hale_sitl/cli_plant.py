"""``hale-sitl plant``: run the simulated aircraft on its own or against an autopilot.

Usage (``python -m hale_sitl.cli_plant plant ...`` runs the same)::

    hale-sitl plant [--hil URL] [--hil-sysid N] [--gcs URL]
        [--lockstep | --realtime [--speed-factor F] | --batch]
        [--aircraft FILE] [--modes NB,NT] [--speed 50] [--altitude 18000] [--heading 0]
        [--lat 47.397742] [--lon 8.545594] [--perturb NAME=VALUE[,...]]
        [--duration S] [--log-dir DIR] [--seed N] [--no-noise]
        [--elastic-rate HZ] [--connect-timeout S] [--stall-timeout S] [--lockstep-timeout S]
        [--link-timeout S] [--ready-file PATH] [--signing-passphrase-file FILE] [--truth-rate HZ]
        [--hil-signing-passphrase-file FILE]

* ``--hil URL`` (e.g. ``tcpin:127.0.0.1:4560``, PX4's default, or
  ``udpin:127.0.0.1:4560``): the HIL link to an autopilot; default mode then
  lockstep.  Without it the plant holds the trim commands (default mode real
  time) -- useful as a vehicle for a ground station.
* The HIL link belongs to one autopilot: the first system that sends an
  autopilot's HEARTBEAT (not MAV_AUTOPILOT_INVALID, not MAV_TYPE_GCS), or
  system ``--hil-sysid N``.  Actuator messages and commands of other system
  ids are dropped and counted (``hil_foreign_dropped`` in the summary).
* ``--gcs URL`` (e.g. ``udpin:127.0.0.1:14550``): the plant serves a ground
  station as the vehicle (HEARTBEAT, streams, parameters SIM_WIND_N/E/D,
  SIM_NOISE, SIM_SPEEDUP that take effect at once, missions, commands).
* ``--perturb v=20,p=0.1``: deviations added to the trim velocities at t = 0
  (u v w [m/s], p q r [rad/s]).
* ``--ready-file PATH``: once the plant is built (trim done, kernel compiled),
  its links are open and SIGTERM / Ctrl-C stop it cleanly, one JSON line
  ``{"hil": URL or null, "gcs": URL or null, "pid": N, "log_dir": DIR}`` is
  written there (atomic rename), with the real ports (``tcpin:127.0.0.1:0``
  -> the port the OS chose).
* The autopilot going silent is reported on stderr (one line when it goes,
  one when it is back): lockstep waits (``--stall-timeout``, default 10 s,
  ``inf`` = forever, then exit 3); real time holds the trim command after
  ``--link-timeout`` (0.5 s) without an actuator message.
* Every run writes ``plant-hil.tlog`` (HIL link) and ``plant-gcs.tlog`` (GCS
  link) -- one per link that is open, both directions, stamped with
  simulation time + the wall-clock start of the run -- and ``truth.npz``
  (state, inputs, body velocities and tip values at the physics rate) to
  ``--log-dir`` (default ``logs/plant-<UTC time>``); SIGTERM and Ctrl-C stop
  after the current step and close them cleanly.  Exit status 0 when the run
  ends normally or on SIGTERM, 1 for a link that cannot be opened after the
  checks (e.g. a port taken during the trim), 2 on divergence or bad input,
  3 when the autopilot link is lost, 130 on Ctrl-C.
* ``--signing-passphrase-file FILE``: MAVLink 2 signing on the GCS link, key =
  SHA-256 of the passphrase in FILE (MAVProxy: ``signing key PASSPHRASE``);
  unsigned or badly signed messages that change anything are refused and
  counted (``gcs_refused_*`` in the summary), telemetry is signed.  A
  ``--gcs`` bound beyond loopback without it gets a warning.
* ``--hil-signing-passphrase-file FILE``: sign the HIL link too (the bundled
  autopilot takes the same option; PX4 does not sign): there nothing is taken
  unsigned, so no one can spoof the autopilot's system id.
* ``--truth-rate HZ``: truth-log rows per simulated second (default every
  physics step); sizes per simulated hour in docs/runtime.md.
* ``--no-hil-tlog``: no ``plant-hil.tlog`` (it records every frame of the
  lockstep link, ~250 MB per simulated hour): with ``--truth-rate`` the way
  to bound the disk of a run of days.
* Bad input is refused in one line on stderr, exit 2, before the trim and
  before anything is created on disk: connection strings (parsed, host
  resolved, the ``udpin``/``tcpin`` port tried), ``--log-dir`` and the ready
  file's folder writable, numbers finite and in range (``--altitude`` inside
  the standard atmosphere -4 km .. 79 km, ``--speed`` > 0 and below Mach 0.9
  at that altitude, ``--duration`` > 0, ``--lat``/``--lon``, timeouts,
  rates, ``--seed`` >= 0, ``--hil-sysid`` 1..255), conflicting modes.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from pathlib import Path

from .cli_common import add_aircraft_args, one_line_errors, standalone_main
from .inputs import link_problem, writable_folder_problem

EXIT_BAD_OPTION = 1
EXIT_DIVERGED = 2
EXIT_USAGE = 2
EXIT_LINK_LOST = 3
EXIT_INTERRUPTED = 130
SUMMARY_NAME = "plant-summary.json"
"""The run summary (the JSON line printed at the end) is also written here in the log folder."""
HIL_TLOG = "plant-hil.tlog"
GCS_TLOG = "plant-gcs.tlog"


def add_subcommands(subparsers) -> argparse.ArgumentParser:
    """Register ``plant`` on an argparse subparsers object."""
    p = subparsers.add_parser("plant", help="run the simulated aircraft (plant) with its HIL and GCS links",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--hil", metavar="URL", help="HIL link to an autopilot (tcpin:/udpin:/udpout:HOST:PORT)")
    p.add_argument("--no-truth", action="store_true",
                   help="send neither HIL_STATE_QUATERNION nor ELASTIC on the HIL link: the autopilot gets what "
                        "flight hardware has (IMU, GPS, air data, the WINGSENS wing sensors)")
    p.add_argument("--hil-datagram-per-message", action="store_true",
                   help="send every HIL message in its own datagram (default: one datagram per sensor period, "
                        "its frames back to back, as MAVLink allows; for a client that reads one message a datagram)")
    p.add_argument("--hil-sysid", type=int, metavar="N",
                   help="the autopilot's MAVLink system id (1..255): only its actuator messages and commands are "
                        "taken (default: lock onto the first autopilot HEARTBEAT)")
    p.add_argument("--gcs", metavar="URL", help="serve a ground station as the vehicle on this link")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", dest="mode", action="store_const", const="lockstep",
                      help="advance only when the autopilot answers each HIL_SENSOR (default with --hil)")
    mode.add_argument("--realtime", dest="mode", action="store_const", const="realtime",
                      help="pace by the wall clock (default without --hil)")
    mode.add_argument("--batch", dest="mode", action="store_const", const="batch",
                      help="no network, as fast as possible, trim commands")
    p.add_argument("--speed-factor", type=float, default=1.0, metavar="F", help="real time: sim s per wall s")
    add_aircraft_args(p)  # --aircraft FILE, --modes NB,NT (as every subcommand that builds a model)
    p.add_argument("--speed", type=float, default=50.0, help="trim airspeed [m/s] (50)")
    p.add_argument("--altitude", type=float, default=18000.0, help="initial altitude MSL [m] (18000)")
    p.add_argument("--heading", type=float, default=0.0, help="initial heading [deg] (0)")
    p.add_argument("--lat", type=float, default=47.397742, help="initial latitude [deg]")
    p.add_argument("--lon", type=float, default=8.545594, help="initial longitude [deg]")
    p.add_argument("--duration", type=float, default=math.inf, metavar="S", help="simulated seconds (default: until stopped)")
    p.add_argument("--perturb", metavar="NAME=VALUE[,...]",
                   help="add to the trim velocities at t = 0: u, v, w [m/s], p, q, r [rad/s] (e.g. v=20,p=0.1)")
    p.add_argument("--log-dir", metavar="DIR", help=f"where {HIL_TLOG}, {GCS_TLOG} and truth.npz go")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (0)")
    p.add_argument("--no-noise", action="store_true", help="start with sensor noise off")
    p.add_argument("--elastic-rate", type=float, default=50.0, metavar="HZ",
                   help="default rate of the ELASTIC message on the HIL link [Hz] (50; 0 = off until asked); "
                        "the autopilot changes it with SET_MESSAGE_INTERVAL 350")
    p.add_argument("--connect-timeout", type=float, default=60.0, metavar="S",
                   help="lockstep: wait this long for the autopilot [s] (60)")
    p.add_argument("--stall-timeout", type=float, default=10.0, metavar="S",
                   help="lockstep: give up (exit 3) after the autopilot is silent this long [s] (10; inf = wait forever)")
    p.add_argument("--lockstep-timeout", type=float, default=0.5, metavar="S",
                   help="lockstep: say the autopilot is silent and send the period again after this long [s] (0.5)")
    p.add_argument("--link-timeout", type=float, default=0.5, metavar="S",
                   help="real time with --hil: no actuator message this long [s] -> hold the trim command (0.5)")
    p.add_argument("--ready-file", metavar="PATH",
                   help='write {"hil": URL, "gcs": URL, "pid": N, "log_dir": DIR} here once the plant is ready')
    p.add_argument("--signing-passphrase-file", metavar="FILE",
                   help="MAVLink 2 signing on the GCS link with the key of this passphrase (as MAVProxy's "
                        "`signing key PASSPHRASE`): what changes anything must be signed (docs/mavlink.md)")
    p.add_argument("--hil-signing-passphrase-file", metavar="FILE",
                   help="MAVLink 2 signing on the HIL link too (bundled autopilot: the same option); every message "
                        "of the autopilot must then be signed")
    p.add_argument("--truth-rate", type=float, default=None, metavar="HZ",
                   help="truth-log rows per simulated second (default: every physics step; docs/runtime.md)")
    p.add_argument("--no-hil-tlog", action="store_true",
                   help="do not write plant-hil.tlog (every frame of the lockstep link: ~250 MB per simulated "
                        "hour); for runs of days. The GCS tlog and the truth log are still written")
    p.set_defaults(func=run_plant)
    one_line_errors(p, "hale-sitl plant")  # no usage block
    return p


ALTITUDE_RANGE_M = (-4000.0, 79000.0)
"""``--altitude`` inside the standard atmosphere (the ICAO table covers -5 km .. 80 km)."""
MAX_MACH = 0.9
"""The strip aerodynamics are incompressible: the model's Mach limit."""


def check_options(args) -> str | None:
    """The first problem with the options (one line), or None.

    Cheap and side-effect free: runs before the trim and before anything is
    created on disk (URLs parsed and their ports tried, folders probed
    without being created, numbers checked against the model's range).
    The checks that need the model's modules (``--perturb`` names, the
    speed of sound for the Mach limit) come last."""
    if args.hil:  # the lockstep spin's budget from the environment (hale_sitl.mavlink.transport.SpinWait)
        from hale_sitl.mavlink.transport import _spin_budget_s

        try:
            _spin_budget_s()
        except ValueError as e:
            return str(e)
    def finite(opt, value):
        return None if math.isfinite(value) else f"{opt} must be finite (got {value})"

    for opt, value in (("--speed", args.speed), ("--altitude", args.altitude), ("--heading", args.heading),
                       ("--lat", args.lat), ("--lon", args.lon), ("--speed-factor", args.speed_factor)):
        problem = finite(opt, value)
        if problem:
            return problem
    lo, hi = ALTITUDE_RANGE_M
    if not lo <= args.altitude <= hi:
        return (f"--altitude {args.altitude:g} m is outside the standard atmosphere "
                f"({lo / 1000:g} km .. {hi / 1000:g} km)")
    if not args.speed > 0:
        return f"--speed must be a positive airspeed [m/s] (got {args.speed:g})"
    if not -90.0 <= args.lat <= 90.0:
        return f"--lat must be -90 .. 90 deg (got {args.lat:g})"
    if not -180.0 <= args.lon <= 180.0:
        return f"--lon must be -180 .. 180 deg (got {args.lon:g})"
    if not args.duration > 0:
        return f"--duration must be > 0 s of simulation time (got {args.duration:g})"
    if not args.speed_factor > 0:
        return f"--speed-factor must be > 0 (got {args.speed_factor:g})"
    if args.seed < 0:
        return f"--seed must be >= 0 (got {args.seed})"
    if args.hil_sysid is not None and not 1 <= args.hil_sysid <= 255:
        return f"--hil-sysid must be a MAVLink system id 1..255 (got {args.hil_sysid})"
    for opt, value in (("--stall-timeout", args.stall_timeout), ("--link-timeout", args.link_timeout),
                       ("--lockstep-timeout", args.lockstep_timeout),
                       ("--connect-timeout", args.connect_timeout)):
        if not value > 0:
            return f"{opt} must be > 0 s (got {value})"
    if not (math.isfinite(args.elastic_rate) and args.elastic_rate >= 0):
        return f"--elastic-rate must be a finite rate >= 0 Hz (got {args.elastic_rate})"
    truth_rate = getattr(args, "truth_rate", None)
    if truth_rate is not None and not (math.isfinite(truth_rate) and truth_rate > 0):
        return f"--truth-rate must be a finite rate > 0 Hz (got {truth_rate})"
    if getattr(args, "signing_passphrase_file", None) is not None:
        from hale_sitl.mavlink.signing import key_from_file

        try:
            key_from_file(args.signing_passphrase_file)
        except ValueError as e:
            return str(e)
        if not args.gcs:
            return "--signing-passphrase-file signs the GCS link: give --gcs URL too"
    if getattr(args, "hil_signing_passphrase_file", None) is not None:
        from hale_sitl.mavlink.signing import key_from_file

        try:
            key_from_file(args.hil_signing_passphrase_file)
        except ValueError as e:
            return str(e).replace("--signing-passphrase-file", "--hil-signing-passphrase-file", 1)
        if not args.hil:
            return "--hil-signing-passphrase-file signs the HIL link: give --hil URL too"
    from .model.aircraft import aircraft_source_exists  # a file, or a bundled aircraft by name

    if args.aircraft is not None and not aircraft_source_exists(args.aircraft):
        return f"--aircraft {args.aircraft}: no such file"
    problem = writable_folder_problem("--log-dir", args.log_dir or "logs")
    if problem:
        return problem
    if args.ready_file:
        ready = Path(args.ready_file)
        if ready.is_dir():
            return f"--ready-file {ready}: is a folder"
        if not ready.absolute().parent.is_dir():
            return f"--ready-file {ready}: folder {ready.absolute().parent} does not exist"
        problem = writable_folder_problem("--ready-file", ready.absolute().parent)
        if problem:
            return problem
    held: list = []
    try:
        for opt, url in (("--hil", args.hil), ("--gcs", args.gcs)):
            if url is not None:
                problem = link_problem(opt, url, held)
                if problem:
                    return problem
    finally:
        for sock in held:
            sock.close()
    # last: these two import the model's modules (about 0.5 s)
    try:
        parse_perturb(args.perturb)
    except ValueError as e:
        return str(e)
    from hale_sitl.environment.atmosphere import air_data

    mach = args.speed / air_data(args.altitude).speed_of_sound_m_s
    if mach >= MAX_MACH:
        return (f"--speed {args.speed:g} is Mach {mach:.2f} at {args.altitude:g} m: "
                f"beyond the model's Mach {MAX_MACH:g}")
    return None


class StatusLine:
    """One-line live status on a terminal (stderr, only if it is a tty)."""

    def __init__(self, stream=None) -> None:
        self.stream = stream or sys.stderr
        self.enabled = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last = None

    def __call__(self, loop, out) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        st = loop.stats
        if self._last is None:
            rtf = st.real_time_factor
        else:
            dwall, dsim = now - self._last[0], out.time_s - self._last[1]
            rtf = dsim / dwall if dwall > 0 else float("inf")
        self._last = (now, out.time_s)
        tr, el = out.truth, out.elastic
        self.stream.write(f"\r t {out.time_s:9.2f} s | x{rtf:5.1f} real time | V {tr.airspeed_true_m_s:6.2f} m/s"
                          f" | h {tr.alt_m:9.1f} m | tip {el.tip_deflection_r_m:+6.2f}/{el.tip_deflection_l_m:+6.2f} m"
                          f" | late {st.late_steps} ")
        self.stream.flush()

    def notice(self, line: str) -> None:
        """A line that stays (the loop's reports); the status line is redrawn after it."""
        self.stream.write(("\r\x1b[K" if self.enabled else "") + line + "\n")
        self.stream.flush()

    def end(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def parse_perturb(text: str | None) -> dict:
    """``"v=20,p=0.1"`` -> ``{"v": 20.0, "p": 0.1}`` for ``PlantConfig.perturb_velocity``.

    Raises
    ------
    ValueError
        One-line message naming the bad item.
    """
    from hale_sitl.runtime.plant import PERTURBABLE

    out: dict = {}
    if not text:
        return out
    for item in text.split(","):
        name, sep, value = (part.strip() for part in item.partition("="))
        if not sep or not name:
            raise ValueError(f"--perturb: {item.strip()!r} is not NAME=VALUE (e.g. v=20,p=0.1)")
        if name not in PERTURBABLE:
            raise ValueError(f"--perturb: unknown velocity {name!r} (expected one of {', '.join(PERTURBABLE)})")
        if name in out:
            raise ValueError(f"--perturb: {name!r} given twice")
        try:
            v = float(value)
        except ValueError:
            raise ValueError(f"--perturb: {name}={value!r}: the value is not a number") from None
        if not math.isfinite(v):
            raise ValueError(f"--perturb: {name}={value}: the value must be finite")
        out[name] = v
    return out


def write_ready_file(path, **fields) -> None:
    """One JSON line to ``path``, atomically (written aside, then renamed)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(fields) + "\n")
    os.replace(tmp, path)


def _interrupted(exc: BaseException) -> bool:
    """Ctrl-C, also as numba's ``SystemError: ... returned a result with an
    exception set`` when it landed inside a compiled call."""
    for _ in range(8):
        if exc is None:
            return False
        if isinstance(exc, KeyboardInterrupt):
            return True
        if not isinstance(exc, SystemError):
            return False
        exc = exc.__cause__ or exc.__context__
    return False


def run_plant(args) -> int:
    """Run the ``plant`` subcommand; returns the exit status."""
    def fail(message: str, code: int = EXIT_BAD_OPTION) -> int:
        print(f"hale-sitl plant: {message}", file=sys.stderr)
        return code

    mode = args.mode or ("lockstep" if args.hil else "realtime")
    if mode == "lockstep" and not args.hil:
        return fail("--lockstep needs --hil URL (an autopilot to wait for)", EXIT_USAGE)
    if mode == "batch" and (args.hil or args.gcs):
        return fail("--batch runs without network; drop --hil/--gcs", EXIT_USAGE)
    if mode == "batch" and not math.isfinite(args.duration):
        return fail("--batch needs --duration", EXIT_USAGE)
    problem = check_options(args)
    if problem:
        return fail(problem, EXIT_USAGE)
    perturb = parse_perturb(args.perturb)
    from hale_sitl.mavlink.signing import key_from_file, warn_if_exposed

    signing_key = key_from_file(args.signing_passphrase_file) if args.signing_passphrase_file else None
    warn_if_exposed("hale-sitl plant", "--gcs", args.gcs, signing_key)
    hil_key = key_from_file(args.hil_signing_passphrase_file) if args.hil_signing_passphrase_file else None
    warn_if_exposed("hale-sitl plant", "--hil", args.hil, hil_key, remedy="give --hil-signing-passphrase-file "
                    "(the bundled autopilot signs; PX4 does not) or keep it on loopback")

    from hale_sitl.mavlink.hil import HilLink, bound_url
    from hale_sitl.mavlink.tlog import TlogWriter
    from hale_sitl.runtime.loop import LinkLostError, RunLoop, stop_on_signals
    from hale_sitl.runtime.plant import DivergenceError, PlantConfig, make_plant
    from hale_sitl.runtime.vehicle_link import attach_gcs
    from hale_sitl.sensors.models import SensorConfig

    if args.ready_file:
        Path(args.ready_file).unlink(missing_ok=True)  # never a stale one from an earlier run
    log_dir = Path(args.log_dir or f"logs/plant-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}")
    log_dir.mkdir(parents=True, exist_ok=True)
    config = PlantConfig(speed_m_s=args.speed, altitude_m=args.altitude, heading_deg=args.heading,
                         lat_deg=args.lat, lon_deg=args.lon, seed=args.seed,
                         sensors=SensorConfig(noise=not args.no_noise), perturb_velocity=perturb)
    print(f"hale-sitl plant: trimming at {args.speed} m/s, {args.altitude} m; logs in {log_dir}", file=sys.stderr)
    try:
        plant = make_plant(config, aircraft_path=args.aircraft, log_dir=log_dir, n_bending=args.modes[0],
                           n_torsion=args.modes[1])
    except DivergenceError as e:  # the trimmed state itself is beyond the model's limits
        return fail(str(e), EXIT_DIVERGED)
    except (KeyboardInterrupt, SystemError) as e:
        if not _interrupted(e):
            raise
        return fail("interrupted while building the plant", EXIT_INTERRUPTED)
    if args.truth_rate is not None and plant.recorder is not None:
        plant.recorder.set_rate(args.truth_rate)
    wall_start = time.time()  # sim time 0 in the tlogs
    status = StatusLine()
    tlogs: dict = {}
    links: list = []
    hil = gcs = loop = None
    code = 0
    try:
        try:
            if args.hil:
                if not args.no_hil_tlog:
                    tlogs["hil"] = TlogWriter(log_dir / HIL_TLOG, epoch_s=wall_start)
                hil = HilLink(args.hil, tlog=tlogs.get("hil"), elastic_rate_hz=args.elastic_rate,
                              coalesce=not args.hil_datagram_per_message,
                              autopilot_sysid=args.hil_sysid, truth=not args.no_truth,
                              wing_channels=plant.sensors.wing_set.names)
                if hil_key is not None:  # everything of the autopilot signed, HEARTBEAT too
                    hil.transport.set_signing_key(hil_key, unsigned_allowed=frozenset())
                links.append(hil)
            loop = RunLoop(plant, mode, hil=hil, speed_factor=args.speed_factor, status=status,
                           connect_timeout_s=args.connect_timeout, stall_timeout_s=args.stall_timeout,
                           lockstep_timeout_s=args.lockstep_timeout,
                           link_timeout_s=args.link_timeout, notice=status.notice)
            if args.gcs:
                tlogs["gcs"] = TlogWriter(log_dir / GCS_TLOG, epoch_s=wall_start)
                gcs = attach_gcs(loop, args.gcs, tlog=tlogs["gcs"], signing_key=signing_key)
                links.append(gcs.transport)
        except OSError as e:
            code = fail(f"cannot open a link: {e}")
        if code == 0:
            with stop_on_signals(loop):
                if args.ready_file:  # ready = built, links open and SIGTERM / SIGINT handled: stop cleanly
                    write_ready_file(args.ready_file, hil=hil.bound_url if hil is not None else None,
                                     gcs=bound_url(gcs.transport, args.gcs) if gcs is not None else None,
                                     pid=os.getpid(), log_dir=str(log_dir))
                loop.run(args.duration)
            if loop.stop_signal == signal.SIGINT:
                code = EXIT_INTERRUPTED
    except DivergenceError as e:
        status.notice(f"hale-sitl plant: {e}")
        code = EXIT_DIVERGED
        if loop is not None:
            loop.stats.stopped_by = str(e)
    except LinkLostError as e:
        status.notice(f"hale-sitl plant: {e}")
        code = EXIT_LINK_LOST
        if loop is not None:
            loop.stats.stopped_by = loop.stats.stopped_by or f"link lost: {e}"
    except (KeyboardInterrupt, SystemError) as e:
        if not _interrupted(e):
            raise
        code = EXIT_INTERRUPTED
    finally:
        status.end()
        plant.close()
        for link in links:
            link.close()
        for tlog in tlogs.values():
            tlog.close()
    summary = {
        "mode": mode, "exit": code, "sim_time_s": plant.time_s, "log_dir": str(log_dir),
        "truth_log": str(plant.recorder.path),
        "tlog_hil": str(log_dir / HIL_TLOG) if "hil" in tlogs else None,
        "tlog_gcs": str(log_dir / GCS_TLOG) if "gcs" in tlogs else None,
        "clamped_nonfinite": plant.actuators.counters.nonfinite,
        "clamped_out_of_range": plant.actuators.counters.out_of_range,
    }
    if loop is not None:
        st = loop.stats
        rtf = st.real_time_factor
        summary.update(stopped_by=st.stopped_by, real_time_factor=round(rtf, 3) if math.isfinite(rtf) else None,
                       late_steps=st.late_steps, autopilot_silences=st.autopilot_silences, link_floods=st.floods,
                       lockstep_resends=st.lockstep_resends)
        if st.round_trip_s:
            p50, p99 = st.round_trip_percentiles_ms()
            summary.update(round_trip_p50_ms=round(p50, 3), round_trip_p99_ms=round(p99, 3))
    if hil is not None:
        c = hil.counters
        summary.update(hil_received=c.received, hil_dropped=c.dropped, lockstep_timeouts=hil.stats.lockstep_timeouts,
                       hil_foreign_dropped=hil.stats.foreign_dropped, hil_autopilot_sysid=hil.autopilot_sysid,
                       hil_sent=c.sent, hil_send_errors=c.send_errors, hil_scan_limited=c.scan_limited,
                       hil_tlog_dropped=getattr(tlogs.get("hil"), "dropped", 0))
        spin = getattr(hil.transport, "spin", None)
        if spin is not None:  # lockstep waits answered by the spin / that went on to block
            summary.update(hil_spin_caught=spin.caught, hil_spin_blocked=spin.blocked)
        if hil.transport.signing is not None:
            sc = hil.transport.signing.counters
            summary.update(hil_signed_accepted=sc.accepted_signed, hil_refused_unsigned=sc.refused_unsigned,
                           hil_refused_bad_signature=sc.refused_bad_signature, hil_refused_replay=sc.refused_replay)
    if gcs is not None:
        summary.update(gcs.link_counters("gcs"))
    summary["truth_rows"] = plant.recorder.rows if plant.recorder is not None else 0
    print(json.dumps(summary), file=sys.stderr)
    try:  # the same summary as a file in the log folder (hale-sitl fly reads it)
        (log_dir / SUMMARY_NAME).write_text(json.dumps(summary) + "\n")
    except OSError:
        pass
    return code


def main(argv=None) -> int:
    """Standalone entry (``python -m hale_sitl.cli_plant plant ...``): the ``plant`` subcommand alone."""
    return standalone_main(add_subcommands, argv)


if __name__ == "__main__":
    sys.exit(main())
