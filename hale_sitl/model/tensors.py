"""Turn an :class:`Aircraft` into the constant arrays the equations of motion use.

Everything here is computed once per aircraft and mode count:

* modal stiffness K_i = int EI U''^T U'' dy and torsion stiffness
  K_i(torsion) = int GJ Psi'^T Psi' dy (Eq. 46), block-diagonal over r, l;
* the mass model as point masses (exact to second mass moments, see
  :func:`mass_points`) and from it the mass matrix of Eq. (7) as an exact
  quadratic polynomial in the bending coordinates, M(q) = M0 + q_j M1_j +
  1/2 q_j q_k M2_jk with M1_j = dM/dq_j at q = 0 and M2_jk = d2M/dq_j dq_k
  (Eqs. 7-9 depend on q only through U_i q_i);
* gravity, Eq. (22), as constant matrices acting on g in body axes;
* aerodynamic strips (quarter-chord points, Eqs. 13-21) and engines (Eq. 12).

The result, :class:`ModelTensors`, is a NamedTuple of arrays so that the
right-hand side can run either as plain numpy or compiled by numba from the
same source.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .aircraft import Aircraft, AircraftError
from .dynamics import point_rows
from .layout import StateLayout
from .shapes import ModeShapes

RIGHT, LEFT, BODY = 0, 1, 2

# The left half-wing's torsion coordinates are nose-up positive, so that a
# mirror-symmetric state has equal right and left coordinates (as Table 1
# reports them): psi_ly = -Psi(y) xi_l, since y_l points left and a positive
# rotation about y_l is nose-down (Eq. 17 has alpha_l = ... - psi_ly).
LEFT_TORSION_SIGN = -1.0


class ModelTensors(NamedTuple):
    # sizes and block bounds of V = [v, omega, s (2nb), eta (2nt)] (layout.py)
    nb2: int
    nt2: int
    nV: int
    # structure
    K_b: np.ndarray  # (2nb, 2nb) [N/m]
    K_t: np.ndarray  # (2nt, 2nt) [N m/rad]
    D_b: np.ndarray
    D_t: np.ndarray
    # mass matrix polynomial (Eq. 7).  M(q) differs from M0 only in the rows
    # and columns of omega (Eq. 5: q enters v_bar only through (r + U q)~ C_i omega),
    # so only the omega rows R(q) = M[3:6, :] are stored as a polynomial:
    # R(q) = M0[3:6] + q_j Rq1_j + 1/2 q_j q_k Rq2_jk
    M0: np.ndarray  # (nV, nV)
    Rq1: np.ndarray  # (2nb, 3*nV)
    Rq2: np.ndarray  # (2nb*2nb, 3*nV): d2R/dq_j dq_k
    # gravity (Eq. 22): F_g = m g_b, M_g = (s0 + S1 q) x g_b, Q_g = GQ g_b, Theta_g = GT g_b
    mass_kg: float
    s0: np.ndarray  # (3,)
    S1: np.ndarray  # (3, 2nb)
    GQ: np.ndarray  # (2nb, 3)
    GT: np.ndarray  # (2nt, 3)
    # loaded points: aerodynamic strips then engines; rows of C_i, positions in component axes
    Cx: np.ndarray  # (N, 3) first row of C_i for each point
    Cy: np.ndarray
    Cz: np.ndarray
    rx: np.ndarray  # (N,)
    ry: np.ndarray
    rz: np.ndarray
    Ub: np.ndarray  # (N, 2nb) bending shape at the point (zero off its wing; the torsion shape is in PT)
    # aerodynamic strips (the first n_strips points; their axes fwd, nrm, hinge and control
    # derivatives G_ctrl are rows of PT)
    n_strips: int
    width: np.ndarray  # strip width [m]
    chord: np.ndarray
    twist_sign: np.ndarray  # +1 where nose-up twist is +psi_y, -1 on the left wing, 0 on tails
    CL0: np.ndarray
    CLa: np.ndarray
    CD0: np.ndarray
    CDa: np.ndarray
    Cm: np.ndarray
    # engines (the remaining points)
    engine_pair: np.ndarray  # (N_e,) int index into u
    # rigid-body blocks for the quasi-rigid model
    M_rigid: np.ndarray  # (6, 6) M0 rigid block (Eq. 30, q = 0)
    # named offsets of the blocks of x (Eq. 29) and V (Eq. 6), from layout.py, for the kernel:
    # x[i_theta:i_theta + 3], x[i_q:i_q + nb2] (q_r, q_l), x[i_xi:i_xi + nt2] (xi_r, xi_l), x[i_p:] (momenta);
    # V[V_v:V_v + 3], V[V_w:V_w + 3], V[V_s:V_s + nb2], V[V_eta:V_eta + nt2]
    i_R: int
    i_theta: int
    i_q: int
    i_xi: int
    i_p: int
    V_v: int
    V_w: int
    V_s: int
    V_eta: int
    # the mass matrix split for the kernel's solve (dynamics.mass_factor): i_c are the velocities other
    # than omega, whose block A = M0[i_c][:, i_c] does not depend on q; A = Lc diag(dc) Lc^T
    i_c: np.ndarray  # (nV - 3,) int
    Lc: np.ndarray  # (nV - 3, nV - 3) unit lower triangular
    dc: np.ndarray  # (nV - 3,)
    dc_inv: np.ndarray  # 1 / dc
    M0w: np.ndarray  # (3 nV,) M0[omega, :] flattened: R(q) at q = 0
    # strip force axes: 0 "present" (the local inflow), 1 "paper" (rotated by alpha with the twist, Eq. 13)
    aero_paper: int
    # the sums of dynamics.kinetic_gradient: Rq2 row j 2nb + k for every j <= k (in that order), then Rq1 row j
    kg_rows: np.ndarray  # (2nb (2nb + 1) / 2 + 2nb,) int
    # the loaded points' arrays transposed (quantity first, point last, contiguous) for the loops of
    # dynamics._loads that run over the points innermost, in one array (each field is one more
    # argument of every kernel call, measurably slower), at the rows of dynamics.point_rows (the one
    # place that knows their order): rows 3 a + b: C_i[a, b]; then Ub.T (2nb rows), Pt.T (2nt), fwd.T,
    # nrm.T, hinge.T, G_ctrl.T (3 rows each, zero for the engines): Pt the
    # torsion shape at the point, fwd the chordwise forward unit vector (component axes), nrm the
    # zero-incidence lift direction, hinge = fwd x nrm the nose-up axis, G_ctrl the lift-coefficient
    # increment per (dhat_a, dhat_e, dhat_r).  (The kernel's argument is the whole tuple on every
    # call: each array field costs ~0.07 us an rhs, measured, so the kernel's arrays are each once.)
    PT: np.ndarray  # (9 + 2nb + 2nt + 12, N)


# ------------------------------------------------------------ quadrature
def _span_quadrature(y_stations: np.ndarray, per_interval: int = 8):
    """Composite Gauss-Legendre nodes/weights over the station intervals."""
    g, w = np.polynomial.legendre.leggauss(per_interval)
    ys, ws = [], []
    for a, b in zip(y_stations[:-1], y_stations[1:]):
        ys.append(0.5 * (b - a) * g + 0.5 * (a + b))
        ws.append(0.5 * (b - a) * w)
    return np.concatenate(ys), np.concatenate(ws)


def modal_stiffness(ac: Aircraft, shapes: ModeShapes) -> tuple[np.ndarray, np.ndarray]:
    """Per-half-wing modal stiffness from EI and GJ (or as given), Eq. (46)."""
    st = ac.wing.stations
    y, w = _span_quadrature(st.y_m)
    EI = np.interp(y, st.y_m, st.EI_Nm2)
    GJ = np.interp(y, st.y_m, st.GJ_Nm2)
    U2 = shapes.bending_d2(y)
    P1 = shapes.torsion_d1(y)
    K_b = (U2 * (EI * w)[:, None]).T @ U2
    K_t = (P1 * (GJ * w)[:, None]).T @ P1
    if ac.wing.modal_bending_N_m is not None and ac.wing.modal_bending_N_m.shape == K_b.shape:
        K_b = ac.wing.modal_bending_N_m.copy()
    if ac.wing.modal_torsion_Nm_rad is not None and ac.wing.modal_torsion_Nm_rad.shape == K_t.shape:
        K_t = ac.wing.modal_torsion_Nm_rad.copy()
    return K_b, K_t


# ------------------------------------------------------------ mass model
class MassPoints(NamedTuple):
    component: np.ndarray  # RIGHT / LEFT / BODY
    r: np.ndarray  # (n, 3) position in component axes
    m: np.ndarray  # (n,)
    J_own: np.ndarray  # (3, 3) body-axes inertia of body masses about their own centres


def mass_points(ac: Aircraft) -> MassPoints:
    """The aircraft's mass as point masses.

    Each spanwise quadrature section of the wing becomes two point masses on
    the chord line at e +/- k, with e the centre-of-mass offset and
    k^2 = I_ea/m - e^2: this reproduces the section's mass, first and second
    chordwise moments exactly, and the kinetic energy of Eq. (4) is
    quadratic in position, so the mass matrix is exact.  The left half-wing
    is the mirror image (x -> -x in its own axes).  Engines and wing point
    masses move with the wing; body point masses are rigid (h, v, fuselage).
    """
    st = ac.wing.stations
    y, w = _span_quadrature(st.y_m)
    m = np.interp(y, st.y_m, st.mass_kg_m) * w
    e = np.interp(y, st.y_m, st.cg_offset_m)
    i_ea = np.interp(y, st.y_m, st.torsional_inertia_kg_m) * w
    k = np.sqrt(np.maximum(i_ea / m - e**2, 0.0))
    xs = np.concatenate([e + k, e - k])
    ys = np.concatenate([y, y])
    ms = np.concatenate([m, m]) / 2
    wing_pts = [np.column_stack([xs, ys, np.zeros_like(xs)])]
    wing_m = [ms]
    for pm in ac.point_masses:
        if pm.on == "wing":
            wing_pts.append(pm.position_m[None, :])
            wing_m.append(np.array([pm.mass_kg]))
    for eng in ac.engines:
        if eng.mass_kg > 0:
            wing_pts.append(eng.position_m[None, :])
            wing_m.append(np.array([eng.mass_kg]))
    r_right = np.vstack(wing_pts)
    m_right = np.concatenate(wing_m)
    r_left = r_right * np.array([-1.0, 1.0, 1.0])
    body = [pm for pm in ac.point_masses if pm.on == "body"]
    r_body = np.array([pm.position_m for pm in body]).reshape(-1, 3)
    m_body = np.array([pm.mass_kg for pm in body])
    J_own = np.diag(np.sum([pm.inertia_kg_m2 for pm in body], axis=0)) if body else np.zeros((3, 3))
    comp = np.concatenate([np.full(len(m_right), RIGHT), np.full(len(m_right), LEFT), np.full(len(m_body), BODY)])
    return MassPoints(comp, np.vstack([r_right, r_left, r_body]), np.concatenate([m_right, m_right, m_body]), J_own)


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def _point_velocity_maps(ac: Aircraft, shapes: ModeShapes, pts: MassPoints, layout: StateLayout, q: np.ndarray):
    """A_k with v_bar_k = A_k V for every mass point, Eq. (5); q = [q_r, q_l].

    All points at once (this runs 15 times per model build: ~1,000 points each; point by point it
    was a third of `hale-sitl analyze`'s start-up): the same products as one point at a time, so
    the same numbers bit for bit."""
    nb = layout.nb
    n = len(pts.m)
    comp = np.asarray(pts.component, int)
    r = np.asarray(pts.r, float)
    right, left, body = comp == RIGHT, comp == LEFT, comp == BODY
    U = shapes.bending(r[:, 1]) if nb else np.zeros((n, 0))
    Psi = shapes.torsion(r[:, 1]) if layout.nt else np.zeros((n, 0))
    C = np.empty((n, 3, 3))
    C[right], C[left], C[body] = ac.C_r, ac.C_l, np.eye(3)
    ru = r.copy()  # r + u: the bending displacement along z_i of each wing point
    # one dot product per point (a stacked matmul: the same sums as U[k] @ q_i; a matrix-vector
    # product rounds differently)
    ru[right, 2] = r[right, 2] + np.matmul(U[right][:, None, :], q[:nb])[:, 0]
    ru[left, 2] = r[left, 2] + np.matmul(U[left][:, None, :], q[nb:])[:, 0]
    S = np.zeros((n, 3, 3))  # -(r + u)~, the skew matrices of every point
    S[:, 0, 1], S[:, 0, 2] = ru[:, 2], -ru[:, 1]
    S[:, 1, 0], S[:, 1, 2] = -ru[:, 2], ru[:, 0]
    S[:, 2, 0], S[:, 2, 1] = ru[:, 1], -ru[:, 0]
    A = np.zeros((n, 3, layout.n_velocity))
    A[:, :, layout.V_v] = C
    A[body, :, layout.V_omega] = S[body]
    wing = ~body
    A[wing, :, layout.V_omega] = S[wing] @ C[wing]  # (r + u)~^T C_i omega
    A[right, 2, layout.V_s_r] = U[right]  # U_i s_i, bending along z_i
    A[left, 2, layout.V_s_l] = U[left]
    e_y_cross_r = np.stack([r[:, 2], np.zeros(n), -r[:, 0]], axis=1)  # r~^T Psi eta: e_y x r
    A[right, :, layout.V_eta_r] = e_y_cross_r[right, :, None] * Psi[right, None, :]
    A[left, :, layout.V_eta_l] = e_y_cross_r[left, :, None] * (LEFT_TORSION_SIGN * Psi[left])[:, None, :]
    return A


def mass_matrix_direct(ac: Aircraft, shapes: ModeShapes, layout: StateLayout, q: np.ndarray,
                       pts: MassPoints | None = None) -> np.ndarray:
    """M(q) of Eq. (7) summed point by point from T = 1/2 sum m v^T v (Eq. 4)."""
    pts = mass_points(ac) if pts is None else pts
    A = _point_velocity_maps(ac, shapes, pts, layout, np.asarray(q, float))
    M = np.einsum("k,kia,kib->ab", pts.m, A, A)
    M[layout.V_omega, layout.V_omega] += pts.J_own
    return M


def _mass_polynomial(ac, shapes, layout, pts):
    """Exact coefficients of the quadratic M(q) by evaluation at unit steps."""
    nq, nV = 2 * layout.nb, layout.n_velocity
    M0 = mass_matrix_direct(ac, shapes, layout, np.zeros(nq), pts)
    M1 = np.zeros((nq, nV, nV))
    M2 = np.zeros((nq, nq, nV, nV))  # d2M/dq_j dq_k
    e = np.eye(nq)
    Mp = [mass_matrix_direct(ac, shapes, layout, e[j], pts) for j in range(nq)]
    Mm = [mass_matrix_direct(ac, shapes, layout, -e[j], pts) for j in range(nq)]
    for j in range(nq):
        M1[j] = (Mp[j] - Mm[j]) / 2
        M2[j, j] = Mp[j] + Mm[j] - 2 * M0
    for j in range(nq):
        for k in range(j + 1, nq):
            Mjk = mass_matrix_direct(ac, shapes, layout, e[j] + e[k], pts)
            M2[j, k] = M2[k, j] = Mjk - Mp[j] - Mp[k] + M0
    return M0, M1.reshape(nq, nV * nV), M2.reshape(nq * nq, nV * nV)


MIN_MODAL_MASS_KG = 1e-4
"""The smallest generalised mass of an elastic mode (unit tip value) allowed
[kg]: 0.1 g, below any wing that can be built (a 1 m wing of 10 g/m has about
2.5 g); the relative check alone passes a wing of almost no mass."""


def _check_mass_matrix(ac: Aircraft, M0: np.ndarray, layout: StateLayout):
    """Every mode must carry kinetic energy, or V = M^-1 p is meaningless."""
    lam = np.linalg.eigvalsh(M0[6:, 6:])  # the elastic block; the rigid one is m and J
    if lam.size and lam[0] <= 1e-9 * lam[-1]:
        raise AircraftError(
            f"{ac.source}: the mass matrix is singular (condition {lam[-1] / max(lam[0], 1e-300):.3g}) for "
            f"{layout.nb} bending and {layout.nt} torsion modes: wing.stations.mass_kg_m or "
            f"wing.stations.torsional_inertia_kg_m is too small for the modes to have inertia")
    # Absolute: the modes of a wing of almost no mass are well conditioned among
    # themselves (the check above passes) yet carry no inertia at all.
    if lam.size and lam[0] < MIN_MODAL_MASS_KG:
        raise AircraftError(
            f"{ac.source}: wing.stations.mass_kg_m / torsional_inertia_kg_m: the lightest mode's generalised mass "
            f"is {lam[0]:.3g} kg, under {MIN_MODAL_MASS_KG:g} kg: a wing of almost no mass")


# ------------------------------------------------------------ loaded points
def _strips(ac: Aircraft, shapes: ModeShapes, layout: StateLayout):
    """Quarter-chord strip points of both half-wings and both stabilisers."""
    wing, st = ac.wing, ac.wing.stations
    n = wing.n_strips
    edges = np.linspace(0.0, wing.half_length_m, n + 1)
    y = 0.5 * (edges[1:] + edges[:-1])
    width = np.diff(edges)

    def at(a):
        return np.interp(y, st.y_m, a)

    chord, xac = at(st.chord_m), at(st.ac_offset_m)
    coef = {k: at(getattr(st, k)) for k in ("CL0", "CLalpha", "CD0", "CDalpha", "Cm_ac")}
    in_ail = ((y >= wing.aileron_y_m[0]) & (y <= wing.aileron_y_m[1])).astype(float)
    rows = []
    for side, sgn in ((RIGHT, 1.0), (LEFT, -1.0)):
        C = ac.C_r if side == RIGHT else ac.C_l
        for k in range(n):
            rows.append(dict(
                comp=side, C=C, r=np.array([sgn * xac[k], y[k], 0.0]), width=width[k], chord=chord[k],
                fwd=np.array([sgn, 0.0, 0.0]), nrm=np.array([0.0, 0.0, -1.0]), twist=sgn,
                CL0=coef["CL0"][k], CLa=coef["CLalpha"][k], CD0=coef["CD0"][k], CDa=coef["CDalpha"][k],
                Cm=coef["Cm_ac"][k],
                # Eqs. (15), (17): -dhat_a on the right, +dhat_a on the left
                ctrl=np.array([-sgn * in_ail[k], 0.0, 0.0]),
            ))
    for surf, axis, ctrl in ((ac.horizontal_tail, 1, 1), (ac.vertical_tail, 2, 2)):
        e = np.linspace(-surf.span_m / 2, surf.span_m / 2, surf.n_strips + 1)
        mids = 0.5 * (e[1:] + e[:-1])
        for k, s in enumerate(mids):
            r = surf.position_m.copy()
            r[axis] += s
            g = np.zeros(3)
            g[ctrl] = 1.0
            nrm = np.array([0.0, 0.0, -1.0]) if axis == 1 else np.array([0.0, -1.0, 0.0])  # Eqs. (18), (20)
            rows.append(dict(comp=BODY, C=np.eye(3), r=r, width=e[1] - e[0], chord=surf.chord_m,
                             fwd=np.array([1.0, 0.0, 0.0]), nrm=nrm, twist=0.0, CL0=surf.CL0, CLa=surf.CLalpha,
                             CD0=surf.CD0, CDa=surf.CDalpha, Cm=surf.Cm_ac, ctrl=g))
    return rows


def _shape_rows(comp, yk, shapes, layout):
    nb, nt = layout.nb, layout.nt
    ub, pt = np.zeros(2 * nb), np.zeros(2 * nt)
    if comp != BODY:
        off_b = 0 if comp == RIGHT else nb
        off_t = 0 if comp == RIGHT else nt
        if nb:
            ub[off_b:off_b + nb] = shapes.bending([yk])[0]
        if nt:
            sign = 1.0 if comp == RIGHT else LEFT_TORSION_SIGN
            pt[off_t:off_t + nt] = sign * shapes.torsion([yk])[0]
    return ub, pt


def build_tensors(ac: Aircraft, layout: StateLayout) -> ModelTensors:
    """All constant arrays of the complete model for ``layout``'s mode counts."""
    shapes = ModeShapes(ac.wing.half_length_m, layout.nb, layout.nt)
    nb, nt = layout.nb, layout.nt
    Kb1, Kt1 = modal_stiffness(ac, shapes)
    zb, zt = np.zeros((nb, nb)), np.zeros((nt, nt))
    K_b = np.block([[Kb1, zb], [zb, Kb1]])
    K_t = np.block([[Kt1, zt], [zt, Kt1]])
    c = ac.wing.stiffness_damping_s
    pts = mass_points(ac)
    M0, M1, M2 = _mass_polynomial(ac, shapes, layout, pts)
    _check_mass_matrix(ac, M0, layout)
    nq, nV = 2 * nb, layout.n_velocity
    w = layout.V_omega
    M1f, M2f = M1.reshape(nq, nV, nV), M2.reshape(nq * nq, nV, nV)
    mask = np.ones((nV, nV), bool)
    mask[w, :] = mask[:, w] = False
    assert np.all(M1f[:, mask] == 0) and np.all(M2f[:, mask] == 0), "M(q) varies outside the omega rows"
    Rq1 = np.ascontiguousarray(M1f[:, w, :].reshape(nq, 3 * nV))
    Rq2 = np.ascontiguousarray(M2f[:, w, :].reshape(nq * nq, 3 * nV))

    # gravity, Eq. (22): sums over the point masses
    Cs = {RIGHT: ac.C_r, LEFT: ac.C_l, BODY: np.eye(3)}
    s0 = np.zeros(3)
    S1 = np.zeros((3, 2 * nb))
    GQ = np.zeros((2 * nb, 3))
    GT = np.zeros((2 * nt, 3))
    for comp, r, m in zip(pts.component, pts.r, pts.m):
        C = Cs[int(comp)]
        s0 += m * C.T @ r
        ub, pt = _shape_rows(comp, r[1], shapes, layout)
        S1 += m * np.outer(C.T[:, 2], ub)
        GQ += m * np.outer(ub, C[2])
        GT += m * np.outer(pt, r[2] * C[0] - r[0] * C[2])

    strips = _strips(ac, shapes, layout)
    points = []
    for s in strips:
        ub, pt = _shape_rows(s["comp"], s["r"][1], shapes, layout)
        points.append((s["C"], s["r"], ub, pt))
    for side, sgn in ((RIGHT, 1.0), (LEFT, -1.0)):
        for eng in ac.engines:
            r = eng.position_m * np.array([sgn, 1.0, 1.0])
            ub, pt = _shape_rows(side, r[1], shapes, layout)
            points.append((ac.C_r if side == RIGHT else ac.C_l, r, ub, pt))
    C_all = np.array([p[0] for p in points])
    r_all = np.array([p[1] for p in points])
    U_all = np.array([p[2] for p in points]).reshape(len(points), 2 * nb)
    Psi_all = np.array([p[3] for p in points]).reshape(len(points), 2 * nt)
    arr = lambda key: np.array([s[key] for s in strips], dtype=float)  # noqa: E731
    return ModelTensors(
        nb2=2 * nb, nt2=2 * nt, nV=layout.n_velocity,
        K_b=K_b, K_t=K_t, D_b=c * K_b, D_t=c * K_t,
        M0=M0, Rq1=Rq1, Rq2=Rq2,
        mass_kg=float(pts.m.sum()), s0=s0, S1=S1, GQ=GQ, GT=GT,
        Cx=np.ascontiguousarray(C_all[:, 0, :]), Cy=np.ascontiguousarray(C_all[:, 1, :]),
        Cz=np.ascontiguousarray(C_all[:, 2, :]),
        rx=r_all[:, 0].copy(), ry=r_all[:, 1].copy(), rz=r_all[:, 2].copy(),
        Ub=U_all,
        n_strips=len(strips), width=arr("width"), chord=arr("chord"), twist_sign=arr("twist"),
        CL0=arr("CL0"), CLa=arr("CLa"), CD0=arr("CD0"), CDa=arr("CDa"), Cm=arr("Cm"),
        engine_pair=np.array([e.pair - 1 for e in ac.engines] * 2, dtype=np.int64),
        M_rigid=M0[:6, :6].copy(),
        **_kernel_offsets(layout), **_constant_block_factor(M0, layout),
        aero_paper=int(ac.aero_model == "paper"),
        kg_rows=np.array([j * nq + k for j in range(nq) for k in range(j, nq)] + list(range(nq)), dtype=np.int64),
        PT=_transposed(C_all, U_all, Psi_all, arr("fwd"), arr("nrm"), arr("ctrl")),
    )


def _transposed(C_all, U_all, Psi_all, fwd, nrm, G_ctrl) -> np.ndarray:
    """``ModelTensors.PT``: the point arrays with the point index last, at the rows of
    :func:`~hale_sitl.model.dynamics.point_rows` (the strips' axes and control derivatives in the
    columns of the strips, the first points; zero for the engines)."""
    n, ns = C_all.shape[0], fwd.shape[0]
    i_U, i_Psi, i_fwd, i_nrm, i_hinge, i_ctrl, n_rows = point_rows(U_all.shape[1], Psi_all.shape[1])
    PT = np.zeros((n_rows, n))
    PT[0:i_U] = C_all.reshape(n, 9).T
    PT[i_U:i_Psi] = U_all.T
    PT[i_Psi:i_fwd] = Psi_all.T
    PT[i_fwd:i_nrm, :ns] = fwd.T
    PT[i_nrm:i_hinge, :ns] = nrm.T
    PT[i_hinge:i_ctrl, :ns] = np.cross(fwd, nrm).T
    PT[i_ctrl:n_rows, :ns] = G_ctrl.T
    return PT


def _kernel_offsets(layout: StateLayout) -> dict:
    """The block offsets of x and V (layout.py's slices) as the integers the kernel indexes with."""
    return dict(i_R=layout.R.start, i_theta=layout.theta.start, i_q=layout.q_r.start, i_xi=layout.xi_r.start,
                i_p=layout.n_velocity, V_v=layout.V_v.start, V_w=layout.V_omega.start, V_s=layout.V_s_r.start,
                V_eta=layout.V_eta_r.start)


def _constant_block_factor(M0: np.ndarray, layout: StateLayout) -> dict:
    """LDL^T of the block of M that does not depend on q (every velocity but omega), done once."""
    w = layout.V_omega
    i_c = np.array([i for i in range(layout.n_velocity) if not w.start <= i < w.stop], dtype=np.int64)
    A = M0[np.ix_(i_c, i_c)]
    Lchol = np.linalg.cholesky(A)  # A = G G^T, G = Lc diag(sqrt(dc))
    dc = np.diag(Lchol) ** 2
    Lc = Lchol / np.diag(Lchol)[None, :]
    return dict(i_c=i_c, Lc=np.ascontiguousarray(Lc), dc=dc, dc_inv=1.0 / dc, M0w=M0[w, :].ravel().copy())
