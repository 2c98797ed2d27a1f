"""Wind at every aerodynamic point (issue 10): the kernel's per-point wind input and
the plant's penetrating gust.

References, none of them the code's own earlier output:
* a per-point array holding the uniform wind is the uniform case, bit for bit;
* a wind field equal to -omega x r at each point loads the aircraft exactly as
  the body rotating at omega in still air (Eq. 5: the strip's air velocity is
  C_i (v - C w) + (C_i omega) x (r + u)) -- two code paths of the kernel;
* a gust front normal to the track reaches the tail (the aircraft file's
  tailplane position) later than the wing's quarter-chord line by the
  distance over the airspeed;
* a spanwise-uniform vertical gust is mirror-symmetric: no roll, no yaw, equal
  wings -- while it does move the aircraft (not met trivially).
"""

import math

import numpy as np
import pytest

from hale_sitl.environment.disturbances import OneMinusCosineGust, SteadyWind
from hale_sitl.model import dynamics
from hale_sitl.runtime.plant import Plant, PlantConfig
from hale_sitl.sensors.models import SensorConfig

QUIET = PlantConfig(sensors=SensorConfig(noise=False))


def test_per_point_uniform_wind_is_the_uniform_case_bit_for_bit(fa):
    cfg = PlantConfig(sensors=SensorConfig(noise=False), wind_ned_m_s=(3.0, -2.0, 0.5), perturb_velocity={"v": 5.0})
    a = Plant(fa, cfg)
    b = Plant(fa, PlantConfig(sensors=SensorConfig(noise=False), perturb_velocity={"v": 5.0}))
    b.set_wind((0.0, 0.0, 0.0))
    b.set_disturbance(SteadyWind((3.0, -2.0, 0.5)))  # the same wind, given at every point
    assert a.env.shape == (6,) and b.env.shape == (6 + 3 * fa.tensors.n_strips,)
    for _ in range(250):
        a.step(a.trim_command)
        b.step(b.trim_command)
    assert np.array_equal(a.x, b.x)  # bit for bit
    assert a.output.truth.airspeed_true_m_s == b.output.truth.airspeed_true_m_s


def test_wind_minus_omega_cross_r_loads_like_rotation(fa):
    """Per-point wind w_k = -omega x r_k (body axes, rotated to NED) at omega = 0
    gives the loads of the body rotating at omega in still air."""
    mt = fa.tensors
    plant = Plant(fa, QUIET, compiled=False)
    x = plant.x.copy()
    L = fa.layout
    x[L.theta] = (0.05, plant.x[L.theta][1], 0.3)  # some attitude
    nV = mt.nV
    V = dynamics.velocities(x, mt)
    omega = np.array([0.07, -0.03, 0.04])
    V_rot = V.copy()
    V_rot[3:6] = omega
    V_still = V.copy()
    V_still[3:6] = 0.0
    env0 = plant._env(still=True)
    C = dynamics.euler_dcm(*x[L.theta])
    r_b = (dynamics.aero_points_ned(x, mt) - x[:3]) @ C.T  # body-axes positions of the aerodynamic points
    w_b = -np.cross(omega, r_b)
    w_ned = w_b @ C  # C^T w_b, row-wise
    env = np.concatenate((env0, w_ned.ravel()))
    pos = x[:nV]
    F1, M1, Q1, T1 = dynamics.generalized_forces(pos, V_rot, plant.actuators.u, env0, mt)
    F2, M2, Q2, T2 = dynamics.generalized_forces(pos, V_still, plant.actuators.u, env, mt)
    for a, b in ((F1, F2), (M1, M2), (Q1, Q2), (T1, T2)):
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9 * np.max(np.abs(a)))
    F0, M0, _, _ = dynamics.generalized_forces(pos, V_still, plant.actuators.u, env0, mt)
    assert np.max(np.abs(M1 - M0)) > 100.0  # the rotation matters: not met trivially


def test_vertical_gust_reaches_each_point_at_its_distance_over_airspeed(fa):
    """Each strip meets the front (distance ahead of the origin along the track) / V
    after the origin does; the tailplane (aircraft file: 8 m aft) 0.16 s after the wing root."""
    V, start = 50.0, 0.5
    gust = OneMinusCosineGust.of_kind("vertical", 10.0, 5.0, front_position_ned_m=(V * start, 0.0, 0.0))
    plant = Plant(fa, QUIET)
    plant.set_disturbance(gust)
    mt, ns = fa.tensors, fa.tensors.n_strips
    first = np.full(ns, np.nan)
    for _ in range(int(round(1.5 / plant.dt))):
        w_d = plant.env[6:].reshape(-1, 3)[:, 2]
        new = np.isnan(first) & (w_d < 0.0)  # updraft: w_D < 0
        first[new] = plant.time_s
        plant.step(plant.trim_command)
    assert not np.isnan(first).any()
    # body-axes x of every quarter chord, C_i^T r (undeformed: the deflection is along z_i), along the track
    x_b = mt.rx[:ns] * mt.Cx[:ns, 0] + mt.ry[:ns] * mt.Cy[:ns, 0] + mt.rz[:ns] * mt.Cz[:ns, 0]
    z_b = mt.rx[:ns] * mt.Cx[:ns, 2] + mt.ry[:ns] * mt.Cy[:ns, 2] + mt.rz[:ns] * mt.Cz[:ns, 2]
    pitch = plant.trim.x0[fa.layout.theta][1]
    along = x_b * math.cos(pitch) + z_b * math.sin(pitch)  # NED north of the point at trim attitude
    expected = start - along / V  # the front passes the point
    # the wind is held over a sensor period: first seen at the first period start after the front passes
    # (+-2 ms: the wing's bending, up to 2 m at the tip, moves its points by z sin(pitch) along the track)
    assert np.all(first >= expected - 0.002) and np.all(first - expected <= plant.dt + 0.002)
    tail = float(fa.aircraft.horizontal_tail.position_m[0])
    n_wing = 2 * fa.aircraft.wing.n_strips
    delay = first[n_wing:n_wing + fa.aircraft.horizontal_tail.n_strips].mean() - first[[0, n_wing // 2]].mean()
    assert delay == pytest.approx(-tail / V, abs=plant.dt + 0.01)  # 8 m / 50 m/s, up to the root's 0.07 m


def test_spanwise_uniform_vertical_gust_gives_no_roll(fa):
    gust = OneMinusCosineGust.of_kind("vertical", 30.0, 8.0, front_position_ned_m=(5.0, 0.0, 0.0))
    plant = Plant(fa, QUIET)
    plant.set_disturbance(gust)
    L = fa.layout
    x0 = plant.x.copy()
    worst = {"phi": 0.0, "p": 0.0, "r": 0.0, "dq": 0.0}
    for _ in range(500):
        plant.step(plant.trim_command)
        V = dynamics.velocities(plant.x, fa.tensors)
        worst["phi"] = max(worst["phi"], abs(plant.x[L.theta][0]))
        worst["p"] = max(worst["p"], abs(V[3]))
        worst["r"] = max(worst["r"], abs(V[5]))
        worst["dq"] = max(worst["dq"], float(np.max(np.abs(plant.x[L.q_r] - plant.x[L.q_l]))))
    assert worst["phi"] < 1e-9 and worst["p"] < 1e-9 and worst["r"] < 1e-9 and worst["dq"] < 1e-9
    # ... while the gust does bend the wings and pitch the aircraft
    assert np.max(np.abs(plant.x[L.q_r] - x0[L.q_r])) > 0.05
    assert abs(plant.x[L.theta][1] - x0[L.theta][1]) > math.radians(0.5)


def test_antisymmetric_wind_does_roll(fa):
    """The converse: a wind field with a spanwise gradient (the roll gust of
    Dryden's p_g) rolls the aircraft, in the sense of the air's roll rate."""
    class RollGust:
        def wind_at(self, t_s, points_ned_m):
            p = np.asarray(points_ned_m, float)
            w = np.zeros_like(p)
            w[:, 2] = 0.02 * p[:, 1]  # w_D = p_g * east (heading north): the air rolls right
            return w

    plant = Plant(fa, QUIET)
    plant.set_disturbance(RollGust())
    for _ in range(125):
        plant.step(plant.trim_command)
    V = dynamics.velocities(plant.x, fa.tensors)
    assert V[3] > 1e-3  # the aircraft follows the air's roll rate (right wing down)
