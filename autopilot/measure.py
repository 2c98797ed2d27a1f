"""Measured variables z of the gain schedule from what the HIL link delivers.

``full`` and ``rigid`` feedback read the rigid-body state from
HIL_STATE_QUATERNION (position, attitude, velocity, rates) and the elastic
coordinates and rates from the ELASTIC message, as a flight computer with
perfect navigation and wing sensing would.  (Estimating both from the
sensors alone is a separate estimator's job.)
"""

from __future__ import annotations

import re

import numpy as np

from .control import Measurement, measurement
from .geo import LocalFrame
from .nav_ekf import dcm_from_quat

FLOAT64 = np.dtype(np.float64)
_ELASTIC = re.compile(r"^(q_r|q_l|xi_r|xi_l|s_r|s_l|eta_r|eta_l)(\d+)$")


def dcm_body_to_ned(quat_wxyz) -> np.ndarray:
    """Rotation matrix body -> NED of a unit quaternion (scalar first)."""
    q = quat_wxyz.tolist() if type(quat_wxyz) is np.ndarray and quat_wxyz.dtype == np.float64 \
        else [float(v) for v in quat_wxyz]  # (the same floats)
    return dcm_from_quat(q)


def _as_slice(positions):
    """A slice for consecutive increasing positions (a view, cheaper than fancy indexing), else the
    index array."""
    p = [int(i) for i in positions]
    if p and p == list(range(p[0], p[0] + len(p))):
        return slice(p[0], p[0] + len(p))
    return np.array(p)


class MeasurementBuilder:
    """Fill z in the order of ``schedule.measured_names``."""

    RIGID = ("X", "Y", "Z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")

    def __init__(self, schedule) -> None:
        self.names = tuple(schedule.measured_names)
        self.n = len(self.names)
        self.rigid_index = {name: schedule.index(name) for name in self.RIGID}
        self.elastic_index = []  # (position in z, sample attribute, mode index)
        for i, name in enumerate(self.names):
            m = _ELASTIC.match(name)
            if m:
                self.elastic_index.append((i, m.group(1), int(m.group(2)) - 1))
            elif name not in self.rigid_index:
                raise ValueError(f"gain schedule variable {name!r} is not one the HIL link measures")
        ri = self.rigid_index
        self._i_ned = _as_slice([ri["X"], ri["Y"], ri["Z"]])
        self._i_euler = _as_slice([ri["phi"], ri["theta"], ri["psi"]])
        self._i_uvw = _as_slice([ri["u"], ri["v"], ri["w"]])
        self._i_pqr = _as_slice([ri["p"], ri["q"], ri["r"]])
        groups: dict = {}  # sample attribute -> (positions in z, mode indices): one copy per attribute
        for i, attr, k in self.elastic_index:
            groups.setdefault(attr, ([], []))
            groups[attr][0].append(i)
            groups[attr][1].append(k)
        self._elastic_groups = [(attr, _as_slice(at), _as_slice(ks), len(ks)) for attr, (at, ks) in groups.items()]
        # build() lists z's values in source order (NED, Euler, uvw, pqr, then each elastic group);
        # _take[i] is the source slot of z[i]: z is one array built and one take, not a dozen writes
        dest = [ri[k] for k in self.RIGID]
        for _attr, (at, _ks) in groups.items():
            dest += at
        if sorted(dest) != list(range(self.n)):
            raise ValueError(f"gain schedule variables {self.names} do not name each measured value once")
        self._take = np.argsort(np.array(dest))
        self._n_elastic = self.n - 12
        # the usual layout: every group takes its sample array whole (modes 1..n in order), so z's
        # elastic values are the arrays concatenated when each has exactly its n values
        self._whole = [(attr, n_need) for attr, _at, ks, n_need in self._elastic_groups
                       if isinstance(ks, slice) and ks.start == 0 and ks.stop == n_need]
        if len(self._whole) != len(self._elastic_groups):
            self._whole = None
        self.n_bending = sum(1 for _, a, _ in self.elastic_index if a == "q_r")
        self.n_torsion = sum(1 for _, a, _ in self.elastic_index if a == "xi_r")

    def build(self, time_s: float, state, elastic_sample, frame: LocalFrame) -> Measurement:
        """Measurement from a ground-truth record and an elastic sample (None: zeros)."""
        n, e, d = frame.to_ned(state.lat_deg, state.lon_deg, state.alt_m)
        uvw = dcm_body_to_ned(state.quat_wxyz).T @ np.asarray(state.vel_ned_m_s, float)
        src = [n, e, d, *np.asarray(state.euler_rad, float)[:3].tolist(), *uvw.tolist(),
               *np.asarray(state.omega_b_rad_s, float)[:3].tolist()]
        if elastic_sample is not None and self._whole is not None:
            arrays = [src]
            for attr, k in self._whole:  # (a loop, not all() of a generator: ~4 % of a period's instructions)
                a = getattr(elastic_sample, attr)
                if type(a) is not np.ndarray or a.shape != (k,) or not (a.dtype is FLOAT64 or a.dtype == FLOAT64):
                    break
                arrays.append(a)
            else:
                z = np.concatenate(arrays)[self._take]  # (the loop's values, in one call)
                return measurement(time_s, z, float(state.airspeed_true_m_s), float(state.alt_m), n, e)
        if elastic_sample is not None:
            for attr, _at, ks, n_need in self._elastic_groups:
                v = np.asarray(getattr(elastic_sample, attr))[ks]
                if len(v) != n_need:  # a slice would not raise, nor must a short sample broadcast
                    raise IndexError(f"elastic sample {attr} has {len(v)} of the {n_need} modes the gains need")
                src += v.tolist()
        else:
            src += [0.0] * self._n_elastic
        z = np.array(src, dtype=float)[self._take]
        return measurement(time_s, z, float(state.airspeed_true_m_s), float(state.alt_m), n, e)
