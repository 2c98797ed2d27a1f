"""Suite-wide settings: a private gain-schedule cache, one BLAS thread, no lockstep spin.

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

# No spin-then-block receive in the lockstep flights the tests start (HALE_SITL_SPIN_US=0, in every
# subprocess; a value set outside is kept).  On by default for a flight alone on the machine: each of
# its two processes polls up to 1 ms before it blocks, so a flight keeps both cores busy.  Here two
# xdist workers fly at once on two cores, and every poll takes the core from the other flight: the
# closed-loop tests of test_fly, test_estimation and test_autopilot_control took 152-226 s of wall
# (115-116 s of CPU) with it, 94-192 s (102-109 s CPU) without, three pairs at load 4-7 (docs/runtime.md;
# on a quiet machine the lead measured the opposite for the whole suite once: 6 min 23 s with the spin,
# 7 min 18 s without).  Lockstep flights
# are the same bit for bit either way (the plant waits for each answer however it waits); the spin
# itself is tested where it is set explicitly (test_loop_pipeline.py), and one closed-loop flight
# flies with it on (test_fly.py, the full-feedback replay).
os.environ.setdefault("HALE_SITL_SPIN_US", "0")
try:  # a test dependency (pyproject [test]); without it only the subprocesses are limited
    from threadpoolctl import threadpool_limits
except ImportError:
    _BLAS_LIMIT = None
else:
    _BLAS_LIMIT = threadpool_limits(limits=1)  # kept for the whole session


# ------------------------------------------------------------------ compiled kernels, once
# On a clean clone numba's on-disk cache is empty, and each process that needs a kernel compiles it
# (~100 s of one core for the plant's and the analyses' kernels): both xdist workers and the plant
# subprocesses of their first flights did, all at once.  The process that starts the workers starts
# tests/warm_kernels.py first (it compiles each kernel once, or loads the cache in a few seconds), and
# every worker waits for it before its first test (its collection meanwhile); what the warm-up does not
# cover compiles where it is used, as before.  HALE_SITL_TEST_NO_WARMUP=1 skips it.
_WARMUP_ENV = "HALE_SITL_TEST_WARMUP"
_WARMUP = {"proc": None, "log": None, "waited": False}
WARMUP_WAIT_S = 900.0
"""Bound on the wait (a cold compile takes ~100 s of one core; a loaded machine, several times that)."""


def pytest_configure(config):
    import subprocess
    import sys

    if hasattr(config, "workerinput"):
        return
    if hasattr(config.option, "loadscopereorder"):  # xdist's default sorts the units by their number of tests
        config.option.loadscopereorder = False  # keep LONGEST_FIRST's order (pytest_collection_modifyitems)
    if os.environ.get("HALE_SITL_TEST_NO_WARMUP") or _WARMUP_ENV in os.environ:
        return
    if not getattr(config.option, "numprocesses", None) or getattr(config.option, "collectonly", False):
        return  # one process: it compiles what it needs (the same compile, not several at once)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    folder = tempfile.mkdtemp(prefix="hale-sitl-test-warmup-")
    atexit.register(shutil.rmtree, folder, True)
    done = os.path.join(folder, "done")
    log = open(os.path.join(folder, "log.txt"), "w")
    env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    _WARMUP["proc"] = subprocess.Popen([sys.executable, os.path.join(root, "tests", "warm_kernels.py"), "--done", done],
                                       stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, cwd=root, env=env,
                                       start_new_session=True)  # its process group: it and its second part
    _WARMUP["log"] = log
    os.environ[_WARMUP_ENV] = done  # the workers (started after this hook) inherit it


def _wait_for_warmup():
    import time

    done = os.environ.get(_WARMUP_ENV)
    if _WARMUP["waited"] or not done:
        return
    _WARMUP["waited"] = True
    deadline = time.monotonic() + WARMUP_WAIT_S
    while not os.path.exists(done) and time.monotonic() < deadline:
        time.sleep(0.1)


def pytest_unconfigure(config):
    proc, log = _WARMUP["proc"], _WARMUP["log"]
    if proc is not None:
        if proc.poll() is None:  # the session ended first (Ctrl-C): end both of its processes
            import signal

            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        proc.wait()
        log.close()


_WORKERS = {"t0": None, "last": {}, "busy": {}}
"""Per xdist worker, seen from the process that starts them: when its last test's report came (seconds
after the session started) and the sum of its tests' durations, for the balance line of the summary."""


def pytest_sessionstart(session):
    import time

    _WORKERS["t0"] = time.monotonic()


def pytest_runtest_logreport(report):
    node = getattr(report, "node", None)  # set on the reports the controller receives from a worker
    if node is None or _WORKERS["t0"] is None:
        return
    import time

    name = getattr(getattr(node, "gateway", None), "id", "?")
    _WORKERS["last"][name] = time.monotonic() - _WORKERS["t0"]
    _WORKERS["busy"][name] = _WORKERS["busy"].get(name, 0.0) + report.duration


def pytest_terminal_summary(terminalreporter):
    log = _WARMUP["log"]
    if log is not None:
        log.flush()
        lines = [x for x in open(log.name).read().splitlines() if x.strip()]
        terminalreporter.write_line("numba warm-up (tests/warm_kernels.py): " + (lines[-1] if lines else "no output"))
    if _WORKERS["last"]:  # balance: both workers should finish together (LONGEST_FIRST, below)
        terminalreporter.write_line("xdist workers: " + ", ".join(
            f"{w} last test ended at {_WORKERS['last'][w]:.0f} s ({_WORKERS['busy'][w]:.0f} s in tests)"
            for w in sorted(_WORKERS["last"])))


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
LONGEST_FIRST = (
    "group:replay_library",  # the bundled scenario library, short versions: ~120 s of CPU (load 10)
    "group:campaign_serial",  # the serial reference, then a LocalCluster and a scheduler campaign: ~95 s
    "test_fly.py::test_mavproxy_three_waypoint_mission",  # ~165 s of simulation at 8x real time: ~95 s
    "test_fly.py::test_mavproxy_names_the_mode",  # ~135 s at 8x: ~90 s
    "test_fly.py::test_mavsdk_sees_home",  # ~120 s at 8x: ~45 s
    "test_fly.py::test_paper_sideslip_recovers_on_sensors_alone",
    "test_fly.py::test_paper_sideslip_full_feedback",
    "test_replay.py::test_a_mission_is_uploaded",
    "group:hil_loop_flight",
    "test_campaign.py::test_resume_after_a_killed_campaign",
    "test_estimation.py::test_estimated_flight",
    "group:speed_equivalence_recorded",
    "test_fly.py::",
    "test_replay.py::test_setpoints",
    "test_estimation.py::test_stuck",
    "test_autopilot_control.py::test_altitude_change",
    "test_autopilot_control.py::test_speed_change",
    "test_flutter.py::test_critical_real_part",
    "test_flutter.py::test_restrained_uniform_wing",
    "test_batch_loop.py::test_batch_with_nothing",
    "test_long_run_logs.py::",  # were among the last in the files' order: a ~25 s test at the end
    "test_gain_schedule.py::test_cli_design_speeds",
)
"""Work units (a test, or an ``xdist_group`` whose tests share a module fixture) sent to the two xdist
workers first, longest first (CPU seconds of each, process and subprocesses, from a suite run at load
~10 on the shared 2-core machine, where wall times said more about the load; the flights paced at 8x
real time take at least their simulated time / 8 whatever the CPU): the longest
processing time first is what keeps both workers busy to the end; run last, one long flight kept one
worker busy while the other had nothing left.  Everything else follows in the files' order.  Only the
order changes, and only under xdist (the workers collect; xdist's reordering by group size is turned
off in pytest_configure, below).  No longer here, now a few seconds each: the reference commit's tests
of test_speed_bit_identity.py (their kernels compiled in the warm-up) and the MAVProxy parameter tests
(MAVProxy ended by closing its input, not 10 s later by SIGKILL)."""


def _rank(item):
    name = item.nodeid.rsplit("/", 1)[-1]
    mark = item.get_closest_marker("xdist_group")
    group = "group:" + (mark.args[0] if mark.args else mark.kwargs.get("name", "")) if mark else None
    for k, key in enumerate(LONGEST_FIRST):
        if key == group or name.startswith(key):
            return k
    return len(LONGEST_FIRST)


@pytest.hookimpl(tryfirst=True)
def pytest_runtestloop(session):
    """Each process that runs tests (an xdist worker, after its collection) waits for the warm-up
    first; the wait is not counted in a test's duration."""
    _wait_for_warmup()


def pytest_collection_modifyitems(config, items):
    if not hasattr(config, "workerinput"):  # an xdist worker (the controller does not collect)
        return
    items.sort(key=_rank)  # stable: within a rank, the files' order
