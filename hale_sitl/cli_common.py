"""What the ``hale-sitl`` subcommand modules share (argparse helpers, the exit-status mapping).

Imports flow one way: :mod:`hale_sitl.cli` (the parser of every subcommand)
imports the subcommand modules (``cli_analyses``, ``cli_plant``, ``cli_fly``,
``cli_replay``, ...), and they import this module, never ``cli`` back.  A
subcommand module run on its own (``python -m hale_sitl.cli_plant plant``)
builds its parser here with :func:`standalone_main`.
"""

from __future__ import annotations

import argparse
import sys

from .model.aircraft import modes_problem

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


def parse_modes(text: str) -> tuple[int, int]:
    """``--modes NB,NT``: bending and torsion modes per half-wing (argparse type)."""
    try:
        nb, nt = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError("--modes takes two integers, bending,torsion (e.g. 2,2)") from None
    problem = modes_problem(nb, nt)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return nb, nt


def add_aircraft_args(p: argparse.ArgumentParser) -> None:
    """``--aircraft FILE`` and ``--modes NB,NT``, the same on every subcommand that builds a model."""
    p.add_argument("--aircraft", metavar="FILE", help="aircraft TOML file (default: the bundled SHAMPO-like UAV)")
    p.add_argument("--modes", type=parse_modes, default=(2, 2), metavar="NB,NT",
                   help="bending and torsion modes per half-wing (default 2,2)")


def one_line_errors(parser: argparse.ArgumentParser, prog: str) -> argparse.ArgumentParser:
    """Make ``parser.error`` (bad flags, bad numbers) print one line and exit 2."""
    def error(message):
        print(f"{prog}: error: {message}", file=sys.stderr)
        sys.exit(EXIT_USAGE)

    parser.error = error
    return parser


def new_parser() -> tuple[argparse.ArgumentParser, object]:
    """The top-level ``hale-sitl`` parser and its subparsers object (no subcommand registered yet)."""
    ap = argparse.ArgumentParser(prog="hale-sitl", description="Flexible HALE UAV: analyses and MAVLink SITL plant")
    return ap, ap.add_subparsers(dest="command", required=True)


def run_command(args) -> int:
    """Run a parsed subcommand: bad input (aircraft file, trim, values) exits 2 in one line, Ctrl-C 130."""
    from .analysis.trim import TrimError
    from .model.aircraft import AircraftError

    try:
        return int(args.func(args) or 0)
    except (AircraftError, TrimError, ValueError) as exc:
        print(f"hale-sitl {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"hale-sitl {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def standalone_main(add_subcommands, argv=None) -> int:
    """``python -m hale_sitl.cli_X ...``: a ``hale-sitl`` parser with only that module's subcommands."""
    ap, sub = new_parser()
    add_subcommands(sub)
    return run_command(ap.parse_args(argv))
