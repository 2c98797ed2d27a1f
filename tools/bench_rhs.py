"""The compiled right-hand side and its parts, inside numba (thread CPU time, best of 5), and the
compiled sensor period (``period.run_periods``, sensors on, no truth log) per period: where the
rhs's microseconds go (issue 9).  One JSON line.

Usage: ``PYTHONPATH=TREE python tools/bench_rhs.py`` (any tree with the compiled periods; compare
trees A/B alternating, the figures are CPU time of this thread so load matters less).
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench import per_call_us, rhs_in_kernel_us  # noqa: E402  (tools/bench.py, the same measures)
from bench_rhs_ab import loops  # noqa: E402


def _best_us(many, args, n):
    many(*args, 2)
    best = float("inf")
    for _ in range(5):
        t0 = time.thread_time()
        many(*args, n)
        best = min(best, (time.thread_time() - t0) / n * 1e6)
    return round(best, 3)


def main() -> int:
    import numba

    import hale_sitl
    from hale_sitl.model import dynamics
    from hale_sitl.model.model import FlexibleAircraft
    from hale_sitl.runtime.plant import PlantConfig, make_plant

    fa = FlexibleAircraft.from_file()
    mt = fa.tensors
    plant = make_plant(PlantConfig(), fa=fa)
    k = dynamics.compiled()
    x, u, env = plant.x.copy(), plant.trim.u0.copy(), plant.env.copy()
    x = x + np.random.default_rng(1).normal(size=x.size) * 1e-3  # a generic state (no exact zeros)
    V = k.velocities(x, mt)
    xdot_f, motion = k._xdot, k.motion
    parts = loops(k, mt)  # _loads, factor + solve, dT/dq: the calls tools/bench_rhs_ab.py times

    @numba.njit
    def m_xdot(x, V, u, env, mt, n):
        s = 0.0
        for _ in range(n):
            s += xdot_f(x, V, u, env, mt)[0]
        return s

    @numba.njit
    def m_motion(x, u, env, mt, n):
        s = 0.0
        for _ in range(n):
            s += motion(0.0, x, u, env, mt)[0][0]
        return s

    @numba.njit
    def m_trig(a, n):  # the strips' transcendentals alone: arctan, sin, cos of 60 arguments
        s = 0.0
        for _ in range(n):
            for j in range(a.shape[0]):
                al = np.arctan(a[j]) + 0.001 * j
                s += np.sin(al) + np.cos(al)
        return s

    n = 20000
    res = {"tree": str(os.path.dirname(os.path.dirname(os.path.abspath(hale_sitl.__file__)))),
           "load": list(os.getloadavg()),
           "rhs_us": round(rhs_in_kernel_us(k, x, u, env, mt, n), 3),
           "xdot_us": _best_us(m_xdot, (x, V, u, env, mt), n),
           "loads_us": _best_us(parts["_loads"], (x, V, u, env, mt), n),
           "factor_solve_us": _best_us(parts["factor_solve"], (x, V, u, env, mt), n),
           "kinetic_gradient_us": _best_us(parts["kinetic_gradient"], (x, V, u, env, mt), n),
           "motion_us": _best_us(m_motion, (x, u, env, mt), n // 2),
           "strip_trig_60_us": _best_us(m_trig, (np.linspace(-0.2, 0.2, mt.n_strips),), n)}
    res["period_us"] = period_us(plant)
    res["load_after"] = list(os.getloadavg())
    print(json.dumps(res))
    return 0


def period_us(plant, sim_s=4.0):
    """Thread CPU us per sensor period of ``Plant.run`` (sensors on, no truth log), best of 3."""
    plant.run(0.2)
    return round(per_call_us(plant.run, (sim_s,), n=1, repeats=3) / round(sim_s / plant.dt), 2)


if __name__ == "__main__":
    sys.exit(main())
