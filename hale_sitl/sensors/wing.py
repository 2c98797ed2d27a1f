"""Wing-mounted sensors named by the aircraft file: accelerometers and strain gauges.

Each ``[[wing_sensor]]`` of the aircraft file (docs/aircraft_format.md) sits on
one or both half-wings at a spanwise station ``y`` of the elastic axis:

* ``accel``: the specific force along the local normal of the deformed
  section, at a point ``x`` forward of the elastic axis.  In the half-wing's
  component axes (Eq. 42, the left wing mirrored: x -> -x) the point is

      r = (x_i, y, U(y) q + c xi),   c = -x_i sgn Psi(y)

  with sgn = +1 on the right wing and LEFT_TORSION_SIGN on the left (the
  torsion displacement of a chord point, as the mass points of Eq. (5) move:
  e_y x r); its velocity and acceleration relative to the body are
  (0, 0, U s + c eta) and (0, 0, U s_dot + c eta_dot).  In body axes
  (C_i^T), the specific force is Eq. (5) differentiated:

      f = v_dot + w x v + w_dot x r + w x (w x r) + 2 w x r' + r'' - g

  read along the section normal n = (sin t cos a, -sin a, cos t cos a) with
  t = sgn Psi xi the twist and a = atan(U'(y) q) the bending slope (wing z,
  down: level and at rest a sensor reads -g, as the IMU's z axis does);
* ``strain``: the bending moment M = EI(y) U''(y) q [N m] of the section
  (positive when the curvature bends the tip down; lift bends the wing up,
  M < 0), as the root gauge of the ELASTIC message.

Every channel is low-passed (first order at its ``bandwidth_hz``: the sensor
and its anti-alias filter, exact discretisation over the sensor period),
then gets its turn-on bias and white noise (:class:`hale_sitl.sensors.models.Noise`).
:meth:`WingSensorSet.true_readings` is the noise-free, unfiltered value: the
function the estimator design linearises.
"""

from __future__ import annotations

import math

import numpy as np

from hale_sitl.model.tensors import LEFT_TORSION_SIGN


class WingSensorSet:
    """Geometry of the aircraft's wing sensors, one row per channel.

    Parameters
    ----------
    fa : FlexibleAircraft
        Mode shapes, wing geometry, stiffness and layout.
    """

    def __init__(self, fa) -> None:
        ac, L = fa.aircraft, fa.layout
        self.specs = ac.wing_sensors
        names, side, kind, spec_of = [], [], [], []
        for spec in self.specs:
            for ch, s in spec.channels:
                names.append(ch)
                side.append(s)
                kind.append(spec.kind)
                spec_of.append(spec)
        self.names = tuple(names)
        self.n = len(names)
        self.kinds = tuple(kind)
        self.white_sigma = np.array([s.white_sigma for s in spec_of])
        self.bias_sigma = np.array([s.bias_sigma for s in spec_of])
        self.bandwidth_hz = np.array([s.bandwidth_hz for s in spec_of])
        self.units = tuple("m/s^2" if k == "accel" else "N m" for k in kind)
        y = np.array([s.y_m for s in spec_of])
        x = np.array([s.x_m for s in spec_of])
        right = np.array([s == "r" for s in side])
        sgn = np.where(right, 1.0, LEFT_TORSION_SIGN)
        x_comp = np.where(right, x, -x)  # left wing: mirror image in its own axes
        sh = fa.shapes
        nb, nt = L.nb, L.nt
        self.U = np.array(sh.bending(y)).reshape(self.n, nb) if self.n else np.zeros((0, nb))
        self.U1 = np.array(sh.bending_d1(y)).reshape(self.n, nb) if self.n else np.zeros((0, nb))
        U2 = np.array(sh.bending_d2(y)).reshape(self.n, nb) if self.n else np.zeros((0, nb))
        Psi = np.array(sh.torsion(y)).reshape(self.n, nt) if self.n else np.zeros((0, nt))
        self.c_tw = (-x_comp * sgn)[:, None] * Psi  # z displacement per unit xi, (n, nt)
        self.twist = sgn[:, None] * Psi  # rotation about component y per unit xi
        st = ac.wing.stations
        self.EIU2 = np.interp(y, st.y_m, st.EI_Nm2)[:, None] * U2
        self.x_comp, self.y = x_comp, y
        self.accel = np.array([k == "accel" for k in kind])
        self.right = right
        Ct = {"r": ac.C_r.T, "l": ac.C_l.T}
        self.Ct = np.array([Ct[s] for s in side]).reshape(self.n, 3, 3)
        # displacement and velocity blocks per channel side
        # index arrays (n, nb) / (n, nt) into x and V of each channel's own half-wing blocks
        def rows(blocks):
            return np.array([_indices(blocks[s])
                             for s in side], dtype=np.intp).reshape(self.n, -1)

        self._iq = rows({"r": L.q_r, "l": L.q_l})
        self._ixi = rows({"r": L.xi_r, "l": L.xi_l})
        self._is = rows({"r": L.V_s_r, "l": L.V_s_l})
        self._ieta = rows({"r": L.V_eta_r, "l": L.V_eta_l})
        self._ez = np.ascontiguousarray(self.Ct[:, :, 2]).reshape(self.n, 3)
        self._r0 = (self.Ct[:, :, 0] * x_comp[:, None] + self.Ct[:, :, 1] * y[:, None]).reshape(self.n, 3)
        c = np.ascontiguousarray
        self._kernel_args = (c(self._iq), c(self._ixi), c(self._is), c(self._ieta), c(self.U, dtype=float),
                             c(self.U1, dtype=float), c(self.c_tw, dtype=float), c(self.twist, dtype=float),
                             c(self.EIU2, dtype=float), c(self._ez), c(self._r0), c(self.Ct),
                             c(self.accel.astype(np.bool_)))

    def true_readings(self, k, x) -> np.ndarray:
        """Noise-free, unfiltered readings (n,) of the state ``x`` with the motion ``k``
        (:class:`hale_sitl.sensors.models.Kinematics`, which carries V and V_dot).

        The compiled kernel (:func:`_readings_kernel`, one loop over the channels) when numba is
        there, else :meth:`true_readings_numpy`: the same equations, the reference in the tests."""
        if self.n == 0:
            return np.zeros(0)
        kern = _compiled_kernel()
        if kern is None:
            return self.true_readings_numpy(k, x)
        f = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        return kern(f(x), f(k.V), f(k.V_dot), f(k.omega_b), f(k.omega_dot_b), f(k.v_b), f(k.v_dot_b), f(k.g_b),
                    *self._kernel_args)

    def true_readings_numpy(self, k, x) -> np.ndarray:
        """:meth:`true_readings` in numpy array operations."""
        if self.n == 0:
            return np.zeros(0)
        x, V, Vd = np.asarray(x, float), np.asarray(k.V, float), np.asarray(k.V_dot, float)
        q, xi = x[self._iq], x[self._ixi]  # (n, nb), (n, nt): each channel's own half-wing
        s, eta, s_d, eta_d = V[self._is], V[self._ieta], Vd[self._is], Vd[self._ieta]
        U, c = self.U, self.c_tw
        z = (U * q).sum(1) + (c * xi).sum(1)
        zd = (U * s).sum(1) + (c * eta).sum(1)
        zdd = (U * s_d).sum(1) + (c * eta_d).sum(1)
        ez = self._ez  # (n, 3): body-axes direction of each half-wing's z axis
        r = self._r0 + ez * z[:, None]
        om, om_d = np.asarray(k.omega_b, float), np.asarray(k.omega_dot_b, float)
        v, v_d, g = np.asarray(k.v_b, float), np.asarray(k.v_dot_b, float), np.asarray(k.g_b, float)
        f0 = v_d + _cross(om, v) - g  # the body origin's specific force
        # w_dot x r + w x (w x r) = (W_dot + w w^T - |w|^2 I) r;  2 w x r' = 2 W r'
        M = _skew(om_d) + np.outer(om, om) - float(om @ om) * np.eye(3)
        f = f0 + r @ M.T + (zd[:, None] * ez) @ (2.0 * _skew(om)).T + zdd[:, None] * ez
        t = (self.twist * xi).sum(1)
        slope = (self.U1 * q).sum(1)
        ca = 1.0 / np.sqrt(1.0 + slope * slope)  # cos(atan(slope)), sin = slope cos
        n_comp = np.column_stack([np.sin(t) * ca, -slope * ca, np.cos(t) * ca])
        n_b = np.einsum("nij,nj->ni", self.Ct, n_comp)
        accel = (f * n_b).sum(1)
        strain = (self.EIU2 * q).sum(1)
        return np.where(self.accel, accel, strain)


def _readings_kernel(x, V, Vd, om, om_d, v, v_d, g, iq, ixi, i_s, ieta, U, U1, c_tw, twist, EIU2, ez, r0, Ct,
                     accel):
    """The readings of :meth:`WingSensorSet.true_readings_numpy`, one explicit loop per channel
    (compiled by numba: a few microseconds instead of ~50 of array calls)."""
    n = U.shape[0]
    out = np.empty(n)
    # the body origin's specific force f0 = v_dot + w x v - g, and M = W_dot + w w^T - |w|^2 I
    f0 = np.empty(3)
    f0[0] = v_d[0] + om[1] * v[2] - om[2] * v[1] - g[0]
    f0[1] = v_d[1] + om[2] * v[0] - om[0] * v[2] - g[1]
    f0[2] = v_d[2] + om[0] * v[1] - om[1] * v[0] - g[2]
    w2 = om[0] * om[0] + om[1] * om[1] + om[2] * om[2]
    M = np.empty((3, 3))
    M[0, 0], M[0, 1], M[0, 2] = om[0] * om[0] - w2, -om_d[2] + om[0] * om[1], om_d[1] + om[0] * om[2]
    M[1, 0], M[1, 1], M[1, 2] = om_d[2] + om[1] * om[0], om[1] * om[1] - w2, -om_d[0] + om[1] * om[2]
    M[2, 0], M[2, 1], M[2, 2] = -om_d[1] + om[2] * om[0], om_d[0] + om[2] * om[1], om[2] * om[2] - w2
    for c in range(n):
        z = zd = zdd = t = slope = strain = 0.0
        for j in range(U.shape[1]):
            q = x[iq[c, j]]
            z += U[c, j] * q
            zd += U[c, j] * V[i_s[c, j]]
            zdd += U[c, j] * Vd[i_s[c, j]]
            slope += U1[c, j] * q
            strain += EIU2[c, j] * q
        for j in range(c_tw.shape[1]):
            xi = x[ixi[c, j]]
            z += c_tw[c, j] * xi
            zd += c_tw[c, j] * V[ieta[c, j]]
            zdd += c_tw[c, j] * Vd[ieta[c, j]]
            t += twist[c, j] * xi
        if not accel[c]:
            out[c] = strain
            continue
        r = np.empty(3)
        for i in range(3):
            r[i] = r0[c, i] + ez[c, i] * z
        ca = 1.0 / np.sqrt(1.0 + slope * slope)
        n0, n1, n2 = np.sin(t) * ca, -slope * ca, np.cos(t) * ca
        acc = 0.0
        for i in range(3):
            # f_i = f0 + (M r)_i + 2 (w x r')_i + r''_i, r' = zd ez, r'' = zdd ez
            wxe = (om[(i + 1) % 3] * ez[c, (i + 2) % 3] - om[(i + 2) % 3] * ez[c, (i + 1) % 3])
            f = f0[i] + M[i, 0] * r[0] + M[i, 1] * r[1] + M[i, 2] * r[2] + 2.0 * zd * wxe + zdd * ez[c, i]
            nb = Ct[c, i, 0] * n0 + Ct[c, i, 1] * n1 + Ct[c, i, 2] * n2
            acc += f * nb
        out[c] = acc
    return out


_KERNEL = {}
"""The compiled kernel, built on first use (numba's on-disk cache makes later processes fast);
None when numba is missing.  Process-local and only ever set once, so the module global is safe."""


def _compiled_kernel():
    if "k" not in _KERNEL:
        try:
            import numba

            _KERNEL["k"] = numba.njit(cache=True)(_readings_kernel)
        except ImportError:  # numba is a dependency; without it, the numpy path
            _KERNEL["k"] = None
    return _KERNEL["k"]


def _skew(a) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _cross(a, b) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _indices(block) -> np.ndarray:
    """Indices of a slice (or index array) of the layout."""
    if isinstance(block, slice):
        return np.arange(block.start, block.stop, block.step or 1)
    return np.asarray(block, dtype=np.intp)


class WingSensors:
    """The noisy, band-limited wing sensors of one plant.

    Parameters
    ----------
    sensor_set : WingSensorSet
    noise : hale_sitl.sensors.models.Noise
        One vector sensor over all channels (own seeded stream).
    period_s : float
        Sampling period [s] of :meth:`read` (the plant's sensor period).
    """

    def __init__(self, sensor_set: WingSensorSet, noise, period_s: float) -> None:
        self.set = sensor_set
        self.noise = noise
        # exact first-order hold-free discretisation: y <- y + (1 - e^{-w T}) (u - y)
        self.alpha = 1.0 - np.exp(-2.0 * math.pi * sensor_set.bandwidth_hz * period_s)
        self.filtered: np.ndarray | None = None

    def read(self, k, x) -> np.ndarray:
        """One sample: true readings -> low-pass -> bias + white noise."""
        true = self.set.true_readings(k, x)
        if self.filtered is None:
            self.filtered = true.copy()  # the filter starts settled at the first reading
        else:
            self.filtered += self.alpha * (true - self.filtered)
        return self.noise.apply(self.filtered)


__all__ = ["WingSensorSet", "WingSensors"]
