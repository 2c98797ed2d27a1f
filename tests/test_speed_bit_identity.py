"""Same seed, same truth log, before and after the speed work of issue 9: a flight flown by the
code of the reference commit (main before the compiled periods, extracted with ``git archive`` and
run in a subprocess, with its own numba cache) against the same flight flown by this tree's
``Plant.run`` (compiled periods and the current kernel).  An independent reference: the other
code, not this code's own output.  Skipped where the repository history is not at hand."""

from __future__ import annotations

import os
import subprocess
import sys
import tarfile
import io
from pathlib import Path

import numpy as np
import pytest

from hale_sitl.runtime.plant import PlantConfig, make_plant
from hale_sitl.runtime.recorder import read_truth

REFERENCE_COMMIT = "52f4950a1fee6e521df7d62c49473f17f85b7e7e"
"""main before issue 9's compiled periods and kernel passes."""
ROOT = Path(__file__).resolve().parents[1]
AIRCRAFT = ROOT / "hale_sitl" / "data" / "shampo_coupled.toml"
"""The reference commit's bundled aircraft (its shampo.toml, shipped here as shampo_coupled), given to both
trees by path: the comparison flies like with like whatever the bundled default is."""

FLIGHT = """
import sys
import numpy as np
from hale_sitl.runtime.plant import PlantConfig, make_plant
cfg = PlantConfig(seed=11, perturb_velocity={"w": 1.5, "p": 0.05, "r": -0.02}, wind_ned_m_s=(2.0, -1.0, 0.3))
plant = make_plant(cfg, log_dir=sys.argv[1], aircraft_path=sys.argv[2])
c = plant.trim_command.copy()
c[4] += 0.05
plant.step(c)
plant.run(2.0)
out = plant.output
np.savez(sys.argv[1] + "/output.npz", accel=out.imu.accel_b_m_s2, mag=out.imu.mag_b_gauss, wing=out.wing,
         p=out.imu.abs_pressure_pa, diff=out.imu.diff_pressure_pa)
plant.close()
"""


def _reference_tree(tmp_path) -> Path:
    try:
        data = subprocess.run(["git", "-C", str(ROOT), "archive", REFERENCE_COMMIT, "hale_sitl"],
                              capture_output=True, check=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        pytest.skip(f"reference commit {REFERENCE_COMMIT[:7]} not in this repository")
    tree = tmp_path / "reference"
    tree.mkdir()
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(tree, filter="data")
    return tree


def test_truth_log_is_the_reference_commits_bit_for_bit(tmp_path):
    tree = _reference_tree(tmp_path)
    ref_dir = tmp_path / "ref_log"
    ref_dir.mkdir()
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_CACHE_DIR=str(tmp_path / "numba_cache"))
    subprocess.run([sys.executable, "-c", FLIGHT, str(ref_dir), str(AIRCRAFT)], env=env, check=True, timeout=900, cwd=tree)
    new_dir = tmp_path / "new_log"
    new_dir.mkdir()
    subprocess.run([sys.executable, "-c", FLIGHT, str(new_dir), str(AIRCRAFT)], check=True, timeout=900, cwd=ROOT)
    a, b = read_truth(ref_dir), read_truth(new_dir)
    assert a.keys() == b.keys() and a["t"].size == 1 + 2 * 501
    for k in a:
        if a[k].dtype.kind == "f":
            assert a[k].tobytes() == b[k].tobytes(), k  # bit for bit
    assert np.ptp(a["x"][:, 3]) > 1e-4  # the flight moved (roll)
    with np.load(ref_dir / "output.npz") as za, np.load(new_dir / "output.npz") as zb:
        for k in za.files:
            assert np.array_equal(za[k], zb[k]), k  # the sensors' numbers too


def test_flight_uses_the_compiled_periods():
    """The flight above runs through the compiled periods (not one step per period)."""
    plant = make_plant(PlantConfig())
    log = []
    plant.run(0.1, sample_log=log)
    assert plant.compiled_period and sum(len(r) for r in log) == 24


def test_kernel_is_the_reference_commits_bit_for_bit():
    """rhs, auxiliary stage and RK4 steps of this tree's compiled kernel against main's at the
    reference commit (its dynamics.py compiled here, without cache), on random states with uniform
    and per-point wind: the same numbers to the bit."""
    import types

    import numba

    from hale_sitl.model import dynamics
    from hale_sitl.model.model import FlexibleAircraft

    try:
        src = subprocess.run(["git", "-C", str(ROOT), "show", f"{REFERENCE_COMMIT}:hale_sitl/model/dynamics.py"],
                             capture_output=True, check=True, timeout=60, text=True).stdout
    except (OSError, subprocess.SubprocessError):
        pytest.skip(f"reference commit {REFERENCE_COMMIT[:7]} not in this repository")
    old = types.ModuleType("dynamics_reference")
    exec(compile(src, "dynamics_reference.py", "exec"), old.__dict__)
    ns, ko = dict(vars(old)), types.SimpleNamespace()
    for name in old._KERNEL_FUNCTIONS:
        f = getattr(old, name)
        ns[name] = numba.njit(types.FunctionType(f.__code__, ns, name, f.__defaults__, f.__closure__))
        setattr(ko, name, ns[name])
    kn = dynamics.compiled()
    fa = FlexibleAircraft.from_file()
    mt = fa.tensors
    plant = make_plant(PlantConfig(), fa=fa)
    rng = np.random.default_rng(9)
    for i in range(300):
        x = plant.x + rng.normal(size=plant.x.size) * np.abs(plant.x + 0.1) * 0.05
        u = plant.actuators.u * (1 + 0.1 * rng.normal(size=7))
        env = plant.env if i % 2 else np.concatenate((plant.env, rng.normal(size=3 * mt.n_strips)))
        assert kn.rhs(0.0, x, u, env, mt).tobytes() == ko.rhs(0.0, x, u, env, mt).tobytes()
        for a, b in zip(kn.auxiliary(0.0, x, u, env, mt), ko.auxiliary(0.0, x, u, env, mt)):
            assert a.tobytes() == b.tobytes()
        assert (kn.rk4_trajectory(0.0, x, u, env, mt, 0.002, 2).tobytes()
                == ko.rk4_trajectory(0.0, x, u, env, mt, 0.002, 2).tobytes())
