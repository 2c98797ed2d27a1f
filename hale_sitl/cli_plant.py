"""``hale-sitl plant``: run the simulated aircraft on its own or against an autopilot.

Usage::

    python -m hale_sitl.cli_plant plant [--hil URL] [--gcs URL]
        [--lockstep | --realtime [--speed-factor F] | --batch]
        [--aircraft FILE] [--speed 50] [--altitude 18000] [--heading 0]
        [--lat 47.397742] [--lon 8.545594] [--duration S] [--log-dir DIR]
        [--seed N] [--no-noise]

* ``--hil URL`` (e.g. ``tcpin:127.0.0.1:4560``, PX4's default, or
  ``udpin:127.0.0.1:4560``): the HIL link to an autopilot; default mode then
  lockstep.  Without it the plant holds the trim commands (default mode real
  time) -- useful as a vehicle for a ground station.
* ``--gcs URL`` (e.g. ``udpin:127.0.0.1:14550``): the plant serves a ground
  station as the vehicle (HEARTBEAT, streams, parameters SIM_WIND_N/E/D,
  SIM_NOISE, SIM_SPEEDUP that take effect at once, missions, commands).
* Every run writes ``plant.tlog`` (all links, both directions) and
  ``truth.npz`` (state and inputs at the physics rate) to ``--log-dir``
  (default ``logs/plant-<UTC time>``); SIGTERM and Ctrl-C close them
  cleanly.  Exit status 0 when the run ends normally, 2 on divergence, 3
  when the autopilot link is lost, 130 on Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

EXIT_DIVERGED = 2
EXIT_LINK_LOST = 3
EXIT_INTERRUPTED = 130


def add_subcommands(subparsers) -> argparse.ArgumentParser:
    """Register ``plant`` on an argparse subparsers object."""
    p = subparsers.add_parser("plant", help="run the simulated aircraft (plant) with its HIL and GCS links",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--hil", metavar="URL", help="HIL link to an autopilot (tcpin:/udpin:/udpout:HOST:PORT)")
    p.add_argument("--gcs", metavar="URL", help="serve a ground station as the vehicle on this link")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", dest="mode", action="store_const", const="lockstep",
                      help="advance only when the autopilot answers each HIL_SENSOR (default with --hil)")
    mode.add_argument("--realtime", dest="mode", action="store_const", const="realtime",
                      help="pace by the wall clock (default without --hil)")
    mode.add_argument("--batch", dest="mode", action="store_const", const="batch",
                      help="no network, as fast as possible, trim commands")
    p.add_argument("--speed-factor", type=float, default=1.0, metavar="F", help="real time: sim s per wall s")
    p.add_argument("--aircraft", metavar="FILE", help="aircraft TOML (default: bundled)")
    p.add_argument("--speed", type=float, default=50.0, help="trim airspeed [m/s] (50)")
    p.add_argument("--altitude", type=float, default=18000.0, help="initial altitude MSL [m] (18000)")
    p.add_argument("--heading", type=float, default=0.0, help="initial heading [deg] (0)")
    p.add_argument("--lat", type=float, default=47.397742, help="initial latitude [deg]")
    p.add_argument("--lon", type=float, default=8.545594, help="initial longitude [deg]")
    p.add_argument("--duration", type=float, default=math.inf, metavar="S", help="simulated seconds (default: until stopped)")
    p.add_argument("--log-dir", metavar="DIR", help="where plant.tlog and truth.npz go")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (0)")
    p.add_argument("--no-noise", action="store_true", help="start with sensor noise off")
    p.add_argument("--connect-timeout", type=float, default=60.0, metavar="S",
                   help="lockstep: wait this long for the autopilot [s] (60)")
    p.set_defaults(func=run_plant)
    return p


def build_parameter_store(*spec_lists):
    """ParameterStore from plant/loop ``parameter_specs()`` (``apply`` wired to ``on_change``)."""
    from hale_sitl.mavlink.params import Parameter, ParameterStore

    store = ParameterStore()
    for specs in spec_lists:
        for s in specs:
            apply = s["apply"]
            store.add(Parameter(s["name"], s["default"], s["min"], s["max"], s["is_int"], s["description"],
                                on_change=lambda _name, value, apply=apply: apply(value)))
    return store


def attach_gcs(loop, url: str, tlog=None):
    """Make the plant of ``loop`` the vehicle on a GCS link: opens ``url``,
    registers the plant's and the loop's parameters (SIM_WIND_N/E/D,
    SIM_NOISE, SIM_SPEEDUP) and sets ``loop.gcs``.  Returns the
    :class:`~hale_sitl.mavlink.vehicle.VehicleServices`."""
    from hale_sitl.mavlink.transport import open_link
    from hale_sitl.mavlink.vehicle import VehicleServices, VehicleSnapshot

    plant = loop.plant
    link = open_link(url, tlog=tlog)
    params = build_parameter_store(plant.parameter_specs(), loop.parameter_specs())
    gcs = VehicleServices(link, params, lambda: VehicleSnapshot(
        truth=plant.output.truth, controls=_controls16(plant.output.controls)))
    loop.gcs = gcs
    return gcs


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

    def end(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def run_plant(args) -> int:
    """Run the ``plant`` subcommand; returns the exit status."""
    from hale_sitl.mavlink.hil import HilLink
    from hale_sitl.mavlink.tlog import TlogWriter
    from hale_sitl.runtime.loop import LinkLostError, RunLoop, stop_on_signals
    from hale_sitl.runtime.plant import DivergenceError, PlantConfig, make_plant
    from hale_sitl.sensors.models import SensorConfig

    mode = args.mode or ("lockstep" if args.hil else "realtime")
    if mode == "lockstep" and not args.hil:
        print("hale-sitl plant: --lockstep needs --hil URL (an autopilot to wait for)", file=sys.stderr)
        return 1
    if mode == "batch" and (args.hil or args.gcs):
        print("hale-sitl plant: --batch runs without network; drop --hil/--gcs", file=sys.stderr)
        return 1
    if mode == "batch" and not math.isfinite(args.duration):
        print("hale-sitl plant: --batch needs --duration", file=sys.stderr)
        return 1
    log_dir = Path(args.log_dir or f"logs/plant-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}")
    log_dir.mkdir(parents=True, exist_ok=True)
    config = PlantConfig(speed_m_s=args.speed, altitude_m=args.altitude, heading_deg=args.heading,
                         lat_deg=args.lat, lon_deg=args.lon, seed=args.seed,
                         sensors=SensorConfig(noise=not args.no_noise))
    print(f"hale-sitl plant: trimming at {args.speed} m/s, {args.altitude} m; logs in {log_dir}", file=sys.stderr)
    plant = make_plant(config, aircraft_path=args.aircraft, log_dir=log_dir)
    tlog = TlogWriter(log_dir / "plant.tlog")
    hil = gcs = gcs_link = None
    status = StatusLine()
    code = 0
    try:
        if args.hil:
            hil = HilLink(args.hil, tlog=tlog)
        loop = RunLoop(plant, mode, hil=hil, speed_factor=args.speed_factor, status=status,
                       connect_timeout_s=args.connect_timeout)
        if args.gcs:
            gcs = attach_gcs(loop, args.gcs, tlog=tlog)
            gcs_link = gcs.transport
        with stop_on_signals(loop):
            stats = loop.run(args.duration)
    except DivergenceError as e:
        print(f"\nhale-sitl plant: {e}", file=sys.stderr)
        code = EXIT_DIVERGED
    except LinkLostError as e:
        print(f"\nhale-sitl plant: {e}", file=sys.stderr)
        code = EXIT_LINK_LOST
    except KeyboardInterrupt:
        code = EXIT_INTERRUPTED
    finally:
        status.end()
        plant.close()
        for link in (hil, gcs_link):
            if link is not None:
                link.close()
        tlog.close()
    summary = {
        "mode": mode, "exit": code, "sim_time_s": plant.time_s, "log_dir": str(log_dir),
        "truth_log": str(plant.recorder.path), "tlog": str(log_dir / "plant.tlog"),
        "clamped_nonfinite": plant.actuators.counters.nonfinite,
        "clamped_out_of_range": plant.actuators.counters.out_of_range,
    }
    if code == 0 or code == EXIT_INTERRUPTED:
        summary.update(real_time_factor=round(stats.real_time_factor, 3) if code == 0 else None)
    if hil is not None:
        c = hil.counters
        summary.update(hil_received=c.received, hil_dropped=c.dropped, lockstep_timeouts=hil.stats.lockstep_timeouts)
    print(json.dumps(summary), file=sys.stderr)
    return code


def _controls16(controls7):
    import numpy as np

    out = np.zeros(16)
    out[: len(controls7)] = controls7
    return out


def main(argv=None) -> int:
    """Standalone entry: the same subcommands through the main ``hale-sitl`` parser."""
    from .cli import main as cli_main

    return cli_main(argv)


if __name__ == "__main__":
    sys.exit(main())
