"""The mass points' velocity maps A_k (v_k = A_k V, Eq. 5), built for all points at once, against the
point-by-point construction they replaced (written out here as the reference): the same numbers bit
for bit, so the mass tensors, and every flight built on them, are unchanged."""

import numpy as np
import pytest

from hale_sitl.model import tensors as T
from hale_sitl.model.model import FlexibleAircraft


def _skew(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def point_by_point(ac, shapes, pts, layout, q):
    C = {T.RIGHT: ac.C_r, T.LEFT: ac.C_l, T.BODY: np.eye(3)}
    nb = layout.nb
    U = shapes.bending(pts.r[:, 1]) if nb else np.zeros((len(pts.m), 0))
    Psi = shapes.torsion(pts.r[:, 1]) if layout.nt else np.zeros((len(pts.m), 0))
    A = np.zeros((len(pts.m), 3, layout.n_velocity))
    for k, (c, r) in enumerate(zip(pts.component, pts.r)):
        Ci = C[int(c)]
        A[k, :, layout.V_v] = Ci
        if c == T.BODY:
            A[k, :, layout.V_omega] = -_skew(r)
            continue
        qs = q[:nb] if c == T.RIGHT else q[nb:]
        ru = r + np.array([0.0, 0.0, U[k] @ qs])
        A[k, :, layout.V_omega] = -_skew(ru) @ Ci
        A[k, 2, layout.V_s_r if c == T.RIGHT else layout.V_s_l] = U[k]
        sign = 1.0 if c == T.RIGHT else T.LEFT_TORSION_SIGN
        A[k, :, layout.V_eta_r if c == T.RIGHT else layout.V_eta_l] = np.outer([r[2], 0.0, -r[0]], sign * Psi[k])
    return A


@pytest.mark.parametrize("aircraft", [None, "shampo_coupled"])
@pytest.mark.parametrize("modes", [(2, 2), (0, 2), (3, 1), (2, 0)])
def test_all_points_at_once_is_point_by_point_bit_for_bit(aircraft, modes):
    fa = FlexibleAircraft.from_file(aircraft, n_bending=modes[0], n_torsion=modes[1])
    pts = T.mass_points(fa.aircraft)
    rng = np.random.default_rng(3)
    for q in [np.zeros(2 * modes[0])] + [rng.normal(scale=2.0, size=2 * modes[0]) for _ in range(3)]:
        got = T._point_velocity_maps(fa.aircraft, fa.shapes, pts, fa.layout, q)
        np.testing.assert_array_equal(got, point_by_point(fa.aircraft, fa.shapes, pts, fa.layout, q))
