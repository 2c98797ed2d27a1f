"""Compare the autopilot's estimate with the plant's truth after a flight.

    python tools/estimation_report.py LOG_DIR [--wind N,E,D] [--settle S] [--aircraft FILE] [--no-plots]

LOG_DIR is a ``hale-sitl fly`` folder: ``autopilot.npz`` (the estimate z_* and the innovations
nu_* the autopilot logged, truth-free) and ``truth.npz`` (the plant's state).  For every variable of
z: RMS and largest error after the settling time; tip deflection and twist; the innovations'
mean and spread per sensor channel.  PNG plots go to LOG_DIR/estimation/.

The truth's velocities V = M(q)^-1 p (Eq. 10) come from the complete model of the aircraft file;
its body velocities are inertial, the estimate's air-relative, so a steady wind the plant flew in
(``--wind``, NED m/s; default none) is taken off the truth before comparing u, v, w.  Positions
are relative to the autopilot's home (its first GPS fix), so their errors include the GPS bias.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def truth_z(log_dir: Path, names, aircraft=None):
    """(t, z rows) of the truth in the order ``names`` (the gain schedule's measured variables)."""
    from hale_sitl.model.model import FlexibleAircraft
    from hale_sitl.runtime.recorder import read_truth

    tr = read_truth(log_dir)
    sn = [str(n) for n in tr["state_names"]]
    nb = sum(1 for n in sn if n.startswith("q_r"))
    nt = sum(1 for n in sn if n.startswith("xi_r"))
    fa = FlexibleAircraft.from_file(aircraft, nb, nt)
    L = fa.layout
    disp = list(L.state_names[L.displacements])
    vnames = list(L.velocity_names)
    x = tr["x"]
    V = np.array([fa.velocities(row) for row in x])
    cols = {n: x[:, sn.index(n)] for n in disp}
    cols.update({n: V[:, i] for i, n in enumerate(vnames)})
    return tr["t"], np.column_stack([cols[n] for n in names]), tr


def _dcm_ned_to_body(phi, theta, psi):
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    return np.array([[ct * cp, ct * sp, -st],
                     [sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct],
                     [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct]])


def report(log_dir, *, wind_ned=(0.0, 0.0, 0.0), settle_s: float = 20.0, aircraft=None, plots: bool = True) -> dict:
    from autopilot.log import read_autopilot_log

    log_dir = Path(log_dir)
    ap = read_autopilot_log(log_dir)
    cols = [str(c) for c in ap["columns"]]
    names = [c[2:] for c in cols if c.startswith("z_")]
    if not any(c.startswith("nu_") for c in cols):
        raise SystemExit(f"{log_dir}: the autopilot flew on truth feedback (no estimator columns in its log)")
    t_ap = ap["t"]
    z_est = np.column_stack([ap[f"z_{n}"] for n in names])
    t_tr, z_tr, _tr = truth_z(log_dir, names, aircraft)
    # the truth row of each autopilot sample: same simulation time (the physics step divides the sensor period)
    k = np.clip(np.searchsorted(t_tr, t_ap - 1e-9), 0, len(t_tr) - 1)
    zt = z_tr[k]
    ix = {n: i for i, n in enumerate(names)}
    w = np.asarray(wind_ned, float)
    if np.any(w):
        for r in range(len(zt)):
            C = _dcm_ned_to_body(zt[r, ix["phi"]], zt[r, ix["theta"]], zt[r, ix["psi"]])
            zt[r, [ix["u"], ix["v"], ix["w"]]] -= C @ w
    # positions: the autopilot's NED has its origin at its first GPS fix
    first = np.flatnonzero(np.isfinite(z_est[:, ix["X"]]))[0]
    for n in ("X", "Y", "Z"):
        zt[:, ix[n]] = zt[:, ix[n]] - (zt[first, ix[n]] - z_est[first, ix[n]])
    late = t_ap >= settle_s
    err = z_est - zt
    for n in ("phi", "theta", "psi"):
        err[:, ix[n]] = (err[:, ix[n]] + math.pi) % (2 * math.pi) - math.pi
    out = {"log_dir": str(log_dir), "settle_s": settle_s, "samples": int(late.sum()), "states": {}}
    for n in names:
        e = err[late, ix[n]]
        out["states"][n] = {"rms": float(np.sqrt(np.mean(e * e))), "max": float(np.max(np.abs(e))),
                            "truth_std": float(np.std(zt[late, ix[n]]))}
    out["innovations"] = {c[3:]: {"mean": float(np.mean(ap[c][late])), "std": float(np.std(ap[c][late]))}
                          for c in cols if c.startswith("nu_")}
    if plots:
        _plots(log_dir / "estimation", t_ap, z_est, zt, names)
    return out


def _plots(folder: Path, t, z_est, z_true, names) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(exist_ok=True)
    groups = {"attitude": ["phi", "theta", "psi"], "air_velocity": ["u", "v", "w"], "rates": ["p", "q", "r"],
              "bending": [n for n in names if n.startswith("q_")], "torsion": [n for n in names if n.startswith("xi_")],
              "elastic_rates": [n for n in names if n.startswith(("s_", "eta_"))]}
    for g, members in groups.items():
        if not members:
            continue
        fig, axes = plt.subplots(len(members), 1, figsize=(9, 1.8 * len(members)), sharex=True, squeeze=False)
        for ax, n in zip(axes[:, 0], members):
            i = names.index(n)
            ax.plot(t, z_true[:, i], "k-", lw=1.0, label="truth")
            ax.plot(t, z_est[:, i], "r--", lw=0.8, label="estimate")
            ax.set_ylabel(n)
            ax.grid(alpha=0.3)
        axes[0, 0].legend(loc="upper right", fontsize=8)
        axes[-1, 0].set_xlabel("t [s]")
        fig.suptitle(f"estimate vs truth: {g}")
        fig.tight_layout()
        fig.savefig(folder / f"{g}.png", dpi=90)
        plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log_dir")
    ap.add_argument("--wind", default="0,0,0", help="steady wind the plant flew in, N,E,D [m/s]")
    ap.add_argument("--settle", type=float, default=20.0, help="errors from this simulation time on [s]")
    ap.add_argument("--aircraft", default=None)
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        wind = [float(v) for v in args.wind.split(",")]
        if len(wind) != 3 or not all(math.isfinite(v) for v in wind):
            raise ValueError
    except ValueError:
        print(f"estimation_report: --wind must be N,E,D in m/s (got {args.wind!r})", file=sys.stderr)
        return 2
    if not (Path(args.log_dir) / "truth.npz").exists():
        print(f"estimation_report: {args.log_dir}: no truth.npz (a hale-sitl fly log folder?)", file=sys.stderr)
        return 2
    res = report(args.log_dir, wind_ned=wind, settle_s=args.settle, aircraft=args.aircraft, plots=not args.no_plots)
    if args.json:
        import json

        print(json.dumps(res))
        return 0
    print(f"{res['log_dir']}: estimate vs truth after t = {res['settle_s']:g} s ({res['samples']} samples)")
    print(f"  {'variable':10s} {'rms':>11s} {'max':>11s} {'truth std':>11s}")
    for n, s in res["states"].items():
        print(f"  {n:10s} {s['rms']:11.4g} {s['max']:11.4g} {s['truth_std']:11.4g}")
    print("  innovations (measurement - prediction), per channel: mean, std")
    for n, s in res["innovations"].items():
        print(f"  {n:16s} {s['mean']:+11.4g} {s['std']:11.4g}")
    if not args.no_plots:
        print(f"  plots in {Path(args.log_dir) / 'estimation'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
