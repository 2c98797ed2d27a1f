"""Sensor models: trim readings against physics, seeding, geodesy, ISA."""

import math

import numpy as np
import pytest
from ambiance import Atmosphere

from hale_sitl.runtime.plant import PlantConfig, make_plant
from hale_sitl.sensors.airdata import IsaTable
from hale_sitl.sensors.geodesy import GeodeticOrigin
from hale_sitl.sensors.models import Kinematics, SensorConfig, specific_force

G = 9.80665


def test_noise_off_imu_at_trim_reads_gravity_rotated_by_pitch(fa):
    plant = make_plant(PlantConfig(sensors=SensorConfig(noise=False)), fa=fa)
    out = plant.step()
    th = plant.trim.pitch_rad
    np.testing.assert_allclose(out.imu.accel_b_m_s2, [G * math.sin(th), 0.0, -G * math.cos(th)], atol=1e-9)
    np.testing.assert_allclose(out.imu.gyro_b_rad_s, 0.0, atol=1e-12)
    np.testing.assert_allclose(out.imu.mag_b_gauss, [0.21 * math.cos(th) - 0.42 * math.sin(th), 0.0,
                                                     0.21 * math.sin(th) + 0.42 * math.cos(th)], atol=1e-12)
    atm = Atmosphere(18000.0)
    assert out.imu.abs_pressure_pa == pytest.approx(atm.pressure[0], rel=1e-6)
    assert out.imu.temperature_c == pytest.approx(atm.temperature[0] - 273.15, abs=1e-6)
    assert out.imu.diff_pressure_pa == pytest.approx(0.5 * atm.density[0] * 50.0**2, rel=1e-6)
    assert out.imu.pressure_alt_m == pytest.approx(18000.0, abs=0.01)
    assert out.truth.airspeed_indicated_m_s == pytest.approx(50.0 * math.sqrt(atm.density[0] / 1.225), rel=1e-6)


def test_same_seed_same_samples_different_seed_different(fa):
    def readings(seed):
        plant = make_plant(PlantConfig(seed=seed), fa=fa)
        out = [plant.step() for _ in range(30)]
        return np.array([np.r_[o.imu.accel_b_m_s2, o.imu.gyro_b_rad_s, o.imu.mag_b_gauss, o.imu.abs_pressure_pa,
                               o.imu.diff_pressure_pa, o.elastic.tip_accel_z_r_m_s2] for o in out])

    a, b, c = readings(5), readings(5), readings(6)
    assert np.array_equal(a, b)
    assert not np.any(a == c)
    # a seeded generator passed in gives the same as the seed in the config
    plant = make_plant(PlantConfig(seed=99), fa=fa, rng=np.random.default_rng(5))
    assert np.array_equal(plant.step().imu.accel_b_m_s2, a[0, :3])


def test_noise_statistics_match_the_documented_figures(fa):
    plant = make_plant(PlantConfig(seed=11), fa=fa)
    f = plant.config.sensors.figures
    acc = np.array([plant.step().imu.accel_b_m_s2 for _ in range(1500)])
    th = plant.trim.pitch_rad
    err = acc - [G * math.sin(th), 0.0, -G * math.cos(th)]
    np.testing.assert_allclose(err.std(axis=0), f.accel_white, rtol=0.1)
    np.testing.assert_allclose(err.mean(axis=0), plant.sensors.accel.bias, atol=4 * f.accel_white / math.sqrt(1500))


def test_rotating_frame_terms_of_the_accelerometer():
    # spinning about z at 2 rad/s, sensor 0.5 m ahead: centripetal -w^2 r along x;
    # angular acceleration 3 rad/s^2 about z: tangential +alpha r along y
    z3 = np.zeros(3)
    k = Kinematics(0.0, z3, z3, np.eye(3), v_b=z3, omega_b=np.array([0, 0, 2.0]), v_dot_b=z3,
                   omega_dot_b=np.array([0, 0, 3.0]), g_b=np.array([0, 0, G]), air_b=z3, V=z3, V_dot=z3)
    np.testing.assert_allclose(specific_force(k, [0.5, 0, 0]), [-2.0, 1.5, -G])
    # coordinated turn of the origin: v = (50, 0, 0), w = (0, 0, 0.1): a = w x v = (0, 5, 0)
    k = Kinematics(0.0, z3, z3, np.eye(3), v_b=np.array([50.0, 0, 0]), omega_b=np.array([0, 0, 0.1]), v_dot_b=z3,
                   omega_dot_b=z3, g_b=z3, air_b=z3, V=z3, V_dot=z3)
    np.testing.assert_allclose(specific_force(k, z3), [0, 5.0, 0])


def test_geodesy_against_a_spherical_earth_and_round_trip():
    o = GeodeticOrigin(47.4, 8.5, 18000.0)
    lat, lon, alt = o.to_geodetic(10000.0, -5000.0, 100.0)
    assert alt == pytest.approx(17900.0)
    # within 0.5 % of a sphere of the mean radius (the ellipsoid is flatter)
    r = 6371000.0 + 18000.0
    assert lat - 47.4 == pytest.approx(math.degrees(10000.0 / r), rel=5e-3)
    assert lon - 8.5 == pytest.approx(math.degrees(-5000.0 / (r * math.cos(math.radians(47.4)))), rel=5e-3)
    np.testing.assert_allclose(o.to_ned(lat, lon, alt), [10000.0, -5000.0, 100.0], atol=1e-6)


def test_isa_table_against_ambiance():
    table = IsaTable()
    for h in (-1000.0, 0.0, 11000.0, 18003.3, 20000.0, 32017.0, 50000.0):
        atm, a = Atmosphere(h), table(h)
        assert a.density_kg_m3 == pytest.approx(atm.density[0], rel=1e-6)
        assert a.pressure_pa == pytest.approx(atm.pressure[0], rel=1e-6)
        assert a.temperature_k == pytest.approx(atm.temperature[0], abs=1e-6)
        assert a.speed_of_sound_m_s == pytest.approx(atm.speed_of_sound[0], rel=1e-6)
        assert table.pressure_altitude(atm.pressure[0]) == pytest.approx(h, abs=0.01)
    with pytest.raises(ValueError, match="outside"):
        table(90000.0)


def test_wing_root_bending_moment_and_tip_sensors_in_steady_flight(fa):
    plant = make_plant(PlantConfig(sensors=SensorConfig(noise=False)), fa=fa)
    e = plant.step().elastic
    # the lift bends both wings up (tip deflection < 0 with z down) and equally
    assert e.tip_deflection_r_m < 0 and e.tip_deflection_r_m == pytest.approx(e.tip_deflection_l_m, rel=1e-9)
    assert e.root_bending_moment_r_nm < 0
    assert e.root_bending_moment_r_nm == pytest.approx(e.root_bending_moment_l_nm, rel=1e-9)
    # M = EI(0) w''(0), the root curvature taken from the deflected shape w = U q_r itself (not from
    # U''): a clamped root, w(0) = w'(0) = 0, gives w''(0) = (8 w(h) - w(2h)) / (2 h^2) + O(h^2)
    h = 1e-3 * fa.aircraft.wing.half_length_m
    w = fa.shapes.bending([0.0, h, 2 * h]) @ e.q_r
    assert w[0] == pytest.approx(0.0, abs=1e-15)
    curvature = (8 * w[1] - w[2]) / (2 * h**2)
    assert e.root_bending_moment_r_nm == pytest.approx(fa.aircraft.wing.stations.EI_Nm2[0] * curvature, rel=1e-5)


def _random_kinematics(rng):
    from hale_sitl.model.dynamics import euler_dcm

    C = euler_dcm(*rng.uniform(-0.5, 0.5, 3))
    vec = lambda scale: rng.normal(0.0, scale, 3)  # noqa: E731
    return Kinematics(0.0, vec(100.0), vec(0.3), C, v_b=vec(50.0), omega_b=vec(0.5), v_dot_b=vec(2.0),
                      omega_dot_b=vec(1.0), g_b=C @ np.array([0.0, 0.0, G]), air_b=vec(50.0), V=vec(1.0),
                      V_dot=vec(1.0))


def test_specific_force_against_numpy_cross_products():
    # an independent route: numpy.cross and array sums
    rng = np.random.default_rng(4)
    for _ in range(50):
        k = _random_kinematics(rng)
        r = rng.normal(0.0, 10.0, 3)
        w = k.omega_b
        ref = k.v_dot_b + np.cross(w, k.v_b) + np.cross(k.omega_dot_b, r) + np.cross(w, np.cross(w, r)) - k.g_b
        np.testing.assert_allclose(specific_force(k, r), ref, rtol=1e-12, atol=1e-12)


def test_tip_accelerometer_against_the_matrix_form(fa):
    # f_z = [v_dot + w x v + w_dot x r + w x (w x r) + 2 w x r' + r'' - g_b]_z at the elastic-axis tip,
    # r = C_i^T (0, l, U q), r' = C_i^T (0, 0, U s), r'' = C_i^T (0, 0, U s_dot), with numpy throughout
    plant = make_plant(PlantConfig(sensors=SensorConfig(noise=False)), fa=fa)
    s = plant.sensors
    l = fa.aircraft.wing.half_length_m
    U = fa.shapes.bending([l])[0]
    rng = np.random.default_rng(8)
    for side, C_i in (("r", fa.aircraft.C_r), ("l", fa.aircraft.C_l)):
        for _ in range(20):
            k = _random_kinematics(rng)
            q, sd, sdd = (rng.normal(0.0, 0.5, fa.layout.nb) for _ in range(3))
            r = C_i.T @ [0.0, l, U @ q]
            rd, rdd = C_i.T @ [0.0, 0.0, U @ sd], C_i.T @ [0.0, 0.0, U @ sdd]
            w = k.omega_b
            f = (k.v_dot_b + np.cross(w, k.v_b) + np.cross(k.omega_dot_b, r) + np.cross(w, np.cross(w, r))
                 + 2.0 * np.cross(w, rd) + rdd - k.g_b)
            assert s._tip_specific_force_z(k, side, q, sd, sdd) == pytest.approx(f[2], rel=1e-12, abs=1e-12)


def test_scalar_noise_draws_the_same_numbers_as_the_vector_noise():
    from hale_sitl.sensors.models import Noise

    a, b = (Noise(np.random.default_rng(21), 0.7, 0.4, size=1) for _ in range(2))
    assert a.bias[0] == b.bias[0]
    values = np.random.default_rng(1).normal(1e5, 1e3, 200)
    for i, v in enumerate(values):
        a.enabled = b.enabled = i % 7 != 3  # off now and then: no draw, the true value
        ref = float(a.apply([v])[0])
        assert b.apply_scalar(v) == ref and (ref == v) == (not a.enabled)
    assert a.rng.normal() == b.rng.normal()  # both streams at the same place
