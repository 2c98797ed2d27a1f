"""Suite-wide settings: a private gain-schedule cache, and one BLAS thread.

One BLAS thread, in this process and in every subprocess the tests start
(the plant, the autopilot, ``hale-sitl`` commands).  The matrices here are
small (at most a few tens of rows, times a few thousand columns in the
estimator's Monte Carlo); OpenBLAS's worker threads only add synchronisation,
and on a loaded two-core machine their busy waiting slowed the Monte Carlo
test tenfold (70 s against 1.8 s for one call).  Results are the same within
rounding; every bit-for-bit comparison compares runs made under this same
setting.  numpy is already imported when this file loads (a plugin imports
it), so this process is limited through threadpoolctl, the subprocesses
through the environment.
"""

import atexit
import os
import shutil
import tempfile

# A gain-schedule cache of this session only (hale_sitl.analysis.schedule.cached_schedule, used by
# `hale-sitl fly` without --gains, `replay`, `campaign`): the tests fly schedules designed by the code
# under test, never one that an earlier version left in ~/.cache/hale-sitl (the cache key holds the
# package version, which does not change with every edit of the design code).
if "HALE_SITL_CACHE" not in os.environ:
    _CACHE = tempfile.mkdtemp(prefix="hale-sitl-test-cache-")
    os.environ["HALE_SITL_CACHE"] = _CACHE
    atexit.register(shutil.rmtree, _CACHE, True)

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
try:  # a test dependency (pyproject [test]); without it only the subprocesses are limited
    from threadpoolctl import threadpool_limits
except ImportError:
    _BLAS_LIMIT = None
else:
    _BLAS_LIMIT = threadpool_limits(limits=1)  # kept for the whole session


# ------------------------------------------------------------------ shared, read-only set-up
# Built once per test process (each xdist worker has its own) instead of once per module: the
# bundled aircraft (~0.5 s), and its trims and linear models at 50 m/s and 18 km (~1 s), which
# several modules derive the same way.  FlexibleAircraft is a frozen dataclass and no test writes
# into these arrays; a test that needs a changed aircraft builds its own (tests/helpers.py).
import pytest  # noqa: E402


@pytest.fixture(scope="session")
def fa():
    """The bundled aircraft, 2 bending + 2 torsion modes."""
    from hale_sitl.model.model import FlexibleAircraft

    return FlexibleAircraft.from_file()


COUPLED = "shampo_coupled"
"""The earlier bundled aircraft (pods off the elastic axis): the one on which a quasi-rigid LQR
destabilises the complete model, the paper's conclusion 5 (docs/model.md, "The flutter mechanism")."""


@pytest.fixture(scope="session")
def fa_coupled():
    """``shampo_coupled``, 2 bending + 2 torsion modes: the tests of the paper's conclusion 5 fly it."""
    from hale_sitl.model.model import FlexibleAircraft

    return FlexibleAircraft.from_file(COUPLED)


@pytest.fixture(scope="session")
def trim50(fa):
    """The bundled aircraft at 50 m/s, 18 km: ``fa, env, tq, tc, lc, lq`` (quasi-rigid trim, complete
    trim started from it, and their linear models)."""
    from types import SimpleNamespace

    from hale_sitl.analysis import linear, trim
    from hale_sitl.environment.atmosphere import environment_vector

    env = environment_vector(18000.0)
    tq = trim.trim_quasi_rigid(fa, 50.0, env)
    tc = trim.trim_complete(fa, 50.0, env, guess=tq)
    return SimpleNamespace(fa=fa, env=env, tq=tq, tc=tc, lc=linear.linearize_complete(fa, tc),
                           lq=linear.linearize_quasi_rigid(fa, tq))


# ------------------------------------------------------------------ order on two workers
FIRST_ON_WORKERS = ("test_replay", "test_fly", "test_campaign", "test_hil_loop", "test_estimation")
"""Modules sent to the xdist workers first: the longest (a grouped module goes to one worker whole, and
test_fly holds the longest single tests, MAVProxy and MAVSDK flights of 40-80 s).  Sent last, one of
them kept one worker busy while the other had nothing left to run.  Only the order across modules
changes, and only under xdist; within a module the tests keep the file's order."""


def pytest_collection_modifyitems(config, items):
    if not hasattr(config, "workerinput"):  # an xdist worker (the controller does not collect)
        return

    def rank(item):
        name = item.module.__name__.rsplit(".", 1)[-1] if item.module is not None else ""
        return FIRST_ON_WORKERS.index(name) if name in FIRST_ON_WORKERS else len(FIRST_ON_WORKERS)

    items.sort(key=rank)  # stable
