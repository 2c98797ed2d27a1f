"""Jacobians: the complex step (exact) and central differences (the check).

The complex step, J e_k = Im f(x + i h e_k) / h with h = 1e-30, is exact to
machine precision and free of step-size trade-offs for any f that is
analytic in x (the equations of motion avoid abs, comparisons and arctan2
for that reason).  Central differences with a step scaled per variable are
the independent second method the tests compare against.
"""

from __future__ import annotations

import numpy as np

COMPLEX_STEP = 1e-30


def jacobian_complex_step(f, x0: np.ndarray) -> np.ndarray:
    """df/dx at x0 by the complex step."""
    x0 = np.asarray(x0, dtype=float)
    cols = []
    for k in range(x0.size):
        xc = x0.astype(complex)
        xc[k] += 1j * COMPLEX_STEP
        cols.append(np.imag(f(xc)) / COMPLEX_STEP)
    return np.column_stack(cols)


def jacobian_central(f, x0: np.ndarray, scale: np.ndarray, rel: float = 1e-5) -> np.ndarray:
    """df/dx at x0 by central differences, step rel*max(|x_k|, scale_k) per variable."""
    x0 = np.asarray(x0, dtype=float)
    cols = []
    for k in range(x0.size):
        h = rel * max(abs(x0[k]), scale[k])
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        cols.append((f(xp) - f(xm)) / (2 * h))
    return np.column_stack(cols)
