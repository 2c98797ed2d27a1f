"""LQR design (Sec. VI): gains against a second Riccati method, closed-loop stability, gains file."""

import numpy as np
import pytest
import scipy.linalg

from hale_sitl.analysis import gains_io, linear, lqr


@pytest.fixture(scope="module")
def case(trim50):
    fa, lc, lq = trim50.fa, trim50.lc, trim50.lq  # tests/conftest.py: the trims and linear models at 50 m/s, 18 km
    return fa, lc, lq, lqr.table6(fa, lc, lq)


def care_by_hamiltonian(A, B, Q, R):
    """Stabilising solution of Eq. (40) from the stable invariant subspace of the Hamiltonian matrix.

    H = [[A, -B R^-1 B^T], [-Q, -A^T]]; an ordered real Schur form puts its n left-half-plane
    eigenvalues first, and their Schur vectors [U11; U21] span the subspace, so K = U21 U11^-1
    (Laub's method).  The states are first scaled, x = D x~ with D from balancing A (momenta and
    angles differ by orders of magnitude), and K = D^-1 K~ D^-1.  control.lqr without slycot calls
    scipy's solve_continuous_are, so that one would be the same solver, not a second method.
    """
    n = A.shape[0]
    s = scipy.linalg.matrix_balance(A, permute=False, separate=True)[1][0]
    A_s, B_s, Q_s = A * s[None, :] / s[:, None], B / s[:, None], Q * s[:, None] * s[None, :]
    H = np.block([[A_s, -B_s @ np.linalg.solve(R, B_s.T)], [-Q_s, -A_s.T]])
    _, U, sdim = scipy.linalg.schur(H, output="real", sort="lhp")
    assert sdim == n  # no eigenvalue of H on the imaginary axis
    K_s = np.linalg.solve(U[:n, :n].T, U[n:, :n].T).T  # U21 U11^-1
    K = K_s / s[:, None] / s[None, :]
    return 0.5 * (K + K.T)


@pytest.mark.parametrize("which", ["quasi_rigid", "full"])
def test_gain_solves_the_riccati_equation(case, which):
    _, _, _, t6 = case
    d = getattr(t6, which)
    A, B = d.model.A, d.model.B
    K2 = care_by_hamiltonian(A, B, d.Q, d.R)  # a second method
    scale = np.max(np.abs(K2))
    assert np.max(np.abs(d.K - K2)) < 1e-6 * scale
    G2 = np.linalg.solve(d.R, B.T @ K2)  # Eq. (38)
    assert np.max(np.abs(d.G - G2)) < 1e-6 * np.max(np.abs(G2))
    res = -d.Q - A.T @ K2 - K2 @ A + K2 @ B @ np.linalg.solve(d.R, B.T @ K2)  # Eq. (40)
    assert np.max(np.abs(res)) < 1e-8 * np.max(np.abs(A.T @ K2))


def test_full_feedback_stabilises_every_mode(case):
    _, lc, _, t6 = case
    lam = np.linalg.eigvals(lc.A - lc.B @ t6.full.G)  # recomputed, not the design's own list
    assert np.all(lam.real < 0), np.max(lam.real)
    lam_qr = np.linalg.eigvals(t6.quasi_rigid.A_cl)
    assert np.all(lam_qr.real < 0)


def test_open_loop_has_the_four_kinematic_zeros_that_the_weights_move(case):
    _, lc, _, t6 = case
    lam = np.linalg.eigvals(lc.A)
    assert np.sum(np.abs(lam) < 1e-6) == 4
    assert np.min(np.abs(t6.eig_full_feedback)) > 1e-3


def test_rigid_body_map_matches_finite_differences_of_the_velocities(case):
    fa, lc, _, _ = case
    x0 = lc.trim.x0
    C = lqr.rigid_body_map(fa, x0)
    rng = np.random.default_rng(1)
    dx = 1e-6 * rng.standard_normal(x0.size) * np.maximum(1.0, np.abs(x0))
    V0, V1 = fa.velocities(x0), fa.velocities(x0 + dx)
    y_fd = np.concatenate([dx[fa.layout.R], dx[fa.layout.theta], (V1 - V0)[:6]])
    assert np.allclose(C @ dx, y_fd, rtol=1e-4, atol=1e-12 * np.max(np.abs(y_fd)) + 1e-14)
    # a pure elastic displacement at constant momenta changes v, omega (p = M(q) V)
    L = fa.layout
    assert np.max(np.abs(C[6:, L.q])) > 0


def test_rigid_body_gains_have_no_elastic_displacement_and_rate_feedback(case):
    """G_O acts on [R, theta, v, omega] only: acting on a state with only s, eta excited gives zero."""
    fa, lc, _, t6 = case
    L = fa.layout
    pos = lc.trim.x0[L.displacements].copy()
    V = fa.velocities(lc.trim.x0)
    V[L.V_elastic] += 0.3  # elastic rates only
    dx = fa.state_from_velocities(pos, V) - lc.trim.x0
    assert np.max(np.abs(t6.G_rigid_on_complete @ dx)) < 1e-9 * np.max(np.abs(t6.G_rigid_on_complete))


def test_gains_document_round_trip(case, tmp_path):
    fa, lc, _, t6 = case
    doc = gains_io.design_document(t6.full, 18000.0, lqr.MAX_DEVIATION, lqr.MAX_INPUT, lqr.physical_names(fa))
    p = gains_io.save_gains(doc, tmp_path / "g.json")
    g = gains_io.load_gains(p)
    assert g.G.shape == (7, 28) and g.state_names == fa.layout.state_names
    np.testing.assert_array_equal(g.G, t6.full.G)
    # at trim on the reference trajectory the command is u0
    assert np.allclose(g.command(3.0, g.x0 + 3.0 * g.reference_rates), g.u0)
    assert g.reference_rates[fa.layout.index("X")] == 50.0
    doc["schema"] = "other"
    with pytest.raises(ValueError):
        gains_io.load_gains(doc)


def test_gains_document_of_a_model_without_X(case):
    """A restrained design has no X state: no reference rates, and no error."""
    fa, _, lq, _ = case
    d = lqr.lqr_design(linear.linearize_restrained(fa, lq.trim))
    doc = gains_io.design_document(d, 18000.0, lqr.MAX_DEVIATION, lqr.MAX_INPUT)
    assert doc["model"] == "restrained" and "X" not in doc["state_names"]
    np.testing.assert_array_equal(doc["reference_rates"], np.zeros(len(doc["state_names"])))
