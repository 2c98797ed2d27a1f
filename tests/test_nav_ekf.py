"""Navigation EKF against a synthetic flight with analytic kinematics.

The truth is written in closed form (straight, a 10 deg bank turn with a
climb, straight again): attitude, body rates from the Euler rates and the
acceleration from the derivative of the velocity, so the IMU samples are
exact and independent of the filter's strapdown.  Position is the velocity
integrated by Simpson's rule on a grid twice as fine as the IMU (error
~ dt^4, far below the GPS noise).  Sensors carry seeded white noise at the
filter's own 1-sigma figures (so NEES can test consistency) and a constant
gyro bias.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from autopilot.nav_ekf import ATT, NavEKF, NavNoise

G = 9.80665
V_M_S = 50.0
DT_IMU = 1.0 / 250.0
F_GPS_HZ = 10
M_NED = np.array([0.216, 0.0, 0.424])
HOME_ALT_M = 18000.0
GYRO_BIAS = np.array([4e-4, -3e-4, 5e-4])
MAG_BIAS_GAUSS = np.array([0.004, -0.003, 0.005])
"""A magnetometer turn-on bias of the plant's size (0.005 G 1-sigma per axis): about 1 deg of heading."""
MAG_WHITE_GAUSS = 0.002
BARO_BIAS_M = 3.0
T_END_S = 240.0
T_CONVERGED_S = 60.0
PSI0 = math.radians(30.0)
ALPHA = math.radians(2.0)           # pitch above the flight path
BANK = math.radians(10.0)
GAMMA_CLIMB = math.radians(1.5)     # ~1.3 m/s climb in the turn
T_IN, T_OUT, T_RAMP = 40.0, 180.0, 5.0


# ----------------------------------------------------------- analytic truth
def _ramp(t):
    """Shape 0 -> 1 -> 0: smoothstep in over [T_IN, T_IN+T_RAMP], out over [T_OUT-T_RAMP, T_OUT].

    Returns s, ds/dt and the integral of s from 0 to t (all closed form).
    """
    def up(u):   # smoothstep 3u^2 - 2u^3 on u in [0, 1], its derivative and integral
        u = np.clip(u, 0.0, 1.0)
        return 3 * u**2 - 2 * u**3, 6 * u - 6 * u**2, u**3 - 0.5 * u**4

    u1 = (t - T_IN) / T_RAMP
    u2 = (t - (T_OUT - T_RAMP)) / T_RAMP
    s1, d1, i1 = up(u1)
    s2, d2, i2 = up(u2)
    lin1 = np.where(u1 > 1, t - T_IN - T_RAMP, 0.0)     # time spent after the up-ramp
    lin2 = np.where(u2 > 1, t - T_OUT, 0.0)
    s = s1 - s2
    ds = (d1 - d2) / T_RAMP
    integral = T_RAMP * (i1 - i2) + lin1 - lin2
    return s, ds, integral


def truth(t):
    """Euler angles, body rates, v_ned, a_ned at times t (arrays of shape (n, 3))."""
    s, ds, si = _ramp(t)
    b = math.tan(BANK) * s                   # tan(phi) follows the shape: psi integrates in closed form
    phi = np.arctan(b)
    phi_dot = math.tan(BANK) * ds / (1 + b * b)
    psi_dot = G * b / V_M_S                  # coordinated turn
    psi = PSI0 + G * math.tan(BANK) * si / V_M_S
    gamma = GAMMA_CLIMB * s
    gamma_dot = GAMMA_CLIMB * ds
    theta = gamma + ALPHA
    theta_dot = gamma_dot
    p = phi_dot - psi_dot * np.sin(theta)
    q = theta_dot * np.cos(phi) + psi_dot * np.sin(phi) * np.cos(theta)
    r = -theta_dot * np.sin(phi) + psi_dot * np.cos(phi) * np.cos(theta)
    cg, sg, cp, sp = np.cos(gamma), np.sin(gamma), np.cos(psi), np.sin(psi)
    v = V_M_S * np.stack([cg * cp, cg * sp, -sg], axis=1)
    a = V_M_S * np.stack([-sg * gamma_dot * cp - cg * sp * psi_dot,
                          -sg * gamma_dot * sp + cg * cp * psi_dot,
                          -cg * gamma_dot], axis=1)
    return np.stack([phi, theta, psi], axis=1), np.stack([p, q, r], axis=1), v, a


def dcm_nb(euler):
    """C_nb = Rz(psi) Ry(theta) Rx(phi) for an (n, 3) array -> (n, 3, 3)."""
    phi, th, psi = euler.T
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(psi), np.sin(psi)
    C = np.empty((len(phi), 3, 3))
    C[:, 0, 0] = ct * cp
    C[:, 0, 1] = sf * st * cp - cf * sp
    C[:, 0, 2] = cf * st * cp + sf * sp
    C[:, 1, 0] = ct * sp
    C[:, 1, 1] = sf * st * sp + cf * cp
    C[:, 1, 2] = cf * st * sp - sf * cp
    C[:, 2, 0] = -st
    C[:, 2, 1] = sf * ct
    C[:, 2, 2] = cf * ct
    return C


def flight(t_end=T_END_S):
    """Truth on the IMU grid; IMU samples at t_k are the values at mid-interval (delta-angle convention)."""
    n = int(round(t_end / DT_IMU))
    t = np.arange(n + 1) * DT_IMU
    euler, _, v, _ = truth(t)
    euler_mid, omega_mid, v_mid, a_mid = truth(t - 0.5 * DT_IMU)
    C_mid = dcm_nb(euler_mid)
    f_b = np.einsum("kji,kj->ki", C_mid, a_mid - np.array([0.0, 0.0, G]))   # C_bn (a - g)
    # position: Simpson over [t_{k-1}, t_k] with the mid-point velocity
    dp = DT_IMU / 6.0 * (v[:-1] + 4.0 * v_mid[1:] + v[1:])
    pos = np.vstack([np.zeros(3), np.cumsum(dp, axis=0)])
    return dict(t=t, euler=euler, C=dcm_nb(euler), v=v, pos=pos, gyro=omega_mid, accel=f_b)


# ------------------------------------------------------------------ runner
def run(noise: NavNoise, seed=1, *, t_end=T_END_S, gps_gap=None, air_bias=np.zeros(3),
        glitch_at=None, heading_error_rad=math.radians(10.0)):
    """Fly the filter over the synthetic flight; returns histories sampled at 10 Hz."""
    rng = np.random.default_rng(seed)
    tr = flight(t_end)
    t, n = tr["t"], len(tr["t"])
    gyro = tr["gyro"] + GYRO_BIAS + rng.normal(0.0, noise.gyro_white_rad_s, (n, 3))
    accel_sigma = math.hypot(noise.accel_white_m_s2, noise.accel_vibration_m_s2)
    accel = tr["accel"] + rng.normal(0.0, accel_sigma, (n, 3))
    mag_sigma = MAG_WHITE_GAUSS  # the plant's magnetometer: white 0.002 G and a turn-on bias per axis
    decim = int(round(1.0 / (F_GPS_HZ * DT_IMU)))

    ekf = NavEKF(noise)
    # initial mag sample as if the heading were wrong by heading_error_rad
    e0 = tr["euler"][0] + [0.0, 0.0, heading_error_rad]
    mag0 = dcm_nb(e0[None, :])[0].T @ M_NED
    gps_p0 = tr["pos"][0] + rng.normal(0.0, noise.gps_pos_m)
    ekf.initialise(t[0], accel[0], mag0, gps_p0, tr["v"][0] + rng.normal(0.0, noise.gps_vel_m_s, 3),
                   HOME_ALT_M - tr["pos"][0, 2] + BARO_BIAS_M + rng.normal(0.0, noise.baro_m), HOME_ALT_M)
    init_err = ekf.euler_rad - tr["euler"][0]
    hist = {k: [] for k in ("t", "att_err", "euler_err", "v_err", "p_err", "P_att", "bias", "gps")}
    for k in range(1, n):
        ekf.predict(t[k], gyro[k], accel[k])
        if k % decim:
            continue
        C = tr["C"][k]
        in_gap = gps_gap is not None and gps_gap[0] <= t[k] < gps_gap[1]
        if in_gap:
            v_air = tr["v"][k] + air_bias + rng.normal(0.0, 0.3, 3)
            ekf.fuse_air_velocity(v_air)
        else:
            gps_p = tr["pos"][k] + rng.normal(0.0, noise.gps_pos_m)
            if glitch_at is not None and abs(t[k] - glitch_at) < 1e-9:
                gps_p = gps_p + [50.0, 0.0, 0.0]
            res = ekf.fuse_gps(gps_p, tr["v"][k] + rng.normal(0.0, noise.gps_vel_m_s, 3))
            hist["gps"].append((t[k], res["rejected"]))
        ekf.fuse_baro(HOME_ALT_M - tr["pos"][k, 2] + BARO_BIAS_M + rng.normal(0.0, noise.baro_m))
        ekf.fuse_mag_heading(C.T @ M_NED + MAG_BIAS_GAUSS + rng.normal(0.0, mag_sigma, 3))
        # error as a NED-frame rotation: C_true C_est^T = I + [e x]
        E = C @ ekf.C_nb.T
        hist["t"].append(t[k])
        hist["att_err"].append(0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]]))
        de = ekf.euler_rad - tr["euler"][k]
        de[2] = (de[2] + math.pi) % (2 * math.pi) - math.pi
        hist["euler_err"].append(de)
        hist["v_err"].append(ekf.vel_ned_m_s - tr["v"][k])
        hist["p_err"].append(ekf.pos_ned_m - tr["pos"][k])
        hist["P_att"].append(ekf.P[ATT, ATT].copy())
        hist["bias"].append(ekf.gyro_bias_rad_s)
    out = {k: np.array(v) for k, v in hist.items() if k != "gps"}
    out["gps"] = hist["gps"]
    out["init_euler_err"] = init_err
    out["ekf"] = ekf
    return out


@pytest.fixture(scope="module")
def nominal():
    return run(NavNoise(), seed=1, glitch_at=200.0)


@pytest.fixture(scope="module")
def gps_loss():
    return run(NavNoise(), seed=2, t_end=170.0, gps_gap=(100.0, 130.0), air_bias=np.array([0.4, -0.3, 0.0]))


def _rms(x, axis=0):
    return np.sqrt(np.mean(np.square(x), axis=axis))


# ------------------------------------------------------------------- tests
def test_truth_is_self_consistent():
    """The analytic IMU integrates back to the analytic velocity (checks the test, not the filter)."""
    tr = flight(60.0)
    a = np.einsum("kij,kj->ki", dcm_nb(truth(tr["t"] - 0.5 * DT_IMU)[0]), tr["accel"]) + [0, 0, G]
    v = tr["v"][0] + np.cumsum(a[1:] * DT_IMU, axis=0)
    assert np.max(np.abs(v - tr["v"][1:])) < 1e-3
    assert np.max(np.abs(np.linalg.norm(tr["v"], axis=1) - V_M_S)) < 1e-9


def test_initialise_recovers_attitude_from_gravity_and_field():
    """Noise-free alignment at an arbitrary attitude returns it exactly."""
    euler = np.array([math.radians(12.0), math.radians(-7.0), math.radians(-140.0)])
    C = dcm_nb(euler[None, :])[0]
    decl = math.radians(4.0)
    m_ned = np.array([0.216 * math.cos(decl), 0.216 * math.sin(decl), 0.424])
    ekf = NavEKF(declination_rad=decl)
    ekf.initialise(0.0, C.T @ [0.0, 0.0, -G], C.T @ m_ned, [0, 0, 0], [50, 0, 0], HOME_ALT_M, HOME_ALT_M)
    assert np.allclose(ekf.euler_rad, euler, atol=1e-12)
    assert np.allclose(ekf.C_nb, C, atol=1e-12)
    assert ekf.baro_bias_m == pytest.approx(0.0)


def test_converges_from_wrong_heading(nominal):
    h = nominal
    ok = h["t"] > T_CONVERGED_S
    rms_euler = np.degrees(_rms(h["euler_err"][ok]))
    rms_v = _rms(h["v_err"][ok])
    bias = h["bias"][-1]
    print(f"\nRMS after {T_CONVERGED_S:.0f} s: roll {rms_euler[0]:.3f} deg, pitch {rms_euler[1]:.3f} deg, "
          f"heading {rms_euler[2]:.3f} deg; velocity {rms_v} m/s; pos {_rms(h['p_err'][ok])} m")
    print(f"gyro bias estimate {bias} vs true {GYRO_BIAS} rad/s")
    assert abs(np.degrees(h["init_euler_err"][2])) > 9.0         # it did start wrong
    assert rms_euler[0] < 0.2 and rms_euler[1] < 0.2
    assert rms_euler[2] < 1.0
    assert np.all(rms_v < 0.1)
    assert np.all(np.abs(bias - GYRO_BIAS) < 0.3 * np.abs(GYRO_BIAS))


def test_attitude_nees_consistent(nominal):
    """Average NEES of the attitude error within a two-sided 99 % chi-square band.

    Samples 20 s apart after convergence, taken as independent.  The heading
    error decorrelates slowly (the gyro random walk against 0.05 rad of mag
    noise at 10 Hz gives a time constant of tens of seconds): over seeds 1-8
    the mean NEES spread is that of ~9 independent samples, not of all 1800.
    """
    h = nominal
    idx = np.flatnonzero(h["t"] > T_CONVERGED_S)[::200]
    nees = np.array([e @ np.linalg.solve(P, e) for e, P in zip(h["att_err"][idx], h["P_att"][idx])])
    n = len(idx)
    lo, hi = chi2.ppf([0.005, 0.995], 3 * n) / n
    print(f"\nattitude NEES mean {nees.mean():.2f} over {n} samples, band [{lo:.2f}, {hi:.2f}]")
    assert lo < nees.mean() < hi


def test_gps_glitch_rejected(nominal):
    h = nominal
    ekf = h["ekf"]
    rejected_at = [t for t, rej in h["gps"] if rej]
    assert rejected_at == [pytest.approx(200.0)]
    assert ekf.rejected["gps_pos"] == 1 and ekf.resets["gps"] == 0
    after = (h["t"] >= 200.0) & (h["t"] < 202.0)
    assert np.max(np.abs(h["p_err"][after])) < 3.0                # the 50 m never got in


def test_gps_loss_dead_reckoning(gps_loss):
    """30 s without GPS on air-velocity pseudo-measurements biased by a 0.5 m/s wind error."""
    h = gps_loss
    ekf = h["ekf"]
    t = h["t"]
    gap = (t >= 100.0) & (t < 130.0)
    drift = np.max(np.linalg.norm(h["p_err"][gap, :2], axis=1))
    back = t > 140.0
    after = np.max(np.linalg.norm(h["p_err"][back, :2], axis=1))
    alt_gap = np.max(np.abs(h["p_err"][gap, 2]))
    print(f"\nGPS loss 30 s: horizontal drift max {drift:.1f} m, vertical {alt_gap:.1f} m; "
          f"10 s after return max {after:.2f} m; resets {ekf.resets}, rejected {ekf.rejected}")
    assert drift < 20.0
    assert alt_gap < 5.0
    assert after < 2.0               # GPS horizontal sigma 0.5 m
    assert ekf.rejected["air_vel"] == 0


def test_timing_benchmark():
    ekf = NavEKF()
    ekf.initialise(0.0, [0.0, 0.0, -G], M_NED, [0, 0, 0], [50, 0, 0], HOME_ALT_M, HOME_ALT_M)
    gyro, accel = np.array([1e-3, 2e-3, 3e-2]), np.array([0.1, 0.0, -G])
    n = 5000
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        ekf.predict(k * DT_IMU, gyro, accel)
    us_predict = (time.perf_counter() - t0) / n * 1e6
    timings = {}
    for name, call in (("gps", lambda: ekf.fuse_gps(ekf.pos_ned_m, ekf.vel_ned_m_s)),
                       ("baro", lambda: ekf.fuse_baro(ekf.alt_m + ekf.baro_bias_m)),
                       ("mag", lambda: ekf.fuse_mag_heading(ekf.C_nb.T @ M_NED)),
                       ("air", lambda: ekf.fuse_air_velocity(ekf.vel_ned_m_s))):
        t0 = time.perf_counter()
        for _ in range(500):
            call()
        timings[name] = (time.perf_counter() - t0) / 500 * 1e6
    print(f"\npredict {us_predict:.1f} us; fuse " + ", ".join(f"{k} {v:.1f} us" for k, v in timings.items()))
    assert np.all(np.linalg.eigvalsh(ekf.P) > 0)


def test_no_scipy_or_plant_import():
    root = Path(__file__).resolve().parents[1]
    code = ("import autopilot.nav_ekf, sys; "
            "print([m for m in sys.modules if m.startswith(('scipy','hale_sitl'))])")
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
