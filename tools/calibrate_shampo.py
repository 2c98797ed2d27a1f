#!/usr/bin/env python3
"""Calibrate the bundled SHAMPO-like aircraft to what the paper publishes.

The paper gives no distributions.  This script builds a physically plausible
aircraft from a small set of physical parameters and fits them to the
published calibration targets:

* Eq. (42) C_r, C_l -- exact by construction (the two printed rotations);
* Eq. (46) K, K_torsion -- exact: EI(y) and GJ(y) are solved from the three
  independent entries of each matrix (a positive quadratic-in-span basis);
* Eq. (47) m, S, J -- the masses of the groups (distributed wing mass,
  engines, wing pods, fuselage pod, tail) and the pod's own inertia are
  solved by bounded linear least squares for each trial geometry;
* Tables 1 and 2 (complete and quasi-rigid trims) and Table 5 (restrained
  eigenvalues) -- nonlinear least squares over geometry and aerodynamics
  (weighted --trim-weight and --t5-weight against the rest), with the tailplane's
  rigging incidence and the wing's washout as design freedoms (--design-freedoms);
* design requirements, not fits: static margin >= 0.10 mean chords; wing pods
  balanced on the elastic axis and the section centre of mass >= 2 cm ahead of
  it; the complete model's torsion roots within 4.5 % of the restrained ones at
  50 m/s and every elastic root stable at 40, 50, 60 and 66 m/s (issue 11).

Tables 3, 4, 6 and the flutter results are NOT used: they are what the
model must predict.

Run: ``python tools/calibrate_shampo.py --start docs/calibration_params.json``
(a few minutes; the fit is local, so the start matters: the bundled aircraft
came from the first candidate's parameters by the warm-started runs listed in
docs/calibration.md); it writes the bundled aircraft of issue 11,
``hale_sitl/data/shampo.toml`` and ``docs/calibration_params.json`` (use --out
and --params-out to write elsewhere); then ``python tools/calibration_report.py``
writes ``docs/calibration.md``.  The earlier default, ``shampo_coupled``
(``hale_sitl/data/shampo_coupled.toml``, pods off the elastic axis), was written
by this tool as it was at commit 82386e0 (``git show
82386e0:tools/calibrate_shampo.py``) and is described by
``docs/calibration_coupled.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares, lsq_linear

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hale_sitl.analysis.linear import jacobian_central  # noqa: E402
from hale_sitl.model import dynamics  # noqa: E402
from hale_sitl.analysis.trim import TrimError, trim_complete, trim_quasi_rigid  # noqa: E402
from hale_sitl.environment.atmosphere import environment_vector  # noqa: E402
from hale_sitl.model.aircraft import parse_aircraft, wing_rotation  # noqa: E402
from hale_sitl.model.model import FlexibleAircraft  # noqa: E402
from hale_sitl.model.shapes import ModeShapes  # noqa: E402
from hale_sitl.model.tensors import _span_quadrature  # noqa: E402

PAPER = json.loads((ROOT.parent / "shared" / "reference" / "paper_data.json").read_text())
HALF = PAPER["geometry"]["half_wing_length_m"]
# stations: dense at the root, where the wing-body joint makes the beam stiffest
Y_ST = np.concatenate([[0.0, 0.4, 0.8, 1.2, 1.6, 2.0, 2.5, 3.0], np.linspace(4.0, HALF, 12)])
N_STATIONS = Y_ST.size
ENGINE_Y = (4.5, 10.5, 16.5, 22.5)  # assumed: four engines per side over the inner 2/3 span
SPEEDS = (40.0, 50.0, 60.0)
# design requirements on the rigid-elastic coupling and the envelope (issue 11; not fits to Table 3):
# the complete model's torsion roots within PAIR_TOL of the restrained ones at 50 m/s (the pairs the paper
# has), and every elastic root of the complete model stable, Re < -STABLE_RE, at 40, 50, 60 m/s and at the
# flutter-margin speed V_MARGIN (10 % above the fastest speed of Table 1); the restrained model's at 40, 50, 60
PAIR_TOL = 0.045
STABLE_RE = 0.02
V_MARGIN = 66.0
AERO_MODEL = "paper"
STRUCTURAL_DAMPING_S = 2.2e-4
"""Structural damping D = c K [s]: 1 % of critical (g = 0.02, the customary assumption of flutter analyses
without measured data) at the second torsion, ~90 rad/s, the fastest mode of the paper's model;
zeta_i = c omega_i / 2 is less at the slower modes (0.6 % at the first torsion, 52 rad/s, 0.04 % at the
first bending).  The paper has none.  Without it the second torsion keeps only its aerodynamic damping,
0.08-0.15 % of critical at 50 m/s, and the bundled autopilot's elevator, rate-limited by its servo, pumps
it into a limit cycle after the paper's 20 m/s sideslip (docs/model.md, "Structural damping")."""
OMEGA_ELASTIC = 5.0  # rad/s: the complete model's roots above this are the elastic ones (rigid modes are slower)
ROT_X, ROT_Z = -0.2484, 5.15  # Eq. (42)

# ------------------------------------------------------------------ stiffness, Eq. (46)


def _modal_from_stations(values, kind):
    """The 2x2 modal matrix that the station values give (same quadrature as the model)."""
    shapes = ModeShapes(HALF, 2, 2)
    y, w = _span_quadrature(Y_ST)
    v = np.interp(y, Y_ST, values)
    d = shapes.bending_d2(y) if kind == "bending" else shapes.torsion_d1(y)
    return (d * (v * w)[:, None]).T @ d


def solve_stiffness(target: np.ndarray, kind: str):
    """The smoothest non-increasing positive station values matching ``target`` best.

    The modal matrix is linear in the station values (piecewise-linear EI or
    GJ), so this is a bounded linear least-squares problem in the
    non-negative root-ward increments of the distribution (which makes it
    non-increasing from root to tip, as a cantilever wing's is), with the
    three independent entries of Eq. (46) as heavily weighted rows and the
    distribution's curvature as smoothness rows.  Returns the values and the
    modal matrix they give.

    With unit-tip bending modes (shapes.py) both matrices are met exactly by
    smooth root-heavy distributions.
    """
    n = N_STATIONS
    G = []
    for k in range(n):
        e = np.zeros(n)
        e[k] = 1.0
        K = _modal_from_stations(e, kind)
        G.append([K[0, 0], K[0, 1], K[1, 1]])
    G = np.array(G).T  # (3, n): entries per unit station value
    t = np.array([target[0, 0], target[0, 1], target[1, 1]])
    Tcum = np.triu(np.ones((n, n)))  # values = Tcum @ increments (increment k adds to stations 0..k)
    h = np.diff(Y_ST)
    D1 = np.diff(np.eye(n), axis=0) / h[:, None]
    D2 = np.diff(D1, axis=0) * np.sqrt(0.5 * (h[1:] + h[:-1]))[:, None]  # integral of curvature^2
    mean_guess = abs(float(np.linalg.lstsq(G, t, rcond=None)[0].mean()))
    Gs = G / t[:, None]
    rows = np.vstack([Gs @ Tcum * 1e4, D2 @ Tcum / mean_guess])
    rhs = np.concatenate([np.ones(3) * 1e4, np.zeros(n - 2)])
    lo = np.zeros(n)
    lo[-1] = 0.02 * mean_guess  # the tip keeps some stiffness
    d = lsq_linear(rows, rhs, bounds=(lo, np.inf), tol=1e-14, max_iter=5000).x
    v = Tcum @ d
    return v, _modal_from_stations(v, kind)


# ------------------------------------------------------------------ the parametrised aircraft
@dataclass(frozen=True)
class Param:
    name: str
    lo: float
    hi: float
    prior: float
    unit: str
    meaning: str


PARAMS = [
    Param("chord_root", 1.8, 3.6, 2.8, "m", "wing chord at the root"),
    Param("chord_tip", 1.0, 3.0, 1.9, "m", "wing chord at the tip (linear taper)"),
    Param("mass_taper", 0.0, 0.9, 0.5, "-", "distributed mass per span falls linearly by this fraction root to tip"),
    # at least 2 cm ahead: with the quarter chord on the elastic axis the torsion modes are damped only through
    # the mass offsets, and a centre of mass 1-2 cm aft of the axis already flutters at 29-43 m/s (issue 11)
    Param("cg_offset", 0.02, 0.3, 0.05, "m", "section centre of mass ahead of the elastic axis (mass balance)"),
    Param("gyration", 0.08, 0.35, 0.2, "chord", "section radius of gyration about its centre of mass"),
    Param("ac_offset", 0.0, 0.6, 0.15, "m", "quarter chord ahead of the elastic axis"),
    Param("CL0", 0.0, 1.4, 0.6, "-", "wing section lift at zero incidence (includes rigging incidence)"),
    Param("CLalpha", 4.0, 6.8, 5.7, "1/rad", "wing section lift-curve slope"),
    Param("CD0", 0.004, 0.04, 0.012, "-", "wing section drag at zero incidence"),
    Param("CDalpha", -0.2, 0.8, 0.1, "1/rad", "wing section drag slope"),
    Param("Cm_ac", -0.3, 0.05, -0.1, "-", "wing section moment about the quarter chord"),
    Param("engine_x", 0.3, 2.5, 1.2, "m", "engine mass and thrust line ahead of the elastic axis"),
    Param("engine_z", 0.0, 0.8, 0.25, "m", "thrust line below the wing"),
    Param("pod1_y", 2.0, 20.0, 9.0, "m", "inboard wing pod (fuel cells, tanks) span station"),
    Param("pod1_dx", 0.0, 2.0, 0.8, "m", "inboard pod: half-separation of its fore/aft pair (balanced on the elastic axis)"),
    # pods hang below the wing or sit in a fairing on it: their centre of mass at most 0.3 m above the wing
    Param("pod1_z", -0.3, 1.5, 0.0, "m", "inboard pod centre of mass below the wing"),
    Param("pod2_y", 10.0, 34.0, 20.0, "m", "outboard wing pod span station"),
    Param("pod2_dx", 0.0, 2.0, 0.8, "m", "outboard pod: half-separation of its fore/aft pair (balanced on the elastic axis)"),
    Param("pod2_z", -0.3, 1.5, 0.0, "m", "outboard pod centre of mass below the wing"),
    Param("fus_x", -3.0, 3.0, 0.5, "m", "fuselage pod (avionics, payload) centre of mass, body x"),
    Param("fus_z", -2.0, 1.5, -0.3, "m", "fuselage pod centre of mass, body z"),
    Param("tail_x", -20.0, -5.0, -11.0, "m", "tail arm: stabilisers' quarter chord, body x"),
    Param("tail_z", -3.0, 0.5, -1.0, "m", "horizontal stabiliser height, body z"),
    Param("htail_span", 3.0, 16.0, 8.0, "m", "horizontal stabiliser span"),
    Param("htail_chord", 0.5, 2.5, 1.2, "m", "horizontal stabiliser chord"),
]
# optional design freedoms (--design-freedoms): a rigging incidence of the tailplane (every aircraft sets one) and
# a linear geometric washout of the wing (most HALE wings have one).  Without them the tail carries no lift at zero
# incidence and every wing section has the same CL0, which ties Table 1's elevator to the wing's own C_m and its
# twist (docs/calibration.md, 'Tables 1 and 2 against the coupling')
PARAMS_DESIGN = [
    Param("htail_incidence", -0.12, 0.12, 0.0, "rad", "tailplane rigging incidence (nose-up positive)"),
    Param("washout", -0.08, 0.02, 0.0, "rad", "wing geometric twist at the tip, linear from zero at the root (nose-up positive)"),
]
TAIL_CLALPHA = 4.5
# weights of the Table 1 and 2 residuals and of the Table 5 residuals against the rest (the mass, static-margin,
# stability and coupling terms and the priors).  1, 1 was the objective of the first candidate (commit 1b65c65),
# which met the coupling and the envelope but lost Tables 1 and 2 against the default aircraft
TRIM_WEIGHT = 3.0
MASS_WEIGHT = 1.0e5
T5_WEIGHT = 3.0
PRIOR_WEIGHT = 0.02
MASS_GROUPS = ("wing", "engine", "pod1", "pod2", "fuselage", "tail", "fus_x2", "fus_y2", "fus_z2")
MASS_PRIORS = np.array([330.0, 15.0, 80.0, 40.0, 80.0, 45.0, 150.0, 50.0, 50.0])
# physical bounds: the wing structure with its solar cells is at least ~0.7 kg/m^2 (Helios: ~0.6),
# an engine with its propeller and nacelle at least 5 kg; the fuselage pod's own second moments about its centre
# (sum m x^2, m y^2, m z^2) those of a body longer than it is wide or tall: sum m x^2 at least 100 kg m^2 (500 kg
# over a uniform 1.5 m, 300 kg over 2 m), sum m y^2 and m z^2 at most 150 kg m^2 (500 kg in a 1.9 m box)
MASS_LO = np.array([100.0, 5.0, 0.0, 0.0, 20.0, 20.0, 100.0, 0.0, 0.0])
MASS_HI = np.array([700.0, 40.0, 300.0, 300.0, 500.0, 150.0, 2000.0, 150.0, 150.0])


def _chord(p):
    return p["chord_root"] + (p["chord_tip"] - p["chord_root"]) * Y_ST / HALF


def _mass_shape(p):
    return 1.0 - p["mass_taper"] * Y_ST / HALF


def _wing_points_unit(p):
    """Body-axes positions and weights of a unit total distributed wing mass (both halves)."""
    y, w = _span_quadrature(Y_ST)
    m = np.interp(y, Y_ST, _mass_shape(p)) * w
    m = m / (2 * m.sum())
    k = p["gyration"] * np.interp(y, Y_ST, _chord(p))
    pts, ms = [], []
    for s in (+1, -1):
        pts.append(np.column_stack([p["cg_offset"] + s * k, y, 0 * y]))
        ms += [m / 2]
    return np.vstack(pts), np.concatenate(ms)


def _to_body(r_right):
    """Right-wing points and their mirror images, in body axes."""
    C = wing_rotation(ROT_X, ROT_Z)
    right = r_right @ C  # (C^T r)^T = r^T C
    left = right * np.array([1.0, -1.0, 1.0])
    return np.vstack([right, left])


def _props(r_body, m):
    """[m, s_x, s_z, Jxx, Jyy, Jzz, Jxz(-sum m x z)] of point masses."""
    x, y, z = r_body.T
    return np.array([m.sum(), m @ x, m @ z, m @ (y * y + z * z), m @ (x * x + z * z), m @ (x * x + y * y),
                     -(m @ (x * z))])


def mass_columns(p):
    r, m = _wing_points_unit(p)
    cols = [_props(_to_body(r), np.concatenate([m, m]))]
    eng = np.array([[p["engine_x"], y, p["engine_z"]] for y in ENGINE_Y])
    cols.append(_props(_to_body(eng), np.ones(8)))
    for pod in ("pod1", "pod2"):  # a fore/aft pair, half the pod's mass each, at +-dx: no first moment about the EA
        r = np.array([[s * p[f"{pod}_dx"], p[f"{pod}_y"], p[f"{pod}_z"]] for s in (1.0, -1.0)])
        cols.append(_props(_to_body(r), 0.5 * np.ones(4)))
    cols.append(_props(np.array([[p["fus_x"], 0.0, p["fus_z"]]]), np.ones(1)))
    cols.append(_props(np.array([[p["tail_x"], 0.0, p["tail_z"] - 0.5]]), np.ones(1)))
    # own inertia of the fuselage pod from its non-negative second moments about its centre, sum m x^2, m y^2,
    # m z^2: Ixx = y2 + z2, Iyy = x2 + z2, Izz = x2 + y2, so every triangle inequality of a real body holds
    for axes in ((4, 5), (3, 5), (3, 4)):
        c = np.zeros(7)
        c[list(axes)] = 1.0
        cols.append(c)
    return np.array(cols).T


def mass_targets():
    S = np.array(PAPER["mass"]["S_kg_m"])
    J = np.array(PAPER["mass"]["J_kg_m2"])
    s = np.array([-S[1, 2], S[0, 2], -S[0, 1]])  # S = skew(s)
    return np.array([PAPER["mass"]["total_kg"], s[0], s[2], J[0, 0], J[1, 1], J[2, 2], J[0, 2]])


def solve_masses(p):
    A = mass_columns(p)
    b = mass_targets()
    scale = np.array([b[0], 100.0, 100.0, b[3], b[4], b[5], 100.0])  # s_z, J_xz are small: absolute scales
    W = 1.0 / scale
    rows = np.vstack([A * W[:, None] * 1e3, np.diag(PRIOR_WEIGHT / MASS_PRIORS)])
    rhs = np.concatenate([b * W * 1e3, PRIOR_WEIGHT * np.ones(len(MASS_PRIORS))])
    sol = lsq_linear(rows, rhs, bounds=(MASS_LO, MASS_HI))
    mu = sol.x
    achieved = A @ mu
    return mu, achieved, (achieved - b) / scale


def aircraft_dict(p, mu, EI, GJ, Cm_tail=0.0):
    st = {
        "y_m": Y_ST.tolist(),
        "mass_kg_m": (mu[0] / 2 * _mass_shape(p) / np.trapezoid(_mass_shape(p), Y_ST)).tolist(),
        "cg_offset_m": [p["cg_offset"]] * N_STATIONS,
        "torsional_inertia_kg_m": [],
        "EI_Nm2": EI.tolist(), "GJ_Nm2": GJ.tolist(),
        "chord_m": _chord(p).tolist(),
        "ac_offset_m": [p["ac_offset"]] * N_STATIONS,
        # geometric washout: the section's zero-incidence lift falls linearly by CLalpha * washout to the tip
        "CL0": (p["CL0"] + p.get("washout", 0.0) * p["CLalpha"] * Y_ST / HALF).tolist(),
        "CLalpha": [p["CLalpha"]] * N_STATIONS,
        "CD0": [p["CD0"]] * N_STATIONS, "CDalpha": [p["CDalpha"]] * N_STATIONS,
        "Cm_ac": [p["Cm_ac"]] * N_STATIONS,
    }
    mass = np.array(st["mass_kg_m"])
    st["torsional_inertia_kg_m"] = (mass * (p["cg_offset"] ** 2 + (p["gyration"] * _chord(p)) ** 2)).tolist()
    d = {
        "name": "SHAMPO-like",
        "description": "Calibrated SHAMPO-like solar HALE UAV, wing pods balanced (tools/calibrate_shampo.py; docs/calibration.md)",
        # the paper's strip forces as written (Eq. 13: rotated by alpha with the twist): its Table 1 thrusts,
        # above the quasi-rigid ones at every speed, need them (docs/model.md)
        "aero_model": AERO_MODEL,
        "wing": {
            "half_length_m": HALF, "dihedral_rotation_deg": ROT_X, "sweep_rotation_deg": ROT_Z,
            "aileron_y_m": [0.6 * HALF, 0.95 * HALF], "aileron_max": 0.3, "n_strips": 24,
            "stiffness_damping_s": STRUCTURAL_DAMPING_S, "stations": st,
        },
        "engine": [{"pair": j + 1, "position_m": [p["engine_x"], y, p["engine_z"]], "mass_kg": float(mu[1]),
                    "max_thrust_N": 250.0} for j, y in enumerate(ENGINE_Y)],
        "point_mass": [
            {"name": f"{where} wing pod (fuel cells, tanks), {half} half", "mass_kg": float(mu[k]) / 2,
             "position_m": [sgn * p[f"{pod}_dx"], p[f"{pod}_y"], p[f"{pod}_z"]], "on": "wing"}
            for k, pod, where in ((2, "pod1", "inboard"), (3, "pod2", "outboard"))
            for half, sgn in (("fore", 1.0), ("aft", -1.0))
        ] + [
            {"name": "fuselage pod (avionics, payload)", "mass_kg": float(mu[4]),
             "position_m": [p["fus_x"], 0.0, p["fus_z"]], "on": "body",
             "inertia_kg_m2": [float(mu[7] + mu[8]), float(mu[6] + mu[8]), float(mu[6] + mu[7])]},
            {"name": "tail group (stabilisers, boom share)", "mass_kg": float(mu[5]),
             "position_m": [p["tail_x"], 0.0, p["tail_z"] - 0.5], "on": "body"},
        ],
        "horizontal_tail": {
            "position_m": [p["tail_x"], 0.0, p["tail_z"]], "span_m": p["htail_span"], "chord_m": p["htail_chord"],
            "CL0": TAIL_CLALPHA * p.get("htail_incidence", 0.0), "CLalpha": TAIL_CLALPHA, "CD0": 0.01,
            "CDalpha": 0.0, "Cm_ac": Cm_tail, "elevator_max": 0.6,
            "n_strips": 8,
        },
        "vertical_tail": {
            "position_m": [p["tail_x"], 0.0, p["tail_z"] - 1.6], "span_m": 3.2,
            "chord_m": p["htail_chord"], "CL0": 0.0, "CLalpha": 3.5, "CD0": 0.01, "CDalpha": 0.0,
            "Cm_ac": 0.0, "rudder_max": 0.5, "n_strips": 4,
        },
    }
    d["wing_sensor"] = [dict(w) for w in WING_SENSORS]
    # drop the pods the mass solve emptied
    d["point_mass"] = [pm for pm in d["point_mass"] if pm["mass_kg"] > 1e-6]
    return d


# ------------------------------------------------------------------ targets and residuals
def _paper_pairs(speed):
    """Distinct restrained roots of Table 5 at ``speed``: the slow pair (or two reals), then 3 pairs."""
    rows = PAPER["eigenvalues_restrained"][str(int(speed))]
    out = []
    for r in rows:
        out.append(complex(r[0], r[1]))
    return out


def static_margin(fa, tq, env) -> float:
    """Static margin of the quasi-rigid aircraft at its trim, in mean chords.

    -(dM_cg/dalpha)/(dL/dalpha)/c_mean from the loads' derivatives with
    respect to the body vertical velocity w (alpha = w / V).
    """
    from hale_sitl.model import dynamics

    mt = fa.tensors
    L = fa.layout
    pos = np.zeros(L.n_velocity)
    pos[L.theta] = tq.x0[3:6]
    V = np.zeros(L.n_velocity)
    V[L.V_v] = tq.x0[6:9]
    dw = 1e-3
    out = []
    for sgn in (1.0, -1.0):
        Vp = V.copy()
        Vp[2] += sgn * dw
        F, M, _, _ = dynamics.generalized_forces(pos, Vp, tq.u0, env, mt)
        out.append((F, M))
    dF = (out[0][0] - out[1][0]) / (2 * dw)
    dM = (out[0][1] - out[1][1]) / (2 * dw)
    r_cg = mt.s0 / mt.mass_kg
    dM_cg = dM[1] - (r_cg[2] * dF[0] - r_cg[0] * dF[2])
    st = fa.aircraft.wing.stations
    c_mean = np.trapezoid(st.chord_m, st.y_m) / fa.aircraft.wing.half_length_m
    return float(-dM_cg / (-dF[2]) / c_mean)


def _kernel():
    return dynamics.compiled()


def eig_restrained(fa, tq):
    """Roots of A_R (Eq. 36) about the quasi-rigid trim: the compiled kernel, central differences."""
    k, L = _kernel(), fa.layout
    z0 = np.zeros(2 * L.n_elastic)
    scale = np.concatenate([0.1 * np.ones(2 * L.nb), 0.01 * np.ones(2 * L.nt), np.ones(2 * L.nb),
                            0.1 * np.ones(2 * L.nt)])
    A = jacobian_central(lambda z: k.rhs_restrained(0.0, z, tq.rigid_state, tq.u0, tq.env, fa.tensors), z0, scale,
                         rel=1e-6)
    return np.linalg.eigvals(A)


def eig_complete(fa, tc):
    """Roots of A (Eq. 28) about the complete trim: the compiled kernel, central differences."""
    k, L, mt = _kernel(), fa.layout, fa.tensors
    md = np.diag(mt.M0)
    scale = np.concatenate([np.ones(6), 0.1 * np.ones(2 * L.nb), 0.01 * np.ones(2 * L.nt),
                            md * np.concatenate([np.ones(3), 0.1 * np.ones(3), np.ones(L.n_elastic)])])
    A = jacobian_central(lambda x: k.rhs(0.0, x, tc.u0, tc.env, mt), tc.x0, scale, rel=1e-6)
    return np.linalg.eigvals(A)


def evaluate(p, EI, GJ, detail=False):
    mu, achieved, mass_res = solve_masses(p)
    d = aircraft_dict(p, mu, EI, GJ)
    fa = FlexibleAircraft.build(parse_aircraft(d, "calibration"))
    env = environment_vector(PAPER["flight_condition"]["altitude_m"])
    # Eq. (47) exact: 1 per 1e-5 relative (1.2 kg m^2 of J_xx); the mass solve meets it whenever its bounds allow,
    # and this term makes the geometry move where they bind
    res = [MASS_WEIGHT * mass_res]
    out = {"mass": (mu, achieved), "trim": {}, "restrained": {}}
    t1, t2 = PAPER["trim_complete"], PAPER["trim_quasi_rigid"]
    for i, V in enumerate(SPEEDS):
        try:
            tq = trim_quasi_rigid(fa, V, env, kernel=_kernel())
            tc = trim_complete(fa, V, env, tq, kernel=_kernel())
        except TrimError as exc:
            if detail:
                raise
            print(f"  (trial without trim: {exc})", file=sys.stderr)
            return np.full(_n_res(), 1e3)
        L = fa.layout
        qr, xr = tc.x0[L.q_r], tc.x0[L.xi_r]
        res.append(TRIM_WEIGHT * np.array([(tq.pitch_rad - t2["pitch_rad"][i]) / 0.002,
                    (tq.thrust_per_engine_N / t2["thrust_per_engine_N"][i] - 1) / 0.05,
                    (tq.elevator_hat / t2["elevator_hat"][i] - 1) / 0.05,
                    (tc.pitch_rad - t1["pitch_rad"][i]) / 0.002,
                    (tc.thrust_per_engine_N / t1["thrust_per_engine_N"][i] - 1) / 0.05,
                    (tc.elevator_hat / t1["elevator_hat"][i] - 1) / 0.05,
                    (qr[0] - t1["q_r_m"][i][0]) / 0.1, (qr[1] - t1["q_r_m"][i][1]) / 0.02,
                    (xr[0] - t1["xi_r_rad"][i][0]) / 0.001, (xr[1] - t1["xi_r_rad"][i][1]) / 0.0005]))
        lam = eig_restrained(fa, tq)
        lam = np.unique(np.round(lam[lam.imag >= 0], 5))  # r and l halves repeat each root
        lam_sorted = lam[np.argsort(np.abs(lam))]
        paper = _paper_pairs(V)
        # first bending: the two slowest roots (a pair or two reals).  Compare the sum of its
        # two roots (damping over generalised mass); Table 5's first pair itself cannot be met
        # (docs/calibration.md)
        reals = [z for z in lam_sorted if z.imag == 0]
        pairs = [z for z in lam_sorted if z.imag > 0]
        if len(reals) >= 2:  # overdamped first bending
            b1 = (reals[0], reals[1])
            rest = pairs
        else:
            b1 = (pairs[0], np.conj(pairs[0]))
            rest = pairs[1:]
        pb1 = (paper[0], np.conj(paper[0])) if paper[0].imag else (paper[0], paper[1])
        paper_rest = [z for z in paper if z.imag > 5.0]
        # first bending as its characteristic polynomial s^2 + (c/m) s + k/m: works for a pair or two reals
        ours_slow_sum = (b1[0] + b1[1]).real
        paper_slow_sum = (pb1[0] + pb1[1]).real
        ours_prod, paper_prod = (b1[0] * b1[1]).real, (pb1[0] * pb1[1]).real
        rest = [z for z in rest if z.imag > 0.0][:3]
        if len(rest) < 3:
            if detail:
                raise RuntimeError(f"fewer than 3 oscillatory restrained pairs at {V} m/s: {lam_sorted}")
            return np.full(_n_res(), 1e3)
        res.append(T5_WEIGHT * np.array([(ours_slow_sum / paper_slow_sum - 1) / 0.5, (ours_prod / paper_prod - 1) / 0.5]))
        for zo, zp in zip(rest, paper_rest):
            res.append(T5_WEIGHT * np.array([(abs(zo) / abs(zp) - 1) / 0.02,
                                             (zo.real - zp.real) / (0.1 * abs(zp.real) + 0.05)]))
        # design requirement (not a fit to Table 4): the aircraft is statically stable in pitch,
        # static margin >= 0.10 mean aerodynamic chords
        sm = static_margin(fa, tq, env)
        res.append([max(0.0, 0.10 - sm) / 0.003])
        out["static_margin"] = out.get("static_margin", {})
        out["static_margin"][V] = sm
        out["trim"][V] = (tq, tc)
        out["restrained"][V] = (lam_sorted, ours_slow_sum, paper_slow_sum, rest, paper_rest)
        res.append([_stability_residual(lam[lam.imag > OMEGA_ELASTIC])])  # the restrained model too (Table 5)
        lc = eig_complete(fa, tc)
        lc = lc[lc.imag > OMEGA_ELASTIC]
        res.append([_stability_residual(lc)])
        out.setdefault("complete_max_re", {})[V] = float(np.max(lc.real))
        if V == 50.0:
            errs = []
            for zr in rest[1:3]:  # first and second torsion
                near = sorted(lc, key=lambda c: abs(abs(c) - abs(zr)))[:2]
                errs.append(max(abs(abs(c) / abs(zr) - 1.0) for c in near))
            res.append([max(0.0, e - PAIR_TOL) / 0.0002 for e in errs])  # 1 per 0.02 % beyond: a constraint
            out["pair_errors_50"] = errs
    try:
        tqm = trim_quasi_rigid(fa, V_MARGIN, env, kernel=_kernel())
        tcm = trim_complete(fa, V_MARGIN, env, tqm, kernel=_kernel())
        lc = eig_complete(fa, tcm)
        lc = lc[lc.imag > OMEGA_ELASTIC]
        res.append([_stability_residual(lc)])
        out.setdefault("complete_max_re", {})[V_MARGIN] = float(np.max(lc.real))
    except TrimError as exc:
        if detail:
            raise
        print(f"  (trial without trim at {V_MARGIN} m/s: {exc})", file=sys.stderr)
        return np.full(_n_res(), 1e3)
    prior = [PRIOR_WEIGHT * 5 * (p[q.name] - q.prior) / (q.hi - q.lo) for q in PARAMS]
    r = np.concatenate([np.ravel(np.concatenate([np.ravel(x) for x in res])), prior])
    if detail:
        out["residuals"] = r
        out["dict"] = d
        out["fa"] = fa
        return out
    return r


def _stability_residual(lam_elastic) -> float:
    """Zero while every elastic root has Re < -STABLE_RE; grows by one per 0.005 1/s beyond."""
    return max(0.0, float(np.max(lam_elastic.real)) + STABLE_RE) / 0.005


_N = None


def _n_res():
    return 7 + len(SPEEDS) * (10 + 2 + 6 + 1 + 2) + 2 + 1 + len(PARAMS)


# ------------------------------------------------------------------ output
def _fmt_toml_value(v):
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int,)):
        return str(v)
    if isinstance(v, float):
        return f"{v:.8g}" if "e" not in f"{v:.8g}" else f"{v:.8e}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt_toml_value(x) for x in v) + "]"
    raise TypeError(v)


WING_SENSORS = (
    # leading- and trailing-edge accelerometers at mid-span and near the tip (together they see bending
    # and torsion), a strain gauge at the root; forward of the elastic axis (about the quarter chord)
    # the LE spar is 0.3 m ahead at mid-span (chord 1.54 m) and 0.2 m at the tip (1.09 m)
    {"name": "acc_mid_le", "kind": "accel", "y_m": 18.3, "x_m": 0.3, "white_sigma": 0.05, "bias_sigma": 0.02,
     "bandwidth_hz": 100.0},
    {"name": "acc_mid_te", "kind": "accel", "y_m": 18.3, "x_m": -0.8, "white_sigma": 0.05, "bias_sigma": 0.02,
     "bandwidth_hz": 100.0},
    {"name": "acc_tip_le", "kind": "accel", "y_m": 36.0, "x_m": 0.2, "white_sigma": 0.05, "bias_sigma": 0.02,
     "bandwidth_hz": 100.0},
    {"name": "acc_tip_te", "kind": "accel", "y_m": 36.0, "x_m": -0.6, "white_sigma": 0.05, "bias_sigma": 0.02,
     "bandwidth_hz": 100.0},
    {"name": "strain_root", "kind": "strain", "y_m": 0.0, "white_sigma": 50.0, "bias_sigma": 20.0,
     "bandwidth_hz": 50.0},
)
"""The wing sensors of the bundled aircraft (noise figures as the sensor table of docs/runtime.md)."""


def write_toml(d, path, header):
    lines = [f"# {h}" if h else "#" for h in header] + [""]
    for k in ("name", "description", "aero_model"):
        lines.append(f"{k} = {_fmt_toml_value(d[k])}")
    lines.append("")
    lines.append("[wing]")
    for k, v in d["wing"].items():
        if k not in ("stations", "modal_stiffness"):
            lines.append(f"{k} = {_fmt_toml_value(v)}")
    lines.append("")
    lines.append("[wing.stations]  # right half-wing axes; offsets positive forward of the elastic axis")
    for k, v in d["wing"]["stations"].items():
        lines.append(f"{k} = {_fmt_toml_value([float(x) for x in v])}")

    for e in d["engine"]:
        lines += ["", "[[engine]]"] + [f"{k} = {_fmt_toml_value(v)}" for k, v in e.items()]
    for pm in d["point_mass"]:
        lines += ["", "[[point_mass]]"] + [f"{k} = {_fmt_toml_value(v)}" for k, v in pm.items()]
    for s in ("horizontal_tail", "vertical_tail"):
        lines += ["", f"[{s}]"] + [f"{k} = {_fmt_toml_value(v)}" for k, v in d[s].items()]
    for ws in d.get("wing_sensor", ()):
        lines += ["", "[[wing_sensor]]"] + [f"{k} = {_fmt_toml_value(v)}" for k, v in ws.items()]
    path.write_text("\n".join(lines) + "\n")


def main(argv=None):
    global AERO_MODEL, TRIM_WEIGHT, T5_WEIGHT
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-nfev", type=int, default=60)
    ap.add_argument("--out", type=Path, default=ROOT / "hale_sitl" / "data" / "shampo.toml")
    ap.add_argument("--start", type=Path, help="start from a previous run's docs/calibration_params.json")
    ap.add_argument("--aero-model", choices=("paper", "present"), default=AERO_MODEL,
                    help="strip force axes of the calibrated aircraft (default: %(default)s)")
    ap.add_argument("--params-out", type=Path, default=ROOT / "docs" / "calibration_params.json")
    ap.add_argument("--trim-weight", type=float, default=TRIM_WEIGHT,
                    help="weight of the Table 1 and 2 residuals (default: %(default)s)")
    ap.add_argument("--t5-weight", type=float, default=T5_WEIGHT,
                    help="weight of the Table 5 residuals (default: %(default)s)")
    ap.add_argument("--design-freedoms", action=argparse.BooleanOptionalAction, default=True,
                    help="also fit the tailplane incidence and the wing washout (PARAMS_DESIGN; default: yes)")
    args = ap.parse_args(argv)
    AERO_MODEL = args.aero_model
    TRIM_WEIGHT = args.trim_weight
    T5_WEIGHT = args.t5_weight
    if args.design_freedoms:
        PARAMS.extend(q for q in PARAMS_DESIGN if q not in PARAMS)
    K_b = np.array(PAPER["structure"]["K_bending_N_per_m"])
    K_t = np.array(PAPER["structure"]["K_torsion_Nm_per_rad"])
    EI, _ = solve_stiffness(K_b, "bending")
    GJ, _ = solve_stiffness(K_t, "torsion")
    names = [q.name for q in PARAMS]
    lo = np.array([q.lo for q in PARAMS])
    hi = np.array([q.hi for q in PARAMS])
    x0 = np.array([q.prior for q in PARAMS])
    if args.start:
        prev = json.loads(args.start.read_text())["params"]
        x0 = np.clip([prev.get(q.name, q.prior) for q in PARAMS], lo, hi)
    to_p = lambda x: dict(zip(names, x))  # noqa: E731
    t0 = time.time()
    sol = least_squares(lambda x: evaluate(to_p(x), EI, GJ), x0, bounds=(lo, hi), x_scale=(hi - lo) / 10,
                        diff_step=1e-4, max_nfev=args.max_nfev, xtol=1e-10, ftol=1e-8, verbose=1)
    print(f"calibration: {time.time() - t0:.1f} s, cost {sol.cost:.3f}", file=sys.stderr)
    p = to_p(sol.x)
    out = evaluate(p, EI, GJ, detail=True)
    header = [
        "SHAMPO-like flexible solar HALE UAV, generated by tools/calibrate_shampo.py -- do not edit by hand.",
        "The paper (Tuzcu et al. 2007) publishes no distributions: these are invented, physically plausible",
        "values calibrated to Eqs. (42), (46), (47) and Tables 1, 2, 5, with the design requirements of issue 11",
        "(torsion roots of the complete model near the restrained ones, elastic roots stable to 66 m/s at 18 km).",
        "Structural damping c = 2.2e-4 s (1 % of critical at the second torsion; the paper has none): docs/model.md.",
        "Assumptions and residuals: docs/calibration.md. Units SI; frames in docs/aircraft_format.md.",
    ]
    write_toml(out["dict"], args.out, header)
    json.dump({"params": p, "masses": dict(zip(MASS_GROUPS, out["mass"][0].tolist())),
               "trim_weight": TRIM_WEIGHT, "t5_weight": T5_WEIGHT, "design_freedoms": bool(args.design_freedoms)},
              open(args.params_out, "w"), indent=1)
    for q in PARAMS:
        flag = " (at bound)" if np.isclose(p[q.name], q.lo) or np.isclose(p[q.name], q.hi) else ""
        print(f"{q.name:12s} {p[q.name]:10.4f} {q.unit:6s} {q.meaning}{flag}")
    for g, m in zip(MASS_GROUPS, out["mass"][0]):
        print(f"{g:10s} {m:10.3f}")
    print("mass targets", mass_targets(), "achieved", out["mass"][1])
    for V in SPEEDS:
        tq, tc = out["trim"][V]
        print(V, "QR", tq.pitch_rad, tq.thrust_per_engine_N, tq.elevator_hat)
        print(V, "C ", tc.pitch_rad, tc.thrust_per_engine_N, tc.elevator_hat, tc.x0[6:8], tc.x0[10:12])
        print(V, "R ", out["restrained"][V])
    print("complete elastic max Re", out["complete_max_re"], "torsion pairs at 50 m/s", out["pair_errors_50"])


if __name__ == "__main__":
    main()
