"""The bundled autopilot's control law against the nonlinear plant, in one
process (no MAVLink: the plant's SI records go straight to the autopilot's
measurement builder), and against linear predictions made independently
here with scipy from the linear model."""

import math

import numpy as np
import pytest
import scipy.linalg

from autopilot import modes
from autopilot.control import Controller
from autopilot.flight import FlightManager
from autopilot.measure import MeasurementBuilder
from autopilot.schedule import GainSchedule
from hale_sitl.analysis.lqr import physical_map
from hale_sitl.analysis.sampled import sampled_closed_loop_eigenvalues
from hale_sitl.analysis.schedule import linear_models
from hale_sitl.environment.atmosphere import environment_vector
from hale_sitl.runtime.actuators import SURFACE_TAU_S, THRUST_TAU_S
from hale_sitl.runtime.plant import DivergenceError, PlantConfig, make_plant
from hale_sitl.sensors.models import SensorConfig

from .helpers import bundled_schedule

ALT = 18000.0


@pytest.fixture(scope="module")
def schedule(fa):
    return GainSchedule.load(bundled_schedule([40.0, 50.0, 60.0], ALT))  # designed once per session


@pytest.fixture(scope="module")
def coupled_schedule(fa_coupled):
    """The schedule of shampo_coupled, where the quasi-rigid design destabilises the complete model
    (the paper's conclusion 5; on the bundled aircraft it does not: docs/model.md)."""
    return GainSchedule.load(bundled_schedule([40.0, 50.0, 60.0], ALT, "shampo_coupled"))


def fly(fa, schedule, feedback, perturb, duration_s, mode=modes.CRUISE, on_step=None, speed=50.0):
    plant = make_plant(PlantConfig(speed_m_s=speed, altitude_m=ALT, sensors=SensorConfig(noise=False),
                                   perturb_velocity=perturb), fa=fa)
    ctl, build = Controller(schedule, feedback), MeasurementBuilder(schedule)
    fm = FlightManager(schedule.index("psi"), mode=mode, airspeed_m_s=speed)
    o = plant.output
    fm.set_home(o.truth.lat_deg, o.truth.lon_deg, o.truth.alt_m)
    rows = []
    for _ in range(int(round(duration_s * plant.config.sensor_rate_hz))):
        o = plant.output
        m = build.build(o.time_s, o.truth, o.elastic, fm.frame)
        out = ctl.update(m, fm.targets(m))
        rows.append((o.time_s, m.z[schedule.index("v")], o.elastic.tip_deflection_r_m, o.elastic.tip_twist_r_rad,
                     out.controls[4], m.alt_m, m.airspeed_m_s, m.z[schedule.index("phi")], out.scheduled_speed_m_s))
        if on_step is not None:
            on_step(fm, m)
        plant.step(out.controls)
    return np.array(rows), plant


def sampled_prediction(fa, schedule, feedback, speed=50.0):
    lc, _ = linear_models(fa, speed, environment_vector(ALT))
    op = schedule.at(speed, feedback)
    G_x = op.G @ physical_map(fa, lc.trim.x0)  # gains on the model state
    tau = [THRUST_TAU_S] * 4 + [SURFACE_TAU_S] * 3
    lam = sampled_closed_loop_eigenvalues(lc.A, lc.B, G_x, tau, 1.0 / 250.0)
    return lam[np.argmax(lam.real)]


def test_position_columns_left_out_keep_every_design_stable(fa, schedule):
    """The controller zeroes the X and Y errors (guidance owns them): the
    remaining closed loop must be as stable as the LQR, for both models."""
    for speed in schedule.speeds_m_s:
        lc, _ = linear_models(fa, float(speed), environment_vector(ALT))
        T = physical_map(fa, lc.trim.x0)
        G = np.array(schedule.at(float(speed), "full").G)
        G[:, [schedule.index("X"), schedule.index("Y")]] = 0.0
        lam = scipy.linalg.eigvals(lc.A - lc.B @ G @ T)
        lam = lam[np.abs(lam) > 1e-8]  # X and Y themselves are now free integrators
        assert lam.real.max() < -0.01, (speed, lam.real.max())


def test_full_feedback_recovers_from_the_paper_sideslip(fa, schedule):
    """Eq. 48 trim at 50 m/s, v1(0) = 20 m/s (the paper's Figs. 2-6), servo limits on."""
    rows, plant = fly(fa, schedule, "full", {"v": 20.0}, 60.0)
    tip0 = plant.fa.tip_values(plant.trim.x0)["tip_deflection_r_m"]
    last = rows[rows[:, 0] > 50.0]
    assert np.max(np.abs(last[:, 1])) < 1.0  # v back within 1 m/s
    assert np.max(np.abs(last[:, 2] - tip0)) < 0.05  # tip within 5 cm of trim
    assert np.max(np.abs(rows[:, 5] - ALT)) < 20.0  # altitude held through the upset


def test_rigid_feedback_grows_at_the_sampled_linear_rate(fa_coupled, coupled_schedule):
    """The quasi-rigid design destabilises the flexible aircraft (paper, Table 6; on shampo_coupled): the
    tip twist oscillation grows at the rate and frequency of the sampled linear loop
    until the servo rate limit caps it (a limit cycle, not a numerical blow-up)."""
    fa, schedule = fa_coupled, coupled_schedule
    lam = sampled_prediction(fa, schedule, "rigid")
    assert lam.real > 0.05  # the prediction itself says unstable
    try:
        rows, _ = fly(fa, schedule, "rigid", {"v": 0.5}, 12.0)
    except DivergenceError:
        pytest.fail("the servo rate limit should cap the oscillation")
    t, twist = rows[:, 0], rows[:, 3]
    period = 2 * math.pi / abs(lam.imag)
    win = int(round(3 * period * 250))
    env = []
    for t0 in np.arange(3.0, 9.0, 0.5):  # growth phase, before the rate limit bites
        seg = twist[(t >= t0) & (t < t0 + win / 250)]
        env.append((t0, 0.5 * np.ptp(seg - np.polyval(np.polyfit(np.arange(seg.size), seg, 1), np.arange(seg.size)))))
    env = np.array(env)
    growth = np.polyfit(env[:, 0], np.log(env[:, 1]), 1)[0]
    assert growth == pytest.approx(lam.real, rel=0.15)
    seg = twist[(t >= 4.0) & (t < 9.0)]
    seg = seg - np.polyval(np.polyfit(np.arange(seg.size), seg, 2), np.arange(seg.size))
    spec = np.abs(np.fft.rfft(seg * np.hanning(seg.size), 16 * seg.size))
    f = np.fft.rfftfreq(16 * seg.size, 1 / 250.0)
    omega = 2 * math.pi * f[np.argmax(spec * (f > 2.0))]
    assert omega == pytest.approx(abs(lam.imag), rel=0.03)


def test_full_feedback_prediction_is_stable_with_these_servos(fa, schedule, fa_coupled, coupled_schedule):
    """The sampled loop through the plant's servos: the design rule behind the servo data (full feedback
    stable on both bundled aircraft; the rigid-body design unstable on shampo_coupled, conclusion 5)."""
    assert sampled_prediction(fa, schedule, "full").real < 0.0
    assert sampled_prediction(fa_coupled, coupled_schedule, "full").real < 0.0
    assert sampled_prediction(fa_coupled, coupled_schedule, "rigid").real > 0.0


def test_altitude_change_is_flown_within_the_climb_limit(fa, schedule):
    climbs = []

    def command(fm, m):
        if m.time_s == 0.0:
            fm.altitude_target_m = ALT + 100.0
        climbs.append(m.alt_m)

    rows, _ = fly(fa, schedule, "full", {}, 150.0, on_step=command)
    h = rows[:, 5]
    rate = np.diff(h) * 250.0
    assert rate.max() < 1.5 * 1.1  # the climb-rate limit (Limits.climb_rate_max_m_s), with margin for transients
    assert h.max() < ALT + 100.0 + 10.0  # no overshoot beyond 10 m
    assert abs(h[-1] - (ALT + 100.0)) < 3.0


def test_speed_change_45_to_58_is_flown_through_the_schedule(fa):
    """DO_CHANGE_SPEED 45 -> 58 m/s: the airspeed follows the limited-acceleration
    reference without overshoot, and altitude, bank and the wing stay quiet while
    the gains are interpolated across four design points."""
    schedule = GainSchedule.load(bundled_schedule([40.0, 45.0, 50.0, 55.0, 60.0], ALT))

    def command(fm, m):
        if m.time_s >= 2.0:
            fm.airspeed_target_m_s = 58.0

    rows, plant = fly(fa, schedule, "full", {}, 140.0, on_step=command, speed=45.0)
    t, h, V, phi, sched = rows[:, 0], rows[:, 5], rows[:, 6], rows[:, 7], rows[:, 8]
    assert sched.min() < 45.5 and sched.max() > 57.5  # the schedule was crossed
    assert V.max() < 58.0 + 1.0  # no overshoot beyond 1 m/s
    assert abs(V[-1] - 58.0) < 0.3
    assert np.max(np.abs(h - ALT)) < 15.0
    assert np.degrees(np.max(np.abs(phi))) < 2.0
    tip = rows[:, 2]
    assert np.all(np.isfinite(tip)) and np.ptp(tip[t > 100]) < 0.05  # settled wing at the new speed
