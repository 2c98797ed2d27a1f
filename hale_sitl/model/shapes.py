"""Galerkin shape functions of the half-wings, Eqs. (44)-(45).

Bending: eigenfunctions of a uniform cantilever beam, Eq. (44),

    U_j(y) = sin(b_j y) - sinh(b_j y)
             - (sin b_j l + sinh b_j l)/(cos b_j l + cosh b_j l) (cos b_j y - cosh b_j y)

with cos(b_j l) cosh(b_j l) = -1.  Torsion: eigenfunctions of a uniform
clamped-free shaft, Eq. (45), Psi_j(y) = sin((2j - 1) pi y / (2 l)).

Normalisation (stated once, used everywhere): every bending mode is Eq.
(44) divided by its tip value, so U_j(l) = +1 and q_j is the tip
deflection of mode j [m].  Eq. (44) as printed has U_1(l) = 2.724 and
U_2(l) = -1.964.  Only the unit-tip normalisation makes the paper's numbers
agree with each other: with it, a smooth root-heavy EI reproduces Eq. (46)
exactly (negative K_12 included); Table 5's first restrained bending root
(|lambda|^2 = K_11 / m_11) implies a wing of about 4 kg/m, consistent with the
inertia of Eq. (47) and the trim deflections of Table 1 (tip deflection
~1.2 m); with Eq. (44)'s amplitude they would need a wing of 0.6 kg/m that
Eq. (47)'s J_xx rules out (docs/calibration.md).  Torsion modes are used as
printed, Eq. (45): Psi_2(l) = -1; with that, a root-heavy GJ gives the
positive K_12 of Eq. (46).
"""

from __future__ import annotations

import numpy as np


def cantilever_roots(n: int) -> np.ndarray:
    """First ``n`` roots b_j l of cos(x) cosh(x) = -1 (dimensionless)."""
    # Newton on the well-scaled form cos(x) + 1/cosh(x) = 0 from x = (2j - 1) pi / 2,
    # within 0.3 of each root (1.8751, 4.6941, 7.8548, ...)
    x = (2 * np.arange(1, n + 1) - 1) * np.pi / 2
    x[:1] = 1.8751  # the first root is farther from its asymptote
    for _ in range(50):
        f = np.cos(x) + 1.0 / np.cosh(x)
        df = -np.sin(x) - np.tanh(x) / np.cosh(x)
        x = x - f / df
    return x


class ModeShapes:
    """Bending and torsion shape functions of a half-wing of length ``length_m``.

    Parameters
    ----------
    length_m : float
        Half-wing length l [m].
    n_bending, n_torsion : int
        Number of bending and torsion modes per half-wing.
    """

    def __init__(self, length_m: float, n_bending: int = 2, n_torsion: int = 2):
        if length_m <= 0:
            raise ValueError("half-wing length must be positive")
        if n_bending > 8:
            raise ValueError("at most 8 bending modes (Eq. 44 loses precision beyond)")
        self.length_m = float(length_m)
        self.nb = int(n_bending)
        self.nt = int(n_torsion)
        bl = cantilever_roots(self.nb)
        self.beta = bl / self.length_m  # [1/m]
        self._sigma = (np.sin(bl) + np.sinh(bl)) / (np.cos(bl) + np.cosh(bl))
        raw_tip = np.sin(bl) - np.sinh(bl) - self._sigma * (np.cos(bl) - np.cosh(bl))
        self._sign = 1.0 / raw_tip  # unit tip value
        self.torsion_k = (2 * np.arange(1, self.nt + 1) - 1) * np.pi / (2 * self.length_m)  # [1/m]

    # Bending, Eq. (44) normalised to a unit tip value ---------------------
    def bending(self, y_m) -> np.ndarray:
        """U_j(y), shape (len(y), nb), dimensionless."""
        by = np.outer(np.asarray(y_m, dtype=float), self.beta)
        u = np.sin(by) - np.sinh(by) - self._sigma * (np.cos(by) - np.cosh(by))
        return u * self._sign

    def bending_d1(self, y_m) -> np.ndarray:
        """dU_j/dy [1/m]."""
        by = np.outer(np.asarray(y_m, dtype=float), self.beta)
        d = np.cos(by) - np.cosh(by) - self._sigma * (-np.sin(by) - np.sinh(by))
        return d * self.beta * self._sign

    def bending_d2(self, y_m) -> np.ndarray:
        """d2U_j/dy2 [1/m^2]."""
        by = np.outer(np.asarray(y_m, dtype=float), self.beta)
        d = -np.sin(by) - np.sinh(by) - self._sigma * (-np.cos(by) - np.cosh(by))
        return d * self.beta**2 * self._sign

    # Torsion, Eq. (45) ---------------------------------------------------
    def torsion(self, y_m) -> np.ndarray:
        """Psi_j(y), shape (len(y), nt), dimensionless."""
        return np.sin(np.outer(np.asarray(y_m, dtype=float), self.torsion_k))

    def torsion_d1(self, y_m) -> np.ndarray:
        """dPsi_j/dy [1/m]."""
        return np.cos(np.outer(np.asarray(y_m, dtype=float), self.torsion_k)) * self.torsion_k
