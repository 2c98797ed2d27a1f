"""Error-state extended Kalman filter for navigation (EKF2 / EKF3 style).

Nominal state (kept in full, propagated by strapdown integration):

    q_nb     unit quaternion body -> NED (scalar first)
    v_ned    velocity [m/s]
    p_ned    position relative to home [m]
    b_g      gyro bias, body axes [rad/s]
    b_baro   barometer bias [m]  (baro alt = home_alt - p_D + b_baro)

Error state x (13), what the covariance P describes:

    x[ATT] = dtheta   NED-frame small rotation, C_nb_true = (I + [dtheta x]) C_nb
    x[VEL] = dv_ned   v_true = v + dv
    x[POS] = dp_ned   p_true = p + dp
    x[BG]  = db_g     b_g_true = b_g + db_g
    x[BB]  = db_baro

Error dynamics (omega_m, f_m the measured rate and specific force, n_g, n_a
their white noise):

    dtheta_dot = -C_nb db_g - C_nb n_g
    dv_dot     = -[(C_nb f) x] dtheta - C_nb n_a
    dp_dot     = dv
    db_g_dot   = w_bg,   db_baro_dot = w_bb        (random walks)

discretised to first order, F = I + A dt, P <- F P F^T + Q, with the
discrete noise of EKF2: var(dtheta) += (sigma_g dt)^2 and var(dv) +=
(sigma_a dt)^2 per IMU sample (sigma per sample); the bias walks are
continuous, var += walk^2 dt.

Measurements are fused one scalar at a time (Joseph form), each behind an
innovation gate: test ratio = y^2 / (gate^2 S) > 1 rejects it.

Flight software: numpy and math only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geo import STANDARD_GRAVITY_M_S2

G_M_S2 = STANDARD_GRAVITY_M_S2
G_NED = np.array([0.0, 0.0, G_M_S2])

# Error-state layout: the only place these offsets are written.
ATT = slice(0, 3)
VEL = slice(3, 6)
POS = slice(6, 9)
BG = slice(9, 12)
BB = 12
BM = slice(13, 16)
N_STATES = 16
_I_ATT, _I_VEL, _I_POS, _I_BG = 0, 3, 6, 9

_F_AT = (np.array([3, 3, 4, 4, 5, 5, 6, 7, 8]), np.array([1, 2, 0, 2, 0, 1, 3, 4, 5]))
"""Entries of the transition matrix F that predict() writes besides the attitude-bias block:
-[f x] dt (rows VEL, columns ATT) and dt (rows POS, columns VEL)."""

GPS_RESET_TIMEOUT_S = 5.0
"""GPS position/velocity not fused for this long and rejected -> reset to GPS."""


@dataclass(frozen=True)
class NavNoise:
    """1-sigma noise figures of the filter, SI; defaults = the plant's sensor table."""

    gyro_white_rad_s: float = 0.003       # per sample at 250 Hz
    gyro_bias_rad_s: float = 0.0005       # initial bias uncertainty
    gyro_bias_walk_rad_s2: float = 1e-5   # var += walk^2 dt
    accel_white_m_s2: float = 0.03        # per sample
    accel_vibration_m_s2: float = 0.3     # wing vibration reaching the fuselage, per sample (tunable)
    gps_pos_m: tuple = (0.5, 0.5, 1.0)
    gps_vel_m_s: float = 0.1
    baro_m: float = 1.0
    baro_bias_walk_m_s: float = 0.01      # var += walk^2 dt
    mag_heading_rad: float = 0.05
    mag_bias_gauss: float = 0.005         # initial uncertainty of the magnetometer's body-axes bias
    mag_bias_walk_gauss_s: float = 1e-5   # var += walk^2 dt
    air_velocity_m_s: float = 1.0         # dead-reckoning pseudo-measurement while GPS is lost
    gate_sigma: float = 5.0               # innovation gate (test ratio) per EKF2

    # initial 1-sigma of the attitude (the level-flight tilt and the magnetic heading)
    init_tilt_rad: float = 0.1
    init_heading_rad: float = 0.3
    init_vel_m_s: float = 0.5


def dcm_from_quat(q) -> np.ndarray:
    """C_nb of a unit quaternion (w, x, y, z): v_ned = C_nb v_b."""
    w, x, y, z = q
    # one flat list reshaped (cheaper than numpy reading nested lists; the same nine numbers)
    return np.array([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ]).reshape(3, 3)


def quat_from_euler(phi: float, theta: float, psi: float) -> tuple:
    """Quaternion (w, x, y, z) of C_nb = Rz(psi) Ry(theta) Rx(phi)."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def euler_from_dcm(C) -> np.ndarray:
    """(phi, theta, psi) [rad], 3-2-1, of C_nb."""
    (c00, _c01, _c02), (c10, _c11, _c12), (c20, c21, c22) = C.tolist() if type(C) is np.ndarray else C  # floats
    return np.array([math.atan2(c21, c22), -math.asin(max(-1.0, min(1.0, c20))), math.atan2(c10, c00)])


def _quat_mul(a, b) -> tuple:
    """Hamilton product a (x) b of (w, x, y, z) tuples."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def _quat_exp(rx: float, ry: float, rz: float) -> tuple:
    """Quaternion of the rotation vector r (exact: angle |r| about r/|r|)."""
    ang = math.sqrt(rx * rx + ry * ry + rz * rz)
    if ang < 1e-9:
        return (1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz)
    s = math.sin(0.5 * ang) / ang
    return (math.cos(0.5 * ang), s * rx, s * ry, s * rz)


def _normalised(q) -> tuple:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0:                       # keep w >= 0: one sign for the read-out
        n = -n
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class NavEKF:
    """16-state error-state EKF: attitude, velocity, position, gyro bias, baro bias, magnetometer bias.

    See the module docstring for the state and the equations.  Call
    :meth:`initialise` once, then :meth:`predict` at the IMU rate and the
    ``fuse_*`` methods whenever a measurement arrives (after the predict of
    the same time).
    """

    def __init__(self, noise: NavNoise = NavNoise(), *, declination_rad: float = 0.0) -> None:
        self.noise = noise
        self.declination_rad = float(declination_rad)
        self.initialised = False
        self.rejected = {"gps_pos": 0, "gps_vel": 0, "baro": 0, "mag": 0, "air_vel": 0}
        self.resets = {"gps": 0}
        self._t = 0.0
        self._q = (1.0, 0.0, 0.0, 0.0)
        self._C = np.eye(3)
        self._v = np.zeros(3)
        self._p = np.zeros(3)
        self._bg = np.zeros(3)
        self._bb = 0.0
        self._bm = np.zeros(3)
        self.mag_tilt_coupling = True
        self._home_alt = 0.0
        self._omega_b = np.zeros(3)
        self.P = np.eye(N_STATES)
        self._F = np.eye(N_STATES)
        self._diag = np.arange(N_STATES)
        self._q_cache: dict = {}  # dt -> process noise of the diagonal (_q_diag)
        self._t_gps_pos_fused = 0.0
        self._t_gps_vel_fused = 0.0
        n = noise
        self._R_gps = np.concatenate([np.asarray(n.gps_pos_m, float) ** 2,
                                      np.full(3, n.gps_vel_m_s ** 2)])
        self._gate2 = n.gate_sigma ** 2
        self._idx_gps = np.r_[POS.start:POS.stop, VEL.start:VEL.stop]

    # ------------------------------------------------------------------ set-up
    def initialise(self, t_s, accel_b, mag_b, pos_ned_m, vel_ned_m_s, baro_alt_m, home_alt_m) -> None:
        """Align from one IMU/mag sample and a GPS fix.

        Tilt from the specific force of unaccelerated flight, f_b = -C_bn g_ned:
        phi = atan2(-f_y, -f_z), theta = atan2(f_x, sqrt(f_y^2 + f_z^2)).
        Heading from the magnetometer levelled by that tilt, m_h = Ry(theta) Rx(phi) m_b:
        psi = declination - atan2(m_h,y, m_h,x).
        """
        fx, fy, fz = (float(v) for v in accel_b)
        phi = math.atan2(-fy, -fz)
        theta = math.atan2(fx, math.hypot(fy, fz))
        mx, my, mz = (float(v) for v in mag_b)
        cphi, sphi, cth, sth = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
        # Rx(phi) then Ry(theta): body -> heading frame
        my_1 = cphi * my - sphi * mz
        mz_1 = sphi * my + cphi * mz
        mh_x = cth * mx + sth * mz_1
        mh_y = my_1
        psi = _wrap_pi(self.declination_rad - math.atan2(mh_y, mh_x))
        self._q = _normalised(quat_from_euler(phi, theta, psi))
        self._C = dcm_from_quat(self._q)
        self._v = np.array(vel_ned_m_s, dtype=float)
        self._p = np.array(pos_ned_m, dtype=float)
        self._bg = np.zeros(3)
        self._home_alt = float(home_alt_m)
        self._bb = float(baro_alt_m) - (self._home_alt - self._p[2])
        self._t = float(t_s)
        self._t_gps_pos_fused = self._t_gps_vel_fused = self._t
        n = self.noise
        sig = np.concatenate([
            [n.init_tilt_rad, n.init_tilt_rad, n.init_heading_rad],
            np.full(3, n.init_vel_m_s),
            np.asarray(n.gps_pos_m, float),
            np.full(3, n.gyro_bias_rad_s),
            [math.hypot(n.baro_m, n.gps_pos_m[2])],
            np.full(3, n.mag_bias_gauss),
        ])
        self.P = np.diag(sig ** 2)
        self.initialised = True

    # --------------------------------------------------------------- predict
    def predict(self, t_s, gyro_b_rad_s, accel_b_m_s2) -> None:
        """Strapdown step over (t_prev, t_s] with the sample at t_s held over it.

        q <- q (x) exp((omega_m - b_g) dt)           (exact rotation)
        v <- v + (C_mid f_m + g_ned) dt,  C_mid = (C_prev + C) / 2
        p <- p + (v_prev + v) dt / 2
        P <- F P F^T + Q
        A step with dt <= 0 or dt > 0.1 s only moves the clock (a gap is not
        integrated through).
        """
        omega = np.asarray(gyro_b_rad_s, dtype=float) - self._bg
        self._omega_b = omega
        dt = float(t_s) - self._t
        self._t = float(t_s)
        if not self.initialised or dt <= 0.0 or dt > 0.1:
            return
        wx, wy, wz = omega.tolist()
        self._q = _normalised(_quat_mul(self._q, _quat_exp(wx * dt, wy * dt, wz * dt)))
        C_prev = self._C
        C = dcm_from_quat(self._q)
        self._C = C
        f_ned = 0.5 * ((C_prev + C) @ np.asarray(accel_b_m_s2, dtype=float))
        fn, fe, fd = f_ned.tolist()
        # v <- v + (f + g) dt, p <- p + dt/2 (v_prev + v), component by component: numpy's
        # element-wise arithmetic of these arrays, the same operations on the same floats
        (vn, ve, vd), (pn, pe, pd), g = self._v.tolist(), self._p.tolist(), G_M_S2
        vn1, ve1, vd1 = vn + (fn + 0.0) * dt, ve + (fe + 0.0) * dt, vd + (fd + g) * dt
        h = 0.5 * dt
        self._v = np.array([vn1, ve1, vd1])
        self._p = np.array([pn + h * (vn + vn1), pe + h * (ve + ve1), pd + h * (vd + vd1)])

        F = self._F                      # identity outside the blocks set here
        F[ATT, BG] = C * -dt
        # -[f x] dt, then dp/dv = dt (one write: the entries of _F_AT)
        F[_F_AT] = (fd * dt, -fe * dt, -fd * dt, fn * dt, fe * dt, -fn * dt, dt, dt, dt)
        P = F @ self.P @ F.T
        P[self._diag, self._diag] += self._q_diag(dt)  # the diagonal: process noise of this step
        self.P = 0.5 * (P + P.T)

    def _q_diag(self, dt: float) -> np.ndarray:
        """Process noise added to the diagonal of P over a step of ``dt`` [s] (cached for the last
        few steps: a lockstep plant's dt takes a handful of values, its round-off)."""
        hit = self._q_cache.get(dt)
        if hit is not None:
            return hit
        n = self.noise
        q_att = (n.gyro_white_rad_s * dt) ** 2
        q_vel = (n.accel_white_m_s2 ** 2 + n.accel_vibration_m_s2 ** 2) * dt * dt
        q_bg = n.gyro_bias_walk_rad_s2 ** 2 * dt
        q_bb = n.baro_bias_walk_m_s ** 2 * dt
        q_bm = n.mag_bias_walk_gauss_s ** 2 * dt
        q = np.array((q_att, q_att, q_att, q_vel, q_vel, q_vel,
                      0.0, 0.0, 0.0, q_bg, q_bg, q_bg, q_bb, q_bm, q_bm, q_bm))
        if len(self._q_cache) >= 16:
            self._q_cache.clear()
        self._q_cache[dt] = q
        return q

    # ---------------------------------------------------------------- fusion
    def _fuse_scalar(self, h, y: float, R: float, dx: np.ndarray) -> None:
        """One scalar measurement y = h x + noise(R), symmetric update.

        K = P h / S, S = h P h + R, P <- P - (P h)(P h)^T / S: exactly
        symmetric, and for the optimal K equal to the Joseph form at a fraction
        of the cost.  ``h`` is a state index (H = unit row, the common case), a
        pair (i, j) of indices (H = unit row i - unit row j: the same sums as the
        full row's products, whose other terms are exact zeros) or a full row.
        ``y`` is the innovation about the nominal state; the correction dx of
        earlier scalars of the same sample is taken off first.
        """
        P = self.P
        if isinstance(h, int):
            Ph = P[:, h].copy()
            S = float(Ph[h]) + R
            hdx = float(dx[h])
        elif isinstance(h, tuple):
            i, j = h
            Ph = P[:, i] - P[:, j]
            S = float(Ph[i] - Ph[j]) + R
            hdx = float(dx[i] - dx[j])
        else:
            Ph = P @ h
            S = float(h @ Ph) + R
            hdx = float(h @ dx)
        dx += Ph * ((y - hdx) / S)
        P -= Ph[:, None] * (Ph / S)  # numpy's outer(Ph, Ph / S), without its wrapper
        # rounding must not leave a negative variance (EKF2 clamps the same way)
        if P.diagonal().min() < 1e-15:
            d = self._diag
            neg = P[d, d] < 1e-15
            P[d[neg], d[neg]] = 1e-15

    def _inject(self, dx: np.ndarray) -> None:
        """Move the error estimate into the nominal state: q <- exp(dtheta) (x) q, ..."""
        tx, ty, tz = dx[ATT].tolist()
        self._q = _normalised(_quat_mul(_quat_exp(tx, ty, tz), self._q))
        self._C = dcm_from_quat(self._q)
        self._v = self._v + dx[VEL]
        self._p = self._p + dx[POS]
        self._bg = self._bg + dx[BG]
        self._bb += float(dx[BB])
        self._bm = self._bm + dx[BM]

    def fuse_gps(self, pos_ned_m, vel_ned_m_s) -> dict:
        """GPS position and velocity, H = I on dp and dv, gated as two groups.

        Returns ``{"pos": ratios(3), "vel": ratios(3), "rejected": bool}``.  When
        a group is rejected and GPS has not been fused for more than
        ``GPS_RESET_TIMEOUT_S``, position and velocity are reset to the fix
        (cross-covariances zeroed), as EKF2 does after a long rejection or an
        outage the dead reckoning did not survive.
        """
        z = np.concatenate([np.asarray(pos_ned_m, float), np.asarray(vel_ned_m_s, float)])
        y = z - np.concatenate([self._p, self._v])
        idx = self._idx_gps
        S = self.P[idx, idx] + self._R_gps
        ratio = y * y / (self._gate2 * S)
        pos_ok = bool(np.all(ratio[:3] <= 1.0))
        vel_ok = bool(np.all(ratio[3:] <= 1.0))
        if not pos_ok:
            self.rejected["gps_pos"] += 1
        if not vel_ok:
            self.rejected["gps_vel"] += 1
        timed_out = ((not pos_ok and self._t - self._t_gps_pos_fused > GPS_RESET_TIMEOUT_S)
                     or (not vel_ok and self._t - self._t_gps_vel_fused > GPS_RESET_TIMEOUT_S))
        if timed_out:
            self._reset_to_gps(z)
        elif pos_ok or vel_ok:
            dx = np.zeros(N_STATES)
            for k in range(6):
                if (k < 3 and pos_ok) or (k >= 3 and vel_ok):
                    self._fuse_scalar(int(idx[k]), float(y[k]), float(self._R_gps[k]), dx)
            self._inject(dx)
        if pos_ok or timed_out:
            self._t_gps_pos_fused = self._t
        if vel_ok or timed_out:
            self._t_gps_vel_fused = self._t
        return {"pos": ratio[:3], "vel": ratio[3:], "rejected": not (pos_ok and vel_ok)}

    def _reset_to_gps(self, z: np.ndarray) -> None:
        self._p = z[:3].copy()
        self._v = z[3:].copy()
        P = self.P
        P[VEL.start:POS.stop, :] = 0.0
        P[:, VEL.start:POS.stop] = 0.0
        P[POS, POS] = np.diag(self._R_gps[:3])
        P[VEL, VEL] = np.diag(self._R_gps[3:])
        self.resets["gps"] += 1

    def fuse_baro(self, baro_alt_m) -> float:
        """Baro altitude = home_alt - p_D + b_baro; H = -1 on dp_D, +1 on db_baro.

        Returns the test ratio (> 1: rejected).
        """
        y = float(baro_alt_m) - (self._home_alt - self._p[2] + self._bb)
        R = self.noise.baro_m ** 2
        d = POS.start + 2
        S = self.P[d, d] + self.P[BB, BB] - 2.0 * self.P[d, BB] + R
        ratio = y * y / (self._gate2 * S)
        if ratio > 1.0:
            self.rejected["baro"] += 1
            return ratio
        dx = np.zeros(N_STATES)
        self._fuse_scalar((BB, d), y, R, dx)  # H = +1 on db_baro, -1 on dp_D
        self._inject(dx)
        return ratio

    def fuse_mag_heading(self, mag_b_gauss) -> float:
        """Heading-only magnetometer fusion (EKF2 MAG_TYPE heading).

        m_ned = C_nb m_b; y = wrap(declination - atan2(m_E, m_N)) = dtheta_D + noise,
        so H = 1 on the down component of dtheta: the field cannot pull the tilt.
        Returns the test ratio (> 1: rejected).
        """
        C = self._C
        m_ned = C @ (np.asarray(mag_b_gauss, dtype=float) - self._bm)
        n_, e_ = float(m_ned[0]), float(m_ned[1])
        h2 = n_ * n_ + e_ * e_
        if h2 < 1e-12:
            return 0.0
        y = _wrap_pi(self.declination_rad - math.atan2(e_, n_))
        # H: +1 on dtheta_D; on the body-axes bias, -(d atan2 / d m_ned) C (the bias turns with the body,
        # so turns tell it from a heading error)
        h = np.zeros(N_STATES)
        h[ATT.start + 2] = 1.0
        if self.mag_tilt_coupling:
            d_ = float(m_ned[2])  # a tilt error turns the strong vertical field into the horizontal
            h[ATT.start] = -n_ * d_ / h2
            h[ATT.start + 1] = -e_ * d_ / h2
        h[BM] = (e_ * C[0] - n_ * C[1]) / h2
        R = self.noise.mag_heading_rad ** 2
        S = float(h @ self.P @ h) + R
        ratio = y * y / (self._gate2 * S)
        if ratio > 1.0:
            self.rejected["mag"] += 1
            return ratio
        dx = np.zeros(N_STATES)
        self._fuse_scalar(h, y, R, dx)
        self._inject(dx)
        return ratio

    def fuse_air_velocity(self, vel_ned_m_s, sigma_m_s=None) -> dict:
        """Pseudo velocity (air velocity + wind estimate) for dead reckoning without GPS.

        H = I on dv, R = sigma^2 (default ``noise.air_velocity_m_s``); gated as a group.
        Returns ``{"vel": ratios(3), "rejected": bool}``.
        """
        sigma = self.noise.air_velocity_m_s if sigma_m_s is None else float(sigma_m_s)
        R = sigma * sigma
        y = np.asarray(vel_ned_m_s, dtype=float) - self._v
        S = self.P[self._diag[VEL], self._diag[VEL]] + R
        ratio = y * y / (self._gate2 * S)
        if np.any(ratio > 1.0):
            self.rejected["air_vel"] += 1
            return {"vel": ratio, "rejected": True}
        dx = np.zeros(N_STATES)
        for k in range(3):
            self._fuse_scalar(VEL.start + k, float(y[k]), R, dx)
        self._inject(dx)
        return {"vel": ratio, "rejected": False}

    # ------------------------------------------------------------- read-outs
    def shared_kinematics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(C_nb, vel_ned_m_s, pos_ned_m)`` as the filter holds them, without the copies the
        read-outs below make: read only.  Every update replaces these arrays and never changes
        them in place, so they keep the values of the moment they were taken."""
        return self._C, self._v, self._p

    @property
    def C_nb(self) -> np.ndarray:
        """Rotation body -> NED."""
        return self._C.copy()

    @property
    def quat_wxyz(self) -> np.ndarray:
        return np.array(self._q)

    @property
    def euler_rad(self) -> np.ndarray:
        """(phi, theta, psi) [rad], 3-2-1."""
        return euler_from_dcm(self._C)

    @property
    def vel_ned_m_s(self) -> np.ndarray:
        return self._v.copy()

    @property
    def pos_ned_m(self) -> np.ndarray:
        return self._p.copy()

    @property
    def alt_m(self) -> float:
        """Altitude above MSL [m] = home_alt - p_D."""
        return self._home_alt - float(self._p[2])

    @property
    def gyro_bias_rad_s(self) -> np.ndarray:
        return self._bg.copy()

    @property
    def baro_bias_m(self) -> float:
        return self._bb

    @property
    def mag_bias_gauss(self) -> np.ndarray:
        return self._bm.copy()

    @property
    def omega_b_rad_s(self) -> np.ndarray:
        """Last gyro sample less the estimated bias [rad/s]."""
        return self._omega_b.copy()

    @property
    def sigmas(self) -> dict:
        """1-sigma of the error state: att_rad (NED rotation), vel_m_s, pos_m, gyro_bias_rad_s, baro_bias_m."""
        s = np.sqrt(np.maximum(np.diag(self.P), 0.0))
        return {"att_rad": s[ATT], "vel_m_s": s[VEL], "pos_m": s[POS],
                "gyro_bias_rad_s": s[BG], "baro_bias_m": float(s[BB]), "mag_bias_gauss": s[BM]}
