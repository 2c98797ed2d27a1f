"""Equations of motion of the complete model, Eq. (2), as one pure kernel.

``rhs(t, x, u, env, mt)`` returns dx/dt for the state of Eq. (29).  It is
written in plain numpy that numba can compile unchanged (:func:`compiled`),
and it avoids ``abs``, comparisons and ``arctan2`` on state-dependent values
so the same source also runs on complex arrays (complex-step derivatives in
the tests).  There is one implementation of the physics; the compiled one is
the same function.

``env`` is a float array ``[rho, speed_of_sound, g, wind_N, wind_E, wind_D]``
(SI; :mod:`hale_sitl.environment` builds it), optionally followed by the wind
at every aerodynamic point: ``env[ENV_POINT_WIND + 3 k : ENV_POINT_WIND + 3 k + 3]``
is the air velocity [m/s, NED] at the quarter chord of strip ``k`` (both
half-wings, then the tail strips, in the order of ``mt``; length
``ENV_POINT_WIND + 3 n_strips``).  Without it the wind ``env[3:6]`` is
uniform, the special case (the same numbers, bit for bit, as a per-point array
holding ``env[3:6]`` at every point).  ``env[3:6]`` is always the wind at the
body origin (the compressibility Mach number).  ``mt`` is the aircraft's
:class:`~hale_sitl.model.tensors.ModelTensors`.

Modelling choices where the paper is silent or approximate (documented in
docs/model.md):

* the aerodynamic point of every strip is its quarter chord, and the local
  angle of attack is taken from the velocity of that point (Eq. 14), so the
  torsion rate enters alpha through the chordwise offset of the quarter chord
  from the elastic axis (a damping term);
* the angle of attack is arctan(v_n / v_f) exactly (not the small-angle form);
  with ``aero_model = "present"`` (``mt.aero_paper == 0``) lift and drag are
  perpendicular / parallel to the local in-plane relative velocity, the twist
  rotates the coefficients, not the force axes; with ``"paper"`` the force
  axes are rotated by the whole local angle of attack, twist included, as
  the exact forms of Eqs. (13), (16), (18), (20) are written;
* the compressibility factor 1/sqrt(1 - Mach^2) multiplies C_L0 and C_Lalpha,
  with Mach the airspeed of the body origin over the speed of sound;
* strips see the body-axes air velocity v - C w_NED with the wind w_NED at
  their own aerodynamic point (per-point wind), or the uniform env[3:6].
"""

from __future__ import annotations

import numpy as np

ENV_RHO = 0
"""env[ENV_RHO]: air density [kg/m^3]."""
ENV_SOUND_SPEED = ENV_A = 1
"""env[ENV_SOUND_SPEED]: speed of sound [m/s] (ENV_A: the short name the kernel uses)."""
ENV_G = 2
"""env[ENV_G]: gravitational acceleration [m/s^2]."""
ENV_WIND = 3
"""env[ENV_WIND:ENV_WIND + 3]: wind at the body origin [m/s, NED] (all points when uniform)."""
ENV_POINT_WIND = 6
"""env[ENV_POINT_WIND + 3 k : + 3]: wind at strip k's aerodynamic point [m/s, NED], when present."""


def euler_dcm(phi, theta, psi):
    """C: NED -> body for 3-2-1 Euler angles (vector_b = C vector_ned)."""
    return _dcm(np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi))


def _dcm(cf, sf, ct, st, cp, sp):
    """:func:`euler_dcm` from the cosines and sines of the angles, filled in place (compiled, a
    nested-list ``np.array`` costs more than the trigonometry)."""
    C = np.empty((3, 3), type(cf * ct * cp))  # complex when any angle is
    C[0, 0], C[0, 1], C[0, 2] = ct * cp, ct * sp, -st
    C[1, 0], C[1, 1], C[1, 2] = sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct
    C[2, 0], C[2, 1], C[2, 2] = cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct
    return C


def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _matvec(A, x):
    """A @ x for the small matrices of the kernel, without a BLAS call per product."""
    n, m = A.shape
    out = np.zeros(n) + 0.0 * x[0] if m else np.zeros(n)
    for i in range(n):
        acc = out[i]
        for j in range(m):
            acc += A[i, j] * x[j]
        out[i] = acc
    return out


def _solve_spd(M, b):
    """M^-1 b for a symmetric positive definite matrix: LDL^T, no pivoting.

    Without conjugation, so the same code solves the complex-symmetric matrices
    of the complex step.  A non-positive pivot (a singular M or a non-finite
    state) raises ZeroDivisionError... or gives non-finite numbers, which the
    callers check.  (The equations of motion use :func:`mass_factor`, which
    factors only the q-dependent part of M; this is the general solve.)
    """
    n = M.shape[0]
    L = M * 1.0  # a copy, of the right type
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
    y = b * 1.0 + 0.0 * M[0, 0]  # complex when M or b is
    for i in range(n):
        for k in range(i):
            y[i] -= L[i, k] * y[k]
    for i in range(n):
        y[i] = y[i] / d[i]
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            y[i] -= L[k, i] * y[k]
    return y


def _omega_rows_flat(qb, mt):
    """R(q) = M(q)[omega, :] flattened (3 nV,), the only rows of M that depend on q:
    R = M0[omega] + q_j Rq1_j + 1/2 q_j q_k Rq2_jk (Rq2 symmetric in j, k: each pair once)."""
    nq, m = mt.nb2, 3 * mt.nV
    R = np.empty(m, qb.dtype)
    for i in range(m):
        R[i] = mt.M0w[i]
    for j in range(nq):
        qj = qb[j]
        for i in range(m):
            R[i] += qj * mt.Rq1[j, i]
        for k in range(j, nq):
            c = 0.5 * qj * qb[j] if k == j else qj * qb[k]
            row = j * nq + k
            for i in range(m):
                R[i] += c * mt.Rq2[row, i]
    return R


def _omega_rows(qb, mt):
    """R(q) = M(q)[omega, :], (3, nV)."""
    return _omega_rows_flat(qb, mt).reshape(3, mt.nV)


def _omega_rows_gradient(qb, mt):
    """dR/dq_j for every j, (2nb, 3, nV)."""
    nq, nV = mt.nb2, mt.nV
    m = 3 * nV
    dR = np.empty((nq, m), qb.dtype)
    for j in range(nq):
        for i in range(m):
            acc = mt.Rq1[j, i]
            for k in range(nq):
                acc += qb[k] * mt.Rq2[j * nq + k, i]
            dR[j, i] = acc
    return dR.reshape(nq, 3, nV)


def mass_matrix(qb, mt):
    """M(q) of Eq. (7) from its exact quadratic expansion in the bending coordinates."""
    R = _omega_rows(qb, mt)
    w0 = mt.V_w
    M = np.empty((mt.nV, mt.nV), R.dtype)  # complex when q is (R's dtype is q's, also without q)
    M[:, :] = mt.M0
    for r in range(3):
        for c in range(mt.nV):
            M[w0 + r, c] = R[r, c]
            M[c, w0 + r] = R[r, c]
    return M


def mass_factor(qb, mt):
    """M(q) = [[A, B], [B^T, W]] factored, with c the velocities other than omega
    (their block A of M0 is constant, factored once: ``mt.Lc``, ``mt.dc``) and
    omega last: B = M[c, omega], W = M[omega, omega] from R(q).

    Returns ``(R, Y, Ls, ds)``: R(q) flattened (:func:`_omega_rows_flat`),
    Y = Lc^-1 B (nc, 3) and the LDL^T of the 3 x 3 Schur complement
    S = W - Y^T Dc^-1 Y (Ls unit lower, ds its pivots), Y, Ls and ds views of one array (the
    Schur complement is factored in the place of Ls).  A non-positive
    pivot (a singular M or a non-finite state) raises ZeroDivisionError or
    gives non-finite numbers, which the callers check.  No conjugation: the
    complex-symmetric matrices of the complex step work too."""
    nV, w0 = mt.nV, mt.V_w
    ic, Lc, dci = mt.i_c, mt.Lc, mt.dc_inv
    nc = ic.shape[0]
    R = _omega_rows_flat(qb, mt)
    buf = np.empty((nc + 7, 3), qb.dtype)  # rows: Y (nc), Ls (3, S first), ds (1), unused (3)
    Y, Ls, ds = buf[0:nc], buf[nc:nc + 3], buf[nc + 3]
    # forward substitution Lc Y = B, B[i, r] = R[r, ic[i]]: the three columns side by side (each
    # column's sums in the order of k)
    for i in range(nc):
        a0, a1, a2 = R[ic[i]], R[nV + ic[i]], R[2 * nV + ic[i]]
        for k in range(i):
            lik = Lc[i, k]
            a0 -= lik * Y[k, 0]
            a1 -= lik * Y[k, 1]
            a2 -= lik * Y[k, 2]
        Y[i, 0], Y[i, 1], Y[i, 2] = a0, a1, a2
    # S = W - Y^T Dc^-1 Y, lower triangle, in the place of Ls: its six sums side by side (each in
    # the order of i)
    s00, s10, s11 = R[w0], R[nV + w0], R[nV + w0 + 1]
    s20, s21, s22 = R[2 * nV + w0], R[2 * nV + w0 + 1], R[2 * nV + w0 + 2]
    for i in range(nc):
        y0, y1, y2, di = Y[i, 0], Y[i, 1], Y[i, 2], dci[i]
        s00 -= y0 * y0 * di
        s10 -= y1 * y0 * di
        s11 -= y1 * y1 * di
        s20 -= y2 * y0 * di
        s21 -= y2 * y1 * di
        s22 -= y2 * y2 * di
    Ls[0, 0], Ls[0, 1], Ls[0, 2] = s00, 0.0, 0.0
    Ls[1, 0], Ls[1, 1], Ls[1, 2] = s10, s11, 0.0
    Ls[2, 0], Ls[2, 1], Ls[2, 2] = s20, s21, s22
    for j in range(3):  # LDL^T of S: each entry of S read before its place takes L's
        dj = Ls[j, j]
        for k in range(j):
            dj -= Ls[j, k] * Ls[j, k] * ds[k]
        ds[j] = dj
        Ls[j, j] = 1.0
        for i in range(j + 1, 3):
            lij = Ls[i, j]
            for k in range(j):
                lij -= Ls[i, k] * Ls[j, k] * ds[k]
            Ls[i, j] = lij / dj
    return R, Y, Ls, ds


def mass_solve(factor, b, mt):
    """M(q)^-1 b with ``factor`` = :func:`mass_factor` (q)."""
    _R, Y, Ls, ds = factor
    nV, w0 = mt.nV, mt.V_w
    ic, Lc, dci = mt.i_c, mt.Lc, mt.dc_inv
    nc = ic.shape[0]
    buf = np.full(nc + 3 + nV, 0.0 * (b[0] + ds[0]))  # z, V_omega, V: one array, complex when b or M(q) is
    z, vw, V = buf[0:nc], buf[nc:nc + 3], buf[nc + 3:]
    for i in range(nc):  # z = Lc^-1 b_c
        acc = b[ic[i]]
        for k in range(i):
            acc -= Lc[i, k] * z[k]
        z[i] = acc
    # Schur right-hand side b_w - Y^T Dc^-1 z (its three sums side by side, each in the order of
    # i), then Ls^-1
    a0, a1, a2 = b[w0], b[w0 + 1], b[w0 + 2]
    for i in range(nc):
        zi, di = z[i], dci[i]
        a0 -= Y[i, 0] * zi * di
        a1 -= Y[i, 1] * zi * di
        a2 -= Y[i, 2] * zi * di
    vw[0] = a0
    a1 -= Ls[1, 0] * vw[0]
    vw[1] = a1
    a2 -= Ls[2, 0] * vw[0]
    a2 -= Ls[2, 1] * vw[1]
    vw[2] = a2
    for r in range(3):
        vw[r] = vw[r] / ds[r]
    for r in range(2, -1, -1):
        for k in range(r + 1, 3):
            vw[r] -= Ls[k, r] * vw[k]
    for i in range(nc):  # V_c = Lc^-T Dc^-1 (z - Y V_w)
        z[i] = (z[i] - (Y[i, 0] * vw[0] + Y[i, 1] * vw[1] + Y[i, 2] * vw[2])) * dci[i]
    for i in range(nc - 1, -1, -1):
        for k in range(i + 1, nc):
            z[i] -= Lc[k, i] * z[k]
    for i in range(nc):
        V[ic[i]] = z[i]
    for r in range(3):
        V[w0 + r] = vw[r]
    return V


def kinetic_gradient(qb, V, mt):
    """dT/dq_i at constant V, Eq. (11), as 1/2 V^T (dM/dq) V.

    dM/dq_j has entries only in the omega rows and columns, so
    1/2 V^T dM_j V = omega . (dR_j V) - 1/2 omega . (dR_j[:, omega] omega)
    = sum_m W_m dR_j[m] with W[r, c] = omega_r V'_c, V' = V with its omega
    part halved, and dR_j = Rq1_j + q_k Rq2_jk.
    """
    nq, nV, w0 = mt.nb2, mt.nV, mt.V_w
    m = 3 * nV
    zero = 0.0 * (np.sum(qb) + V[0])  # complex when q or V is
    rows = mt.kg_rows  # sum s: Rq2 row j nq + k (j <= k) for s < n2, then Rq1 row j
    n2 = nq * (nq + 1) // 2
    n_sums = n2 + nq
    buf = np.full(m + n_sums + nq, zero)  # W, the sums, g: one allocation
    W, out, g = buf[0:m], buf[m:m + n_sums], buf[m + n_sums:]
    for r in range(3):
        wr = V[w0 + r]
        for c in range(nV):
            W[r * nV + c] = wr * V[c] * (0.5 if w0 <= c < w0 + 3 else 1.0)
    # T_jk = Rq2_jk . W (symmetric: j <= k), Rq1_j . W: every sum from 0 W_0 over i in order, eight
    # sums side by side in one pass over i (independent chains overlap)
    last = n_sums - 1
    for s0 in range(0, n_sums, 8):
        a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0 * W[0]
        A0 = mt.Rq2 if s0 < n2 else mt.Rq1
        A1 = mt.Rq2 if s0 + 1 < n2 else mt.Rq1
        A2 = mt.Rq2 if s0 + 2 < n2 else mt.Rq1
        A3 = mt.Rq2 if s0 + 3 < n2 else mt.Rq1
        A4 = mt.Rq2 if s0 + 4 < n2 else mt.Rq1
        A5 = mt.Rq2 if s0 + 5 < n2 else mt.Rq1
        A6 = mt.Rq2 if s0 + 6 < n2 else mt.Rq1
        A7 = mt.Rq2 if s0 + 7 < n2 else mt.Rq1
        r0, r1, r2, r3 = rows[s0], rows[min(s0 + 1, last)], rows[min(s0 + 2, last)], rows[min(s0 + 3, last)]
        r4, r5, r6, r7 = rows[min(s0 + 4, last)], rows[min(s0 + 5, last)], rows[min(s0 + 6, last)], rows[min(s0 + 7, last)]
        for i in range(m):
            wi = W[i]
            a0 += A0[r0, i] * wi
            a1 += A1[r1, i] * wi
            a2 += A2[r2, i] * wi
            a3 += A3[r3, i] * wi
            a4 += A4[r4, i] * wi
            a5 += A5[r5, i] * wi
            a6 += A6[r6, i] * wi
            a7 += A7[r7, i] * wi
        acc = (a0, a1, a2, a3, a4, a5, a6, a7)
        for t in range(8):
            if s0 + t < n_sums:
                out[s0 + t] = acc[t]
    for j in range(nq):  # g_j = Rq1_j . W + q_k T_jk, k in order
        acc_j = out[n2 + j]
        for k in range(nq):
            a, b = (j, k) if j <= k else (k, j)
            acc_j += qb[k] * out[a * nq - a * (a - 1) // 2 + (b - a)]
        g[j] = acc_j
    return g


def point_rows(nq, nt):
    """The first row of each block of ``ModelTensors.PT`` (the point arrays with the point index
    last; :func:`hale_sitl.model.tensors.build_tensors` fills them at these rows), and the row count:
    C_i (9 rows, from row 0), then U (nq), Psi (nt), fwd, nrm, hinge and G_ctrl (3 each) ->
    (i_U, i_Psi, i_fwd, i_nrm, i_hinge, i_ctrl, n_rows).  The one place that knows the order."""
    i_U = 9
    i_Psi = i_U + nq
    i_fwd = i_Psi + nt
    return i_U, i_Psi, i_fwd, i_fwd + 3, i_fwd + 6, i_fwd + 9, i_fwd + 12


# the scratch rows of _loads, w[row, point]: the modal sums U q, U s, Psi xi, Psi eta; the air velocity
# at the strip (body axes); the deformed z, forward and normal inflow, |v_bar|^2 (then the section
# moment), the angle of attack, its sine and cosine; lift, drag and the force along fwd and nrm; each
# point's terms of F, M, its f_z and its Theta moment
_W_EL = 0
_W_WDOT = 1
_W_PSI = 2
_W_PSIDOT = 3
_W_WA0 = 4
_W_WA1 = 5
_W_WA2 = 6
_W_RZ = 7
_W_B = 8
_W_AN = 9
_W_U2 = 10
_W_ALPHA = 11
_W_SA = 12
_W_CA = 13
_W_LIFT = 14
_W_DRAG = 15
_W_CF = 16
_W_CN = 17
_W_TF0 = 18
_W_TF1 = 19
_W_TF2 = 20
_W_TM0 = 21
_W_TM1 = 22
_W_TM2 = 23
_W_FZ = 24
_W_TY = 25
_W_ROWS = 26


def _loads(C, v_b, omega_b, qb, sb, xi, eta, u, env, mt):
    """Resultants F, M (body axes) and generalized forces Q, Theta, Eq. (12).

    Aerodynamic strips (Eqs. 13-21), the eight engines and gravity (Eq. 22).
    Explicit loops over the loaded points, compiled by numba without temporaries (the hot path of
    the plant).  The loops over the points run innermost, on the transposed tensors (``mt.PT``)
    and on scratch rows indexed by the point, so that the compiler can do several
    points per vector instruction: the inflow, then arctan (libm, one point at a time), then each
    point's force and moment terms, then the sums over the points in their order.  Every point's
    arithmetic and the order of every sum are those of one loop over the points, the numbers are
    the same.
    """
    ns = mt.n_strips
    n_pts = mt.rx.shape[0]
    nq, nt = qb.shape[0], xi.shape[0]
    rho, a_sound, g = env[ENV_RHO], env[ENV_A], env[ENV_G]
    # real, or complex when any argument is (the complex step): positions enter through C, qb and xi
    zero = 0.0 * (C[0, 0] + v_b[0] + omega_b[0] + np.sum(qb) + np.sum(sb) + np.sum(xi) + np.sum(eta) + u[0]
                  + env[0])
    # air velocity of the body origin, body axes: v - C w_NED (Eq. 5 with the wind at the origin)
    va0 = v_b[0] - (C[0, 0] * env[3] + C[0, 1] * env[4] + C[0, 2] * env[5])
    va1 = v_b[1] - (C[1, 0] * env[3] + C[1, 1] * env[4] + C[1, 2] * env[5])
    va2 = v_b[2] - (C[2, 0] * env[3] + C[2, 1] * env[4] + C[2, 2] * env[5])
    beta_c = 1.0 / np.sqrt(1.0 - (va0 * va0 + va1 * va1 + va2 * va2) / (a_sound * a_sound))  # compressibility
    per_point = env.shape[0] >= ENV_POINT_WIND + 3 * ns  # a wind for every aerodynamic point
    # one array for the results F, M, Q, Theta and the scratch rows of the passes, one row per
    # quantity, indexed by the point: one allocation (only the modal sums' rows start from zero;
    # every other row is written before it is read)
    base = np.empty(6 + nq + nt + _W_ROWS * n_pts, type(zero))
    F, M, Q, Th = base[0:3], base[3:6], base[6:6 + nq], base[6 + nq:6 + nq + nt]
    w = base[6 + nq + nt:].reshape(_W_ROWS, n_pts)
    for k in range(n_pts):
        w[_W_EL, k] = w[_W_WDOT, k] = w[_W_PSI, k] = w[_W_PSIDOT, k] = zero
    P = mt.PT  # the point arrays transposed, rows: C_i (9), U (nq), Psi (nt), fwd, nrm, hinge, G_ctrl (3 each)
    iU, iP, iF, iN, iH, iG, _ = point_rows(nq, nt)
    rxs, rys, rzs = mt.rx, mt.ry, mt.rz
    om0, om1, om2 = omega_b[0], omega_b[1], omega_b[2]
    u4, u5, u6 = u[4], u[5], u[6]
    # --- pass 1: the inflow of every aerodynamic strip at its quarter chord (and the bending of
    # every point): the modal sums over j for all points side by side, each in the order of j
    for j in range(nq):
        qj, sj = qb[j], sb[j]
        for k in range(n_pts):
            w[_W_EL, k] += P[iU + j, k] * qj
            w[_W_WDOT, k] += P[iU + j, k] * sj
    for j in range(nt):
        xj, ej = xi[j], eta[j]
        for k in range(ns):
            w[_W_PSI, k] += P[iP + j, k] * xj
            w[_W_PSIDOT, k] += P[iP + j, k] * ej
    if per_point:
        for k in range(ns):
            e = ENV_POINT_WIND + 3 * k
            w[_W_WA0, k] = v_b[0] - (C[0, 0] * env[e] + C[0, 1] * env[e + 1] + C[0, 2] * env[e + 2])
            w[_W_WA1, k] = v_b[1] - (C[1, 0] * env[e] + C[1, 1] * env[e + 1] + C[1, 2] * env[e + 2])
            w[_W_WA2, k] = v_b[2] - (C[2, 0] * env[e] + C[2, 1] * env[e + 1] + C[2, 2] * env[e + 2])
    else:
        for k in range(ns):
            w[_W_WA0, k], w[_W_WA1, k], w[_W_WA2, k] = va0, va1, va2
    for k in range(ns):
        rx, ry, rz0 = rxs[k], rys[k], rzs[k]
        rz = rz0 + w[_W_EL, k]  # r + U q: bending moves the point along z_i
        pd = w[_W_PSIDOT, k]
        a0, a1, a2 = w[_W_WA0, k], w[_W_WA1, k], w[_W_WA2, k]
        # rows of C_i (component axes from body axes)
        vx = P[0, k] * a0 + P[1, k] * a1 + P[2, k] * a2
        vy = P[3, k] * a0 + P[4, k] * a1 + P[5, k] * a2
        vz = P[6, k] * a0 + P[7, k] * a1 + P[8, k] * a2
        wx = P[0, k] * om0 + P[1, k] * om1 + P[2, k] * om2
        wy = P[3, k] * om0 + P[4, k] * om1 + P[5, k] * om2
        wz = P[6, k] * om0 + P[7, k] * om1 + P[8, k] * om2
        # v_bar = C_i v + (C_i omega) x (r + u) + U s + (e_y x r) Psi eta, Eq. (5)
        ux = vx + wy * rz - wz * ry + pd * rz0
        uy = vy + wz * rx - wx * rz
        uz = vz + wx * ry - wy * rx + w[_W_WDOT, k] - pd * rx
        w[_W_RZ, k] = rz
        w[_W_B, k] = P[iF + 0, k] * ux + P[iF + 1, k] * uy + P[iF + 2, k] * uz  # forward component
        w[_W_AN, k] = -(P[iN + 0, k] * ux + P[iN + 1, k] * uy + P[iN + 2, k] * uz)  # flow from the lift side
        w[_W_U2, k] = ux * ux + uy * uy + uz * uz
        w[_W_ALPHA, k] = mt.twist_sign[k] * w[_W_PSI, k]
    # --- pass 2: the local angle of attack, Eqs. (14), (17), (19), (21) (libm, point by point)
    paper = mt.aero_paper
    for k in range(ns):
        alpha = np.arctan(w[_W_AN, k] / w[_W_B, k]) + w[_W_ALPHA, k]
        w[_W_ALPHA, k] = alpha
        if paper:
            w[_W_SA, k], w[_W_CA, k] = np.sin(alpha), np.cos(alpha)
    # --- pass 3: every point's force f and moment m in component axes, then its terms of Eq. (12)
    for k in range(ns):
        alpha = w[_W_ALPHA, k]
        qcw = 0.5 * rho * w[_W_U2, k] * mt.chord[k] * mt.width[k]
        CL = (beta_c * (mt.CL0[k] + mt.CLa[k] * alpha) + P[iG + 0, k] * u4 + P[iG + 1, k] * u5
              + P[iG + 2, k] * u6)
        w[_W_LIFT, k] = qcw * CL  # Eqs. (15), (17), (19), (21)
        w[_W_DRAG, k] = qcw * (mt.CD0[k] + mt.CDa[k] * alpha)
        w[_W_U2, k] = qcw * mt.chord[k] * mt.Cm[k]  # (in u2's place) the section moment about the nose-up axis
    if paper:  # Eqs. (13), (16), (18), (20) as written: force axes rotated by alpha, twist included
        for k in range(ns):
            lift, drag, sa, ca = w[_W_LIFT, k], w[_W_DRAG, k], w[_W_SA, k], w[_W_CA, k]
            w[_W_CF, k] = lift * sa - drag * ca
            w[_W_CN, k] = lift * ca + drag * sa
    else:  # lift perpendicular, drag parallel to the local in-plane inflow (b, an)
        for k in range(ns):
            lift, drag, b, an = w[_W_LIFT, k], w[_W_DRAG, k], w[_W_B, k], w[_W_AN, k]
            vp = np.sqrt(an * an + b * b)
            w[_W_CF, k] = (lift * an - drag * b) / vp  # along fwd
            w[_W_CN, k] = (lift * b + drag * an) / vp  # along nrm
    for k in range(ns):
        cf, cn, mac = w[_W_CF, k], w[_W_CN, k], w[_W_U2, k]
        fx = cf * P[iF + 0, k] + cn * P[iN + 0, k]
        fy = cf * P[iF + 1, k] + cn * P[iN + 1, k]
        fz = cf * P[iF + 2, k] + cn * P[iN + 2, k]
        mx, my, mz = mac * P[iH + 0, k], mac * P[iH + 1, k], mac * P[iH + 2, k]  # section moment
        _point_terms(w, P, k, fx, fy, fz, mx, my, mz, rxs[k], rys[k], rzs[k], w[_W_RZ, k])
    for k in range(ns, n_pts):  # engines: thrust T_j along body x, i.e. C_i [T, 0, 0] in component axes
        T = u[mt.engine_pair[k - ns]]
        _point_terms(w, P, k, T * P[0, k], T * P[3, k], T * P[6, k], zero, zero, zero, rxs[k], rys[k], rzs[k],
                     rzs[k] + w[_W_EL, k])
    # --- the sums over the points, in their order (each from zero, in registers, several
    # independent sums side by side)
    f0 = f1 = f2 = m0 = m1 = m2 = zero
    for k in range(n_pts):
        f0 += w[_W_TF0, k]
        f1 += w[_W_TF1, k]
        f2 += w[_W_TF2, k]
        m0 += w[_W_TM0, k]
        m1 += w[_W_TM1, k]
        m2 += w[_W_TM2, k]
    F[0], F[1], F[2], M[0], M[1], M[2] = f0, f1, f2, m0, m1, m2
    _weighted_sums(P, iU, nq, w, _W_FZ, zero, Q)
    _weighted_sums(P, iP, nt, w, _W_TY, zero, Th)
    # --- gravity, Eq. (22): g in body axes is the third column of C times g; in place, the
    # operations of F + m g_b, s = s0 + S1 q, M + s x g_b, Q + GQ g_b, Theta + GT g_b (the sums
    # of _matvec: from 0 + 0 x_0, left to right)
    gb0, gb1, gb2 = C[0, 2] * g, C[1, 2] * g, C[2, 2] * g
    F[0] = F[0] + mt.mass_kg * gb0
    F[1] = F[1] + mt.mass_kg * gb1
    F[2] = F[2] + mt.mass_kg * gb2
    S1 = mt.S1
    s0 = mt.s0[0] + _row_dot(S1, 0, qb)  # first moment of the deformed aircraft
    s1 = mt.s0[1] + _row_dot(S1, 1, qb)
    s2 = mt.s0[2] + _row_dot(S1, 2, qb)
    M[0] = M[0] + (s1 * gb2 - s2 * gb1)
    M[1] = M[1] + (s2 * gb0 - s0 * gb2)
    M[2] = M[2] + (s0 * gb1 - s1 * gb0)
    for j in range(nq):
        Q[j] = Q[j] + ((0.0 + 0.0 * gb0) + mt.GQ[j, 0] * gb0 + mt.GQ[j, 1] * gb1 + mt.GQ[j, 2] * gb2)
    for j in range(nt):
        Th[j] = Th[j] + ((0.0 + 0.0 * gb0) + mt.GT[j, 0] * gb0 + mt.GT[j, 1] * gb1 + mt.GT[j, 2] * gb2)
    return F, M, Q, Th


def _point_terms(w, P, k, fx, fy, fz, mx, my, mz, rx, ry, rz0, rz):
    """Point k's terms of Eq. (12) into the scratch rows of :func:`_loads` from its force f and
    moment m (component axes) at r (rz: deformed): C_i^T f, C_i^T ((r + u) x f + m), f_z and
    (r x f + m)_y with the undeformed r (Theta, Eq. 12)."""
    mcx = ry * fz - rz * fy + mx
    mcy = rz * fx - rx * fz + my
    mcz = rx * fy - ry * fx + mz
    w[_W_TF0, k] = P[0, k] * fx + P[3, k] * fy + P[6, k] * fz
    w[_W_TF1, k] = P[1, k] * fx + P[4, k] * fy + P[7, k] * fz
    w[_W_TF2, k] = P[2, k] * fx + P[5, k] * fy + P[8, k] * fz
    w[_W_TM0, k] = P[0, k] * mcx + P[3, k] * mcy + P[6, k] * mcz
    w[_W_TM1, k] = P[1, k] * mcx + P[4, k] * mcy + P[7, k] * mcz
    w[_W_TM2, k] = P[2, k] * mcx + P[5, k] * mcy + P[8, k] * mcz
    w[_W_FZ, k] = fz
    w[_W_TY, k] = rz0 * fx - rx * fz + my


def _weighted_sums(A, a0, nr, X, r, zero, out):
    """out[j] = sum over k of A[a0 + j, k] X[r, k] for j < nr, each from ``zero`` in the order of
    k, four rows side by side (independent chains overlap)."""
    n = A.shape[1]
    for j0 in range(0, nr, 4):
        j1, j2, j3 = min(j0 + 1, nr - 1), min(j0 + 2, nr - 1), min(j0 + 3, nr - 1)
        s0 = s1 = s2 = s3 = zero
        for k in range(n):
            xk = X[r, k]
            s0 += A[a0 + j0, k] * xk
            s1 += A[a0 + j1, k] * xk
            s2 += A[a0 + j2, k] * xk
            s3 += A[a0 + j3, k] * xk
        out[j0] = s0
        if j0 + 1 < nr:
            out[j1] = s1
        if j0 + 2 < nr:
            out[j2] = s2
        if j0 + 3 < nr:
            out[j3] = s3


def _row_dot(A, i, x):
    """(A @ x)[i] as :func:`_matvec` sums it (from 0 + 0 x_0, left to right), without an array."""
    m = A.shape[1]
    acc = 0.0 + 0.0 * x[0] if m else 0.0
    for j in range(m):
        acc += A[i, j] * x[j]
    return acc


def generalized_forces(pos, V, u, env, mt):
    """F, M, Q, Theta for displacements ``pos`` = x[:nV] and velocities ``V`` (the loads alone,
    for analyses and tests; the equations of motion call :func:`_loads` themselves)."""
    nb2, nt2, it, iq, ixi = mt.nb2, mt.nt2, mt.i_theta, mt.i_q, mt.i_xi
    C = euler_dcm(pos[it], pos[it + 1], pos[it + 2])
    vv, vw, vs, ve = mt.V_v, mt.V_w, mt.V_s, mt.V_eta
    return _loads(C, V[vv:vv + 3], V[vw:vw + 3], pos[iq:iq + nb2], V[vs:vs + nb2], pos[ixi:ixi + nt2],
                  V[ve:ve + nt2], u, env, mt)


def euler_rates(phi, theta, omega):
    """theta_dot = E^-1 omega for 3-2-1 Euler angles."""
    p, q, r = omega[0], omega[1], omega[2]
    sf, cf = np.sin(phi), np.cos(phi)
    return np.array([p + (q * sf + r * cf) * np.tan(theta), q * cf - r * sf, (q * sf + r * cf) / np.cos(theta)])


def _xdot(x, V, u, env, mt):
    """dx/dt of Eq. (2) for the state of Eq. (29) given its velocities V = M(q)^-1 p."""
    nb2, nt2 = mt.nb2, mt.nt2
    it, iq, ixi, ip = mt.i_theta, mt.i_q, mt.i_xi, mt.i_p
    vv, vw, vs, ve = mt.V_v, mt.V_w, mt.V_s, mt.V_eta
    qb, xi = x[iq:iq + nb2], x[ixi:ixi + nt2]
    v_b, omega_b = V[vv:vv + 3], V[vw:vw + 3]
    sb, eta = V[vs:vs + nb2], V[ve:ve + nt2]
    phi, theta, psi = x[it], x[it + 1], x[it + 2]
    sf, cf, ct = np.sin(phi), np.cos(phi), np.cos(theta)  # once, for C and theta_dot
    C = _dcm(cf, sf, ct, np.sin(theta), np.cos(psi), np.sin(psi))
    F, M, Q, Th = _loads(C, v_b, omega_b, qb, sb, xi, eta, u, env, mt)
    g = kinetic_gradient(qb, V, mt)
    out = np.empty(x.shape[0], F.dtype)  # complex when any argument is (the loads are)
    v0, v1, v2 = v_b[0], v_b[1], v_b[2]
    w0, w1, w2 = omega_b[0], omega_b[1], omega_b[2]
    for i in range(3):  # R_dot = C^T v
        out[mt.i_R + i] = C[0, i] * v0 + C[1, i] * v1 + C[2, i] * v2
    out[it] = w0 + (w1 * sf + w2 * cf) * np.tan(theta)  # theta_dot = E^-1 omega
    out[it + 1] = w1 * cf - w2 * sf
    out[it + 2] = (w1 * sf + w2 * cf) / ct
    for i in range(nb2):  # q_dot = s, xi_dot = eta
        out[iq + i] = sb[i]
    for i in range(nt2):
        out[ixi + i] = eta[i]
    pv0, pv1, pv2 = x[ip + vv], x[ip + vv + 1], x[ip + vv + 2]
    pw0, pw1, pw2 = x[ip + vw], x[ip + vw + 1], x[ip + vw + 2]
    # p_v_dot = -omega x p_v + F;  rho_omega_dot = -v x p_v - omega x rho_omega + M (Eq. 2)
    out[ip + vv] = -(w1 * pv2 - w2 * pv1) + F[0]
    out[ip + vv + 1] = -(w2 * pv0 - w0 * pv2) + F[1]
    out[ip + vv + 2] = -(w0 * pv1 - w1 * pv0) + F[2]
    out[ip + vw] = -(v1 * pv2 - v2 * pv1) - (w1 * pw2 - w2 * pw1) + M[0]
    out[ip + vw + 1] = -(v2 * pv0 - v0 * pv2) - (w2 * pw0 - w0 * pw2) + M[1]
    out[ip + vw + 2] = -(v0 * pv1 - v1 * pv0) - (w0 * pw1 - w1 * pw0) + M[2]
    for i in range(nb2):  # p_q_dot = dT/dq - K q - D s + Q
        acc = g[i] + Q[i]
        for j in range(nb2):
            acc -= mt.K_b[i, j] * qb[j] + mt.D_b[i, j] * sb[j]
        out[ip + vs + i] = acc
    for i in range(nt2):  # rho_xi_dot = -K xi - D eta + Theta
        acc = Th[i]
        for j in range(nt2):
            acc -= mt.K_t[i, j] * xi[j] + mt.D_t[i, j] * eta[j]
        out[ip + ve + i] = acc
    return out


def rhs(t, x, u, env, mt):
    """dx/dt of Eq. (2) for the state of Eq. (29): V = M(q)^-1 p (Eq. 10), then the loads."""
    iq, ip = mt.i_q, mt.i_p
    V = mass_solve(mass_factor(x[iq:iq + mt.nb2], mt), x[ip:], mt)  # Eq. (10)
    return _xdot(x, V, u, env, mt)


def velocities(x, mt):
    """V = M(q)^-1 p, Eq. (10)."""
    iq, ip = mt.i_q, mt.i_p
    return mass_solve(mass_factor(x[iq:iq + mt.nb2], mt), x[ip:], mt)


def momenta(pos, V, mt):
    """p = M(q) V, Eq. (10)."""
    return mass_matrix(pos[mt.i_q:mt.i_q + mt.nb2], mt) @ V


# ---------------------------------------------------------------- reduced models
def rhs_quasi_rigid(t, y, u, env, mt):
    """Quasi-rigid aircraft, Eqs. (30)-(31): y = [R, theta, v, omega].

    The complete model with elastic displacements and velocities set to
    zero; momenta are eliminated with the rigid mass matrix (q = 0).
    """
    nb2, nt2 = mt.nb2, mt.nt2
    zq, zt = np.zeros(nb2) * y[0], np.zeros(nt2) * y[0]  # q = s = 0, xi = eta = 0
    C = euler_dcm(y[3], y[4], y[5])  # y = [R (3), theta (3), v (3), omega (3)], layout.QR_*
    v_b, omega_b = y[6:9], y[9:12]
    F, M, Q, Th = _loads(C, v_b, omega_b, zq, zq, zt, zt, u, env, mt)
    pr = mt.M_rigid @ y[6:12]
    p_v, rho_w = pr[0:3], pr[3:6]
    pdot = np.concatenate((-_cross(omega_b, p_v) + F, -_cross(v_b, p_v) - _cross(omega_b, rho_w) + M))
    return np.concatenate((C.T @ v_b, euler_rates(y[3], y[4], omega_b), np.linalg.solve(mt.M_rigid, pdot)))


def rhs_restrained(t, z, rigid, u, env, mt):
    """Restrained aircraft, Eqs. (34)-(36): z = [q_r, q_l, xi_r, xi_l, s_r, s_l, eta_r, eta_l].

    The body axes are held at ``rigid`` = [R, theta, v, omega] (the
    quasi-rigid trim, omega = 0); with omega = 0, dT/dq vanishes and the
    elastic mass block M_ee is constant (Eq. 35).
    """
    nV, nb2 = mt.nV, mt.nb2
    ne = nV - 6  # z = [q (nb2), xi (nt2), s (nb2), eta (nt2)] (layout.Z_*); rigid = [R, theta, v, omega]
    V = np.concatenate((rigid[6:12], z[ne:]))  # the order of Eq. (6): v, omega, s, eta
    C = euler_dcm(rigid[3], rigid[4], rigid[5])
    qb, xi = z[0:nb2], z[nb2:ne]
    sb, eta = z[ne:ne + nb2], z[ne + nb2:]
    F, M, Q, Th = _loads(C, V[mt.V_v:mt.V_v + 3], V[mt.V_w:mt.V_w + 3], qb, sb, xi, eta, u, env, mt)
    Mq = mass_matrix(qb, mt)
    pe_dot = np.concatenate((kinetic_gradient(qb, V, mt) - mt.K_b @ qb - mt.D_b @ sb + Q,
                             -mt.K_t @ xi - mt.D_t @ eta + Th))
    # p_e = M_e0 V_rigid + M_ee V_e with V_rigid held constant, so M_ee V_e_dot = p_e_dot
    return np.concatenate((z[ne:], np.linalg.solve(Mq[mt.V_s:, mt.V_s:], pe_dot)))


def _mass_rate_times_velocity(qb, V, mt):
    """M_dot V with M_dot = sum_j (dM/dq_j) s_j (Eq. 10 differentiated): dM/dq_j is nonzero only in
    the omega rows and columns, dR/dt = s_j (Rq1_j + q_k Rq2_jk), so M_dot V = dR/dt^T omega on
    every entry plus, on the omega rows, dR/dt V less its omega-omega block counted twice."""
    nq, nV, w0 = mt.nb2, mt.nV, mt.V_w
    m = 3 * nV
    sb = V[mt.V_s:mt.V_s + nq]
    zero = 0.0 * (np.sum(qb) + V[0])  # complex when q or V is
    # dR_j = Rq1_j + q_k Rq2_jk (k in order), then dR/dt = s_j dR_j (j in order, from zero): each
    # entry's sums as one entry at a time would make them, the loops over the entries innermost
    dR = np.full((nq, m), zero)
    for j in range(nq):
        for i in range(m):
            dR[j, i] = mt.Rq1[j, i]
        for k in range(nq):
            qk, row = qb[k], j * nq + k
            for i in range(m):
                dR[j, i] += qk * mt.Rq2[row, i]
    dRdt = np.full(m, zero)
    for j in range(nq):
        sj = sb[j]
        for i in range(m):
            dRdt[i] += sj * dR[j, i]
    out = np.full(nV, zero)
    for c in range(nV):  # the omega columns: dRdt^T omega
        out[c] = dRdt[c] * V[w0] + dRdt[nV + c] * V[w0 + 1] + dRdt[2 * nV + c] * V[w0 + 2]
    for r in range(3):  # the omega rows, block (omega, omega) once
        acc = 0.0 * V[0]
        for c in range(nV):
            if not w0 <= c < w0 + 3:
                acc += dRdt[r * nV + c] * V[c]
        out[w0 + r] += acc
    return out


def accelerations(x, xdot, mt):
    """V_dot = M^-1 (p_dot - M_dot V) with M_dot = sum_j (dM/dq_j) s_j (from Eq. 10)."""
    iq, ip = mt.i_q, mt.i_p
    qb = x[iq:iq + mt.nb2]
    fac = mass_factor(qb, mt)
    V = mass_solve(fac, x[ip:], mt)
    return mass_solve(fac, xdot[ip:] - _mass_rate_times_velocity(qb, V, mt), mt)


def rk4_trajectory(t, x, u, env, mt, h, n):
    """``n`` classical Runge-Kutta steps of size ``h`` with constant u and env.

    Returns the (n, len(x)) states after each step.  In the compiled
    namespace the whole sub-stepping loop is one call, so the aircraft
    tensors cross the Python/numba boundary once per sensor period instead
    of four times per physics step.  (:func:`rk4_steps` with the velocities of
    ``x``: the same numbers.)
    """
    out = np.empty((n, x.shape[0]))
    V_rows = np.empty((n, mt.nV))
    rk4_steps(t, x, velocities(x, mt), u, env, mt, h, n, out, V_rows, out[0], False)
    return out


def rk4_steps(t, x, V0, u, env, mt, h, n, traj, V_rows, xdot0, xdot0_known):
    """:func:`rk4_trajectory`'s steps from ``x`` whose velocities ``V0`` = M(q)^-1 p are known
    (the first stage of a step is ``_xdot(x, V)``, what :func:`rhs` computes after its solve):
    ``traj[i]`` the state after step i, ``V_rows[i]`` its velocities for i < n - 1 (the solve of
    the next step's first stage; the last row's is the caller's, e.g. the auxiliary stage's).
    ``xdot0_known``: ``xdot0`` is dx/dt at ``x`` with these u and env, the first stage itself
    (e.g. the auxiliary stage's x_dot when the inputs did not change)."""
    m = x.shape[0]
    xs = np.empty(m)
    x = x * 1.0
    V = V0
    for i in range(n):
        k1 = xdot0 if i == 0 and xdot0_known else _xdot(x, V, u, env, mt)
        for j in range(m):
            xs[j] = x[j] + 0.5 * h * k1[j]
        k2 = rhs(t + 0.5 * h, xs, u, env, mt)
        for j in range(m):
            xs[j] = x[j] + 0.5 * h * k2[j]
        k3 = rhs(t + 0.5 * h, xs, u, env, mt)
        for j in range(m):
            xs[j] = x[j] + h * k3[j]
        k4 = rhs(t + h, xs, u, env, mt)
        for j in range(m):
            x[j] = x[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        t = t + h
        traj[i] = x
        if i < n - 1:
            V = velocities(x, mt)
            V_rows[i] = V


def motion(t, x, u, env, mt):
    """(x_dot, V, V_dot) at one state, what the sensors need, in one call with one factorization
    of M(q): V = M^-1 p, x_dot of Eq. (2), V_dot = M^-1 (p_dot - M_dot V)."""
    iq, ip = mt.i_q, mt.i_p
    qb = x[iq:iq + mt.nb2]
    fac = mass_factor(qb, mt)
    V = mass_solve(fac, x[ip:], mt)
    xdot = _xdot(x, V, u, env, mt)
    return xdot, V, mass_solve(fac, xdot[ip:] - _mass_rate_times_velocity(qb, V, mt), mt)


def auxiliary(t, x, u, env, mt):
    """The derived quantities of one state every consumer of the plant reads, in one call:
    (x_dot, V, V_dot) of :func:`motion` (one factorization of M(q)), the NED -> body matrix C and
    the velocity of the body origin relative to the air in body axes, v - C w_origin, with the
    wind at the body origin ``env[ENV_WIND:ENV_WIND + 3]``."""
    xdot, V, V_dot = motion(t, x, u, env, mt)
    it, vv = mt.i_theta, mt.V_v
    C = euler_dcm(x[it], x[it + 1], x[it + 2])
    w0, w1, w2 = env[ENV_WIND], env[ENV_WIND + 1], env[ENV_WIND + 2]
    air_b = np.empty(3)
    for i in range(3):
        air_b[i] = V[vv + i] - (C[i, 0] * w0 + C[i, 1] * w1 + C[i, 2] * w2)
    return xdot, V, V_dot, C, air_b


def velocities_rows(rows, mt):
    """V = M(q)^-1 p, Eq. (10), of every row of ``rows`` (n, n_state) -> (n, nV)."""
    out = np.empty((rows.shape[0], mt.nV))
    for i in range(rows.shape[0]):
        out[i] = velocities(rows[i], mt)
    return out


def rk4_trajectory_velocities(t, x, u, env, mt, h, n, n_rows):
    """:func:`rk4_trajectory` and the velocities V of its last ``n_rows``
    states (:func:`velocities_rows`), in one call: (traj (n, len(x)),
    V (n_rows, nV)).  The same numbers as the separate calls; the plant's
    sensor period crosses into compiled code once for both."""
    traj = rk4_trajectory(t, x, u, env, mt, h, n)
    return traj, velocities_rows(traj[n - n_rows:], mt)


def aero_points_ned(x, mt):
    """Positions [m, NED] of the aerodynamic points (the quarter chord of every
    strip, in the kernel's order), (n_strips, 3): R + C^T C_i^T (r + U q e_z),
    the deformed position of Eq. (5) (the torsion turns the section about its
    elastic axis and moves the quarter chord by a negligible xi x_ac; left out).
    Plain numpy, outside the compiled kernel (the plant calls it once per
    sensor period to evaluate the wind at every point)."""
    ns, nb2 = mt.n_strips, mt.nb2
    pos = np.asarray(x, dtype=float)
    key = id(mt)
    cached = _POINT_GEOMETRY.get(key)
    if cached is None or cached[0] is not mt:
        # body-axes position: C_i^T r = rx Cx + ry Cy + rz Cz (rows of C_i); bending adds (U q) Cz
        r0 = mt.rx[:ns, None] * mt.Cx[:ns] + mt.ry[:ns, None] * mt.Cy[:ns] + mt.rz[:ns, None] * mt.Cz[:ns]
        cached = _POINT_GEOMETRY[key] = (mt, r0, np.ascontiguousarray(mt.Ub[:ns]), np.ascontiguousarray(mt.Cz[:ns]))
    _, r0, Ub, Cz = cached
    iq, it, iR = mt.i_q, mt.i_theta, mt.i_R
    r_b = r0 + (Ub @ pos[iq:iq + nb2])[:, None] * Cz if nb2 else r0
    C = euler_dcm(pos[it], pos[it + 1], pos[it + 2])
    return pos[iR:iR + 3][None, :] + r_b @ C


_POINT_GEOMETRY: dict = {}  # id(mt) -> (mt, undeformed body-axes positions, U, third rows of C_i)


_COMPILED = None
"""The namespace :func:`compiled` returns, built on its first call.  A process-wide memo, and safe
as one: it holds only compiled functions (no state, nothing a caller can change that another would
see: the functions take every input as an argument), it is set once and never replaced, and
building it twice would only compile twice.  It is a memo so that every caller shares numba's
in-memory dispatchers instead of each loading the on-disk cache again (~0.5 s)."""
_KERNEL_FUNCTIONS = ("point_rows", "euler_dcm", "_dcm", "_cross", "_matvec", "_row_dot", "_point_terms", "_weighted_sums", "_solve_spd", "_omega_rows_flat", "_omega_rows",
                     "_omega_rows_gradient", "mass_matrix", "mass_factor", "mass_solve", "kinetic_gradient", "_loads",
                     "euler_rates", "generalized_forces", "_xdot", "rhs", "velocities", "rhs_quasi_rigid",
                     "rhs_restrained", "_mass_rate_times_velocity", "accelerations", "rk4_trajectory", "rk4_steps", "motion",
                     "auxiliary",
                     "velocities_rows", "rk4_trajectory_velocities")


def compiled():
    """The same kernel functions compiled by numba (cached on disk), one namespace per process
    (:data:`_COMPILED`).

    Each function is re-bound to a namespace in which its callees are the
    compiled versions (same code objects, no second copy of the physics).
    Returns a namespace with attributes ``rhs``, ``generalized_forces``,
    ``velocities``, ...; the first call of each compiles (or loads the cache).
    """
    global _COMPILED
    if _COMPILED is None:
        _COMPILED = njit_functions(_KERNEL_FUNCTIONS, dict(globals()), __name__)
    return _COMPILED


def njit_functions(names, ns: dict, module: str, options: dict | None = None):
    """numba-compile the functions ``names`` of namespace ``ns`` (a copy of their module's
    globals, with any compiled callees put in by the caller) so that they call each other
    compiled; the pure-Python originals stay as they are.  ``options``: extra ``numba.njit``
    options by function name (e.g. ``inline="always"``).  Returns them as attributes."""
    import types

    import numba

    out = types.SimpleNamespace()
    for name in names:
        f = ns[name]
        clone = types.FunctionType(f.__code__, ns, name, f.__defaults__, f.__closure__)
        clone.__module__ = module
        clone.__qualname__ = name
        ns[name] = numba.njit(cache=True, **(options or {}).get(name, {}))(clone)
        setattr(out, name, ns[name])
    return out
