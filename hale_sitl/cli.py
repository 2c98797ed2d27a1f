"""Command line: ``hale-sitl analyze | design | respond | flutter | plant | fly | replay``."""

from __future__ import annotations

import argparse
import json
import sys

from .analysis.trim import TrimError
from .model.aircraft import AircraftError


def _modes(text: str) -> tuple[int, int]:
    try:
        nb, nt = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError("--modes takes two integers, bending,torsion (e.g. 2,2)") from None
    if not (1 <= nb <= 8 and 0 <= nt <= 20):
        raise argparse.ArgumentTypeError("--modes: 1..8 bending and 0..20 torsion modes (the equations need "
                                         "at least one bending mode)")
    return nb, nt


def add_aircraft_args(p: argparse.ArgumentParser):
    p.add_argument("--aircraft", metavar="FILE", help="aircraft TOML file (default: the bundled SHAMPO-like UAV)")
    p.add_argument("--modes", type=_modes, default=(2, 2), metavar="NB,NT",
                   help="bending and torsion modes per half-wing (default 2,2)")


def cmd_analyze(args) -> int:
    from .analysis.report import analyze, to_json, to_text
    from .model.model import FlexibleAircraft

    fa = FlexibleAircraft.from_file(args.aircraft, *args.modes)
    a = analyze(fa, args.speed, args.altitude)
    if args.json:
        json.dump(to_json(a, fa), sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        print(to_text(a, fa))
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hale-sitl", description="Flexible HALE UAV: analyses and MAVLink SITL plant")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("analyze", help="trim, linear models and eigenvalues at one flight condition")
    add_aircraft_args(p)
    p.add_argument("--speed", type=float, default=50.0, help="forward speed V_X [m/s] (default 50)")
    p.add_argument("--altitude", type=float, default=18000.0, help="altitude [m] (default 18000)")
    p.add_argument("--json", action="store_true", help="print one JSON document instead of tables")
    from . import cli_analyses, cli_fly, cli_plant, cli_replay  # they use add_aircraft_args from here

    p.set_defaults(func=cli_analyses.checked(cmd_analyze))  # bad input: one line, exit 2, before any work
    cli_analyses.one_line_errors(p, "hale-sitl analyze")

    for mod in (cli_analyses, cli_plant, cli_fly, cli_replay):
        mod.add_subcommands(sub)
    cli_analyses.one_line_errors(sub.choices["fly"], "hale-sitl fly")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (AircraftError, TrimError, ValueError) as exc:
        print(f"hale-sitl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"hale-sitl {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
