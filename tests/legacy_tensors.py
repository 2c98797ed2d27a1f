"""The aircraft tensors as the reference commit's kernel reads them: this tree's
:class:`~hale_sitl.model.tensors.ModelTensors` plus the point arrays it now holds only transposed,
in ``PT`` (``Pt``, ``fwd``, ``nrm``, ``hinge``, ``G_ctrl``), for the kernel comparisons of
tests/test_speed_bit_identity.py.  PT itself is checked against the strips' own construction in
tests/test_point_rows.py."""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from hale_sitl.model.dynamics import point_rows
from hale_sitl.model.tensors import ModelTensors

LEGACY_FIELDS = ("Pt", "fwd", "nrm", "hinge", "G_ctrl")
LegacyModelTensors = namedtuple("LegacyModelTensors", ModelTensors._fields + LEGACY_FIELDS)
"""A class importable by name: numba pickles the argument types into its on-disk cache index, and
a class made inside a function cannot be pickled (the reference kernels compiled again in every run,
~30 s of the kernel test)."""


def legacy_tensors(mt):
    """``mt`` with the fields :data:`LEGACY_FIELDS` back (contiguous, point index first)."""
    ns = mt.n_strips
    _, i_psi, i_fwd, i_nrm, i_hinge, i_ctrl, n_rows = point_rows(mt.nb2, mt.nt2)
    rows = lambda a, b, n: np.ascontiguousarray(mt.PT[a:b, :n].T)  # noqa: E731
    extra = (rows(i_psi, i_fwd, mt.PT.shape[1]), rows(i_fwd, i_nrm, ns), rows(i_nrm, i_hinge, ns),
             rows(i_hinge, i_ctrl, ns), rows(i_ctrl, n_rows, ns))
    return LegacyModelTensors(*mt, *extra)
