"""A frozen copy of the equations of motion's mass-matrix, solve and right-hand-side code as it was
before the kernel was made faster (issue 9): the second method the new kernel is checked against
(tests/test_kernel_speedup.py).  Only the aerodynamic and gravity loads (``dynamics._loads``) are
shared, they did not change.  Plain numpy, never compiled; do not edit except to follow a change of
the physics itself."""

from __future__ import annotations

import numpy as np

from hale_sitl.model import dynamics


def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def solve_spd(M, b):
    n = M.shape[0]
    L = M * 1.0
    d = np.zeros(n) + 0.0 * M[0, 0]
    for j in range(n):
        dj = L[j, j]
        for k in range(j):
            dj -= L[j, k] * L[j, k] * d[k]
        d[j] = dj
        for i in range(j + 1, n):
            lij = L[i, j]
            for k in range(j):
                lij -= L[i, k] * L[j, k] * d[k]
            L[i, j] = lij / dj
    y = b * 1.0 + 0.0 * M[0, 0]
    for i in range(n):
        for k in range(i):
            y[i] -= L[i, k] * y[k]
    for i in range(n):
        y[i] = y[i] / d[i]
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            y[i] -= L[k, i] * y[k]
    return y


def omega_rows(qb, mt):
    nq, nV = mt.nb2, mt.nV
    R = mt.M0[3:6, :].ravel() + 0.0 * qb[0] if nq else mt.M0[3:6, :].ravel() * 1.0
    for j in range(nq):
        R += qb[j] * mt.Rq1[j]
        for k in range(nq):
            R += (0.5 * qb[j] * qb[k]) * mt.Rq2[j * nq + k]
    return R.reshape(3, nV)


def omega_rows_gradient(qb, mt):
    nq, nV = mt.nb2, mt.nV
    dRq2 = mt.Rq2.reshape(nq, nq, 3 * nV).transpose(0, 2, 1).reshape(nq * 3 * nV, nq)  # (dRq2 @ q)[j] = Rq2_jk q_k
    return (mt.Rq1 + (dRq2 @ qb).reshape(nq, 3 * nV)).reshape(nq, 3, nV)


def mass_matrix(qb, mt):
    R = omega_rows(qb, mt)
    M = mt.M0 + 0.0 * qb[0]
    M[3:6, :] = R
    M[:, 3:6] = R.T
    return M


def kinetic_gradient(qb, V, mt):
    nq, nV = mt.nb2, mt.nV
    dR = omega_rows_gradient(qb, mt).reshape(nq * 3, nV)
    Vw = V * 0.0
    Vw[3:6] = V[3:6]
    return ((dR @ V - 0.5 * (dR @ Vw)).reshape(nq, 3)) @ V[3:6]


def euler_rates(phi, theta, omega):
    p, q, r = omega[0], omega[1], omega[2]
    sf, cf = np.sin(phi), np.cos(phi)
    return np.array([p + (q * sf + r * cf) * np.tan(theta), q * cf - r * sf, (q * sf + r * cf) / np.cos(theta)])


def rhs(t, x, u, env, mt):
    nV, nb2 = mt.nV, mt.nb2
    pos = x[:nV]
    p = x[nV:]
    qb = pos[6:6 + nb2]
    xi = pos[6 + nb2:]
    V = solve_spd(mass_matrix(qb, mt), p)
    v_b, omega_b = V[0:3], V[3:6]
    sb, eta = V[6:6 + nb2], V[6 + nb2:]
    C = dynamics.euler_dcm(pos[3], pos[4], pos[5])
    F, M, Q, Th = dynamics._loads(C, v_b, omega_b, qb, sb, xi, eta, u, env, mt)
    p_v, rho_w = p[0:3], p[3:6]
    return np.concatenate((
        C.T @ v_b,
        euler_rates(pos[3], pos[4], omega_b),
        V[6:],
        -_cross(omega_b, p_v) + F,
        -_cross(v_b, p_v) - _cross(omega_b, rho_w) + M,
        kinetic_gradient(qb, V, mt) - mt.K_b @ qb - mt.D_b @ sb + Q,
        -mt.K_t @ xi - mt.D_t @ eta + Th,
    ))


def velocities(x, mt):
    return solve_spd(mass_matrix(x[6:6 + mt.nb2], mt), x[mt.nV:])


def accelerations(x, xdot, mt):
    nV, nq = mt.nV, mt.nb2
    qb = x[6:6 + nq]
    V = velocities(x, mt)
    sb = V[6:6 + nq]
    dRdt = (sb @ omega_rows_gradient(qb, mt).reshape(nq, 3 * nV)).reshape(3, nV)
    w = V[3:6]
    MdV = w[0] * dRdt[0] + w[1] * dRdt[1] + w[2] * dRdt[2]
    Rww = dRdt[:, 3] * w[0] + dRdt[:, 4] * w[1] + dRdt[:, 5] * w[2]
    MdV[3:6] = MdV[3:6] + dRdt @ V - Rww
    return solve_spd(mass_matrix(qb, mt), xdot[nV:] - MdV)
