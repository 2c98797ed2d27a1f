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

from .control import Measurement
from autopilot.geo import LocalFrame

_ELASTIC = re.compile(r"^(q_r|q_l|xi_r|xi_l|s_r|s_l|eta_r|eta_l)(\d+)$")


def dcm_body_to_ned(quat_wxyz) -> np.ndarray:
    """Rotation matrix body -> NED of a unit quaternion (scalar first)."""
    w, x, y, z = (float(v) for v in quat_wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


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
        self.n_bending = sum(1 for _, a, _ in self.elastic_index if a == "q_r")
        self.n_torsion = sum(1 for _, a, _ in self.elastic_index if a == "xi_r")

    def build(self, time_s: float, state, elastic_sample, frame: LocalFrame) -> Measurement:
        """Measurement from a ground-truth record and an elastic sample (None: zeros)."""
        z = np.zeros(self.n)
        ri = self.rigid_index
        n, e, d = frame.to_ned(state.lat_deg, state.lon_deg, state.alt_m)
        z[ri["X"]], z[ri["Y"]], z[ri["Z"]] = n, e, d
        eul = state.euler_rad
        z[ri["phi"]], z[ri["theta"]], z[ri["psi"]] = eul[0], eul[1], eul[2]
        v_b = dcm_body_to_ned(state.quat_wxyz).T @ np.asarray(state.vel_ned_m_s, float)
        z[ri["u"]], z[ri["v"]], z[ri["w"]] = v_b
        w = state.omega_b_rad_s
        z[ri["p"]], z[ri["q"]], z[ri["r"]] = w[0], w[1], w[2]
        if elastic_sample is not None:
            for i, attr, k in self.elastic_index:
                z[i] = float(getattr(elastic_sample, attr)[k])
        return Measurement(time_s=time_s, z=z, airspeed_m_s=float(state.airspeed_true_m_s),
                           alt_m=float(state.alt_m), north_m=n, east_m=e)
