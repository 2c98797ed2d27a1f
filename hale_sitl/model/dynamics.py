"""Equations of motion of the complete model, Eq. (2), as one pure kernel.

``rhs(t, x, u, env, mt)`` returns dx/dt for the state of Eq. (29).  It is
written in plain numpy that numba can compile unchanged (:func:`compiled`),
and it avoids ``abs``, comparisons and ``arctan2`` on state-dependent values
so the same source also runs on complex arrays (complex-step derivatives in
the tests).  There is one implementation of the physics; the compiled one is
the same function.

``env`` is a float array ``[rho, speed_of_sound, g, wind_N, wind_E, wind_D]``
(SI; :mod:`hale_sitl.environment` builds it).  ``mt`` is the aircraft's
:class:`~hale_sitl.model.tensors.ModelTensors`.

Modelling choices where the paper is silent or approximate (documented in
docs/model.md):

* the aerodynamic point of every strip is its quarter chord, and the local
  angle of attack is taken from the velocity of that point (Eq. 14), so the
  torsion rate enters alpha through the chordwise offset of the quarter chord
  from the elastic axis (a damping term);
* the angle of attack is arctan(v_n / v_f) exactly (not the small-angle form)
  and lift and drag are perpendicular / parallel to the local in-plane
  relative velocity; the twist rotates the coefficients, not the force axes;
* the compressibility factor 1/sqrt(1 - Mach^2) multiplies C_L0 and C_Lalpha,
  with Mach the airspeed of the body origin over the speed of sound;
* wind is uniform: strips see the body-axes air velocity v - C w_NED.
"""

from __future__ import annotations

import numpy as np

ENV_RHO, ENV_A, ENV_G = 0, 1, 2  # env[3:6] is the wind in NED [m/s]


def euler_dcm(phi, theta, psi):
    """C: NED -> body for 3-2-1 Euler angles (vector_b = C vector_ned)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    return np.array([
        [ct * cp, ct * sp, -st],
        [sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct],
        [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct],
    ])


def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def mass_matrix(qb, mt):
    """M(q) of Eq. (7) from its exact quadratic expansion in the bending coordinates."""
    nV = mt.nV
    qq = np.outer(qb, qb).ravel()
    return mt.M0 + ((qb @ mt.M1) + 0.5 * (qq @ mt.M2)).reshape(nV, nV)


def kinetic_gradient(qb, V, mt):
    """dT/dq_i at constant V, Eq. (11), as 1/2 V^T (dM/dq) V."""
    nq = mt.nb2
    W = np.outer(V, V).ravel()
    first = mt.M1 @ W
    second = (mt.M2 @ W).reshape(nq, nq) @ qb
    return 0.5 * (first + second)


def _loads(C, v_b, omega_b, qb, sb, xi, eta, u, env, mt):
    """Resultants F, M (body) and generalized forces Q, Theta (Eq. 12).

    Aerodynamics (Eqs. 13-21), gravity (Eq. 22) and the eight engines.
    """
    ns = mt.n_strips
    rho, a_sound, g = env[ENV_RHO], env[ENV_A], env[ENV_G]
    v_air = v_b - C @ env[3:6]
    # --- velocities of the loaded points, Eq. (5), component axes
    Cx, Cy, Cz = mt.Cx[:ns], mt.Cy[:ns], mt.Cz[:ns]
    rx, ry, rz0 = mt.rx[:ns], mt.ry[:ns], mt.rz[:ns]
    rz = rz0 + mt.Ub[:ns] @ qb
    vx, vy, vz = Cx @ v_air, Cy @ v_air, Cz @ v_air
    wx, wy, wz = Cx @ omega_b, Cy @ omega_b, Cz @ omega_b
    wdot = mt.Ub[:ns] @ sb  # bending velocity along z_i
    psi = mt.Pt[:ns] @ xi
    psidot = mt.Pt[:ns] @ eta
    ux = vx + wy * rz - wz * ry + psidot * rz0
    uy = vy + wz * rx - wx * rz
    uz = vz + wx * ry - wy * rx + wdot - psidot * rx
    fwd, nrm = mt.fwd, mt.nrm
    b = fwd[:, 0] * ux + fwd[:, 1] * uy + fwd[:, 2] * uz  # forward component
    an = -(nrm[:, 0] * ux + nrm[:, 1] * uy + nrm[:, 2] * uz)  # flow from the lift side
    alpha = np.arctan(an / b) + mt.twist_sign * psi  # Eqs. (14), (17), (19), (21)
    speed2 = ux * ux + uy * uy + uz * uz
    qdyn = 0.5 * rho * speed2
    airspeed2 = v_air @ v_air
    beta_c = 1.0 / np.sqrt(1.0 - airspeed2 / (a_sound * a_sound))  # compressibility
    CL = beta_c * (mt.CL0 + mt.CLa * alpha) + mt.G_ctrl @ u[4:7]
    CD = mt.CD0 + mt.CDa * alpha
    lift = qdyn * mt.chord * CL * mt.width
    drag = qdyn * mt.chord * CD * mt.width
    vp = np.sqrt(an * an + b * b)
    cf = (lift * an - drag * b) / vp  # force along fwd
    cn = (lift * b + drag * an) / vp  # force along nrm
    fx = cf * fwd[:, 0] + cn * nrm[:, 0]
    fy = cf * fwd[:, 1] + cn * nrm[:, 1]
    fz = cf * fwd[:, 2] + cn * nrm[:, 2]
    mac = qdyn * mt.chord * mt.chord * mt.Cm * mt.width
    mx, my, mz = mac * mt.hinge[:, 0], mac * mt.hinge[:, 1], mac * mt.hinge[:, 2]
    # --- engines: thrust along body x, Eq. (43)
    Ce_x = mt.Cx[ns:, 0]
    Ce_y = mt.Cy[ns:, 0]
    Ce_z = mt.Cz[ns:, 0]
    T = u[mt.engine_pair]
    ex, ey, ez = T * Ce_x, T * Ce_y, T * Ce_z
    erx, ery, erz0 = mt.rx[ns:], mt.ry[ns:], mt.rz[ns:]
    erz = erz0 + mt.Ub[ns:] @ qb
    # --- resultants, Eq. (12): sum over points of C_i^T f and C_i^T (r + u) x f
    F = Cx.T @ fx + Cy.T @ fy + Cz.T @ fz
    F = F + mt.Cx[ns:].T @ ex + mt.Cy[ns:].T @ ey + mt.Cz[ns:].T @ ez
    Mcx = ry * fz - rz * fy + mx
    Mcy = rz * fx - rx * fz + my
    Mcz = rx * fy - ry * fx + mz
    M = Cx.T @ Mcx + Cy.T @ Mcy + Cz.T @ Mcz
    Mex = ery * ez - erz * ey
    Mey = erz * ex - erx * ez
    Mez = erx * ey - ery * ex
    M = M + mt.Cx[ns:].T @ Mex + mt.Cy[ns:].T @ Mey + mt.Cz[ns:].T @ Mez
    Q = mt.Ub[:ns].T @ fz + mt.Ub[ns:].T @ ez
    # Theta uses the undeformed r~ (Eq. 12) plus the section moment
    Th = mt.Pt[:ns].T @ (rz0 * fx - rx * fz + my) + mt.Pt[ns:].T @ (erz0 * ex - erx * ez)
    # --- gravity, Eq. (22)
    g_b = C[:, 2] * g
    F = F + mt.mass_kg * g_b
    s = mt.s0 + mt.S1 @ qb
    M = M + _cross(s, g_b)
    Q = Q + mt.GQ @ g_b
    Th = Th + mt.GT @ g_b
    return F, M, Q, Th


def generalized_forces(pos, V, u, env, mt):
    """F, M, Q, Theta for displacements ``pos`` = x[:nV] and velocities ``V``."""
    nb2 = mt.nb2
    C = euler_dcm(pos[3], pos[4], pos[5])
    qb = pos[6:6 + nb2]
    xi = pos[6 + nb2:]
    return _loads(C, V[0:3], V[3:6], qb, V[6:6 + nb2], xi, V[6 + nb2:], u, env, mt)


def euler_rates(phi, theta, omega):
    """theta_dot = E^-1 omega for 3-2-1 Euler angles."""
    p, q, r = omega[0], omega[1], omega[2]
    sf, cf = np.sin(phi), np.cos(phi)
    return np.array([p + (q * sf + r * cf) * np.tan(theta), q * cf - r * sf, (q * sf + r * cf) / np.cos(theta)])


def rhs(t, x, u, env, mt):
    """dx/dt of Eq. (2) for the state of Eq. (29)."""
    nV, nb2 = mt.nV, mt.nb2
    pos = x[:nV]
    p = x[nV:]
    qb = pos[6:6 + nb2]
    xi = pos[6 + nb2:]
    V = np.linalg.solve(mass_matrix(qb, mt), p)  # Eq. (10)
    v_b, omega_b = V[0:3], V[3:6]
    sb, eta = V[6:6 + nb2], V[6 + nb2:]
    C = euler_dcm(pos[3], pos[4], pos[5])
    F, M, Q, Th = _loads(C, v_b, omega_b, qb, sb, xi, eta, u, env, mt)
    p_v, rho_w = p[0:3], p[3:6]
    return np.concatenate((
        C.T @ v_b,  # R_dot = C^T v
        euler_rates(pos[3], pos[4], omega_b),  # theta_dot = E^-1 omega
        V[6:],  # q_dot = s, xi_dot = eta
        -_cross(omega_b, p_v) + F,
        -_cross(v_b, p_v) - _cross(omega_b, rho_w) + M,
        kinetic_gradient(qb, V, mt) - mt.K_b @ qb - mt.D_b @ sb + Q,
        -mt.K_t @ xi - mt.D_t @ eta + Th,
    ))


def velocities(x, mt):
    """V = M(q)^-1 p, Eq. (10)."""
    nV = mt.nV
    return np.linalg.solve(mass_matrix(x[6:6 + mt.nb2], mt), x[nV:])


def momenta(pos, V, mt):
    """p = M(q) V, Eq. (10)."""
    return mass_matrix(pos[6:6 + mt.nb2], mt) @ V


# ---------------------------------------------------------------- reduced models
def rhs_quasi_rigid(t, y, u, env, mt):
    """Quasi-rigid aircraft, Eqs. (30)-(31): y = [R, theta, v, omega].

    The complete model with elastic displacements and velocities set to
    zero; momenta are eliminated with the rigid mass matrix (q = 0).
    """
    nV, nb2 = mt.nV, mt.nb2
    pos = np.concatenate((y[0:6], np.zeros(nV - 6) * y[0]))
    V = np.concatenate((y[6:12], np.zeros(nV - 6) * y[0]))
    C = euler_dcm(y[3], y[4], y[5])
    v_b, omega_b = y[6:9], y[9:12]
    F, M, Q, Th = _loads(C, v_b, omega_b, pos[6:6 + nb2], V[6:6 + nb2], pos[6 + nb2:], V[6 + nb2:], u, env, mt)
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
    ne = nV - 6
    pos = np.concatenate((rigid[0:6], z[0:ne]))
    V = np.concatenate((rigid[6:12], z[ne:]))
    C = euler_dcm(pos[3], pos[4], pos[5])
    qb, xi = z[0:nb2], z[nb2:ne]
    sb, eta = z[ne:ne + nb2], z[ne + nb2:]
    F, M, Q, Th = _loads(C, V[0:3], V[3:6], qb, sb, xi, eta, u, env, mt)
    Mq = mass_matrix(qb, mt)
    pe_dot = np.concatenate((kinetic_gradient(qb, V, mt) - mt.K_b @ qb - mt.D_b @ sb + Q,
                             -mt.K_t @ xi - mt.D_t @ eta + Th))
    # p_e = M_e0 V_rigid + M_ee V_e with V_rigid held constant, so M_ee V_e_dot = p_e_dot
    return np.concatenate((z[ne:], np.linalg.solve(Mq[6:, 6:], pe_dot)))


def accelerations(x, xdot, mt):
    """V_dot = M^-1 (p_dot - M_dot V) with M_dot = sum_j (dM/dq_j) s_j (from Eq. 10)."""
    nV, nq = mt.nV, mt.nb2
    qb = x[6:6 + nq]
    V = velocities(x, mt)
    sb = V[6:6 + nq]
    dM = (sb @ mt.M1 + ((np.outer(sb, qb).ravel()) @ mt.M2)).reshape(nV, nV)
    return np.linalg.solve(mass_matrix(qb, mt), xdot[nV:] - dM @ V)


_COMPILED = None
_KERNEL_FUNCTIONS = ("euler_dcm", "_cross", "mass_matrix", "kinetic_gradient", "_loads", "euler_rates",
                     "generalized_forces", "rhs", "velocities", "rhs_quasi_rigid", "rhs_restrained", "accelerations")


def compiled():
    """The same kernel functions compiled by numba (cached on disk).

    Each function is re-bound to a namespace in which its callees are the
    compiled versions (same code objects, no second copy of the physics).
    Returns a namespace with attributes ``rhs``, ``generalized_forces``,
    ``velocities``, ...; the first call of each compiles (or loads the cache).
    """
    global _COMPILED
    if _COMPILED is None:
        import types

        import numba

        ns = dict(globals())
        out = types.SimpleNamespace()
        for name in _KERNEL_FUNCTIONS:
            f = globals()[name]
            clone = types.FunctionType(f.__code__, ns, name, f.__defaults__, f.__closure__)
            clone.__module__ = __name__
            clone.__qualname__ = name
            ns[name] = numba.njit(cache=True)(clone)
            setattr(out, name, ns[name])
        _COMPILED = out
    return _COMPILED
