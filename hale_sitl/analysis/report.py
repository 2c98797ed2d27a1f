"""The ``analyze`` job: trims, linear models and eigen tables at one flight condition."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..environment.atmosphere import environment_vector
from ..model.model import FlexibleAircraft
from .eigen import Mode, label_complete, label_quasi_rigid, label_restrained
from .linear import LinearModel, linearize_complete, linearize_quasi_rigid, linearize_restrained
from .trim import Trim, trim_complete, trim_quasi_rigid


@dataclass(frozen=True)
class Analysis:
    aircraft: str
    speed_m_s: float
    altitude_m: float
    trim_complete: Trim
    trim_quasi_rigid: Trim
    complete: LinearModel
    quasi_rigid: LinearModel
    restrained: LinearModel
    modes: dict[str, list[Mode]]


def analyze(fa: FlexibleAircraft, speed_m_s: float, altitude_m: float) -> Analysis:
    env = environment_vector(altitude_m)
    tq = trim_quasi_rigid(fa, speed_m_s, env)
    tc = trim_complete(fa, speed_m_s, env, tq)
    lc = linearize_complete(fa, tc)
    lq = linearize_quasi_rigid(fa, tq)
    lr = linearize_restrained(fa, tq)  # the paper trims the restrained model as quasi-rigid (Sec. VII)
    modes = {"complete": label_complete(fa, lc.A, tc.x0), "quasi_rigid": label_quasi_rigid(lq.A),
             "restrained": label_restrained(fa, lr.A)}  # named by energy (eigen.py), rigid roots as quasi-rigid
    return Analysis(fa.aircraft.name, speed_m_s, altitude_m, tc, tq, lc, lq, lr, modes)


def to_json(a: Analysis, fa: FlexibleAircraft) -> dict:
    """The documented ``analyze --json`` document."""
    L = fa.layout
    tc, tq = a.trim_complete, a.trim_quasi_rigid

    def eig(ms):
        return [[float(m.eigenvalue.real), float(m.eigenvalue.imag)] for m in ms]

    return {
        "aircraft": a.aircraft,
        "speed_m_s": a.speed_m_s,
        "altitude_m": a.altitude_m,
        "trim": {
            "complete": {
                "pitch_rad": tc.pitch_rad, "thrust_per_engine_N": tc.thrust_per_engine_N,
                "elevator_hat": tc.elevator_hat,
                "q_r": tc.x0[L.q_r].tolist(), "q_l": tc.x0[L.q_l].tolist(),
                "xi_r": tc.x0[L.xi_r].tolist(), "xi_l": tc.x0[L.xi_l].tolist(),
                "residual": tc.residual, "warnings": list(tc.warnings),
            },
            "quasi_rigid": {
                "pitch_rad": tq.pitch_rad, "thrust_per_engine_N": tq.thrust_per_engine_N,
                "elevator_hat": tq.elevator_hat, "residual": tq.residual, "warnings": list(tq.warnings),
            },
        },
        "eigenvalues": {k: eig(v) for k, v in a.modes.items()},
    }


def _mode_rows(ms: list[Mode]) -> list[str]:
    rows = []
    k = 0
    while k < len(ms):
        m = ms[k]
        z = m.eigenvalue
        pair = z.imag > 0 and k + 1 < len(ms) and np.isclose(ms[k + 1].eigenvalue, np.conj(z))
        idx = f"{k + 1},{k + 2}" if pair else f"{k + 1}"
        val = f"{z.real:10.4f} ± {z.imag:8.4f}i" if pair else f"{z.real:10.4f}{'':12s}"
        zeta = "     -" if np.isnan(m.damping_ratio) else f"{m.damping_ratio:6.3f}"
        rows.append(f"  λ{idx:7s} {val}   ω {m.frequency_rad_s:8.3f} rad/s   ζ {zeta}   {m.label}")
        k += 2 if pair else 1
    return rows


def to_text(a: Analysis, fa: FlexibleAircraft) -> str:
    L = fa.layout
    tc, tq = a.trim_complete, a.trim_quasi_rigid
    tips = fa.tip_values(tc.x0)
    out = [f"{a.aircraft}: steady level flight at {a.speed_m_s:g} m/s, {a.altitude_m:g} m "
           f"({L.nb} bending + {L.nt} torsion modes per half-wing)", ""]
    out.append("Trim                     complete     quasi-rigid")
    out.append(f"  pitch theta0 [rad]   {tc.pitch_rad:10.4f}   {tq.pitch_rad:10.4f}")
    out.append(f"  thrust T0 [N/engine] {tc.thrust_per_engine_N:10.2f}   {tq.thrust_per_engine_N:10.2f}")
    out.append(f"  elevator dhat_e0     {tc.elevator_hat:10.4f}   {tq.elevator_hat:10.4f}")
    out.append(f"  residual [N, N m]    {tc.residual:10.2e}   {tq.residual:10.2e}")
    out.append(f"  q_r0 = q_l0 [m]      {np.array2string(tc.x0[L.q_r], precision=4)}")
    out.append(f"  xi_r0 = xi_l0 [rad]  {np.array2string(tc.x0[L.xi_r], precision=4)}")
    out.append(f"  tip deflection {tips['tip_deflection_r_m']:.3f} m (+ down), tip twist "
               f"{tips['tip_twist_r_rad']:.4f} rad (+ nose up)")
    for w in tc.warnings + tq.warnings:
        out.append(f"  warning: {w}")
    for key, title in (("complete", f"Complete model ({a.complete.A.shape[0]} states, Eq. 28)"),
                       ("quasi_rigid", "Quasi-rigid model (12 states, Eq. 33)"),
                       ("restrained", f"Restrained model ({a.restrained.A.shape[0]} states, Eq. 36)")):
        out += ["", title] + _mode_rows(a.modes[key])
    return "\n".join(out)
