"""The faster equations of motion (issue 9: the mass matrix factored once per evaluation point, only
its omega rows depending on q, loop mat-vecs) against the frozen copy of the kernel as it was
(tests/kernel_reference.py, a second implementation of the same equations) on random states:
agreement to round-off, in numpy, compiled and complex-step form."""

from __future__ import annotations

import numpy as np
import pytest

from hale_sitl.environment.atmosphere import environment_vector
from hale_sitl.model import dynamics

from . import kernel_reference as ref

ROUND_OFF = 1e-12  # relative to the largest entry of the vector compared


@pytest.fixture(scope="module")
def case(trim50):
    return trim50.fa, trim50.tc  # tests/conftest.py: the trim at 50 m/s, 18 km


def _random_states(fa, tc, n, seed):
    """Random states around the trim: displacements, attitudes and momenta perturbed by up to tens
    of percent of their scale, a wind, random inputs."""
    rng = np.random.default_rng(seed)
    scale = np.maximum(np.abs(tc.x0), 0.05)
    for _ in range(n):
        x = tc.x0 + rng.normal(0.0, 0.2, tc.x0.size) * scale
        u = tc.u0 * (1.0 + rng.normal(0.0, 0.1, tc.u0.size))
        env = environment_vector(float(rng.uniform(0.0, 20000.0)), rng.normal(0.0, 5.0, 3))
        yield x, u, env


def _close(a, b):
    return np.max(np.abs(a - b)) <= ROUND_OFF * np.max(np.abs(b))


def test_rhs_velocities_and_accelerations_agree_with_the_frozen_kernel(case):
    fa, tc = case
    mt = fa.tensors
    for x, u, env in _random_states(fa, tc, 25, 1):
        xd_ref = ref.rhs(0.0, x, u, env, mt)
        assert _close(dynamics.rhs(0.0, x, u, env, mt), xd_ref)
        assert _close(dynamics.velocities(x, mt), ref.velocities(x, mt))
        assert _close(dynamics.accelerations(x, xd_ref, mt), ref.accelerations(x, xd_ref, mt))
        xd, V, Vd = dynamics.motion(0.0, x, u, env, mt)
        assert _close(xd, xd_ref) and _close(V, ref.velocities(x, mt)) and _close(Vd, ref.accelerations(x, xd_ref, mt))
        qb = x[mt.i_q:mt.i_q + mt.nb2]
        assert _close(dynamics.mass_matrix(qb, mt), ref.mass_matrix(qb, mt))
        assert _close(dynamics.kinetic_gradient(qb, V, mt), ref.kinetic_gradient(qb, V, mt))


def test_the_factored_solve_is_the_general_solve(case):
    """mass_solve(mass_factor) against the general LDL^T of the whole M(q) and against numpy's LU."""
    fa, tc = case
    mt = fa.tensors
    rng = np.random.default_rng(2)
    for x, _u, _env in _random_states(fa, tc, 10, 3):
        qb = x[mt.i_q:mt.i_q + mt.nb2]
        b = rng.normal(0.0, 100.0, mt.nV)
        got = dynamics.mass_solve(dynamics.mass_factor(qb, mt), b, mt)
        M = ref.mass_matrix(qb, mt)
        assert _close(got, ref.solve_spd(M, b)) and _close(got, np.linalg.solve(M, b))


def test_compiled_kernel_agrees(case):
    fa, tc = case
    mt, k = fa.tensors, dynamics.compiled()
    for x, u, env in _random_states(fa, tc, 10, 4):
        assert _close(k.rhs(0.0, x, u, env, mt), ref.rhs(0.0, x, u, env, mt))
        xd, V, Vd, C, air_b = k.auxiliary(0.0, x, u, env, mt)
        assert _close(Vd, ref.accelerations(x, ref.rhs(0.0, x, u, env, mt), mt))
        C_ref = dynamics.euler_dcm(*x[fa.layout.theta])
        np.testing.assert_allclose(C, C_ref, rtol=0, atol=1e-15)
        np.testing.assert_allclose(air_b, V[fa.layout.V_v] - C_ref @ env[dynamics.ENV_WIND:dynamics.ENV_WIND + 3],
                                   rtol=1e-13, atol=1e-12)


def test_complex_step_through_the_new_kernel_is_the_reference_s(case):
    """The complex step (what the linearisation uses) through both kernels gives the same column."""
    fa, tc = case
    mt = fa.tensors
    x, u, env = next(_random_states(fa, tc, 1, 5))
    for k in (fa.layout.index("phi"), mt.i_q, mt.i_q + 1, mt.i_xi, mt.i_p + mt.V_w, mt.i_p + mt.V_s):
        xc = x.astype(complex)
        xc[k] += 1e-30j
        a = np.imag(dynamics.rhs(0.0, xc, u.astype(complex), env, mt)) / 1e-30
        b = np.imag(ref.rhs(0.0, xc, u.astype(complex), env, mt)) / 1e-30
        assert np.max(np.abs(a - b)) <= 1e-10 * np.max(np.abs(b)), k


def test_the_environment_builder_puts_each_quantity_at_its_named_index():
    """environment_vector (the environment layer, which imports nothing of the model) against the
    layout the equations of motion name."""
    from hale_sitl.environment.atmosphere import STANDARD_GRAVITY, air_data

    air = air_data(12000.0)
    pw = np.arange(6.0).reshape(2, 3)
    env = environment_vector(12000.0, (1.0, -2.0, 3.0), 9.7, point_wind_ned_m_s=pw)
    assert env[dynamics.ENV_RHO] == air.density_kg_m3 and env[dynamics.ENV_SOUND_SPEED] == air.speed_of_sound_m_s
    assert env[dynamics.ENV_G] == 9.7 and list(env[dynamics.ENV_WIND:dynamics.ENV_WIND + 3]) == [1.0, -2.0, 3.0]
    assert list(env[dynamics.ENV_POINT_WIND:]) == list(pw.ravel()) and env.size == dynamics.ENV_POINT_WIND + 6
    assert environment_vector(0.0)[dynamics.ENV_G] == STANDARD_GRAVITY == 9.80665
