"""Batch plant: trim, aileron sign, actuators, clamping, divergence, truth log."""

import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from hale_sitl.model.layout import AILERON, ELEVATOR, INPUT_NAMES, THRUST
from hale_sitl.model.model import FlexibleAircraft
from hale_sitl.runtime.actuators import SURFACE_TAU_S, THRUST_RATE_PER_S, ActuatorModel
from hale_sitl.runtime.loop import RunLoop
from hale_sitl.runtime.plant import DivergenceError, PlantConfig, make_plant
from hale_sitl.runtime.recorder import read_truth
from hale_sitl.sensors.models import SensorConfig

QUIET = PlantConfig(sensors=SensorConfig(noise=False))


@pytest.fixture(scope="module")
def fa():
    return FlexibleAircraft.from_file()


def test_channel_order_matches_the_mavlink_channel_map():
    from hale_sitl.mavlink import channels

    assert channels.THRUST_CHANNELS == tuple(range(THRUST.start, THRUST.stop))
    assert (channels.AILERON, channels.ELEVATOR, channels.RUDDER) == (AILERON, ELEVATOR, AILERON + 2)
    assert len(INPUT_NAMES) == 7


def test_trim_commands_hold_trim(fa, tmp_path):
    plant = make_plant(QUIET, fa=fa, log_dir=tmp_path)
    x0 = plant.x.copy()
    loop = RunLoop(plant, "batch")
    stats = loop.run(20.0)
    plant.close()
    L = fa.layout
    assert stats.steps == 5000
    # straight and level at 50 m/s: X = V t, everything else constant
    assert plant.x[L.R][0] == pytest.approx(50.0 * 20.0, rel=1e-9)
    np.testing.assert_allclose(plant.x[L.R][1:], 0.0, atol=1e-6)
    np.testing.assert_allclose(plant.x[L.displacements][3:], x0[L.displacements][3:], atol=1e-9)
    np.testing.assert_allclose(plant.x[L.momenta], x0[L.momenta], rtol=1e-9, atol=1e-6)
    truth = read_truth(tmp_path)
    assert truth["x"].shape == (10001, L.n_state)
    np.testing.assert_allclose(truth["u"], np.tile(plant.trim.u0, (10001, 1)))


def test_heading_start_flies_east(fa):
    plant = make_plant(PlantConfig(heading_deg=90.0, sensors=SensorConfig(noise=False)), fa=fa)
    lat0, lon0 = plant.output.truth.lat_deg, plant.output.truth.lon_deg
    plant.run(2.0)
    tr = plant.output.truth
    assert tr.lat_deg == pytest.approx(lat0, abs=1e-9)
    # 100 m east at 47.4 deg N: dlon = 100 / (R_N cos(lat)) (within 0.5 %)
    assert tr.lon_deg - lon0 == pytest.approx(math.degrees(100.0 / (6.389e6 * math.cos(math.radians(lat0)))), rel=5e-3)
    np.testing.assert_allclose(tr.vel_ned_m_s, [0.0, 50.0, 0.0], atol=1e-6)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_aileron_step_rolls_the_right_way(fa, sign):
    # Eqs. (15)/(17): positive dhat_a raises the left wing's lift -> roll right (p > 0)
    plant = make_plant(QUIET, fa=fa)
    cmd = plant.trim_command.copy()
    cmd[AILERON] = 0.3 * sign
    plant.run(1.0, controller=lambda out: cmd)
    p = plant.output.truth.omega_b_rad_s[0]
    phi = plant.output.truth.euler_rad[0]
    assert sign * p > 1e-3 and sign * phi > 1e-4
    assert plant.actuators.u[AILERON] == pytest.approx(0.3 * sign * fa.aircraft.wing.aileron_max, rel=1e-3)


def test_actuator_lag_and_rate_limit(fa):
    ac = fa.aircraft
    act = ActuatorModel(ac, np.zeros(7))
    h = 0.002
    # small elevator step: pure first-order lag, u(t) = target (1 - exp(-t / tau)) (exact ZOH)
    act.set_command([0, 0, 0, 0, 0, 0.01, 0])
    target = 0.01 * ac.horizontal_tail.control_max
    for n in range(1, 51):
        act.advance(h)
        assert act.u[ELEVATOR] == pytest.approx(target * (1 - math.exp(-n * h / SURFACE_TAU_S)), rel=1e-9)
    # full thrust step from zero: rate limited to THRUST_RATE_PER_S x max per second
    act.set_command([1, 1, 1, 1, 0, 0, 0])
    for n in range(1, 101):
        act.advance(h)
        assert act.u[0] == pytest.approx(THRUST_RATE_PER_S * ac.engines[0].max_thrust_N * n * h, rel=1e-9)


def test_bad_commands_are_clamped_and_counted(fa):
    plant = make_plant(QUIET, fa=fa)
    trim = plant.trim_command
    bad = trim.copy()
    bad[[0, 5]] = [np.nan, np.inf]
    bad[4] = 3.0
    bad[1] = -0.5
    plant.step(bad)
    c = plant.actuators.counters
    assert (c.nonfinite, c.out_of_range) == (2, 2)
    held = plant.actuators.command
    assert held[0] == trim[0] and held[5] == trim[5]  # NaN/inf hold the last valid value
    assert held[4] == 1.0 and held[1] == 0.0
    for _ in range(200):
        plant.step(bad)
    u = plant.actuators.u
    assert abs(u[AILERON]) <= fa.aircraft.wing.aileron_max + 1e-12
    assert np.all(u[THRUST] >= 0) and np.all(u[THRUST] <= fa.aircraft.engines[0].max_thrust_N)
    assert c.nonfinite == 2 * 201 and c.out_of_range == 2 * 201


def test_divergence_stops_with_a_message_and_the_truth_log_is_readable(fa, tmp_path):
    plant = make_plant(QUIET, fa=fa, log_dir=tmp_path)
    plant.run(0.4)
    L = fa.layout
    plant.x = plant.x.copy()
    # stall speed at 18 km by hand: sqrt(2 m g / (rho S C_Lmax)), C_Lmax = 1.4
    st = fa.aircraft.wing.stations
    area = 2 * float(np.sum(np.diff(st.y_m) * (st.chord_m[1:] + st.chord_m[:-1]) / 2))
    v_stall = math.sqrt(2 * fa.tensors.mass_kg * 9.80665 / (plant.air.density_kg_m3 * area * 1.4))
    plant.x[L.p_v] *= 0.3 * v_stall / 50.0  # well below half the stall speed
    with pytest.raises(DivergenceError, match="airspeed .* below 0.5 x stall speed"):
        plant.step()
    partial = read_truth(tmp_path)  # before close: the raw chunks are readable
    assert partial["x"].shape[1] == L.n_state
    plant.close()
    truth = read_truth(tmp_path)
    assert len(truth["t"]) == 203 and truth["t"][-1] == pytest.approx(0.404)
    assert np.all(np.isfinite(truth["x"][:201]))

    plant = make_plant(QUIET, fa=fa)
    plant.x = plant.x.copy()
    plant.x[L.p_v] *= 6.0  # ~300 m/s at 18 km (a = 295 m/s); checked on the state as it stands
    with pytest.raises(DivergenceError, match=r"Mach number 1\.\d+ >= 0.9"):
        plant._check()
    plant = make_plant(QUIET, fa=fa)
    plant.x = plant.x.copy()
    plant.x[L.theta.start + 1] = math.radians(88.0)
    with pytest.raises(DivergenceError, match="pitch"):
        plant.step()
    plant = make_plant(QUIET, fa=fa)
    plant.x = plant.x.copy()
    plant.x[L.p_r.start] = np.nan
    with pytest.raises(DivergenceError, match="not finite"):
        plant.step()


def test_parameters_take_effect(fa):
    plant = make_plant(PlantConfig(seed=3), fa=fa)
    specs = {s["name"]: s for s in plant.parameter_specs()}
    assert set(specs) == {"SIM_WIND_N", "SIM_WIND_E", "SIM_WIND_D", "SIM_NOISE"}
    specs["SIM_NOISE"]["apply"](0)
    tas = plant.step().truth.airspeed_true_m_s
    specs["SIM_WIND_N"]["apply"](10.0)  # 10 m/s tailwind on a northbound aircraft
    out = plant.step()
    assert out.truth.airspeed_true_m_s == pytest.approx(tas - 10.0, abs=0.01)
    assert out.imu.diff_pressure_pa == pytest.approx(0.5 * plant.air.density_kg_m3 * (tas - 10.0) ** 2, rel=1e-3)
    assert plant.env[3] == 10.0


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 0), (signal.SIGINT, 130)])
def test_cli_signals_close_the_logs(tmp_path, sig, code):
    log = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "hale_sitl.cli_plant", "plant", "--realtime", "--speed-factor", "2",
                             "--log-dir", str(log)], stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (log / "truth.f64").exists():
        time.sleep(0.1)
    time.sleep(2.0)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == code, err
    truth = read_truth(log / "truth.npz")
    assert truth["t"][-1] > 1.0 and np.all(np.diff(truth["t"]) > 0)
    assert (log / "plant.tlog").exists() and not (log / "truth.f64").exists()


def test_physics_rate_keeps_the_fastest_mode_s_damping(fa):
    # RK4 at the plant's step applied to every mode of the linearised model:
    # the decay rate ln|R(lambda h)| / h must match Re(lambda) within 2 % for
    # the fastest (lightly damped) aeroelastic modes, and stay stable.
    plant = make_plant(QUIET, fa=fa)
    x0, u, env, mt, k = plant.x, plant.trim.u0, plant.env, fa.tensors, plant.kernel
    n = x0.size
    J = np.zeros((n, n))
    for i in range(n):
        d = 1e-6 * max(1.0, abs(x0[i]))
        xp, xm = x0.copy(), x0.copy()
        xp[i] += d
        xm[i] -= d
        J[:, i] = (k.rhs(0.0, xp, u, env, mt) - k.rhs(0.0, xm, u, env, mt)) / (2 * d)
    lam = np.linalg.eigvals(J)
    fast = lam[np.abs(lam) > 0.5 * np.abs(lam).max()]
    h = plant.h
    z = fast * h
    R = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24
    assert np.all(np.abs(R) < 1.0)
    np.testing.assert_allclose(np.log(np.abs(R)) / h, fast.real, rtol=0.02)
    assert plant.config.physics_rate_hz == 500.0 and plant.config.physics_rate_hz % plant.config.sensor_rate_hz == 0
