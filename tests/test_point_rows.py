"""``ModelTensors.PT``, the point arrays transposed for the kernel's loops over the points, against
the arrays they come from: the rows of C_i and the bending shapes of ``Cx``, ``Cy``, ``Cz``, ``Ub``,
and the strips' axes, control derivatives and torsion shapes as :mod:`hale_sitl.model.tensors`
builds them strip by strip (``_strips``, ``_shape_rows``)."""

from __future__ import annotations

import numpy as np

from hale_sitl.model import tensors
from hale_sitl.model.dynamics import point_rows
from hale_sitl.model.model import FlexibleAircraft
from hale_sitl.model.shapes import ModeShapes

from .legacy_tensors import legacy_tensors


def test_point_rows_are_the_points_arrays():
    fa = FlexibleAircraft.from_file()
    mt, layout, ac = fa.tensors, fa.layout, fa.aircraft
    n, nq, nt, ns = mt.rx.shape[0], mt.nb2, mt.nt2, mt.n_strips
    P = mt.PT
    # the order the kernel reads (dynamics.point_rows), written out here as the test's own statement
    assert point_rows(nq, nt) == (9, 9 + nq, 9 + nq + nt, 12 + nq + nt, 15 + nq + nt, 18 + nq + nt, 21 + nq + nt)
    assert P.shape == (9 + nq + nt + 12, n) and P.flags.c_contiguous
    for a, rows in enumerate((mt.Cx, mt.Cy, mt.Cz)):
        for b in range(3):
            assert np.array_equal(P[3 * a + b], rows[:, b])
    assert np.array_equal(P[9:9 + nq], mt.Ub.T)
    shapes = ModeShapes(ac.wing.half_length_m, layout.nb, layout.nt)
    strips = tensors._strips(ac, shapes, layout)
    assert len(strips) == ns
    legacy = legacy_tensors(mt)
    for k, s in enumerate(strips):
        _, pt = tensors._shape_rows(s["comp"], s["r"][1], shapes, layout)
        assert np.array_equal(legacy.Pt[k], pt)
        assert np.array_equal(legacy.fwd[k], s["fwd"]) and np.array_equal(legacy.nrm[k], s["nrm"])
        assert np.array_equal(legacy.hinge[k], np.cross(s["fwd"], s["nrm"]))
        assert np.array_equal(legacy.G_ctrl[k], s["ctrl"])
    assert np.all(P[9 + nq + nt:, ns:] == 0)  # the engines have no strip axes
    assert np.any(legacy.Pt[:ns] != 0) and np.any(legacy.G_ctrl != 0)  # the comparison compared something
