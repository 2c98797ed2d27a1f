"""Regenerate docs/validation.md and docs/figures/: every published number of the paper beside ours.

    python tools/reproduce_paper.py [--out docs/validation.md] [--fig-dir docs/figures]
                                    [--altitudes 0:28000:1000] [--no-response]

Published numbers come from ../shared/reference/paper_data.json, relative to
the repository root (or --paper).
Tables 3, 4, 6 and the flutter results are predictions of the model: nothing
here is tuned to them.  Eigenvalues are paired with the paper's by the
Hungarian assignment on the distance in the complex plane
(scipy.optimize.linear_sum_assignment); a pair listed once in the paper is
expanded to both conjugates and matched as a set.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_PAPER = ROOT.parent / "shared" / "reference" / "paper_data.json"


# ------------------------------------------------------------------ comparison bookkeeping
class Ledger:
    """Collects (quantity, published, ours) rows and the match statistics."""

    def __init__(self):
        self.rows = []  # (group, name, published, ours, rel_err)

    def add(self, group, name, pub, ours, digits=None):
        pub, ours = float(pub), float(ours)
        if pub == 0.0:
            # a printed zero: compare against half a unit of the last printed digit
            tol = 0.5 * 10.0 ** (-(digits if digits is not None else 4))
            rel = 0.0 if abs(ours) <= tol else float("inf")
        else:
            rel = abs(ours - pub) / abs(pub)
        self.rows.append((group, name, pub, ours, rel))
        return rel

    def table(self, group):
        lines = ["| quantity | paper | ours | difference | rel. error |", "|---|---:|---:|---:|---:|"]
        for g, n, p, o, r in self.rows:
            if g == group:
                lines.append(f"| {n} | {p:.6g} | {o:.6g} | {o - p:+.4g} | {_pct(r)} |")
        return "\n".join(lines)

    def summary(self, groups=None):
        rows = [r for r in self.rows if groups is None or r[0] in groups]
        rel = np.array([r[4] for r in rows])
        return len(rows), [(t, int(np.sum(rel <= t))) for t in (0.05, 0.10, 0.25)]


def _summary_rows(text: str) -> dict:
    """group -> [numbers, within 5 %, 10 %, 25 %] from the summary table of a validation.md."""
    out, on, in_table = {}, False, False
    for line in text.splitlines():
        if line.startswith("## Summary"):
            on = True
        elif on and (line.startswith("## ") or (in_table and not line.startswith("|"))):
            break  # the first table only: a before/after table may follow it
        elif on and line.startswith("|"):
            in_table = True
            cells = [c.strip() for c in line.strip("|").split("|")]
            if len(cells) == 5 and cells[0] != "group" and "---" not in line:
                out[cells[0]] = cells[1:]
    return out


def _read_before(path: str) -> str:
    """An earlier validation.md: a file, or REV:path (git)."""
    if not Path(path).exists() and ":" in path:  # REV:path, an earlier committed version
        return subprocess.run(["git", "-C", str(ROOT), "show", path], capture_output=True, text=True,
                              check=True).stdout
    return Path(path).read_text()


def _verdicts(text: str) -> list[tuple[bool, str]]:
    """(holds, why) per conclusion, in the paper's order, from the conclusions list of a validation.md."""
    out = []
    for line in text.splitlines():
        for tag, ok in (("- **holds**: ", True), ("- **does not hold**: ", False)):
            if line.startswith(tag):
                out.append((ok, line.split(" — ", 1)[1].rstrip(".") if " — " in line else ""))
    return out


def _pct(r):
    return "inf" if not np.isfinite(r) else f"{100 * r:.1f} %"


def expand(spec):
    """paper_data eigenvalue list -> full complex array (pairs, multiplicities, zeros)."""
    out = []
    for e in spec:
        if len(e) == 3 and not isinstance(e[2], str):  # [0, 0, n]
            out += [complex(e[0], e[1])] * int(e[2])
            continue
        pair = len(e) >= 3 and e[2] == "pair"
        mult = int(e[3]) if pair and len(e) == 4 else (int(e[2]) if len(e) == 3 and not pair else 1)
        z = complex(e[0], e[1])
        for _ in range(mult):
            out += [z, z.conjugate()] if pair else [z]
    return np.array(out)


def match(ours, pub):
    """Hungarian pairing; returns list of (published, ours) with published imag >= 0."""
    ours, pub = np.asarray(ours), np.asarray(pub)
    cost = np.abs(pub[:, None] - ours[None, :])
    r, c = linear_sum_assignment(cost)
    pairs = [(pub[i], ours[j]) for i, j in zip(r, c)]
    return [(p, o) for p, o in pairs if p.imag >= 0]


def eig_rows(ledger, group, ours, pub_spec, md, label):
    pub = expand(pub_spec)
    md.append(f"\n**{label}** ({len(pub)} published, {len(ours)} ours; Hungarian pairing)\n")
    md.append("| paper | ours | rel. err. modulus | rel. err. real part |")
    md.append("|---|---|---:|---:|")
    seen_zero = 0
    for p, o in sorted(match(ours, pub), key=lambda t: abs(t[0])):
        if p == 0:
            seen_zero += 1
            rel_m = ledger.add(group, f"{label} zero #{seen_zero} |lambda|", 0.0, abs(o), digits=4)
            md.append(f"| 0 | {_c(o)} | {_pct(rel_m)} | - |")
            continue
        rel_m = ledger.add(group, f"{label} {_c(p)} modulus", abs(p), abs(o))
        rel_r = abs(o.real - p.real) / abs(p.real) if p.real != 0 else float("inf")
        ledger.add(group + " (real part)", f"{label} {_c(p)} real part", p.real, o.real)
        md.append(f"| {_c(p)} | {_c(o)} | {_pct(rel_m)} | {_pct(rel_r)} |")


def _c(z):
    z = complex(z)
    if abs(z.imag) < 5e-5:
        return f"{z.real:.4f}"
    return f"{z.real:.4f} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.4f}i"


def _mat(m):
    return "[" + "; ".join(" ".join(f"{v:.4g}" for v in row) for row in np.asarray(m)) + "]"


# ------------------------------------------------------------------ the report
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paper", default=str(DEFAULT_PAPER))
    ap.add_argument("--out", default=str(ROOT / "docs" / "validation.md"))
    ap.add_argument("--fig-dir", default=str(ROOT / "docs" / "figures"))
    ap.add_argument("--altitudes", default="0:28000:1000")
    ap.add_argument("--no-response", action="store_true", help="skip the nonlinear response run")
    ap.add_argument("--aircraft", default=None, help="aircraft file (default: the bundled one)")
    ap.add_argument("--before", action="append", default=[],
                    help="an earlier validation.md, a file or REV:path (git): its summary is shown beside this one "
                         "(the score before/after); repeat it for several (e.g. the default aircraft's and an earlier "
                         "candidate's)")
    a = ap.parse_args(argv)

    from hale_sitl.analysis import eigen, flutter, linear, lqr, response, trim
    from hale_sitl.environment.atmosphere import environment_vector
    from hale_sitl.model.model import FlexibleAircraft

    paper = json.loads(Path(a.paper).read_text())
    fig_dir = Path(a.fig_dir)
    fig_link = Path(os.path.relpath(fig_dir.resolve(), Path(a.out).resolve().parent)).as_posix()  # markdown links
    fig_dir.mkdir(parents=True, exist_ok=True)
    fa = FlexibleAircraft.from_file(a.aircraft)
    L, mt = fa.layout, fa.tensors
    led = Ledger()
    md = []
    try:
        commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True).stdout.strip()
    except OSError:
        commit = "?"
    md.append("# Validation against Tuzcu et al.\n")
    rerun = " ".join(["python tools/reproduce_paper.py"] + sys.argv[1:])
    md.append(f"Generated by `tools/reproduce_paper.py` (commit {commit}, {_dt.date.today()}), aircraft "
              f"\"{fa.aircraft.name}\" ({a.aircraft or 'the bundled default'}). Regenerate with `{rerun}`. "
              "Published numbers from `paper_data.json`; relative error = |ours - paper| / |paper| "
              "(a printed 0 matches when ours rounds to it). Tables 3-6 and the flutter results are "
              "predictions: nothing is tuned to them.")
    if a.aircraft in (None, "shampo"):
        md.append(" Two design requirements of the bundled aircraft's calibration (issue 11) "
                  "touch Table 3 without fitting its numbers: the complete model's torsion roots within 4.5 % of the "
                  "restrained ones at 50 m/s, and every elastic root of the complete model stable (Re < -0.02 1/s) "
                  "at 40, 50, 60 and 66 m/s (docs/calibration.md).")
    c_s = fa.aircraft.wing.stiffness_damping_s
    if c_s:
        md.append(f" The aircraft has structural damping D = c K, c = {c_s:g} s, which the paper's model has not: the "
                  "real parts of the elastic roots (Tables 3 and 5) include it (docs/model.md, \"Structural damping\").")
    md.append(" The aircraft data are still being calibrated, so these numbers move with it.\n")

    # -------- Eq. 42
    md.append("## Geometry, Eq. (42)\n")
    for nm, ours in (("C_r", fa.aircraft.C_r), ("C_l", fa.aircraft.C_l)):
        pub = np.array(paper["geometry"][nm])
        for i in range(3):
            for j in range(3):
                led.add("Eq. 42", f"{nm}[{i + 1},{j + 1}]", pub[i, j], np.asarray(ours)[i, j], digits=4)
    md.append(led.table("Eq. 42"))

    # -------- Eq. 46
    md.append("\n## Stiffness, Eq. (46) (right half-wing blocks)\n")
    nb, nt = L.nb, L.nt
    Kb, Kt = mt.K_b[:2, :2], mt.K_t[:2, :2]
    for nm, ours, pub in (("K_b", Kb, paper["structure"]["K_bending_N_per_m"]),
                          ("K_t", Kt, paper["structure"]["K_torsion_Nm_per_rad"])):
        for i in range(2):
            for j in range(i, 2):
                led.add("Eq. 46", f"{nm}[{i + 1},{j + 1}]", pub[i][j], ours[i, j])
    md.append(led.table("Eq. 46"))
    md.append("\nConvention used here: bending modes are Eq. (44) normalised to a unit tip value (U_j(l) = +1),"
              " torsion modes as printed in Eq. (45); with it a smooth root-heavy EI and GJ reproduce Eq. (46)"
              " exactly, and Eqs. (46)-(47) and Table 5 agree with each other (docs/calibration.md). Sign of K12"
              f" here: {'negative' if Kb[0, 1] < 0 else 'positive'}.\n")

    # -------- Eq. 47
    md.append("\n## Mass, Eq. (47) (constant parts of M_rigid = [[m I, S^T], [S, J]])\n")
    S, J = mt.M_rigid[3:6, 0:3], mt.M_rigid[3:6, 3:6]
    led.add("Eq. 47", "m [kg]", paper["mass"]["total_kg"], mt.mass_kg)
    for nm, ours, pub in (("S", S, paper["mass"]["S_kg_m"]), ("J", J, paper["mass"]["J_kg_m2"])):
        for i in range(3):
            for j in range(3):
                if nm == "J" and j < i:
                    continue
                led.add("Eq. 47", f"{nm}[{i + 1},{j + 1}]", pub[i][j], ours[i, j], digits=1)
    md.append(led.table("Eq. 47"))

    # -------- Tables 1, 2 and eigenvalues at 40, 50, 60 m/s
    env = environment_vector(paper["flight_condition"]["altitude_m"])
    md.append(f"\n## Flight condition\n\nh = 18 km: rho = {env[0]:.5f} kg/m^3 (paper "
              f"{paper['flight_condition']['density_kg_m3']}), a = {env[1]:.2f} m/s (paper "
              f"{paper['flight_condition']['speed_of_sound_m_s']}).\n")
    led.add("Flight condition", "rho [kg/m^3]", paper["flight_condition"]["density_kg_m3"], env[0])
    led.add("Flight condition", "a [m/s]", paper["flight_condition"]["speed_of_sound_m_s"], env[1])
    md.append(led.table("Flight condition"))
    speeds = paper["flight_condition"]["speeds_m_s"]
    trims, lins = {}, {}
    Pt_tip = fa.shapes.torsion([fa.aircraft.wing.half_length_m])[0]
    for V in speeds:
        tq = trim.trim_quasi_rigid(fa, float(V), env)
        tc = trim.trim_complete(fa, float(V), env, guess=tq)
        trims[V] = (tq, tc)
        lins[V] = (linear.linearize_complete(fa, tc), linear.linearize_quasi_rigid(fa, tq),
                   linear.linearize_restrained(fa, tq))
    T1, T2 = paper["trim_complete"], paper["trim_quasi_rigid"]
    for k, V in enumerate(speeds):
        tq, tc = trims[V]
        g = "Table 1"
        led.add(g, f"{V} m/s theta0 [rad]", T1["pitch_rad"][k], tc.pitch_rad)
        led.add(g, f"{V} m/s T0 [N]", T1["thrust_per_engine_N"][k], tc.thrust_per_engine_N)
        led.add(g, f"{V} m/s dhat_e0", T1["elevator_hat"][k], tc.elevator_hat)
        for side in ("r", "l"):
            q = tc.x0[getattr(L, f"q_{side}")]
            xi = tc.x0[getattr(L, f"xi_{side}")]
            for j in range(2):
                led.add(g, f"{V} m/s q_{side}{j + 1} [m]", T1[f"q_{side}_m"][k][j], q[j])
                led.add(g, f"{V} m/s xi_{side}{j + 1} [rad]", T1[f"xi_{side}_rad"][k][j], xi[j])
        g = "Table 2"
        led.add(g, f"{V} m/s theta0 [rad]", T2["pitch_rad"][k], tq.pitch_rad)
        led.add(g, f"{V} m/s T0 [N]", T2["thrust_per_engine_N"][k], tq.thrust_per_engine_N)
        led.add(g, f"{V} m/s dhat_e0", T2["elevator_hat"][k], tq.elevator_hat)
    md.append("\n## Table 1: trim of the complete model\n")
    md.append(led.table("Table 1"))
    md.append("\nThe left-wing torsion coordinate xi_l is nose-up positive in this project (see "
              "`hale_sitl/model/tensors.py`, LEFT_TORSION_SIGN); the paper prints the same values for both wings.\n")
    md.append("\n## Table 2: trim of the quasi-rigid aircraft\n")
    md.append(led.table("Table 2"))
    eig = {}
    for tab, key, idx in (("Table 3", "eigenvalues_complete", 0), ("Table 4", "eigenvalues_quasi_rigid", 1),
                          ("Table 5", "eigenvalues_restrained", 2)):
        md.append(f"\n## {tab}: eigenvalues ({key.split('_', 1)[1].replace('_', '-')} model)\n")
        if paper[key].get("note"):
            md.append("Paper note: " + paper[key]["note"] + "\n")
        for V in speeds:
            lam = np.linalg.eigvals(lins[V][idx].A)
            lam = eigen.sort_eigenvalues(lam, max(1.0, np.max(np.abs(lam))))
            eig[(tab, V)] = lam
            eig_rows(led, tab, lam, paper[key][str(V)], md, f"{V} m/s")
    md.append("\nQuasi-rigid modes at 50 m/s (our labels from eigenvectors): " + ", ".join(
        f"{m.label} {_c(m.eigenvalue)}" for m in eigen.label_quasi_rigid(lins[50][1].A) if m.eigenvalue.imag >= 0))

    # -------- Table 6
    md.append("\n\n## Table 6: closed-loop eigenvalues at 50 m/s (LQR, Bryson weights of `hale_sitl/analysis/lqr.py`)\n")
    md.append("The paper does not give its Q and R, so Table 6 can only be compared in kind; our weights are "
              "documented in `hale_sitl/analysis/lqr.py`.\n")
    lc50, lq50, _ = lins[50]
    t6 = lqr.table6(fa, lc50, lq50)
    eig_rows(led, "Table 6", eigen.sort_eigenvalues(t6.eig_quasi_rigid), paper["closed_loop_50"]["quasi_rigid"], md,
             "quasi-rigid closed loop")
    rb = t6.eig_rigid_body_feedback
    pub_pair = complex(*paper["closed_loop_50"]["rigid_body_feedback_unstable_pair"])
    k = int(np.argmin(np.abs(rb - pub_pair)))
    md.append(f"\nRigid-body feedback on the complete model: paper has the unstable pair {_c(pub_pair)}; our "
              f"nearest eigenvalue is {_c(rb[k])}; our largest real part is {np.max(rb.real):.4f} "
              f"({'unstable' if np.max(rb.real) > 0 else 'stable'}).")
    led.add("Table 6", "rigid-body feedback unstable pair, modulus", abs(pub_pair), abs(rb[k]))
    md.append(f"\nFull feedback: largest real part {np.max(t6.eig_full_feedback.real):.4f} "
              f"({'all stable' if np.all(t6.eig_full_feedback.real < 0) else 'NOT all stable'}; paper: all stable).\n")
    md.append("\n| # | quasi-rigid | rigid-body feedback | full feedback |\n|---|---|---|---|")
    cols = [eigen.sort_eigenvalues(x) for x in (t6.eig_quasi_rigid, rb, t6.eig_full_feedback)]
    for i in range(28):
        md.append(f"| {i + 1} | " + " | ".join(_c(c[i]) if i < len(c) else "" for c in cols) + " |")

    # -------- response figures
    if not a.no_response:
        tc50 = trims[50][1]
        t = np.linspace(0.0, 20.0, 2001)
        x_init = response.initial_state(fa, tc50, {"v": 20.0})
        lin_r = response.linear_response(fa, lc50.A, lc50.B, t6.full.G, tc50, x_init, t)
        nl_r = response.nonlinear_response(fa, t6.full.G, tc50, x_init, t)
        from hale_sitl.plots import plot_responses

        paths = plot_responses(lin_r, nl_r, fig_dir, "  (v1(0) = 20 m/s, 50 m/s, full feedback)")
        md.append("\n## Figs. 2-6: closed-loop response to v1(0) = 20 m/s (full feedback, 50 m/s)\n")
        for p in paths:
            md.append(f"![{p.stem}]({fig_link}/{p.name})")
        md.append("\n| quantity | max abs (linear) | max abs (nonlinear) | max abs difference |\n|---|---:|---:|---:|")
        for key in ("v", "r", "p", "tip_deflection_r_m", "tip_twist_r_rad", "dhat_a", "dhat_r"):
            x, y = lin_r.series[key], nl_r.series[key]
            md.append(f"| {key} | {np.max(np.abs(x)):.4g} | {np.max(np.abs(y)):.4g} | {np.max(np.abs(x - y)):.3g} |")
        md.append("\nA 20 m/s sideslip at 50 m/s is a 22 degree sideslip angle, far outside the linear range, so "
                  "the two differ; for 0.2 m/s they agree (tests/test_response.py).")

    # -------- flutter
    alts = flutter.parse_altitudes(a.altitudes)
    pts = flutter.flutter_vs_altitude(fa, alts, progress=lambda p, k, n: print(flutter.progress_line(p, k, n),
                                                                            file=sys.stderr, flush=True))
    from hale_sitl.plots import plot_flutter

    plot_flutter(pts, fig_dir / "fig7_flutter.png")
    md.append("\n## Fig. 7: flutter speed against altitude\n")
    md.append("Criterion (`hale_sitl/analysis/flutter.py`): lowest speed at which an elastic oscillatory pair "
              "(|Im| > 1 rad/s, over half of the mode's kinetic energy in the elastic velocities) crosses into "
              "the right half-plane; coarse scan at 5 m/s from 10 m/s, bisection to 0.1 m/s; trims with "
              "|theta0| > 0.35 rad or Mach >= 0.9 are not used.\n")
    md.append(f"![fig7]({fig_link}/fig7_flutter.png)\n")
    md.append("Which modelling choice decides the flutter mode, and whether the paper's second-torsion flutter "
              "(89.63 rad/s complete, 87.87 restrained, constant over 0-28 km) and its altitude trend can be "
              "reproduced with the published data and quasi-steady strips: docs/model.md, 'The flutter "
              "mechanism' (measured variants of the bundled aircraft and the Patil-Hodges-Cesnik wing).\n")
    md.append("| h [km] | complete V_F [m/s] | w_F [rad/s] | rigid modes unstable there | restrained V_F [m/s] "
              "| w_F [rad/s] |\n|---:|---:|---:|---|---:|---:|")
    fc, fr = [], []
    for p in pts:
        def cell(ms):
            if ms.result is None:
                return f"none ({ms.stopped_by})", "", ""
            return f"{ms.result.speed_m_s:.1f}", f"{ms.result.frequency_rad_s:.2f}", \
                "yes" if ms.result.rigid_body_unstable else "no"
        c, r = cell(p.complete), cell(p.restrained)
        if p.complete.result:
            fc.append(p.complete.result)
        if p.restrained.result:
            fr.append(p.restrained.result)
        md.append(f"| {p.altitude_m / 1000:.0f} | {c[0]} | {c[1]} | {c[2]} | {r[0]} | {r[1]} |")
    for nm, res, key in (("complete", fc, "frequency_complete_rad_s"), ("restrained", fr, "frequency_restrained_rad_s")):
        pub = paper["flutter"][key]
        if res:
            w = float(np.mean([x.frequency_rad_s for x in res]))
            led.add("Flutter", f"{nm} flutter frequency (mean over altitudes) [rad/s]", pub, w)
            md.append(f"\n{nm}: mean flutter frequency {w:.2f} rad/s over {len(res)} altitudes (paper {pub}).")
        else:
            led.rows.append(("Flutter", f"{nm} flutter frequency [rad/s]", pub, float("nan"), float("inf")))
            md.append(f"\n{nm}: no flutter found at any altitude below the trim/Mach limits (paper {pub} rad/s).")
    md.append("\n\n" + led.table("Flutter"))

    # -------- conclusions
    md.append("\n\n## The paper's conclusions, checked from our numbers\n")
    concl = paper["conclusions"]
    verdicts = []

    def nonzero(lam):
        return lam[np.abs(lam) > 1e-6]

    c3 = {V: eig[("Table 3", V)] for V in speeds}
    zeros_ok = all(np.sum(np.abs(c3[V]) < 1e-6) == 4 for V in speeds)
    unstable40 = np.any(nonzero(c3[40]).real > 0)
    stable5060 = all(np.all(nonzero(c3[V]).real < 0) for V in (50, 60))
    ok = zeros_ok and unstable40 and stable5060

    def unstable_desc(lam):
        u = [z for z in nonzero(lam) if z.real > 0 and z.imag >= 0]
        return ", ".join(("real root " if abs(z.imag) < 1e-9 else "oscillatory pair ") + _c(z) for z in u) or "none"

    verdicts.append((concl[0], ok, "unstable eigenvalues of our complete model: " + "; ".join(
                     f"{V} m/s: {unstable_desc(c3[V])}" for V in speeds) + f". Four zeros at every speed: {zeros_ok}; "
                     f"unstable at 40 m/s: {unstable40}; "
                     f"marginally stable at 50 and 60 m/s: {stable5060} (largest nonzero real parts "
                     + ", ".join(f"{V}: {np.max(nonzero(c3[V]).real):.4f}" for V in speeds) + ")"))
    c4 = {V: nonzero(eig[("Table 4", V)]) for V in speeds}
    r40 = np.any((c4[40].real > 0) & (np.abs(c4[40].imag) < 1e-9))
    o40 = np.any((c4[40].real > 0) & (np.abs(c4[40].imag) > 1e-9))
    o50 = np.any((c4[50].real > 0) & (np.abs(c4[50].imag) > 1e-9))
    verdicts.append((concl[1], bool(r40 and o40 and o50),
                     "unstable eigenvalues of our quasi-rigid model: " + "; ".join(
                         f"{V} m/s: {unstable_desc(eig[('Table 4', V)])}" for V in speeds) + f". Positive real root at 40 m/s: {r40}; unstable oscillatory pair at 40: {o40}, at 50: {o50}"))
    c5 = [eig[("Table 5", V)] for V in speeds]
    verdicts.append((concl[2], all(np.all(x.real < 0) for x in c5),
                     "largest real parts " + ", ".join(f"{np.max(x.real):.4f}" for x in c5)))
    # low modulus near quasi-rigid, high modulus near restrained (relative distance to the nearest)
    lo_d = np.median([np.min(np.abs(c3[50] - z)) / abs(z) for z in c4[50]])
    hi_set = eig[("Table 5", 50)]
    hi_set = hi_set[np.abs(hi_set) > 20]
    hi_d = np.median([np.min(np.abs(c3[50] - z)) / abs(z) for z in hi_set])
    verdicts.append((concl[3], bool(lo_d < 0.1 and hi_d < 0.1),
                     f"at 50 m/s the median relative distance of each quasi-rigid eigenvalue to the nearest complete "
                     f"one is {100 * lo_d:.1f} %, of each restrained eigenvalue with |lambda| > 20 rad/s "
                     f"{100 * hi_d:.1f} % (holds if both under 10 %)"))
    destab = bool(np.max(rb.real) > 0)
    stab = bool(np.all(t6.eig_full_feedback.real < 0))
    verdicts.append((concl[4], destab and stab,
                     f"quasi-rigid gains on the complete model: largest real part {np.max(rb.real):.4f} "
                     f"({'destabilised' if destab else 'still stable: with our weights the rigid-body design is robust enough for this aircraft data'}); "
                     f"full feedback stable: {stab}"))
    hc = {p.altitude_m: p.complete.result.speed_m_s for p in pts if p.complete.result}
    hr = {p.altitude_m: p.restrained.result.speed_m_s for p in pts if p.restrained.result}
    if len(hc) >= 2:
        hs = sorted(hc)
        falls = hc[hs[-1]] < hc[hs[0]]
        above = [h for h in hs if h > 17000 and h in hr]
        mis = bool(above) and np.median([abs(hr[h] - hc[h]) / hc[h] for h in above]) > 0.1
        verdicts.append((concl[5], bool(falls and mis),
                         f"complete-model flutter speed {hc[hs[0]]:.1f} m/s at {hs[0] / 1000:.0f} km and "
                         f"{hc[hs[-1]]:.1f} m/s at {hs[-1] / 1000:.0f} km; restrained error above 17 km "
                         + (f"median {100 * np.median([abs(hr[h] - hc[h]) / hc[h] for h in above]):.0f} %"
                            if above else "not measurable (no restrained flutter there)")))
    else:
        verdicts.append((concl[5], False, f"our model finds elastic flutter at {len(hc)} of {len(pts)} altitudes "
                         "(complete) and "
                         f"{len(hr)} (restrained) below the trim and Mach 0.9 limits, so the trend cannot be "
                         "checked: every elastic root stays stable up to the end of the search (the table above "
                         "says where it ended); why, and what would flutter: docs/model.md, 'The flutter mechanism'"))
    for text, ok, why in verdicts:
        md.append(f"- **{'holds' if ok else 'does not hold'}**: {text}. — {why}.")
    p18 = [p for p in pts if abs(p.altitude_m - 18000.0) < 1.0]
    if p18:
        ms = p18[0].complete
        if ms.result is not None:
            v18 = ms.result.speed_m_s
            md.append(f"\nFlutter margin at 18 km: the complete model flutters at {v18:.1f} m/s, "
                      f"{100 * (v18 / 60.0 - 1):+.0f} % over the paper's fastest case (60 m/s).")
        else:
            md.append(f"\nFlutter margin at 18 km: no complete-model flutter up to {ms.searched_to_m_s:.1f} m/s "
                      f"({ms.stopped_by}), so the margin over the paper's fastest case (60 m/s) is at least "
                      f"{100 * (ms.searched_to_m_s / 60.0 - 1):.0f} %.")
    if a.before:
        md.append("\nThe same conclusions on the aircraft of the earlier documents (`--before`; their own "
                  "numbers, as they were generated):\n")
        bv = [_verdicts(_read_before(path)) for path in a.before]
        md.append("| conclusion | this aircraft | " + " | ".join(f"`{path}`" for path in a.before)
                  + " |\n|---|---|" + "---|" * len(a.before))
        word = {True: "holds", False: "does not hold"}
        for k, (text, ok, why) in enumerate(verdicts):
            cells = [word[b[k][0]] if k < len(b) else "-" for b in bv]
            md.append(f"| {k + 1}. {text[:70]}... | {word[ok]} | " + " | ".join(cells) + " |")
        for j, path in enumerate(a.before):
            for k, (text, ok, why) in enumerate(verdicts):
                if k < len(bv[j]) and bv[j][k][0] != ok:
                    md.append(f"\n- conclusion {k + 1} {word[bv[j][k][0]]} on `{path}` and {word[ok]} here; "
                              f"there: {bv[j][k][1]}.")

    # -------- summary
    md.append("\n## Summary\n")
    n, counts = led.summary()
    n_mod, _ = led.summary([g for g in {r[0] for r in led.rows} if "real part" not in g])
    md.append(f"{n_mod} published numbers compared (an eigenvalue counts once per listed entry, by its modulus); "
              f"the {n - n_mod} real parts of the nonzero eigenvalues are listed as extra rows:\n")
    md.append("| group | numbers | within 5 % | within 10 % | within 25 % |\n|---|---:|---:|---:|---:|")
    groups = []
    for r in led.rows:
        if r[0] not in groups:
            groups.append(r[0])
    for g in groups + [None]:
        n, c = led.summary(None if g is None else [g])
        if g is None:
            n, c = led.summary([x for x in groups if "real part" not in x])
        md.append(f"| {'all (moduli)' if g is None else g} | {n} | " + " | ".join(str(v) for _, v in c) + " |")
    if a.before:
        import re

        befores, labels = [], []
        for k, path in enumerate(a.before):
            before_text = _read_before(path)
            befores.append(_summary_rows(before_text))
            m = re.search(r"\(commit (\w+), ([\d-]+)\), aircraft \"([^\"]*)\" \(([^)]*)\)", before_text)
            labels.append(f"({chr(97 + k)}) `{path}` as generated at commit {m.group(1)} of {m.group(2)}, "
                          f"aircraft {m.group(4)}" if m else f"({chr(97 + k)}) `{path}`")
        md.append(f"\nBefore and after (before: {'; '.join(labels)}; within 5 / 10 / 25 %):\n")
        md.append("| group | numbers | " + " | ".join(f"before ({chr(97 + k)})" for k in range(len(befores)))
                  + " | after |\n|---|---:|" + "---|" * (len(befores) + 1))
        for g in groups + ["all (moduli)"]:
            n, c = led.summary([x for x in groups if "real part" not in x] if g == "all (moduli)" else [g])
            cells = [" / ".join(b[g][1:]) if g in b else "-" for b in befores]
            md.append(f"| {g} | {n} | " + " | ".join(cells) + " | " + " / ".join(str(v) for _, v in c) + " |")
    md.append("\nWhere we disagree, the model engineer's calibration of the bundled aircraft data "
              "(`tools/calibrate_shampo.py`) is the first suspect for Eqs. (42)-(47) and Tables 1-2; Tables 3-6 "
              "and Fig. 7 follow from those inputs and are not tuned.")
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(md) + "\n")
    print(f"wrote {out} and figures in {fig_dir}", file=sys.stderr)
    n, c = led.summary([x for x in groups if "real part" not in x])
    print(f"{n} published numbers: " + ", ".join(f"{v} within {int(t * 100)} %" for t, v in c), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
