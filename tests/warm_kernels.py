"""Compile (or load) the numba kernels the suite uses, once, before the tests start.

numba's ``cache=True`` keeps compiled kernels on disk (``__pycache__`` next to the sources), so
after a first compile every process -- the xdist workers and each ``hale-sitl`` subprocess --
loads them in about a second.  On a clean clone the cache is empty: without this step the first
minute of the suite had both workers and every plant subprocess they started compiling the same
kernels at once (each ~60 s of one core alone; at the start of a suite, with up to six compiling
together on two cores, the first closed-loop fixtures took 200 s instead of 12 s).  Run by
tests/conftest.py in the process that starts the workers, before they start; it only fills the
cache (nothing here is checked: a failure is reported and the tests compile what they need
themselves, as before).

    python tests/warm_kernels.py [--done FILE]   # the wall time of each stage; FILE written at the end
"""

from __future__ import annotations

import os
import sys
import time


def warm(report=print) -> None:
    t0 = time.monotonic()

    def stage(name, t):
        report(f"  {name}: {time.monotonic() - t:.1f} s")
        return time.monotonic()

    import numpy as np

    from hale_sitl.model.model import FlexibleAircraft
    from hale_sitl.runtime.plant import PlantConfig, make_plant
    from hale_sitl.sensors.models import SensorConfig

    t = stage("imports", t0)
    fa = FlexibleAircraft.from_file()
    # the one-period kernel (the plant compiles it when built), with sensor noise and without
    for noise in (True, False):
        plant = make_plant(PlantConfig(sensors=SensorConfig(noise=noise)), fa=fa)
        plant.step()
        plant.run(0.2)  # batch: the compiled chunks of periods
        plant.close()
    t = stage("plant (step, batch)", t)
    # the analyses' compiled kernel: the flutter search's trims and Jacobians, complete and restrained
    from hale_sitl.analysis import flutter

    for model in ("complete", "restrained"):
        flutter.FlutterProblem(fa, 18000.0, model).evaluate(30.0)
    t = stage("flutter (complete, restrained)", t)
    # the remaining kernel functions the tests call directly (tests/test_model_aero.py and others)
    from hale_sitl.analysis import trim
    from hale_sitl.environment.atmosphere import environment_vector

    k = __import__("hale_sitl.model.dynamics", fromlist=["compiled"]).compiled()
    env = environment_vector(18000.0)
    tr = trim.trim_complete(fa, 50.0, env)
    x0, u0, mt = np.asarray(tr.x0, dtype=float), np.asarray(tr.u0, dtype=float), fa.tensors
    k.rhs(0.0, x0, u0, env, mt)
    stage("kernel functions", t)
    report(f"numba kernels ready in {time.monotonic() - t0:.1f} s")


def main(argv) -> int:
    done = argv[argv.index("--done") + 1] if "--done" in argv else None
    status = 0
    try:
        warm(lambda line: print(line, flush=True))
    except Exception as e:  # the tests compile what they need themselves
        print(f"warm_kernels: {type(e).__name__}: {e}", flush=True)
        status = 1
    finally:
        if done is not None:
            with open(done + ".tmp", "w") as f:
                f.write(str(status))
            os.replace(done + ".tmp", done)  # whole or absent, for the processes that wait on it
    return status


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
