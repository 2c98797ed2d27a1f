"""Command-line analyses of Secs. VI-VII: ``design`` (LQR gains), ``respond`` (Figs. 2-6), ``flutter`` (Fig. 7).

The main CLI calls :func:`add_subcommands`; the module also runs on its own::

    python -m hale_sitl.cli_analyses design --speed 50 --altitude 18000 --out gains.json
    python -m hale_sitl.cli_analyses respond --out-dir figs --duration 20
    python -m hale_sitl.cli_analyses flutter --altitudes 0:28000:1000 --json
"""

from __future__ import annotations

import argparse
import json
import sys


def _aircraft(args):
    from .model.model import FlexibleAircraft

    return FlexibleAircraft.from_file(args.aircraft, args.n_bending, args.n_torsion)


def _common(p):
    p.add_argument("--aircraft", default=None, help="aircraft TOML file (default: the bundled SHAMPO-like aircraft)")
    p.add_argument("--n-bending", type=int, default=2, help="bending modes per half-wing")
    p.add_argument("--n-torsion", type=int, default=2, help="torsion modes per half-wing")


def _linear_models(fa, speed, altitude):
    from .analysis import linear, trim
    from .environment.atmosphere import environment_vector

    env = environment_vector(altitude)
    tq = trim.trim_quasi_rigid(fa, speed, env)
    tc = trim.trim_complete(fa, speed, env, guess=tq)
    return linear.linearize_complete(fa, tc), linear.linearize_quasi_rigid(fa, tq)


def _fmt_eigs(lam):
    from .analysis.eigen import sort_eigenvalues

    out = []
    for z in sort_eigenvalues(lam):
        if z.imag < 0:
            continue
        out.append(f"{z.real:9.4f}" + (f" ± {z.imag:8.4f}i" if z.imag > 0 else ""))
    return out


def cmd_design(args) -> int:
    from .analysis import gains_io, lqr

    fa = _aircraft(args)
    lc, lq = _linear_models(fa, args.speed, args.altitude)
    t6 = lqr.table6(fa, lc, lq)
    design = t6.full if args.model == "complete" else t6.quasi_rigid
    extra = (fa.layout.state_names, lc.trim.x0, t6.G_rigid_on_complete) if args.model == "quasi_rigid" else None
    doc = gains_io.design_document(design, args.altitude, lqr.MAX_DEVIATION, lqr.MAX_INPUT,
                                   lqr.physical_names(fa) if args.model == "complete" else None, extra)
    doc["table6"] = {k: [[float(z.real), float(z.imag)] for z in getattr(t6, k)]
                     for k in ("eig_quasi_rigid", "eig_rigid_body_feedback", "eig_full_feedback")}
    if args.out:
        gains_io.save_gains(doc, args.out)
        print(f"gains written to {args.out}", file=sys.stderr)
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
        return 0
    print(f"LQR at V_X = {args.speed} m/s, h = {args.altitude} m (Bryson weights, see hale_sitl/analysis/lqr.py)")
    cols = [("quasi-rigid", t6.eig_quasi_rigid), ("rigid-body feedback", t6.eig_rigid_body_feedback),
            ("full feedback", t6.eig_full_feedback)]
    for name, lam in cols:
        stable = all(z.real < 0 for z in lam)
        print(f"\n{name}: {'all stable' if stable else 'UNSTABLE'} (max Re = {max(lam.real):.4f})")
        for s in _fmt_eigs(lam):
            print("   ", s)
    return 0


def cmd_respond(args) -> int:
    import numpy as np

    from .analysis import lqr, response

    fa = _aircraft(args)
    lc, _ = _linear_models(fa, args.speed, args.altitude)
    design = lqr.lqr_design(lc, fa)
    t = np.linspace(0.0, args.duration, int(round(args.duration / args.dt)) + 1)
    x_init = response.initial_state(fa, lc.trim, {"v": args.sideslip})
    lin = response.linear_response(fa, lc.A, lc.B, design.G, lc.trim, x_init, t)
    print("linear response done; integrating the nonlinear plant...", file=sys.stderr)
    nl = None if args.linear_only else response.nonlinear_response(fa, design.G, lc.trim, x_init, t)
    paths = response.plot_responses(lin, nl, args.out_dir,
                                    f"  (v1(0) = {args.sideslip} m/s, V_X = {args.speed} m/s, full-state LQR)")
    for p in paths:
        print(p)
    if nl is not None:
        for k in ("v", "tip_deflection_r_m", "tip_twist_r_rad", "dhat_a", "dhat_r"):
            d = np.max(np.abs(lin.series[k] - nl.series[k]))
            print(f"  {k:22s} max|linear| {np.max(np.abs(lin.series[k])):.4g}  max|lin - nonlin| {d:.3g}")
    return 0


def cmd_flutter(args) -> int:
    from .analysis import flutter

    fa = _aircraft(args)
    alts = flutter.parse_altitudes(args.altitudes)
    models = ("complete", "restrained") if args.model == "both" else (args.model,)
    pts = flutter.flutter_vs_altitude(fa, alts, models, v_start=args.v_start, coarse_step=args.coarse_step,
                                      tol=args.tol, omega_min=args.omega_min, workers=args.workers,
                                      progress=None if args.quiet else sys.stderr)
    doc = flutter.points_to_json(pts)
    if args.plot:
        flutter.plot_flutter(pts, args.plot)
        print(f"plot written to {args.plot}", file=sys.stderr)
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
        return 0
    print(f"{'h [km]':>7} | {'complete V_F [m/s]':>18} {'w_F [rad/s]':>11} | {'restrained V_F':>14} {'w_F':>8}")
    for e in doc["points"]:
        def cell(m):
            r = e.get(m)
            if r is None:
                s = e.get(m + "_search")
                return f"{'none <= ' + format(s['searched_m_s'][1], '.0f') if s else '-':>18} {'':>11}"
            return f"{r['speed_m_s']:18.1f} {r['frequency_rad_s']:11.2f}"
        print(f"{e['altitude_m'] / 1000:7.1f} | {cell('complete')} | {cell('restrained')}")
    return 0


def add_subcommands(subparsers) -> None:
    """Register ``design``, ``respond`` and ``flutter`` on an argparse subparsers object."""
    p = subparsers.add_parser("design", help="LQR gains (Table 6) saved as JSON for an autopilot")
    _common(p)
    p.add_argument("--speed", type=float, default=50.0, help="design speed V_X [m/s]")
    p.add_argument("--altitude", type=float, default=18000.0, help="design altitude [m]")
    p.add_argument("--model", choices=("complete", "quasi_rigid"), default="complete",
                   help="model the saved gains are designed on (complete = full feedback)")
    p.add_argument("--out", default=None, help="write the gains document here")
    p.add_argument("--json", action="store_true", help="print the gains document on stdout")
    p.set_defaults(func=cmd_design)

    p = subparsers.add_parser("respond", help="closed-loop response to a sideslip (Figs. 2-6)")
    _common(p)
    p.add_argument("--speed", type=float, default=50.0)
    p.add_argument("--altitude", type=float, default=18000.0)
    p.add_argument("--sideslip", type=float, default=20.0, help="v1(0) [m/s]")
    p.add_argument("--duration", type=float, default=20.0, help="[s]")
    p.add_argument("--dt", type=float, default=0.01, help="output step [s]")
    p.add_argument("--out-dir", default="response_figures")
    p.add_argument("--linear-only", action="store_true")
    p.set_defaults(func=cmd_respond)

    p = subparsers.add_parser("flutter", help="flutter speed against altitude (Fig. 7)")
    _common(p)
    p.add_argument("--altitudes", default="0:28000:1000", help="start:stop:step [m] (inclusive) or a comma list")
    p.add_argument("--model", choices=("both", "complete", "restrained"), default="both")
    p.add_argument("--v-start", type=float, default=10.0, help="lowest speed scanned [m/s]")
    p.add_argument("--coarse-step", type=float, default=5.0, help="coarse scan step [m/s]")
    p.add_argument("--tol", type=float, default=0.1, help="bisection tolerance [m/s]")
    p.add_argument("--omega-min", type=float, default=1.0, help="lowest frequency counted as flutter [rad/s]")
    p.add_argument("--workers", type=int, default=None, help="processes (default: CPU count)")
    p.add_argument("--plot", default=None, help="write a Fig. 7-like PNG here")
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=cmd_flutter)


def main(argv=None) -> int:
    """Standalone entry: the same subcommands through the main ``hale-sitl`` parser."""
    from .cli import main as cli_main

    return cli_main(argv)


if __name__ == "__main__":
    sys.exit(main())
