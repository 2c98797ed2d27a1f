"""The aircraft tensors as the reference commit's kernel reads them: this tree's
:class:`~hale_sitl.model.tensors.ModelTensors` plus the point arrays it now holds only transposed,
in ``PT`` (``Pt``, ``fwd``, ``nrm``, ``hinge``, ``G_ctrl``), for the kernel comparisons of
tests/test_speed_bit_identity.py.  PT itself is checked against the strips' own construction in
tests/test_point_rows.py."""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from hale_sitl.model.tensors import ModelTensors

LEGACY_FIELDS = ("Pt", "fwd", "nrm", "hinge", "G_ctrl")
LegacyModelTensors = namedtuple("LegacyModelTensors", ModelTensors._fields + LEGACY_FIELDS)
"""A class importable by name: numba pickles the argument types into its on-disk cache index, and
a class made inside a function cannot be pickled (the reference kernels compiled again in every run,
~30 s of the kernel test)."""


def legacy_tensors(mt):
    """``mt`` with the fields :data:`LEGACY_FIELDS` back (contiguous, point index first)."""
    nq, nt, ns = mt.nb2, mt.nt2, mt.n_strips
    i_f = 9 + nq + nt
    rows = lambda a, b, n: np.ascontiguousarray(mt.PT[a:b, :n].T)  # noqa: E731
    extra = (rows(9 + nq, i_f, mt.PT.shape[1]), rows(i_f, i_f + 3, ns), rows(i_f + 3, i_f + 6, ns),
             rows(i_f + 6, i_f + 9, ns), rows(i_f + 9, i_f + 12, ns))
    return LegacyModelTensors(*mt, *extra)
