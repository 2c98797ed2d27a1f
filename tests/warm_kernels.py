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
import resource
import sys
import time


def cpu_s() -> float:
    """CPU seconds of this process and of its finished subprocesses (on a shared machine the wall
    time says more about the load than about the compile)."""
    own, sub = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + sub.ru_utime + sub.ru_stime


def warm_plant(report) -> None:
    """The plant's one-period kernel (built with the plant) and its batch chunks.  One plant, noise on:
    the noise switch is an argument of the kernels, not a type, so a plant without noise compiles
    nothing more (measured: every kernel function has one signature; the second plant the warm-up
    built cost ~1 s of CPU and compiled nothing)."""
    from hale_sitl.model.model import FlexibleAircraft
    from hale_sitl.runtime.plant import PlantConfig, make_plant
    from hale_sitl.sensors.models import SensorConfig

    t, c = time.monotonic(), cpu_s()
    fa = FlexibleAircraft.from_file()
    plant = make_plant(PlantConfig(sensors=SensorConfig(noise=True)), fa=fa)
    plant.step()
    plant.run(0.2)  # batch: the compiled chunks of periods
    plant.close()
    report(f"  plant (step, batch): {time.monotonic() - t:.1f} s ({cpu_s() - c:.1f} s CPU)")


def warm_analyses(report) -> None:
    """The analyses' compiled kernel: the flutter search's trims and Jacobians, complete and restrained,
    and the right-hand side the tests call directly."""
    import numpy as np

    from hale_sitl.analysis import flutter, trim
    from hale_sitl.environment.atmosphere import environment_vector
    from hale_sitl.model import dynamics
    from hale_sitl.model.model import FlexibleAircraft

    t, c = time.monotonic(), cpu_s()
    fa = FlexibleAircraft.from_file()
    for model in ("complete", "restrained"):
        flutter.FlutterProblem(fa, 18000.0, model).evaluate(30.0)
    env = environment_vector(18000.0)
    tr = trim.trim_complete(fa, 50.0, env)
    dynamics.compiled().rhs(0.0, np.asarray(tr.x0, dtype=float), np.asarray(tr.u0, dtype=float), env, fa.tensors)
    report(f"  analyses (flutter, rhs): {time.monotonic() - t:.1f} s ({cpu_s() - c:.1f} s CPU)")


def warm_reference(report) -> None:
    """The reference commit's kernels of tests/test_speed_bit_identity.py (cached next to its extracted
    tree): its flight's, in a subprocess of that tree (the test's flight script, cut to 0.02 s: the
    same calls compile the same kernels; the 2 s the test flies took ~10 s of CPU more).  The kernel
    test's calls run in that tree too, with the flight's argument types: these kernels serve both."""
    import tempfile
    from pathlib import Path

    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from tests import test_speed_bit_identity as bit

    t, c = time.monotonic(), cpu_s()
    tree = bit.reference_tree()
    if tree is None:
        report("  reference kernels: no reference commit here")
        return
    with tempfile.TemporaryDirectory(prefix="hale-sitl-warm-reference-") as folder:
        bit.fly_reference(tree, Path(folder) / "log", flight_s=0.02)
    report(f"  reference kernels: {time.monotonic() - t:.1f} s ({cpu_s() - c:.1f} s CPU)")


def warm_reference_then_analyses(report) -> None:
    warm_reference(report)
    warm_analyses(report)


PARTS = {"plant": warm_plant, "reference": warm_reference_then_analyses}
"""Two chains of kernels, compiled in two processes at once (own CPU seconds of each compile on a clean
clone, ``python tools/compile_profile.py``, load ~2-4): the plant's, ~76 s (this tree's dynamics
functions ~30 s; ``run_periods`` 17 s and ``step_period`` 12 s, the compiled period inlined into both;
the typed list that holds the run's constants 9 s: its getitem 5.5 s, ``make_holder`` 2.2 s, append
1.3 s), and the reference commit's flight, ~33 s (its subprocess), followed by the analyses', ~15 s
(the rhs variants and the flutter search, which by then load the dynamics functions the plant's chain
has cached).  The kernel test of tests/test_speed_bit_identity.py calls the reference kernels in that
tree too, with its flight's types: before, it compiled a copy of the reference dynamics.py in-process
under another module name (~24 s more CPU: its ``_loads`` 3.8 s, ``rk4_trajectory`` 3.4, ``motion`` 3.1,
``auxiliary`` 2.7, ``rhs`` 2.7, ``_xdot`` 2.5, ...; now its calls in the reference tree compile
nothing, as the profile of that subprocess shows).  What bounds the warm-up's wall time is the plant's chain, one process's serial
compile.  Both chains compile the shared dynamics functions with the same argument types only
(numba's cache index of a function is rewritten whole by whichever process saves last: two processes
adding different signatures of one function at once could pair an index entry with the other's data
file)."""


def main(argv) -> int:
    done = argv[argv.index("--done") + 1] if "--done" in argv else None
    part = argv[argv.index("--part") + 1] if "--part" in argv else None
    report = lambda line: print(line, flush=True)  # noqa: E731
    t0, c0 = time.monotonic(), cpu_s()
    status = 0
    try:
        if part is not None:
            PARTS[part](report)
        else:
            import subprocess

            other = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--part", "reference"],
                                     stdin=subprocess.DEVNULL)
            try:
                warm_plant(report)
            finally:
                status = other.wait()
            report(f"numba kernels ready in {time.monotonic() - t0:.1f} s ({cpu_s() - c0:.1f} s CPU in all, load "
                   f"{os.getloadavg()[0]:.1f})" + ("" if status == 0 else " (a part failed)"))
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
