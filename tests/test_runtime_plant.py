"""Batch plant: trim, aileron sign, actuators, clamping, divergence, truth log,
initial perturbation, signals."""

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from hale_sitl.model.layout import AILERON, ELEVATOR, INPUT_NAMES, THRUST
from hale_sitl.runtime.actuators import SURFACE_TAU_S, THRUST_RATE_PER_S, ActuatorModel
from hale_sitl.runtime.loop import RunLoop
from hale_sitl.runtime.plant import DivergenceError, PlantConfig, make_plant
from hale_sitl.runtime.recorder import read_truth
from hale_sitl.sensors.models import SensorConfig

QUIET = PlantConfig(sensors=SensorConfig(noise=False))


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
    # The signal goes once the plant says it is ready (built, links open, signals handled: a signal during
    # the trim or the compilation is another case) and has logged more than 1 s of simulation time (the
    # recorder flushes every 500 rows = 1 s at 500 Hz), so a slow or loaded machine only waits longer.
    log, ready = tmp_path / "run", tmp_path / "ready.json"
    proc = subprocess.Popen([sys.executable, "-m", "hale_sitl.cli_plant", "plant", "--realtime", "--speed-factor", "4",
                             "--gcs", "udpin:127.0.0.1:0", "--log-dir", str(log), "--ready-file", str(ready)],
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if ready.exists() and (log / "truth.f64").exists() and len(read_truth(log)["t"]) > 500:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the plant ended before the signal"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == code, err
    assert "Traceback" not in err and "SystemError" not in err
    summary = json.loads(err.strip().splitlines()[-1])
    assert summary["exit"] == code and summary["stopped_by"] == f"signal {signal.Signals(sig).name}"
    truth = read_truth(log / "truth.npz")
    assert truth["t"][-1] > 1.0 and np.all(np.diff(truth["t"]) > 0)
    assert truth["t"][-1] == pytest.approx(summary["sim_time_s"])  # stopped after a whole step, all rows kept
    assert (log / "plant-gcs.tlog").exists() and not (log / "truth.f64").exists()
    assert not (log / "plant.tlog").exists() and not (log / "plant-hil.tlog").exists()  # one tlog per open link


def test_sigint_stops_the_loop_after_the_current_step(fa):
    # Python's default SIGINT handler raises KeyboardInterrupt wherever the
    # main thread is -- inside a compiled call that turns into SystemError.
    # Under stop_on_signals, SIGINT only sets the stop flag.
    from hale_sitl.runtime.loop import stop_on_signals

    plant = make_plant(QUIET, fa=fa)
    loop = RunLoop(plant, "batch")
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    previous = signal.getsignal(signal.SIGINT)
    timer.start()
    try:
        with stop_on_signals(loop):
            stats = loop.run(600.0)  # ~40 s of wall time if not stopped
    finally:
        timer.cancel()
    assert signal.getsignal(signal.SIGINT) is previous  # restored
    assert loop.stop_signal == signal.SIGINT and stats.stopped_by == "signal SIGINT"
    assert 0 < stats.steps < 600 * 250 and plant.step_index == stats.steps


def test_interrupt_inside_a_compiled_call_is_recognised():
    from hale_sitl.cli_plant import _interrupted

    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise SystemError("<CPUDispatcher(<function rk4_trajectory>)> returned a result with an exception set")
    except SystemError as e:
        assert _interrupted(e)
    assert not _interrupted(SystemError("something else"))
    assert _interrupted(KeyboardInterrupt())


# ------------------------------------------------------------ truth velocities
def _dcm(phi, theta, psi):
    """NED -> body, 3-2-1, written out here."""
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    return np.array([[ct * cp, ct * sp, -st],
                     [sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct],
                     [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct]])


def check_truth_velocities(truth, fa, atol_v=1e-4, atol_w=1e-4):
    """The derived columns of a truth log against independent routes: 4th-order
    central differences of the logged position rotated into body axes, the
    Euler-angle kinematics for p, q, r, and the shape functions at the tip
    times the logged modal coordinates."""
    t, x = truth["t"], truth["x"]
    names = list(truth["state_names"])
    h = t[1] - t[0]
    np.testing.assert_allclose(np.diff(t), h, rtol=1e-9)

    def d5(y):
        return (-y[4:] + 8 * y[3:-1] - 8 * y[1:-3] + y[:-4]) / (12 * h)

    R = x[:, [names.index(n) for n in ("X", "Y", "Z")]]
    E = x[:, [names.index(n) for n in ("phi", "theta", "psi")]]
    Rd, Ed, Ei = d5(R), d5(E), E[2:-2]
    v_fd = np.einsum("nij,nj->ni", np.array([_dcm(*e) for e in Ei]), Rd)
    np.testing.assert_allclose(truth["v_body_m_s"][2:-2], v_fd, atol=atol_v)
    phi, th = Ei[:, 0], Ei[:, 1]
    dphi, dth, dpsi = Ed.T
    pqr = np.c_[dphi - dpsi * np.sin(th), dth * np.cos(phi) + dpsi * np.cos(th) * np.sin(phi),
                -dth * np.sin(phi) + dpsi * np.cos(th) * np.cos(phi)]
    np.testing.assert_allclose(truth["omega_body_rad_s"][2:-2], pqr, atol=atol_w)
    l = fa.aircraft.wing.half_length_m
    U, P = fa.shapes.bending([l])[0], fa.shapes.torsion([l])[0]
    q_r = x[:, [names.index(f"q_r{j + 1}") for j in range(fa.layout.nb)]]
    q_l = x[:, [names.index(f"q_l{j + 1}") for j in range(fa.layout.nb)]]
    xi_r = x[:, [names.index(f"xi_r{j + 1}") for j in range(fa.layout.nt)]]
    np.testing.assert_allclose(truth["tip_deflection_m"], np.c_[q_r @ U, q_l @ U], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(truth["tip_twist_rad"][:, 0], xi_r @ P, rtol=1e-12, atol=1e-12)


def test_truth_log_velocities_and_tips_match_independent_routes(fa, tmp_path):
    plant = make_plant(PlantConfig(sensors=SensorConfig(noise=False), perturb_velocity={"v": 20.0, "p": 0.1}),
                       fa=fa, log_dir=tmp_path)
    cmd = plant.trim_command.copy()
    cmd[AILERON] = 0.2
    plant.run(3.0, controller=lambda out: cmd)
    plant.close()
    truth = read_truth(tmp_path)
    n = len(truth["t"])
    assert n == 1501
    for key, width in (("v_body_m_s", 3), ("omega_body_rad_s", 3), ("tip_deflection_m", 2), ("tip_twist_rad", 2)):
        assert truth[key].shape == (n, width) and np.all(np.isfinite(truth[key]))
    # the motion is far from trim, so the comparison is not trivially met
    assert np.ptp(truth["omega_body_rad_s"], axis=0).min() > 0.02 and np.ptp(truth["v_body_m_s"][:, 1]) > 1.0
    assert np.ptp(truth["tip_deflection_m"][:, 0]) > 0.05
    check_truth_velocities(truth, fa)


def test_truth_log_tip_twist_sign_is_the_same_on_both_wings(fa, tmp_path):
    # symmetric trim: both tips twist the same way (+ nose up on both), by the
    # same amount; an aileron makes them differ with opposite increments
    plant = make_plant(QUIET, fa=fa, log_dir=tmp_path)
    cmd = plant.trim_command.copy()
    cmd[AILERON] = 0.3
    plant.run(0.3, controller=lambda out: cmd)
    plant.close()
    tw, d = read_truth(tmp_path)["tip_twist_rad"], read_truth(tmp_path)["tip_deflection_m"]
    assert abs(tw[0, 0]) > 1e-3 and tw[0, 0] == pytest.approx(tw[0, 1], rel=1e-9)
    assert d[0, 0] < 0 and d[0, 0] == pytest.approx(d[0, 1], rel=1e-9)  # lift bends both wings up (z down)
    dr, dl = tw[-1] - tw[0]
    assert dr * dl < 0


def test_initial_perturbation_starts_off_trim_by_exactly_that(fa, tmp_path):
    ref = make_plant(QUIET, fa=fa, log_dir=tmp_path / "trim")
    ref.close()
    plant = make_plant(PlantConfig(sensors=SensorConfig(noise=False), perturb_velocity={"v": 20.0}), fa=fa,
                       log_dir=tmp_path / "pert")
    plant.close()
    t0, t1 = read_truth(tmp_path / "trim"), read_truth(tmp_path / "pert")
    L = fa.layout
    v0, v1 = t0["v_body_m_s"][0], t1["v_body_m_s"][0]
    assert math.hypot(v0[0], v0[2]) == pytest.approx(50.0, rel=1e-9) and v0[1] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(v1, v0 + [0.0, 20.0, 0.0], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(t1["omega_body_rad_s"][0], t0["omega_body_rad_s"][0], atol=1e-12)
    np.testing.assert_array_equal(t1["x"][0][L.displacements], t0["x"][0][L.displacements])
    np.testing.assert_array_equal(t1["tip_deflection_m"][0], t0["tip_deflection_m"][0])
    # elastic rates still at trim (zero): V = M(q0)^-1 p of the logged state
    np.testing.assert_allclose(fa.velocities(t1["x"][0])[6:], 0.0, atol=1e-9)
    assert not np.allclose(t1["x"][0][L.momenta], t0["x"][0][L.momenta])
    with pytest.raises(ValueError, match="perturb_velocity: unknown velocity 'beta'"):
        PlantConfig(perturb_velocity={"beta": 1.0})
    with pytest.raises(ValueError, match=r"perturb_velocity\['v'\]"):
        PlantConfig(perturb_velocity={"v": float("nan")})


def run_cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "hale_sitl.cli", "plant", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("text, needle", [("x=1", "unknown velocity 'x'"), ("v=fast", "v='fast': the value is not a number"),
                                          ("v20", "'v20' is not NAME=VALUE"), ("v=1,v=2", "'v' given twice"),
                                          ("q=inf", "must be finite")])
def test_cli_perturb_errors_are_one_line(tmp_path, text, needle):
    r = run_cli("--batch", "--duration", "0.1", "--log-dir", str(tmp_path), "--perturb", text, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hale-sitl plant: --perturb: ") and needle in lines[0], r.stderr
    assert not (tmp_path / "truth.json").exists()  # refused before any work


def test_cli_divergence_exits_2_says_why_and_keeps_the_logs(tmp_path):
    # a pitch rate of 10 rad/s at t = 0 carries the pitch past the Euler-angle singularity (85 deg) before
    # the short period arrests it: even decaying at that mode's rate (sigma = 3.4 1/s, the quasi-rigid short
    # period at 50 m/s, -3.4 +- 2.5i in docs/validation.md) it turns the aircraft by q0 / sigma = 2.9 rad
    r = run_cli("--batch", "--duration", "5", "--no-noise", "--log-dir", str(tmp_path), "--perturb", "q=10")
    assert r.returncode == 2
    assert "divergence at t = " in r.stderr and "pitch" in r.stderr and "Traceback" not in r.stderr
    summary = json.loads((tmp_path / "plant-summary.json").read_text())
    assert summary["exit"] == 2 and summary["stopped_by"].startswith("divergence at t = "), summary
    truth = read_truth(tmp_path)
    assert truth["t"][-1] == pytest.approx(summary["sim_time_s"]) and np.all(np.isfinite(truth["x"][:-1]))


def test_cli_perturb_sets_the_first_truth_row(tmp_path):
    r = run_cli("--batch", "--duration", "0.1", "--no-noise", "--log-dir", str(tmp_path), "--perturb", "v=20,r=0.05")
    assert r.returncode == 0, r.stderr
    truth = read_truth(tmp_path)
    assert truth["v_body_m_s"][0, 1] == pytest.approx(20.0, abs=1e-9)
    np.testing.assert_allclose(truth["omega_body_rad_s"][0], [0.0, 0.0, 0.05], atol=1e-9)


def test_killed_run_truth_log_has_the_velocities(tmp_path, fa):
    log = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "hale_sitl.cli_plant", "plant", "--realtime", "--speed-factor", "4",
                             "--no-noise", "--perturb", "w=3,q=0.05", "--log-dir", str(log)],
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not (log / "truth.f64").exists():
            time.sleep(0.1)
        meta = json.loads((log / "truth.json").read_text())
        chunk = 500 * meta["n_cols"] * 8
        while time.monotonic() < deadline and (log / "truth.f64").stat().st_size < 2 * chunk:
            time.sleep(0.1)
    finally:
        proc.kill()
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert not (log / "truth.npz").exists()
    truth = read_truth(log)  # the raw chunks
    assert len(truth["t"]) >= 1000 and truth["v_body_m_s"].shape == (len(truth["t"]), 3)
    assert truth["v_body_m_s"][0, 2] - truth["v_body_m_s"][-1, 2] != 0.0
    check_truth_velocities(truth, fa)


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


def test_one_compiled_call_per_period_gives_the_separate_calls_numbers(fa):
    # rk4_trajectory_velocities against its two routes, rk4_trajectory and velocities row by row
    plant = make_plant(PlantConfig(sensors=SensorConfig(noise=False), perturb_velocity={"v": 5.0, "q": 0.05}), fa=fa)
    k, mt = plant.kernel, fa.tensors
    x, u, env = plant.x, plant.trim.u0, plant.env
    for n, n_rows in ((2, 2), (2, 1), (5, 3)):
        traj, V = k.rk4_trajectory_velocities(0.0, x, u, env, mt, plant.h, n, n_rows)
        ref = k.rk4_trajectory(0.0, x, u, env, mt, plant.h, n)
        assert np.array_equal(traj, ref) and V.shape == (n_rows, fa.layout.n_velocity)
        assert np.array_equal(V, np.array([k.velocities(row, mt) for row in ref[n - n_rows:]]))
        np.testing.assert_allclose(V, [fa.velocities(row) for row in ref[n - n_rows:]], rtol=1e-12, atol=1e-12)


def test_the_per_period_integration_gives_the_fused_calls_numbers(fa):
    # Plant._integrate (rk4_steps, then V of the last row) against rk4_trajectory_velocities
    plant = make_plant(PlantConfig(sensors=SensorConfig(noise=False), perturb_velocity={"v": 5.0, "q": 0.05}), fa=fa)
    k, mt = plant.kernel, fa.tensors
    rng = np.random.default_rng(3)
    for n in (1, 2, 5):
        x = plant.x + 1e-3 * rng.standard_normal(plant.x.size)
        u = plant.trim.u0 + 1e-2 * rng.standard_normal(plant.trim.u0.size)
        traj, V = plant._integrate(0.0, x, u, n, True)
        ref, V_ref = k.rk4_trajectory_velocities(0.0, x, u, plant.env, mt, plant.h, n, n)
        assert np.array_equal(traj, ref) and np.array_equal(V, V_ref)
        traj, V = plant._integrate(0.0, x, u, n, False)
        assert np.array_equal(traj, ref) and V is None


def test_a_refused_compiled_call_falls_back_to_the_separate_calls(fa, tmp_path):
    # when the last row's solve raises, step() solves the rows one by one: same log, same readings
    import types

    def run(log_dir, refuse):
        plant = make_plant(PlantConfig(seed=4), fa=fa, log_dir=log_dir)
        plant.compiled_period = False  # the per-period path (Plant._integrate)
        if refuse:
            k = plant.kernel = types.SimpleNamespace(**vars(plant.kernel))  # not the shared namespace
            steps, velocities, after_steps = k.rk4_steps, k.velocities, [False]

            def rk4_steps(*args):
                steps(*args)
                after_steps[0] = True

            def refused_after_steps(x, mt):
                if after_steps[0]:
                    after_steps[0] = False
                    raise ZeroDivisionError("refused for the test")
                return velocities(x, mt)

            k.rk4_steps, k.velocities = rk4_steps, refused_after_steps
        cmd = plant.trim_command.copy()
        cmd[AILERON] = 0.2
        out = [plant.step(cmd) for _ in range(30)]
        plant.close()
        return read_truth(log_dir), np.array([np.r_[o.imu.accel_b_m_s2, o.truth.airspeed_true_m_s,
                                                    o.elastic.tip_accel_z_r_m_s2] for o in out])

    (t1, o1), (t2, o2) = run(tmp_path / "fused", False), run(tmp_path / "separate", True)
    for key in ("x", "u", "v_body_m_s", "omega_body_rad_s", "tip_deflection_m", "tip_twist_rad"):
        assert np.array_equal(t1[key], t2[key]), key
    assert np.array_equal(o1, o2)


def test_same_seed_same_truth_log_and_readings_bit_for_bit(fa, tmp_path):
    def run(name):
        plant = make_plant(PlantConfig(seed=9, perturb_velocity={"p": 0.05}), fa=fa, log_dir=tmp_path / name)
        out = [plant.step() for _ in range(100)]
        plant.close()
        truth = read_truth(tmp_path / name)
        rows = np.array([np.r_[o.imu.accel_b_m_s2, o.imu.gyro_b_rad_s, o.imu.abs_pressure_pa, o.imu.diff_pressure_pa,
                               o.truth.accel_b_m_s2, o.elastic.tip_accel_z_l_m_s2, o.elastic.root_bending_moment_r_nm]
                         for o in out])
        return np.c_[truth["x"], truth["v_body_m_s"], truth["tip_twist_rad"]], rows

    (a, ra), (b, rb) = run("a"), run("b")
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64)) and np.array_equal(ra.view(np.uint64), rb.view(np.uint64))
    assert np.ptp(ra[:, 0]) > 0.0  # noise on: the readings vary
