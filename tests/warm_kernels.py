"""Compile (or load) the numba kernels the suite uses, once, before the tests start.

numba's ``cache=True`` keeps compiled kernels on disk (``__pycache__`` next to the sources), so
after a first compile every process -- the xdist workers and each ``hale-sitl`` subprocess --
loads them in about a second.  On a clean clone the cache is empty: without this step the first
minute of the suite had both workers and every plant subprocess they started compiling the same
kernels at once (each ~60 s of one core alone; at the start of a suite, with up to six compiling
together on two cores, the first closed-loop fixtures took 200 s instead of 12 s).  Started by
tests/conftest.py in the process that starts the workers, as they start; each waits for it before
its first test.  It only fills the cache (nothing here is checked: a failure is reported and the
tests compile what they need themselves, as before).

    python tests/warm_kernels.py [--done FILE]   # the wall time of each part; FILE written at the end
"""

from __future__ import annotations

import os
import sys
import time


def warm_plant(report) -> None:
    """The plant's one-period kernel (built with the plant) and its batch chunks, noise on and off."""
    from hale_sitl.model.model import FlexibleAircraft
    from hale_sitl.runtime.plant import PlantConfig, make_plant
    from hale_sitl.sensors.models import SensorConfig

    t = time.monotonic()
    fa = FlexibleAircraft.from_file()
    for noise in (True, False):
        plant = make_plant(PlantConfig(sensors=SensorConfig(noise=noise)), fa=fa)
        plant.step()
        plant.run(0.2)  # batch: the compiled chunks of periods
        plant.close()
    report(f"  plant (step, batch): {time.monotonic() - t:.1f} s")


def warm_analyses(report) -> None:
    """The analyses' compiled kernel: the flutter search's trims and Jacobians, complete and restrained,
    and the right-hand side the tests call directly."""
    import numpy as np

    from hale_sitl.analysis import flutter, trim
    from hale_sitl.environment.atmosphere import environment_vector
    from hale_sitl.model import dynamics
    from hale_sitl.model.model import FlexibleAircraft

    t = time.monotonic()
    fa = FlexibleAircraft.from_file()
    for model in ("complete", "restrained"):
        flutter.FlutterProblem(fa, 18000.0, model).evaluate(30.0)
    env = environment_vector(18000.0)
    tr = trim.trim_complete(fa, 50.0, env)
    dynamics.compiled().rhs(0.0, np.asarray(tr.x0, dtype=float), np.asarray(tr.u0, dtype=float), env, fa.tensors)
    report(f"  analyses (flutter, rhs): {time.monotonic() - t:.1f} s")


def warm_reference(report) -> None:
    """The reference commit's kernels of tests/test_speed_bit_identity.py (cached next to its extracted
    tree): its flight's, in a subprocess of that tree, and the kernel test's in-process module, called
    with the test's argument types.  ~45 s of one core on a clean clone; after the analyses, in their
    process, it fills the second core while the plant's chain compiles on the first."""
    import sys
    import tempfile
    from pathlib import Path

    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from tests import test_speed_bit_identity as bit
    from tests.legacy_tensors import legacy_tensors

    from hale_sitl.runtime.plant import PlantConfig, make_plant

    t = time.monotonic()
    tree = bit.reference_tree()
    if tree is None:
        report("  reference kernels: no reference commit here")
        return
    with tempfile.TemporaryDirectory(prefix="hale-sitl-warm-reference-") as folder:
        bit.fly_reference(tree, Path(folder) / "log")
    old = bit.reference_dynamics()
    sys.modules[old.__name__] = old
    ko = old.compiled()
    plant = make_plant(PlantConfig())
    mt = legacy_tensors(plant.fa.tensors)  # as tests/test_speed_bit_identity.py hands them to the reference
    for x, u, env in bit.kernel_cases(plant, 2):
        ko.rhs(0.0, x, u, env, mt)
        ko.auxiliary(0.0, x, u, env, mt)
        ko.rk4_trajectory(0.0, x, u, env, mt, 0.002, 2)
    plant.close()
    report(f"  reference kernels: {time.monotonic() - t:.1f} s")


def warm_analyses_then_reference(report) -> None:
    warm_analyses(report)
    warm_reference(report)


PARTS = {"plant": warm_plant, "analyses": warm_analyses_then_reference}
"""Two chains of kernels, compiled in two processes at once (the plant's is the longer: ~75 s of one core
on a clean clone here, the analyses' ~30 s, followed by the reference commit's ~45 s); the kernel
functions both call are compiled by both."""


def main(argv) -> int:
    done = argv[argv.index("--done") + 1] if "--done" in argv else None
    part = argv[argv.index("--part") + 1] if "--part" in argv else None
    report = lambda line: print(line, flush=True)  # noqa: E731
    t0 = time.monotonic()
    status = 0
    try:
        if part is not None:
            PARTS[part](report)
        else:
            import subprocess

            other = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--part", "analyses"],
                                     stdin=subprocess.DEVNULL)
            try:
                warm_plant(report)
            finally:
                status = other.wait()
            report(f"numba kernels ready in {time.monotonic() - t0:.1f} s" + ("" if status == 0 else " (a part failed)"))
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
