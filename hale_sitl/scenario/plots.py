"""PNG plots of a replay (matplotlib, Agg backend; drawn after the verdict, never by the numerics).

* ``response.png`` -- the paper's Figs. 2-6 quantities: body velocities u, v, w;
  rates p, q, r; Euler angles; bending and torsion modal coordinates of both
  half-wings; the inputs of Eq. (43).
* ``wing.png`` -- tip deflection, tip twist and root bending moment, both wings.
* ``disturbance.png`` -- the wind at the body origin and the mean over the wing
  and tail strips, NED.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_replay(sc, fa, truth: dict, wind: dict, metrics: dict, out_dir) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .replay import time_series

    s = time_series(sc, fa, truth, wind)
    t, x, L = truth["t"], truth["x"], fa.layout
    out = Path(out_dir)
    files = []

    fig, ax = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
    v, w = truth["v_body_m_s"], truth["omega_body_rad_s"]
    ax[0, 0].plot(t, v[:, 0] - sc.speed_m_s * 0 - v[0, 0], label="u - u0")
    ax[0, 0].plot(t, v[:, 1], label="v")
    ax[0, 0].plot(t, v[:, 2] - v[0, 2], label="w - w0")
    ax[0, 0].set_ylabel("body velocity [m/s]")
    ax[0, 1].plot(t, np.degrees(w), label=["p", "q", "r"])
    ax[0, 1].set_ylabel("body rates [deg/s]")
    ax[1, 0].plot(t, np.degrees(s["phi"]), label="bank")
    ax[1, 0].plot(t, np.degrees(s["theta"] - s["theta"][0]), label="pitch - trim")
    ax[1, 0].plot(t, np.degrees(np.unwrap(s["psi"]) - s["psi"][0]), label="heading change")
    ax[1, 0].set_ylabel("attitude [deg]")
    names = L.state_names
    for sl in (L.q_r, L.q_l):
        for i in range(sl.start, sl.stop):
            ax[1, 1].plot(t, x[:, i], label=names[i])
    ax[1, 1].set_ylabel("bending q [m]")
    if L.q_r.stop == L.q_r.start:  # an aircraft with torsion modes only: say so, not an empty panel
        ax[1, 1].text(0.5, 0.5, "no bending modes", ha="center", va="center", transform=ax[1, 1].transAxes)
    for sl in (L.xi_r, L.xi_l):
        for i in range(sl.start, sl.stop):
            ax[2, 0].plot(t, np.degrees(x[:, i]), label=names[i])
    ax[2, 0].set_ylabel("torsion xi [deg]")
    u = truth["command"]
    for i, n in enumerate(("T1", "T2", "T3", "T4", "aileron", "elevator", "rudder")):
        ax[2, 1].plot(t, u[:, i], label=n)
    ax[2, 1].set_ylabel("command (normalised)")
    for a in ax.flat:
        a.grid(True, alpha=0.3)
        if a.get_legend_handles_labels()[0]:  # matplotlib warns on a legend with nothing in it
            a.legend(fontsize=7, loc="best")
    for a in ax[-1]:
        a.set_xlabel("t [s]")
    fig.suptitle(f"{sc.name}: response")
    fig.tight_layout()
    files.append(out / "response.png")
    fig.savefig(files[-1], dpi=90)
    plt.close(fig)

    fig, ax = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax[0].plot(t, s["tip_deflection"], label=["right", "left"])
    ax[0].set_ylabel("tip deflection [m, + down]")
    ax[1].plot(t, np.degrees(s["tip_twist"]), label=["right", "left"])
    ax[1].set_ylabel("tip twist [deg, + nose up]")
    ax[2].plot(t, s["root_moment"] / 1e3, label=["right", "left"])
    ax[2].set_ylabel("root bending moment [kN m]")
    ax[2].set_xlabel("t [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(f"{sc.name}: wing (peak |M_root| {metrics['root_bending_moment_max_nm'] / 1e3:.2f} kN m, "
                 f"peak |tip| {metrics['tip_deflection_max_m']:.2f} m)")
    fig.tight_layout()
    files.append(out / "wing.png")
    fig.savefig(files[-1], dpi=90)
    plt.close(fig)

    fig, ax = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    tw = wind["t"]
    for i, comp in enumerate("NED"):
        ax[i].plot(tw, wind["wind_origin_ned_m_s"][:, i], label="body origin")
        ax[i].plot(tw, wind["wind_wing_mean_ned_m_s"][:, i], "--", label="wing mean")
        ax[i].plot(tw, wind["wind_tail_mean_ned_m_s"][:, i], ":", label="tail mean")
        ax[i].set_ylabel(f"wind {comp} [m/s]")
        ax[i].grid(True, alpha=0.3)
        ax[i].legend(fontsize=8)
    ax[-1].set_xlabel("t [s]")
    fig.suptitle(f"{sc.name}: disturbance")
    fig.tight_layout()
    files.append(out / "disturbance.png")
    fig.savefig(files[-1], dpi=90)
    plt.close(fig)
    return files
