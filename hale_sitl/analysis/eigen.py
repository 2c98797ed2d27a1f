"""Eigenvalues with frequency and damping, sorted as in Tables 3-5.

Sorting: by modulus, a conjugate pair as (+imag, -imag).  Quasi-rigid
modes are labelled from their eigenvectors (Etkin & Reid): zero roots are
the kinematic X, Y, Z, psi; a real root whose eigenvector is lateral is the
spiral (smaller) or roll convergence (larger); an oscillatory pair is
longitudinal (phugoid if slower, short period if faster) or lateral (Dutch
roll).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ZERO_TOL = 1e-7


@dataclass(frozen=True)
class Mode:
    eigenvalue: complex
    frequency_rad_s: float
    """Natural frequency |lambda| [rad/s]."""
    damping_ratio: float
    """-Re(lambda)/|lambda| (1 for a stable real root, NaN for a zero root)."""
    label: str = ""


def _tidy(lam: np.ndarray, scale: float) -> np.ndarray:
    lam = np.array(lam, dtype=complex)
    lam.real[np.abs(lam.real) < ZERO_TOL * scale] = 0.0
    lam.imag[np.abs(lam.imag) < ZERO_TOL * scale] = 0.0
    return lam


def _order(lam: np.ndarray) -> np.ndarray:
    """Indices in modulus order, each +imag root followed by its conjugate."""
    idx = list(np.lexsort((-lam.imag, np.round(np.abs(lam), 9))))
    out, used = [], set()
    for k in idx:
        if k in used or lam[k].imag < 0:
            continue
        out.append(k)
        used.add(k)
        if lam[k].imag > 0:
            partners = [j for j in idx if j not in used and lam[j].imag < 0]
            j = min(partners, key=lambda j: abs(lam[j] - np.conj(lam[k])))
            out.append(j)
            used.add(j)
    out += [k for k in idx if k not in used]  # unpaired negative-imag roots (not for real A)
    return np.array(out, dtype=int)


def sort_eigenvalues(lam: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Modulus order; a pair as (+imag, -imag); tiny parts set to zero."""
    lam = _tidy(lam, scale)
    return lam[_order(lam)]


def eigen_table(A: np.ndarray, labels=None, lam=None) -> list[Mode]:
    """Sorted modes of A (``lam`` may pass precomputed eigenvalues, aligned with ``labels``)."""
    lam = np.linalg.eigvals(A) if lam is None else lam
    scale = max(1.0, float(np.max(np.abs(lam))))
    lam_t = _tidy(lam, scale)
    order = _order(lam_t)
    out = []
    for k in order:
        z = lam_t[k]
        w = abs(z)
        zeta = float(-z.real / w) if w > 0 else float("nan")
        out.append(Mode(complex(z), float(w), zeta, labels[k] if labels is not None else ""))
    return out


def label_quasi_rigid(A: np.ndarray) -> list[Mode]:
    """Eigen table of A_O (state [X,Y,Z, phi,theta,psi, u,v,w, p,q,r]) with mode names."""
    lam, vec = np.linalg.eig(A)
    scale = max(1.0, float(np.max(np.abs(lam))))
    lam = _tidy(lam, scale)
    lat_idx = [1, 3, 5, 7, 9, 11]  # Y, phi, psi, v, p, r
    lon_idx = [0, 2, 4, 6, 8, 10]  # X, Z, theta, u, w, q
    # weigh velocities against angles: 1 m/s ~ 0.02 rad (v/V at 50 m/s)
    w = np.ones(12)
    w[6:9] = 0.02
    labels = [""] * 12
    real_lat, osc_lon = [], []
    for k, z in enumerate(lam):
        if z == 0:
            labels[k] = "kinematic"
            continue
        e = np.abs(vec[:, k]) * w
        e[:3] = 0.0  # positions grow without bound, they do not tell the mode
        e[5] = 0.0  # nor does the heading
        lateral = np.sum(e[lat_idx] ** 2) > np.sum(e[lon_idx] ** 2)
        if z.imag == 0:
            if lateral:
                real_lat.append(k)
            else:
                labels[k] = "longitudinal real"
        elif lateral:
            labels[k] = "Dutch roll"
        else:
            osc_lon.append(k)
    real_lat.sort(key=lambda k: abs(lam[k]))
    for n, k in enumerate(real_lat):
        labels[k] = "spiral" if n == 0 and len(real_lat) > 1 else "roll"
    if len(real_lat) == 1:
        labels[real_lat[0]] = "spiral" if abs(lam[real_lat[0]]) < 0.1 else "roll"
    if osc_lon:
        lo = min(abs(lam[k]) for k in osc_lon)
        for k in osc_lon:
            labels[k] = "phugoid" if np.isclose(abs(lam[k]), lo) else "short period"
    return eigen_table(A, labels, lam)
