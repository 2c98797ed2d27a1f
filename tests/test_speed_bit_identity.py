"""Same seed, same truth log, before and after the speed work of issue 9: a flight flown by the
code of the reference commit (main before the compiled periods, extracted with ``git archive`` and
run in a subprocess) against the same flight flown by this tree's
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

from .legacy_tensors import legacy_tensors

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
plant.run(float(sys.argv[3]) if len(sys.argv) > 3 else 2.0)
out = plant.output
np.savez(sys.argv[1] + "/output.npz", accel=out.imu.accel_b_m_s2, mag=out.imu.mag_b_gauss, wing=out.wing,
         p=out.imu.abs_pressure_pa, diff=out.imu.diff_pressure_pa)
plant.close()
"""


REFERENCE_TREE = ROOT / "tests" / "__pycache__" / f"reference-{REFERENCE_COMMIT[:12]}"
"""Where the reference commit's ``hale_sitl`` is extracted, once per working tree (``__pycache__``: git
ignores it), and kept: numba's cache of the reference kernels lives next to their sources there, so only
the first run in a tree compiles them (~20 s each for the flight's and the kernel test's), as for this
tree's own kernels.  numba's cache checks the sources' time stamps and the code's hash; nothing writes
into the extracted sources."""


KERNEL_CALLS = """
import sys
import numpy as np
from hale_sitl.model import dynamics
from hale_sitl.model.tensors import ModelTensors
z = np.load(sys.argv[1])
def field(name):
    if name == "dRq2":  # the reference's own arrangement of Rq2 (tensors.py there); its kernel reads Rq2
        nq, rq2 = int(z["mt_nb2"]), z["mt_Rq2"]
        return np.ascontiguousarray(rq2.reshape(nq, nq, -1).transpose(0, 2, 1).reshape(-1, nq))
    a = z["mt_" + name]
    return a[()].item() if a.ndim == 0 else a
mt = ModelTensors(*(field(f) for f in ModelTensors._fields))
k = dynamics.compiled()
out = {}
for i in range(int(z["n"])):
    x, u, env = z[f"x{i}"], z[f"u{i}"], z[f"env{i}"]
    out[f"rhs{i}"] = k.rhs(0.0, x, u, env, mt)
    for j, a in enumerate(k.auxiliary(0.0, x, u, env, mt)):
        out[f"aux{i}_{j}"] = a
    out[f"rk4{i}"] = k.rk4_trajectory(0.0, x, u, env, mt, 0.002, 2)
np.savez(sys.argv[2], **out)
"""
"""The kernel test's calls, made by the reference tree's code in a subprocess (as the flight): its own
``ModelTensors`` of this tree's arrays (:func:`~tests.legacy_tensors.legacy_tensors`), so the argument
types are its flight's and the kernels its flight compiled (cached next to the extracted tree) serve
both; compiled in this process under another module name, they cost ~25 s of CPU more on a clean clone."""


def reference_tree() -> Path | None:
    """The reference commit's ``hale_sitl`` (:data:`REFERENCE_TREE`), extracted on first use (None where
    the commit is not in this repository); under a lock (both xdist workers and the warm-up may ask at
    once), complete once its marker file is there."""
    import fcntl

    done = REFERENCE_TREE / "extracted"
    REFERENCE_TREE.mkdir(parents=True, exist_ok=True)
    with open(REFERENCE_TREE.parent / f"{REFERENCE_TREE.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            try:
                data = subprocess.run(["git", "-C", str(ROOT), "archive", REFERENCE_COMMIT, "hale_sitl"],
                                      capture_output=True, check=True, timeout=60).stdout
            except (OSError, subprocess.SubprocessError):
                return None
            with tarfile.open(fileobj=io.BytesIO(data)) as tar:
                tar.extractall(REFERENCE_TREE, filter="data")
            done.write_text(REFERENCE_COMMIT + "\n")
    return REFERENCE_TREE


def _reference_tree() -> Path:
    tree = reference_tree()
    if tree is None:
        pytest.skip(f"reference commit {REFERENCE_COMMIT[:7]} not in this repository")
    return tree


def fly_reference(tree: Path, log_dir: Path, flight_s: float = 2.0) -> None:
    """:data:`FLIGHT`, flown by the reference tree's code, logged into ``log_dir`` (``flight_s``: its
    ``plant.run``, 2 s; tests/warm_kernels.py flies less, only to compile the same kernels)."""
    log_dir.mkdir()
    env = dict(os.environ, PYTHONPATH=str(tree))
    subprocess.run([sys.executable, "-c", FLIGHT, str(log_dir), str(AIRCRAFT), repr(float(flight_s))], env=env,
                   check=True, timeout=900, cwd=tree)


def reference_kernel_calls(tree: Path, folder: Path, mt, cases) -> dict:
    """:data:`KERNEL_CALLS` on ``cases`` (``(x, u, env)``) with the tensors ``mt`` (this tree's), run by the
    reference tree's code; its results by name (``rhs{i}``, ``aux{i}_{j}``, ``rk4{i}``)."""
    legacy = legacy_tensors(mt)
    arrays = {f"mt_{f}": np.asarray(v) for f, v in zip(legacy._fields, legacy)}
    for i, (x, u, env) in enumerate(cases):
        arrays.update({f"x{i}": x, f"u{i}": u, f"env{i}": env})
    arrays["n"] = np.asarray(len(cases))
    np.savez(folder / "cases.npz", **arrays)
    env = dict(os.environ, PYTHONPATH=str(tree))
    subprocess.run([sys.executable, "-c", KERNEL_CALLS, str(folder / "cases.npz"), str(folder / "out.npz")],
                   env=env, check=True, timeout=900, cwd=tree)
    with np.load(folder / "out.npz") as z:
        return {k: z[k] for k in z.files}


def kernel_cases(plant, count: int):
    """``(x, u, env)`` of the kernel test: random states and inputs about the plant's trim, with uniform
    and per-point wind in turn."""
    rng = np.random.default_rng(9)
    n_strips = plant.fa.tensors.n_strips
    for i in range(count):
        x = plant.x + rng.normal(size=plant.x.size) * np.abs(plant.x + 0.1) * 0.05
        u = plant.actuators.u * (1 + 0.1 * rng.normal(size=7))
        env = plant.env if i % 2 else np.concatenate((plant.env, rng.normal(size=3 * n_strips)))
        yield x, u, env


def test_truth_log_is_the_reference_commits_bit_for_bit(tmp_path):
    tree = _reference_tree()
    ref_dir = tmp_path / "ref_log"
    fly_reference(tree, ref_dir)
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


def test_kernel_is_the_reference_commits_bit_for_bit(tmp_path):
    """rhs, auxiliary stage and RK4 steps of this tree's compiled kernel against main's at the
    reference commit (its code in a subprocess, :func:`reference_kernel_calls`: the kernels its flight
    compiled, cached next to the extracted reference tree), on random states with uniform and
    per-point wind, the same tensors handed to both: the same numbers to the bit."""
    from hale_sitl.model import dynamics
    from hale_sitl.model.model import FlexibleAircraft

    tree = _reference_tree()
    kn = dynamics.compiled()
    fa = FlexibleAircraft.from_file()
    mt = fa.tensors
    plant = make_plant(PlantConfig(), fa=fa)
    cases = list(kernel_cases(plant, 300))
    ref = reference_kernel_calls(tree, tmp_path, mt, cases)
    assert len(ref) == 300 * (2 + 5)
    for i, (x, u, env) in enumerate(cases):
        assert kn.rhs(0.0, x, u, env, mt).tobytes() == ref[f"rhs{i}"].tobytes()
        aux = kn.auxiliary(0.0, x, u, env, mt)
        assert len(aux) == 5
        for j, a in enumerate(aux):
            assert a.tobytes() == ref[f"aux{i}_{j}"].tobytes()
        assert kn.rk4_trajectory(0.0, x, u, env, mt, 0.002, 2).tobytes() == ref[f"rk4{i}"].tobytes()
