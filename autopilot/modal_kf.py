"""Kalman filter of the rigid and elastic state on the linearised complete model (the E of LQG).

The filter is designed offline beside the LQR (hale_sitl/analysis/estimator.py
writes it into the gain schedule); here it runs at each HIL_SENSOR::

    e-  = A_d e + B_d u1                      (u1: the inputs applied over the period, minus trim)
    r   = (y - y0) - C e- - D u1              (innovation)
    e   = e- + K r

with the matrices interpolated in airspeed between designs like the gains.
``e`` is the deviation from the scheduled trim of [phi, theta, q, xi, u, v, w,
p, q, r, s, eta] (air-relative velocities) and one low-pass state per wing
channel.

Sensor checks (per measurement channel, as an EKF's innovation checks):

* frozen: the same value (to the last float32 bit) for ``FROZEN_SAMPLES``
  samples in a row -- a real sensor's noise never repeats so;
* inconsistent: the normalised innovation squared r^2 / S, averaged over
  ``NIS_TAU_S``, above ``NIS_LIMIT``.

A failed channel is excluded and the steady-state gain recomputed for the
sensors left (numpy doubling algorithm for the Riccati equation, at every
design speed); it is taken back once it varies again and agrees with the
model for a while.  Missing values (NaN) of one sample are left out of that
sample's update only.

numpy only (flight software: no scipy).
"""

from __future__ import annotations

import math

import numpy as np

FROZEN_SAMPLES = 50
"""Identical samples in a row that make a channel 'stuck' (0.2 s at 250 Hz)."""
NIS_TAU_S = 1.0
NIS_LIMIT = 30.0
"""Averaged r^2 / S above which a channel is inconsistent (a 5.5-sigma bias)."""
READMIT_S = 2.0
SETTLE_S = 10.0
"""No consistency checks for this long after the first sample: navigation is still aligning."""
SPEED_QUANTUM_M_S = 0.25
"""Matrices are re-interpolated when the airspeed moves this much."""
RECENT_MATRICES = 8
"""Interpolated matrices kept for this many (speed quantum, channel mask) keys: the same arrays
when the airspeed comes back to a quantum (the interpolation is deterministic)."""


def filter_riccati(A: np.ndarray, C: np.ndarray, Q: np.ndarray, R: np.ndarray, *, tol: float = 1e-12,
                   max_iter: int = 60) -> np.ndarray:
    """Prior covariance P of the steady-state filter: P = A P A^T - A P C^T (C P C^T + R)^-1 C P A^T + Q.

    Structure-preserving doubling (the control DARE of the dual pair A^T, C^T): A_k+1 = A_k W^-1 A_k,
    G_k+1 = G_k + A_k W^-1 G_k A_k^T, H_k+1 = H_k + A_k^T H_k W^-1 A_k, W = I + G_k H_k, from
    A_0 = A^T, G_0 = C^T R^-1 C, H_0 = Q; H_k -> P quadratically.
    """
    n = A.shape[0]
    Ak = A.T.copy()
    Gk = C.T @ np.linalg.solve(R, C)
    Hk = Q.copy()
    I = np.eye(n)
    for _ in range(max_iter):
        W = I + Gk @ Hk
        WiA = np.linalg.solve(W, Ak)
        WiG = np.linalg.solve(W, Gk)
        H_new = Hk + Ak.T @ Hk @ WiA
        Gk = Gk + Ak @ WiG @ Ak.T
        Ak = Ak @ WiA
        done = np.linalg.norm(H_new - Hk) <= tol * max(1.0, np.linalg.norm(H_new))
        Hk = 0.5 * (H_new + H_new.T)
        if done:
            break
    return Hk


class ModalFilter:
    """The steady-state Kalman filter of a gain schedule's estimator, with sensor checks.

    Parameters
    ----------
    schedule : autopilot.schedule.EstimatorSchedule
    events : callable, optional
        ``events(text, critical: bool)`` for what the checks find.
    """

    def __init__(self, schedule, events=None) -> None:
        self.s = schedule
        self.N = len(schedule.state_names)
        self.m = len(schedule.measurement_names)
        self.e = np.zeros(self.N)
        self.mask = np.ones(self.m, dtype=bool)
        """Channels in use."""
        self.failed: dict[int, str] = {}
        """Excluded channel -> why."""
        self.events = events or (lambda text, critical=False: None)
        self._gains: dict[bytes, list] = {}  # mask -> [(K, S diagonal) per design]
        self._key = None
        self._recent: dict = {}  # (speed quantum, mask) -> (point, K, S) of the last few keys
        self._pending_check = None  # the arguments of a deferred _check (step(defer_checks=True))
        self._point = None
        self._K = None
        self._S = None
        self.innovation = np.zeros(self.m)
        self.nis = np.zeros(self.m)
        """Averaged normalised innovation squared per channel."""
        self._last = np.full(self.m, np.nan, dtype=np.float32)
        self._same = np.zeros(self.m, dtype=int)
        self._good_since = np.full(self.m, np.nan)
        self.samples = 0
        self._start_s: float | None = None

    # ------------------------------------------------------------------
    def _gains_for(self, mask: np.ndarray) -> list:
        key = mask.tobytes()
        if key not in self._gains:
            out = []
            for k in range(len(self.s.speeds_m_s)):
                d = self.s.design(k)
                if mask.all():
                    K, P = d.K, d.P_prior
                else:
                    C, R = d.C[mask], d.R[np.ix_(mask, mask)]
                    P = filter_riccati(d.A_d, C, d.Q_d, R)
                    K = np.zeros((self.N, self.m))
                    K[:, mask] = np.linalg.solve(C @ P @ C.T + R, C @ P).T
                S = np.einsum("ij,jk,ik->i", d.C, P, d.C) + np.diag(d.R)
                out.append((K, S))
            self._gains[key] = out
        return self._gains[key]

    def _matrices(self, airspeed_m_s: float):
        v = SPEED_QUANTUM_M_S * round(float(airspeed_m_s) / SPEED_QUANTUM_M_S) if math.isfinite(airspeed_m_s) else 0.0
        key = (v, self.mask.tobytes())
        if key != self._key:
            self._key = key
            hit = self._recent.get(key)
            if hit is not None:  # a noisy airspeed goes back and forth between neighbouring quanta
                self._point, self._K, self._S = hit
                return self._point
            self._point = self.s.at(v)
            g = self._gains_for(self.mask)
            sp = self.s._speeds
            if v <= sp[0] or len(sp) == 1:
                k, w = 0, 0.0
            elif v >= sp[-1]:
                k, w = len(sp) - 1, 0.0
            else:
                k = int(np.searchsorted(sp, v, side="right") - 1)
                w = (v - sp[k]) / (sp[k + 1] - sp[k])
            if w == 0.0:
                self._K, self._S = g[k]
            else:
                self._K = (1 - w) * g[k][0] + w * g[k + 1][0]
                self._S = (1 - w) * g[k][1] + w * g[k + 1][1]
            if len(self._recent) >= RECENT_MATRICES:
                self._recent.clear()
            self._recent[key] = (self._point, self._K, self._S)
        return self._point

    # ------------------------------------------------------------------
    def step(self, time_s: float, y: np.ndarray, u1: np.ndarray, airspeed_m_s: float, *,
             defer_checks: bool = False) -> np.ndarray:
        """One period: predict with the inputs ``u1`` applied over it, update with the readings ``y``
        (absolute, NaN where missing).  Returns the state deviation e (a view, do not keep).

        ``defer_checks``: the sensor checks of this sample (which only change what later samples
        use: the channel mask, the NIS averages) are left to :meth:`finish` (or the next step),
        so a caller can answer first; ``y`` must stay unchanged until then."""
        self.finish()
        fp = self._matrices(airspeed_m_s)
        e_prior = fp.A_d @ self.e + fp.B_d @ u1
        r = (y - fp.y0) - fp.C @ e_prior - fp.D @ u1
        finite = np.isfinite(r)
        all_finite = bool(finite.all())
        r0 = r if all_finite else np.where(finite, r, 0.0)  # the innovation, 0 where a reading is missing
        # every channel in use and finite (the common case: r used as it is); mask and failed
        # change together, in _check only
        used = all_finite and not self.failed
        self.e = e_prior + self._K @ (r0 if used else np.where(self.mask & finite, r, 0.0))
        self.innovation = r0
        args = (time_s, y, r0 ** 2 / self._S, finite, all_finite)
        if defer_checks:
            self._pending_check = args
        else:
            self._check(*args)
        self.samples += 1
        return self.e

    def finish(self) -> None:
        """Run the sensor checks a ``step(..., defer_checks=True)`` left (nothing if none)."""
        args, self._pending_check = self._pending_check, None
        if args is not None:
            self._check(*args)

    def _check(self, t: float, y: np.ndarray, nis: np.ndarray, finite: np.ndarray, all_finite: bool) -> None:
        if self._start_s is None:
            self._start_s = t
        a = min(1.0, self.s.dt_s / NIS_TAU_S)
        # (where every reading is finite, the np.where of the general case are the arrays themselves)
        self.nis += a * ((nis if all_finite else np.where(finite, nis, self.nis)) - self.nis)
        y32 = y.astype(np.float32)
        same = (y32 == self._last) if all_finite else (y32 == self._last) & finite
        self._same = np.where(same, self._same + 1, 0)
        self._last = y32
        settled = t - self._start_s >= SETTLE_S
        bad = (self._same >= FROZEN_SAMPLES) | ((self.nis > NIS_LIMIT) & settled) if settled else \
            self._same >= FROZEN_SAMPLES
        if not self.failed and not bad.any():
            return  # nothing failed, nothing failing: the loops below have nothing to do
        names = self.s.measurement_names
        changed = False
        for i in np.flatnonzero(self.mask & bad):
            why = "stuck (frozen value)" if self._same[i] >= FROZEN_SAMPLES else \
                f"inconsistent (innovation {math.sqrt(self.nis[i]):.1f} sigma)"
            if self.mask.sum() <= 1:
                break
            self.mask[i] = False
            self.failed[int(i)] = why
            self._good_since[i] = np.nan
            changed = True
            self.events(f"EKF: sensor {names[i]} {why}: excluded", True)
        for i in list(self.failed):
            good = self._same[i] == 0 and self.nis[i] < 0.3 * NIS_LIMIT and finite[i]
            if not good:
                self._good_since[i] = np.nan
            elif math.isnan(self._good_since[i]):
                self._good_since[i] = t
            elif t - self._good_since[i] >= READMIT_S:
                self.mask[i] = True
                del self.failed[i]
                changed = True
                self.events(f"EKF: sensor {names[i]} consistent again: back in use", False)
        if changed:
            self._key = None

    def reset(self) -> None:
        self.e[:] = 0.0


__all__ = ["FROZEN_SAMPLES", "ModalFilter", "filter_riccati"]
