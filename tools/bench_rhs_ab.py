"""The compiled rhs and its parts of this tree against another tree's ``dynamics.py`` in ONE process,
alternated (thread CPU time, best of N): ratios that the machine's load moves less than two
processes' figures.  The other kernel is handed this tree's tensors plus the point arrays this tree
keeps only transposed (tests/legacy_tensors.py), which a kernel before branch rhs5 reads.

Usage: ``PYTHONPATH=. python tools/bench_rhs_ab.py BASE_TREE [repeats]`` (e.g. a ``git archive`` of
main).  Prints the load average and, for ``_loads``, the rhs, the mass factor + solve and dT/dq,
both trees' microseconds and the ratio.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def base_dynamics(tree: Path):
    """``tree``'s dynamics.py as the module ``dynamics_base`` (a copy under tools/__pycache__, where
    numba caches its compiled functions)."""
    src = tree / "hale_sitl" / "model" / "dynamics.py"
    folder = ROOT / "tools" / "__pycache__" / f"ab-{hashlib.sha256(src.read_bytes()).hexdigest()[:12]}"
    folder.mkdir(parents=True, exist_ok=True)
    copy = folder / "dynamics_base.py"
    if not copy.exists():
        shutil.copy2(src, copy)
    mod = types.ModuleType("dynamics_base")
    mod.__file__ = str(copy)
    sys.modules[mod.__name__] = mod
    exec(compile(copy.read_text(), str(copy), "exec"), mod.__dict__)
    return mod


def loops(k, mt):
    """The measured calls, each ``n`` times inside numba."""
    import numba

    loads, rhs, kg, fac, sol, dcm = k._loads, k.rhs, k.kinetic_gradient, k.mass_factor, k.mass_solve, k._dcm
    iq, it, ip, nb2, nt2 = mt.i_q, mt.i_theta, mt.i_p, mt.nb2, mt.nt2

    @numba.njit
    def m_loads(x, V, u, env, mt, n):
        s = 0.0
        C = dcm(np.cos(x[it]), np.sin(x[it]), np.cos(x[it + 1]), np.sin(x[it + 1]), np.cos(x[it + 2]),
                np.sin(x[it + 2]))
        for _ in range(n):
            F, M, Q, Th = loads(C, V[0:3], V[3:6], x[iq:iq + nb2], V[6:6 + nb2], x[iq + nb2:iq + nb2 + nt2],
                                V[6 + nb2:], u, env, mt)
            s += F[0]
        return s

    @numba.njit
    def m_rhs(x, V, u, env, mt, n):
        s = 0.0
        for _ in range(n):
            s += rhs(0.0, x, u, env, mt)[0]
        return s

    @numba.njit
    def m_factor_solve(x, V, u, env, mt, n):
        s = 0.0
        for _ in range(n):
            s += sol(fac(x[iq:iq + nb2], mt), x[ip:], mt)[0]
        return s

    @numba.njit
    def m_kgrad(x, V, u, env, mt, n):
        s = 0.0
        for _ in range(n):
            s += kg(x[iq:iq + nb2], V, mt)[0]
        return s

    return {"_loads": m_loads, "rhs": m_rhs, "factor_solve": m_factor_solve, "kinetic_gradient": m_kgrad}


def main() -> int:
    from hale_sitl.model import dynamics
    from hale_sitl.model.model import FlexibleAircraft
    from hale_sitl.runtime.plant import PlantConfig, make_plant
    from tests.legacy_tensors import legacy_tensors

    base = base_dynamics(Path(sys.argv[1]))
    repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 7
    fa = FlexibleAircraft.from_file()
    mt = fa.tensors
    plant = make_plant(PlantConfig(), fa=fa)
    x = plant.x + np.random.default_rng(1).normal(size=plant.x.size) * 1e-3  # a generic state
    u, env = plant.trim.u0.copy(), plant.env.copy()
    trees = {"base": (base.compiled(), legacy_tensors(mt)), "this": (dynamics.compiled(), mt)}
    calls = {name: (loops(k, m), m, k.velocities(x, m)) for name, (k, m) in trees.items()}
    for fs, m, V in calls.values():
        for f in fs.values():
            f(x, V, u, env, m, 2)
    n = 20000
    best = {}
    for _ in range(repeats):
        for what in calls["base"][0]:
            for name, (fs, m, V) in calls.items():
                t0 = time.thread_time()
                fs[what](x, V, u, env, m, n)
                us = (time.thread_time() - t0) / n * 1e6
                best[name, what] = min(best.get((name, what), us), us)
    print("load", [round(v, 2) for v in os.getloadavg()])
    for what in calls["base"][0]:
        b, t = best["base", what], best["this", what]
        print(f"{what:17s} base {b:.3f} us  this {t:.3f} us  ratio {t / b:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
