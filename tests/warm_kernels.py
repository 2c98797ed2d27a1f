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
    same calls compile the same kernels; the 2 s the test flies took ~10 s of CPU more), and the kernel
    test's in-process module, called with the test's argument types."""
    import sys
    import tempfile
    from pathlib import Path

    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from types import SimpleNamespace

    import numpy as np

    from tests import test_speed_bit_identity as bit
    from tests.legacy_tensors import legacy_tensors

    from hale_sitl.environment.atmosphere import environment_vector
    from hale_sitl.model.model import FlexibleAircraft

    t, c = time.monotonic(), cpu_s()
    tree = bit.reference_tree()
    if tree is None:
        report("  reference kernels: no reference commit here")
        return
    with tempfile.TemporaryDirectory(prefix="hale-sitl-warm-reference-") as folder:
        bit.fly_reference(tree, Path(folder) / "log", flight_s=0.02)
    old = bit.reference_dynamics()
    sys.modules[old.__name__] = old
    ko = old.compiled()
    # The test's argument types without the test's plant: building one here compiled this tree's
    # one-period kernel a second time, in this process, while the plant's part compiled it in the other.
    # Only the types matter to the compile; values that make a kernel raise still leave it compiled.
    fa = FlexibleAircraft.from_file()
    stand_in = SimpleNamespace(x=np.full(fa.layout.n_state, 0.01), actuators=SimpleNamespace(u=np.full(7, 0.1)),
                               env=environment_vector(18000.0), fa=fa)
    mt = legacy_tensors(fa.tensors)  # as tests/test_speed_bit_identity.py hands them to the reference
    for x, u, env in bit.kernel_cases(stand_in, 2):
        for call in (lambda: ko.rhs(0.0, x, u, env, mt), lambda: ko.auxiliary(0.0, x, u, env, mt),
                     lambda: ko.rk4_trajectory(0.0, x, u, env, mt, 0.002, 2)):
            try:
                call()
            except (ArithmeticError, ValueError, np.linalg.LinAlgError):
                pass
    report(f"  reference kernels: {time.monotonic() - t:.1f} s ({cpu_s() - c:.1f} s CPU)")


def warm_reference_then_analyses(report) -> None:
    warm_reference(report)
    warm_analyses(report)


PARTS = {"plant": warm_plant, "reference": warm_reference_then_analyses}
"""Two chains of kernels, compiled in two processes at once (CPU seconds on a clean clone at load ~10,
measured with a numba compile-event listener and in the report lines): the plant's, ~75 s (this tree's
dynamics functions ~30 s, then ``run_periods`` 19 s, ``step_period`` 13 s and its typed list 7 s: the
compiled period is inlined into both), and the reference commit's, ~59 s (its flight's kernels and the
kernel test's in-process copy of its dynamics.py, a second compile of the same source under another
file name), followed by the analyses', ~14 s (the rhs variants and the flutter search, which by then
load the dynamics functions the plant's chain has cached).  Side by side on two fresh clones: 151 s of
CPU and 427 s of wall against 152 s and 441 s for the order before (analyses first): the split was
already even; what bounds the warm-up is the plant's chain, one process's serial compile.  Both chains
compile the shared dynamics functions with the same argument types only (numba's cache index of a
function is rewritten whole by whichever process saves last: two processes adding different
signatures of one function at once could pair an index entry with the other's data file)."""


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
