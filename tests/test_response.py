"""Closed-loop response (Figs. 2-6): nonlinear convergence, linear vs nonlinear for small perturbations."""

import numpy as np
import pytest

from hale_sitl.analysis import lqr, response


@pytest.fixture(scope="module")
def case(trim50):
    fa, tc, lc = trim50.fa, trim50.tc, trim50.lc  # tests/conftest.py: the trim and linear model at 50 m/s, 18 km
    return fa, tc, lc, lqr.lqr_design(lc, fa)


def test_initial_state_perturbs_only_the_sideslip_velocity(case):
    fa, tc, _, _ = case
    x = response.initial_state(fa, tc, {"v": 20.0})
    dV = fa.velocities(x) - fa.velocities(tc.x0)
    expect = np.zeros_like(dV)
    expect[fa.layout.velocity_names.index("v")] = 20.0
    assert np.allclose(dV, expect, atol=1e-9)
    assert np.array_equal(x[fa.layout.displacements], tc.x0[fa.layout.displacements])


def test_small_perturbation_linear_and_nonlinear_agree(case):
    fa, tc, lc, d = case
    t = np.linspace(0.0, 10.0, 501)
    x_init = response.initial_state(fa, tc, {"v": 0.2})
    lin = response.linear_response(fa, lc.A, lc.B, d.G, tc, x_init, t)
    nl = response.nonlinear_response(fa, d.G, tc, x_init, t)
    for k in ("v", "p", "r", "tip_deflection_r_m", "tip_twist_r_rad", "dhat_a", "dhat_r"):
        a, b = lin.series[k], nl.series[k]
        assert np.max(np.abs(a - b)) < 0.02 * np.max(np.abs(a)), k  # second-order terms: ~ (0.2/50)


def test_linear_propagation_matches_the_eigen_solution(case):
    """expm stepping against the modal solution x(t) = V exp(Lambda t) V^-1 x0."""
    fa, tc, lc, d = case
    t = np.linspace(0.0, 5.0, 251)
    x_init = response.initial_state(fa, tc, {"v": 1.0})
    lin = response.linear_response(fa, lc.A, lc.B, d.G, tc, x_init, t)
    lam, W = np.linalg.eig(d.A_cl)
    c = np.linalg.solve(W, x_init - tc.x0)
    x5 = np.real(W @ (np.exp(lam * 5.0) * c))
    assert np.allclose(lin.x1[-1], x5, rtol=1e-6, atol=1e-8 * np.max(np.abs(x5)))


def test_nonlinear_response_to_20_m_s_sideslip_returns_to_trim(case):
    fa, tc, lc, d = case
    t = np.linspace(0.0, 60.0, 601)
    x_init = response.initial_state(fa, tc, {"v": 20.0})
    nl = response.nonlinear_response(fa, d.G, tc, x_init, t)
    s = nl.series
    assert np.all(np.isfinite(nl.x1))
    late = t > 50.0
    assert np.max(np.abs(s["v"][late])) < 0.5  # from 20 m/s
    assert np.max(np.abs(nl.V1[late][:, :6])) < 0.5
    assert np.max(np.abs(s["tip_deflection_r_m"][late])) < 0.05
    assert np.max(np.abs(s["phi"][late])) < 0.02
    # and it was a real excursion, not a trivially small one
    assert np.max(np.abs(s["tip_deflection_r_m"])) > 0.5
