"""Sensor periods in one compiled call (issue 9): :func:`run_periods`.

The stages of :meth:`hale_sitl.runtime.plant.Plant.step`, in its order, for ``n_periods`` sensor
periods at once:

1. actuators: y <- y + clip(k (target - y), -dmax, +dmax) (:mod:`.actuators`, the no-fault path);
2. integration: ``n_sub`` RK4 steps (``dynamics.rk4_steps``, the steps of ``rk4_trajectory``), and
   V = M(q)^-1 p of every physics step for the truth log: the solves the RK4 steps' first stages
   and the auxiliary stage do anyway (the numbers ``dynamics.velocities_rows`` gives), and the
   auxiliary stage's V is the next period's first stage's (one solve fewer per period), and its
   x_dot the next period's whole first stage when the inputs did not change (one right-hand side
   fewer: in batch the held command's lag settles to a fixed point);
3. the checks of the new state alone (finite, tips, pitch, altitude);
4. the environment at the new state: the tabulated ISA (:class:`~hale_sitl.environment.atmosphere.IsaTable`,
   the same interpolation) and the uniform wind;
5. the auxiliary stage (``dynamics.auxiliary``: V, x_dot, V_dot, C, the air-relative velocity) and
   its checks (stall fraction, Mach);
6. every sensor of :class:`~hale_sitl.sensors.models.SensorSuite` with its bias and white noise,
   the white draws taken in advance from each sensor's own seeded numpy stream
   (:meth:`~hale_sitl.sensors.models.Noise.take`: the numbers the per-period path draws, in the
   same order), and the wing sensors' low-pass filter.

The compiled functions called here are those of :func:`hale_sitl.model.dynamics.compiled` and the
wing sensors' kernel (the same code, so the same numbers: numba does not reassociate or fuse
floating-point operations).  The checks are screens: a period whose state is at (or within 1e-9
relative of) a bound is not done here; the call returns and the plant runs that period through its
per-period path, whose checks decide (and word the error) exactly as before.  Likewise a state the
kernel refuses (a singular or non-finite mass matrix raises) makes the plant redo the call's
periods one by one.

Sensor readings (one row per period, :data:`SAMPLE_NAMES`): the IMU's specific force and rate, the
barometer, the thermometer, the GPS position and the wing sensors are the per-period path's numbers
to the bit; the few that path takes from numpy's small matrix products (the magnetometer C m, the
GPS velocity C^T v, the airspeed |v_air| of the pitot, the tip accelerometers and root gauges of
the ELASTIC message) are written out as explicit sums here, equal to round-off (numpy's BLAS fuses
multiply-adds).  The plant hands out :class:`~hale_sitl.runtime.plant.PlantOutput` s from its
per-period path, so what an autopilot or a test sees is unchanged.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba.typed import List

from hale_sitl.model import dynamics
from hale_sitl.model.dynamics import ENV_G, ENV_RHO, ENV_SOUND_SPEED, ENV_WIND, auxiliary, rk4_steps, velocities
from hale_sitl.sensors.airdata import KELVIN
from hale_sitl.sensors.wing import _readings_kernel

CHECK_MARGIN = 1e-9
"""Relative margin of the screening checks: a value this close to a bound goes to the exact checks."""

STATUS_DONE, STATUS_STATE, STATUS_AIR = 0, 1, 2
"""What stopped :func:`run_periods` (the period it returns): all done, a state bound, an air bound."""

NOISE_SENSORS = ("accel", "gyro", "mag", "baro", "temp", "diff", "gps_pos", "gps_vel", "wing", "wing_set")
"""The noise sources of a :class:`~hale_sitl.sensors.models.SensorSuite`, in the order of the draw
tuple :func:`run_periods` takes (``wing_set``: ``suite.wing_sensors.noise``)."""
I_ACCEL, I_GYRO, I_MAG, I_BARO, I_TEMP, I_DIFF, I_GPS_POS, I_GPS_VEL, I_WING, I_WING_SET = range(len(NOISE_SENSORS))

SAMPLE_NAMES = ("accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z", "mag_x", "mag_y", "mag_z",
                "abs_pressure_pa", "diff_pressure_pa", "temperature_c",
                "gps_n_m", "gps_e_m", "gps_d_m", "gps_vn_m_s", "gps_ve_m_s", "gps_vd_m_s",
                "tip_accel_z_r_m_s2", "tip_accel_z_l_m_s2", "root_bending_moment_r_nm", "root_bending_moment_l_nm")
"""Columns of a period's sensor row (SI, body axes / NED; the GPS columns NaN between fixes), then
one column per wing sensor channel (``SensorSuite.wing_set.names``)."""
S_ACCEL, S_GYRO, S_MAG = 0, 3, 6
S_BARO, S_DIFF, S_TEMP = 9, 10, 11
S_GPS_POS, S_GPS_VEL = 12, 15
S_ELASTIC = 18
S_WING = len(SAMPLE_NAMES)


class PeriodConstants(NamedTuple):
    """What stays fixed over a run, for :func:`run_periods` (built by :func:`period_constants`)."""

    h: float
    n_sub: int
    gps_every: int
    # environment: the ISA table of IsaTable (same grid, same columns)
    origin_alt_m: float
    g: float
    isa_lo: float
    isa_step: float
    isa_rho: np.ndarray
    isa_a: np.ndarray
    isa_p: np.ndarray
    isa_T: np.ndarray
    isa_h_lo: float
    isa_h_hi: float
    # checks
    i_Z: int
    i_pitch: int
    tip_map: np.ndarray  # (n_state, 4): tip deflection r/l, tip twist r/l, linear in x
    tip_deflection_limit_m: float
    tip_twist_limit_rad: float
    pitch_limit_rad: float
    weight_n: float
    wing_area_m2: float
    cl_max_stall: float
    stall_fraction: float
    mach_limit: float
    # sensors: layout indices (from layout.py's slices)
    ix_R: np.ndarray
    ix_theta: np.ndarray
    iV_v: np.ndarray
    iV_w: np.ndarray
    ix_q_r: np.ndarray
    ix_q_l: np.ndarray
    iV_s_r: np.ndarray
    iV_s_l: np.ndarray
    r_imu: np.ndarray
    m_ned: np.ndarray
    U_tip: np.ndarray
    U2_root: np.ndarray
    EI_root: float
    Ct_r: np.ndarray  # wing -> body axes
    Ct_l: np.ndarray
    half_length_m: float
    wing_alpha: np.ndarray  # low-pass factor of every wing channel
    # wing sensors' kernel arguments (WingSensorSet._kernel_args)
    w_iq: np.ndarray
    w_ixi: np.ndarray
    w_is: np.ndarray
    w_ieta: np.ndarray
    w_U: np.ndarray
    w_U1: np.ndarray
    w_c_tw: np.ndarray
    w_twist: np.ndarray
    w_EIU2: np.ndarray
    w_ez: np.ndarray
    w_r0: np.ndarray
    w_Ct: np.ndarray
    w_accel: np.ndarray


def _idx(block) -> np.ndarray:
    return np.arange(block.start, block.stop, dtype=np.int64)


def period_constants(plant, limits: dict) -> PeriodConstants:
    """The :class:`PeriodConstants` of a plant (``limits``: the plant module's bounds by name)."""
    L, s, isa = plant.layout, plant.sensors, plant.isa
    c = np.ascontiguousarray
    ws = s.wing_set
    wa = tuple(c(a) for a in ws._kernel_args)
    return PeriodConstants(
        h=float(plant.h), n_sub=int(plant.config.substeps), gps_every=int(plant.gps_every),
        origin_alt_m=float(plant.origin.alt_m), g=float(plant.g), isa_lo=float(isa._lo), isa_step=float(isa._step),
        isa_rho=c(isa.rho, dtype=float), isa_a=c(isa.a, dtype=float), isa_p=c(isa.p, dtype=float),
        isa_T=c(isa.T, dtype=float), isa_h_lo=float(isa.h[0]), isa_h_hi=float(isa.h[-1]),
        i_Z=int(plant._i_Z), i_pitch=int(plant._i_pitch), tip_map=c(plant._tip_map, dtype=float),
        tip_deflection_limit_m=float(plant._tip_deflection_limit_m), tip_twist_limit_rad=float(limits["twist"]),
        pitch_limit_rad=float(limits["pitch"]), weight_n=float(plant._weight_n), wing_area_m2=float(plant._wing_area_m2),
        cl_max_stall=float(limits["cl_max"]), stall_fraction=float(limits["stall"]), mach_limit=float(limits["mach"]),
        ix_R=_idx(L.R), ix_theta=_idx(L.theta), iV_v=_idx(L.V_v), iV_w=_idx(L.V_omega), ix_q_r=_idx(L.q_r),
        ix_q_l=_idx(L.q_l), iV_s_r=_idx(L.V_s_r), iV_s_l=_idx(L.V_s_l),
        r_imu=c(s.r_imu, dtype=float), m_ned=c(s.m_ned, dtype=float), U_tip=c(s.U_tip, dtype=float),
        U2_root=c(s.U2_root, dtype=float), EI_root=float(s.EI_root), Ct_r=c(s.Ct["r"], dtype=float),
        Ct_l=c(s.Ct["l"], dtype=float), half_length_m=float(s.half_length_m),
        wing_alpha=c(np.atleast_1d(s.wing_sensors.alpha), dtype=float),
        w_iq=wa[0].astype(np.int64), w_ixi=wa[1].astype(np.int64), w_is=wa[2].astype(np.int64),
        w_ieta=wa[3].astype(np.int64), w_U=wa[4], w_U1=wa[5], w_c_tw=wa[6], w_twist=wa[7], w_EIU2=wa[8],
        w_ez=wa[9], w_r0=wa[10], w_Ct=wa[11], w_accel=wa[12])


# ------------------------------------------------------------------ the kernel (numba-compiled by compiled())
def _noisy(true_value, draws, row, j, bias, sigma, on):
    """Noise.apply of one component: true + bias + draw sigma (the same operations)."""
    if on == 0:
        return true_value
    return true_value + bias[j] + draws[row, j] * sigma[j]


def _specific_force3(vd, w, v, wd, g, r, out):
    """sensors.models._specific_force, the same operations in the same order."""
    c0 = w[1] * r[2] - w[2] * r[1]
    c1 = w[2] * r[0] - w[0] * r[2]
    c2 = w[0] * r[1] - w[1] * r[0]
    out[0] = vd[0] + (w[1] * v[2] - w[2] * v[1]) + (wd[1] * r[2] - wd[2] * r[1]) + (w[1] * c2 - w[2] * c1) - g[0]
    out[1] = vd[1] + (w[2] * v[0] - w[0] * v[2]) + (wd[2] * r[0] - wd[0] * r[2]) + (w[2] * c0 - w[0] * c2) - g[1]
    out[2] = vd[2] + (w[0] * v[1] - w[1] * v[0]) + (wd[0] * r[1] - wd[1] * r[0]) + (w[0] * c1 - w[1] * c0) - g[2]


def _tip_force_z(pc, Ct, q, s, sd, vd, w, v, wd, g):
    """SensorSuite._tip_specific_force_z with explicit sums."""
    zq = 0.0
    zd = 0.0
    zdd = 0.0
    for j in range(pc.U_tip.shape[0]):
        zq += pc.U_tip[j] * q[j]
        zd += pc.U_tip[j] * s[j]
        zdd += pc.U_tip[j] * sd[j]
    r = np.empty(3)
    for i in range(3):
        r[i] = Ct[i, 1] * pc.half_length_m + Ct[i, 2] * zq
    e0, e1, e2 = Ct[0, 2], Ct[1, 2], Ct[2, 2]
    f = np.empty(3)
    _specific_force3(vd, w, v, wd, g, r, f)
    return f[2] + 2.0 * (w[0] * (e1 * zd) - w[1] * (e0 * zd)) + e2 * zdd


def _period(k, xc, V_c, xdot_c, u_prev, prev_valid, un, env_c, wind, mt, pc, draws, rows, bias, sigma, noise_on,
            filtered, with_sensors, traj, V_rows, env_n, xdot_o, V_o, Vd_o, C_o, air_o, f_o, row):
    """Stages 2-6 of the sensor period ``k`` from state ``xc`` (velocities ``V_c``, environment
    ``env_c``) under the inputs ``un`` the actuators give over it.  ``xdot_c``: the auxiliary
    stage's x_dot of ``xc`` under the inputs ``u_prev`` (valid when ``prev_valid``), the period's
    first RK4 stage when ``un`` is ``u_prev`` bit for bit.  Writes the physics steps' states
    (``traj``, (n_sub, n_state)) and V (``V_rows``, rows < n_sub - 1), the new state's environment
    (``env_n``) and auxiliary stage (``xdot_o``, ``V_o``, ``Vd_o``, ``C_o``, ``air_o``; ``f_o``
    the true specific force at the IMU) and, when ``with_sensors``, its sensor row (``row``; the
    white draw of sensor i is ``draws[i][rows[i]]``; ``filtered`` updated in place).  Returns
    :data:`STATUS_DONE`, or the status of a screen that may cross a bound (nothing of the sensors
    written then)."""
    n_sub, h = pc.n_sub, pc.h
    n_in = un.shape[0]
    # 2. integration from t = k n_sub h (Plant.step's time of the period's start)
    t = (k * n_sub) * h
    # the auxiliary stage's x_dot is the first RK4 stage when the inputs did not change (bit for
    # bit: held commands settle to a fixed point of the lag within a few periods)
    same = prev_valid
    for i in range(n_in):
        if not (un[i] == u_prev[i] and math.copysign(1.0, un[i]) == math.copysign(1.0, u_prev[i])):
            same = False
    rk4_steps(t, xc, V_c, un, env_c, mt, h, n_sub, traj, V_rows, xdot_c, same)
    xn = traj[n_sub - 1]
    # 3. checks of the state alone (screens; the plant's checks decide)
    for i in range(xn.shape[0]):
        if not math.isfinite(xn[i]):
            return STATUS_STATE
    lim_d = pc.tip_deflection_limit_m * (1.0 - CHECK_MARGIN)
    lim_t = pc.tip_twist_limit_rad * (1.0 - CHECK_MARGIN)
    for c in range(4):
        tv = 0.0
        for i in range(xn.shape[0]):
            tv += xn[i] * pc.tip_map[i, c]
        if abs(tv) > (lim_d if c < 2 else lim_t):
            return STATUS_STATE
    if abs(xn[pc.i_pitch]) > pc.pitch_limit_rad * (1.0 - CHECK_MARGIN):
        return STATUS_STATE
    alt = pc.origin_alt_m - xn[pc.i_Z]
    fi = (alt - pc.isa_lo) / pc.isa_step
    ii = math.floor(fi)
    if not (pc.isa_h_lo < alt < pc.isa_h_hi and 0 <= ii < pc.isa_rho.shape[0] - 1):
        return STATUS_STATE
    # 4. environment at the new state (IsaTable.__call__, environment_vector)
    wf = fi - ii
    rho = pc.isa_rho[ii] + wf * (pc.isa_rho[ii + 1] - pc.isa_rho[ii])
    a_snd = pc.isa_a[ii] + wf * (pc.isa_a[ii + 1] - pc.isa_a[ii])
    p_air = pc.isa_p[ii] + wf * (pc.isa_p[ii + 1] - pc.isa_p[ii])
    T_air = pc.isa_T[ii] + wf * (pc.isa_T[ii + 1] - pc.isa_T[ii])
    env_n[ENV_RHO] = rho
    env_n[ENV_SOUND_SPEED] = a_snd
    env_n[ENV_G] = pc.g
    for i in range(3):
        env_n[ENV_WIND + i] = wind[i]
    # 5. the auxiliary stage and its checks
    t_new = (k * n_sub + n_sub) * h
    xdot, V, Vd, C, air_b = auxiliary(t_new, xn, un, env_n, mt)
    tas = math.sqrt(air_b[0] * air_b[0] + air_b[1] * air_b[1] + air_b[2] * air_b[2])
    v_stall = math.sqrt(2.0 * pc.weight_n / (rho * pc.wing_area_m2 * pc.cl_max_stall))
    if not tas >= pc.stall_fraction * v_stall * (1.0 + CHECK_MARGIN):
        return STATUS_AIR
    if tas / a_snd >= pc.mach_limit * (1.0 - CHECK_MARGIN):
        return STATUS_AIR
    xdot_o[:] = xdot
    V_o[:] = V
    Vd_o[:] = Vd
    C_o[:, :] = C
    air_o[:] = air_b
    # 6. sensors (SensorSuite.kinematics, gps, imu, elastic, wing_sensors.read)
    g_b = np.empty(3)
    vd = np.empty(3)
    w = np.empty(3)
    v = np.empty(3)
    wd = np.empty(3)
    for i in range(3):
        g_b[i] = C[i, 2] * pc.g  # C @ (0, 0, g)
        vd[i] = Vd[pc.iV_v[i]]
        w[i] = V[pc.iV_w[i]]
        v[i] = V[pc.iV_v[i]]
        wd[i] = Vd[pc.iV_w[i]]
    _specific_force3(vd, w, v, wd, g_b, pc.r_imu, f_o)
    if not with_sensors:
        return STATUS_DONE
    if (k + 1) % pc.gps_every == 0:
        dg, dv = draws[I_GPS_POS], draws[I_GPS_VEL]
        for i in range(3):
            row[S_GPS_POS + i] = _noisy(xn[pc.ix_R[i]], dg, rows[I_GPS_POS], i, bias[I_GPS_POS], sigma[I_GPS_POS],
                                        noise_on[I_GPS_POS])
            vn = C[0, i] * v[0] + C[1, i] * v[1] + C[2, i] * v[2]  # C^T v
            row[S_GPS_VEL + i] = _noisy(vn, dv, rows[I_GPS_VEL], i, bias[I_GPS_VEL], sigma[I_GPS_VEL],
                                        noise_on[I_GPS_VEL])
    else:
        for i in range(6):
            row[S_GPS_POS + i] = np.nan
    row[S_BARO] = _noisy(p_air, draws[I_BARO], rows[I_BARO], 0, bias[I_BARO], sigma[I_BARO], noise_on[I_BARO])
    for i in range(3):
        row[S_ACCEL + i] = _noisy(f_o[i], draws[I_ACCEL], rows[I_ACCEL], i, bias[I_ACCEL], sigma[I_ACCEL],
                                  noise_on[I_ACCEL])
        row[S_GYRO + i] = _noisy(w[i], draws[I_GYRO], rows[I_GYRO], i, bias[I_GYRO], sigma[I_GYRO], noise_on[I_GYRO])
        mv = C[i, 0] * pc.m_ned[0] + C[i, 1] * pc.m_ned[1] + C[i, 2] * pc.m_ned[2]
        row[S_MAG + i] = _noisy(mv, draws[I_MAG], rows[I_MAG], i, bias[I_MAG], sigma[I_MAG], noise_on[I_MAG])
    q_dyn = 0.5 * rho * tas * tas
    row[S_DIFF] = _noisy(q_dyn, draws[I_DIFF], rows[I_DIFF], 0, bias[I_DIFF], sigma[I_DIFF], noise_on[I_DIFF])
    row[S_TEMP] = _noisy(T_air, draws[I_TEMP], rows[I_TEMP], 0, bias[I_TEMP], sigma[I_TEMP], noise_on[I_TEMP]) - KELVIN
    # ELASTIC: tip accelerometers and root gauges
    nb = pc.ix_q_r.shape[0]
    qr, ql, sr, sl, sdr, sdl = np.empty(nb), np.empty(nb), np.empty(nb), np.empty(nb), np.empty(nb), np.empty(nb)
    for j in range(nb):
        qr[j], ql[j] = xn[pc.ix_q_r[j]], xn[pc.ix_q_l[j]]
        sr[j], sl[j] = V[pc.iV_s_r[j]], V[pc.iV_s_l[j]]
        sdr[j], sdl[j] = Vd[pc.iV_s_r[j]], Vd[pc.iV_s_l[j]]
    mr = 0.0
    ml = 0.0
    for j in range(nb):
        mr += pc.U2_root[j] * qr[j]
        ml += pc.U2_root[j] * ql[j]
    el = (_tip_force_z(pc, pc.Ct_r, qr, sr, sdr, vd, w, v, wd, g_b),
          _tip_force_z(pc, pc.Ct_l, ql, sl, sdl, vd, w, v, wd, g_b), pc.EI_root * mr, pc.EI_root * ml)
    for i in range(4):
        row[S_ELASTIC + i] = _noisy(el[i], draws[I_WING], rows[I_WING], i, bias[I_WING], sigma[I_WING],
                                    noise_on[I_WING])
    # wing sensors: true readings -> low-pass -> bias + white noise (WingSensors.read)
    n_wing = pc.w_U.shape[0]
    if n_wing:
        true = _readings_kernel(xn, V, Vd, w, wd, v, vd, g_b, pc.w_iq, pc.w_ixi, pc.w_is, pc.w_ieta, pc.w_U,
                                pc.w_U1, pc.w_c_tw, pc.w_twist, pc.w_EIU2, pc.w_ez, pc.w_r0, pc.w_Ct, pc.w_accel)
        for i in range(n_wing):
            filtered[i] += pc.wing_alpha[i] * (true[i] - filtered[i])
            row[S_WING + i] = _noisy(filtered[i], draws[I_WING_SET], rows[I_WING_SET], i, bias[I_WING_SET],
                                     sigma[I_WING_SET], noise_on[I_WING_SET])
    return STATUS_DONE


def run_periods(n_periods, k0, x, u, target, klag, dmax, wind, env, mt, pc, draws, bias, sigma, noise_on,
                filtered, with_sensors, with_velocities, traj_out, V_out, u_out, samples_out):
    """Up to ``n_periods`` sensor periods from step index ``k0`` (state ``x``, inputs ``u``, the
    environment ``env`` of ``x``).  Writes the physics steps' states (``traj_out``, (n_periods
    n_sub, n_state)), their V (``V_out``, when ``with_velocities``), each period's inputs
    (``u_out``) and sensor row (``samples_out``, when ``with_sensors``; ``filtered``, the wing
    filter's state, is updated in place).  Returns (periods done, status, env of the last state
    done): a period that may cross a bound is not done (status :data:`STATUS_STATE` or
    :data:`STATUS_AIR`, the plant's exact checks take it).  Stage 1 (the actuators) here, stages
    2-6 by :func:`_period`, the one-period kernel of ``Plant.step`` (one code for both paths: the
    white draw of period ``p`` is row ``p`` of each sensor's draws, the GPS's row the fixes so far)."""
    n_sub = pc.n_sub
    n_in = u.shape[0]
    m = x.shape[0]
    xc = x.copy()
    uc = u.copy()
    un = np.empty(n_in)
    env_c = env.copy()
    env_n = env.copy()
    traj = np.empty((n_sub, m))
    V_rows = np.empty((n_sub, mt.nV))
    # the auxiliary stage's V, x_dot of the period's new state, which the next period starts from
    # (V_c = V_o, xdot_c = xdot_o: _period reads them before it writes them)
    V_c = velocities(xc, mt)
    xdot_c = np.zeros(m)  # valid from the second period on
    Vd_o = np.empty(mt.nV)
    C_o = np.empty((3, 3))
    air_o = np.empty(3)
    f_o = np.empty(3)
    rows = np.zeros(len(NOISE_SENSORS), np.int64)
    no_row = np.empty(S_WING + pc.w_U.shape[0])
    i_gps = 0
    for p in range(n_periods):
        k = k0 + p
        # 1. actuators (ActuatorModel.advance without faults)
        for i in range(n_in):
            du = klag[i] * (target[i] - uc[i])
            if du < -dmax[i]:
                du = -dmax[i]
            elif du > dmax[i]:
                du = dmax[i]
            un[i] = uc[i] + du
        for i in range(len(NOISE_SENSORS)):
            rows[i] = i_gps if i == I_GPS_POS or i == I_GPS_VEL else p
        status = _period(k, xc, V_c, xdot_c, uc, p > 0, un, env_c, wind, mt, pc, draws, rows, bias, sigma, noise_on,
                         filtered, with_sensors, traj, V_rows, env_n, xdot_c, V_c, Vd_o, C_o, air_o, f_o,
                         samples_out[p] if with_sensors else no_row)
        if status != STATUS_DONE:
            return p, status, env_c
        # the period is done: commit
        for i in range(n_sub):
            traj_out[p * n_sub + i] = traj[i]
        if with_velocities:  # V of every physics step: the RK4 steps' first stages', the auxiliary stage's
            for i in range(n_sub - 1):
                V_out[p * n_sub + i] = V_rows[i]
            V_out[p * n_sub + n_sub - 1] = V_c
        for i in range(n_in):
            uc[i] = un[i]
            u_out[p, i] = un[i]
        xc[:] = traj[n_sub - 1]
        env_c[:] = env_n
        if with_sensors and (k + 1) % pc.gps_every == 0:
            i_gps += 1
    return n_periods, STATUS_DONE, env_c


def make_holder(mt, pc, bias, sigma):
    """The run's constants (tensors, period constants, the noise sources' bias and sigma) in a
    numba typed list: a compiled call unboxes the list in ~2 us, the ~100 arrays themselves in ~10
    (:func:`step_period` takes it once per sensor period)."""
    h = List()
    h.append((mt, pc, bias, sigma))
    return h


def step_period(holder, k, xc, V_c, xdot_c, u_prev, prev_valid, un, env_c, wind, draws, rows, noise_on, filtered,
                traj, V_rows, env_n, xdot_o, V_o, Vd_o, C_o, air_o, f_o, row):
    """:func:`_period` with sensors, its constants from ``holder`` (:func:`make_holder`)."""
    mt, pc, bias, sigma = holder[0]
    return _period(k, xc, V_c, xdot_c, u_prev, prev_valid, un, env_c, wind, mt, pc, draws, rows, bias, sigma,
                   noise_on, filtered, True, traj, V_rows, env_n, xdot_o, V_o, Vd_o, C_o, air_o, f_o, row)


_COMPILED = None
"""The compiled namespace of :func:`compiled` (a process-wide memo of compiled functions only, as
``dynamics._COMPILED``)."""
_FUNCTIONS = ("_noisy", "_specific_force3", "_tip_force_z", "_period", "run_periods", "make_holder",
              "step_period")

_OPTIONS = {"_period": {"inline": "always"}}
"""``_period`` inlined (numba IR) into its two callers, :func:`run_periods`'s loop and
:func:`step_period`: as a call it passes the tensors and the run's constants (~100 arrays) once per
period, which made the batch loop ~10 % slower than its stages written out in the loop (measured,
tools/bench_rhs.py); inlined it is as fast, and the stages are written once."""


def compiled():
    """:func:`run_periods` and its helpers compiled by numba (cached on disk), in a namespace where
    ``dynamics`` is the compiled kernel and ``_readings_kernel`` the wing sensors' compiled kernel:
    the same source, rebound (as :func:`hale_sitl.model.dynamics.compiled`); the module's own
    functions are the plain-numpy form of the same code."""
    global _COMPILED
    if _COMPILED is None:
        from hale_sitl.sensors import wing

        k = dynamics.compiled()
        ns = dict(globals())
        ns.update(rk4_steps=k.rk4_steps, velocities=k.velocities, auxiliary=k.auxiliary,
                  _readings_kernel=wing._compiled_kernel())
        out = dynamics.njit_functions(_FUNCTIONS, ns, __name__, _OPTIONS)
        _drop_stale_cache([ns[name] for name in _FUNCTIONS], wing)
        _COMPILED = out
    return _COMPILED


def _drop_stale_cache(dispatchers, wing) -> None:
    """numba's on-disk cache of a function is keyed on its own source file only, but the compiled
    period inlines the kernel of dynamics.py and the wing sensors' of wing.py: when any of the three
    sources changed since the cache was written, empty it (the next call compiles again)."""
    import hashlib
    from pathlib import Path

    digest = hashlib.sha256(b"".join(Path(m.__file__).read_bytes() for m in (dynamics, wing))
                            + Path(__file__).read_bytes()).hexdigest()
    try:
        stamp = Path(dispatchers[0]._cache._cache_path) / "period_kernel_sources.sha256"
    except AttributeError:  # another numba: no cache to check
        return
    try:
        if stamp.read_text() == digest:
            return
    except OSError:
        pass
    for d in dispatchers:
        d._cache.flush()
    try:
        stamp.write_text(digest)
    except OSError:
        pass
