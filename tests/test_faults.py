"""Faults (issue 10): actuators, sensors, and the HIL link at the bridge.

References: the fault's definition written out (a stuck servo holds, a
reduced-effectiveness input is factor x the healthy one, a dead engine pair
spins down at the rate limit), sample statistics against the given sigma and
loss fraction (binomial bounds), latencies counted in sensor periods.
"""

import contextlib
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from hale_sitl.mavlink.link_faults import FaultyTransport, LinkFaults
from hale_sitl.model.layout import AILERON, ELEVATOR, THRUST
from hale_sitl.runtime.actuators import THRUST_RATE_PER_S, ActuatorFault, ActuatorModel
from hale_sitl.runtime.faults import SensorFault, SensorFaults
from hale_sitl.runtime.plant import Plant, PlantConfig
from hale_sitl.sensors.models import SensorConfig


def _pair(fa):
    u0 = np.array([60.0, 60.0, 60.0, 60.0, 0.0, 0.01, 0.0])
    return ActuatorModel(fa.aircraft, u0), ActuatorModel(fa.aircraft, u0)


# ------------------------------------------------------------------ actuators
def test_stuck_servo_holds_where_it_was_and_the_others_move(fa):
    healthy, faulty = _pair(fa)
    faulty.set_faults([ActuatorFault(AILERON, "stuck", start_s=0.1)])
    dt = 0.004
    cmd = np.array([0.3, 0.3, 0.3, 0.3, 0.5, -0.4, 0.2])
    held = None
    for k in range(100):
        t = k * dt
        for m in (healthy, faulty):
            m.set_command(cmd if t >= 0.1 else m.command)
        uh, uf = healthy.advance(dt, t).copy(), faulty.advance(dt, t).copy()
        if t < 0.1:
            assert np.array_equal(uh, uf)
        else:
            held = uf[AILERON] if held is None else held
            assert uf[AILERON] == held
            np.testing.assert_array_equal(np.delete(uf, AILERON), np.delete(uh, AILERON))
    assert abs(uh[AILERON] - held) > 0.1 * healthy.scale[AILERON]  # the healthy one moved on


def test_stuck_at_a_given_value_and_release(fa):
    _, m = _pair(fa)
    m.set_faults([ActuatorFault(ELEVATOR, "stuck", start_s=0.0, end_s=0.2, value=-0.5)])
    u = m.advance(0.004, 0.0)
    assert u[ELEVATOR] == pytest.approx(-0.5 * m.scale[ELEVATOR])
    m.set_command(np.zeros(7))
    for k in range(1, 200):
        u = m.advance(0.004, k * 0.004)
    assert abs(u[ELEVATOR]) < 1e-6  # released at 0.2 s, back to the command


def test_reduced_effectiveness_scales_the_input(fa):
    healthy, faulty = _pair(fa)
    faulty.set_faults([ActuatorFault(AILERON, "effectiveness", factor=0.4)])
    for m in (healthy, faulty):
        m.set_command([0.2, 0.2, 0.2, 0.2, 0.6, 0.0, 0.0])
    for k in range(50):
        uh, uf = healthy.advance(0.004, k * 0.004), faulty.advance(0.004, k * 0.004)
        assert uf[AILERON] == pytest.approx(0.4 * uh[AILERON], rel=1e-12, abs=1e-15)
        assert faulty.u[AILERON] == healthy.u[AILERON]  # the servo itself moves as commanded


def test_engine_out_is_that_pair_commanded_to_zero(fa):
    """A dead engine pair spins down as a healthy one commanded to 0 (its lag and rate
    limit), whatever the command; the other pairs are untouched."""
    healthy, faulty = _pair(fa)
    ch = THRUST.start + 3
    faulty.set_faults([ActuatorFault(ch, "engine_out", start_s=0.0)])
    cmd = np.array([0.3, 0.3, 0.3, 1.0, 0.0, 0.0, 0.0])  # the command asks for full thrust
    faulty.set_command(cmd)
    cmd0 = cmd.copy()
    cmd0[ch] = 0.0
    healthy.set_command(cmd0)
    h = 0.004
    rate = THRUST_RATE_PER_S * faulty.scale[ch]  # [N/s]
    T = []
    for k in range(750):
        uf, uh = faulty.advance(h, k * h), healthy.advance(h, k * h)
        np.testing.assert_array_equal(uf, uh)
        T.append(uf[ch])
    assert T[0] == pytest.approx(60.0 - rate * h)  # the first steps at the rate limit (250 N/s)
    assert np.all(np.diff(T) <= 0) and T[-1] < 0.01 * 60.0  # down through the 0.2 s lag


def test_floating_surface_trails_to_its_value(fa):
    _, m = _pair(fa)
    m.set_faults([ActuatorFault(AILERON, "floating", start_s=0.0, value=0.0)])
    m.set_command([0.2, 0.2, 0.2, 0.2, 1.0, 0.0, 0.0])
    for k in range(100):
        u = m.advance(0.004, k * 0.004)
    assert abs(u[AILERON]) < 1e-9  # the command is ignored


def test_fault_validation():
    with pytest.raises(ValueError, match="engine_out needs a thrust channel"):
        ActuatorFault(AILERON, "engine_out")
    with pytest.raises(ValueError, match="kind"):
        ActuatorFault(AILERON, "melted")


# ------------------------------------------------------------------ sensors
def _outputs(fa, n=400):
    plant = Plant(fa, PlantConfig(sensors=SensorConfig(noise=False)))
    outs = []
    for _ in range(n):
        outs.append(plant.step(plant.trim_command))
    return outs


@pytest.fixture(scope="module")
def outputs(fa):
    return _outputs(fa)


def test_sensor_bias_noise_stuck_dropout(outputs):
    f = SensorFaults([SensorFault("gyro", "bias", start_s=0.4, value=0.01),
                      SensorFault("baro", "noise", start_s=0.0, sigma=2.0),
                      SensorFault("nav_airspeed", "stuck", start_s=0.8, value=42.0),
                      SensorFault("gps", "dropout", start_s=1.0),
                      SensorFault("root_moment", "dropout", start_s=1.2, end_s=1.4)], seed=5)
    faulted = [f(o) for o in outputs]
    dp = []
    for o, g in zip(outputs, faulted):
        t = o.time_s
        expect_gyro = o.imu.gyro_b_rad_s + (0.01 if t >= 0.4 else 0.0)
        np.testing.assert_array_equal(g.imu.gyro_b_rad_s, expect_gyro)
        dp.append(g.imu.abs_pressure_pa - o.imu.abs_pressure_pa)
        if t >= 0.8:
            assert g.truth.airspeed_true_m_s == 42.0 and g.truth.airspeed_indicated_m_s == 42.0
        else:
            assert g.truth.airspeed_true_m_s == o.truth.airspeed_true_m_s
        if t >= 1.0:
            assert g.gps is None
        elif o.gps is not None:
            assert g.gps is not None and g.gps.alt_m == o.gps.alt_m
        if 1.2 <= t < 1.4:
            assert g.elastic.root_bending_moment_r_nm == 0.0 and g.elastic.root_bending_moment_l_nm == 0.0
        else:
            assert g.elastic.root_bending_moment_r_nm == o.elastic.root_bending_moment_r_nm
    dp = np.array(dp)
    n = dp.size
    assert abs(dp.std() - 2.0) < 2.0 * 4.0 / math.sqrt(2 * n)  # 4 standard errors of a sample sigma
    assert abs(dp.mean()) < 4.0 * 2.0 / math.sqrt(n)
    again = SensorFaults(f.faults, seed=5)
    assert [again(o).imu.abs_pressure_pa for o in outputs] == [g.imu.abs_pressure_pa for g in faulted]
    other = SensorFaults(f.faults, seed=6)
    assert [other(o).imu.abs_pressure_pa for o in outputs] != [g.imu.abs_pressure_pa for g in faulted]


def test_wing_sensor_bias(outputs):
    if outputs[0].wing is None:
        pytest.skip("no wing sensors in this plant")
    f = SensorFaults([SensorFault("wing", "bias", start_s=0.0, value=0.5)])
    for o in outputs[:20]:
        np.testing.assert_array_equal(f(o).wing, np.asarray(o.wing) + 0.5)


def test_stuck_without_value_freezes_the_reading(outputs):
    f = SensorFaults([SensorFault("accel", "stuck", start_s=0.2)])
    faulted = [f(o) for o in outputs]
    frozen = [g.imu.accel_b_m_s2 for o, g in zip(outputs, faulted) if o.time_s >= 0.2]
    at_onset = next(o.imu.accel_b_m_s2 for o in outputs if o.time_s >= 0.2)
    for a in frozen:
        np.testing.assert_array_equal(a, at_onset)


# ------------------------------------------------------------------ link
class LoopbackAutopilot:
    """A fake inner transport: answers every HIL_SENSOR it is given with a lockstep
    HIL_ACTUATOR_CONTROLS whose controls[0] carries the sensor time [s]."""

    def __init__(self):
        self.answers = []
        self.sensors_seen = []
        self.peers = [("127.0.0.1", 1)]
        self.time_s = 0.0

    @contextlib.contextmanager
    def coalesced(self):
        yield self

    def send(self, msg, time_s=None, peer=None):
        if msg.get_type() == "HIL_SENSOR":
            self.sensors_seen.append(msg.time_usec)
            c = [0.0] * 16
            c[0] = msg.time_usec * 1e-6
            a = M.MAVLink_hil_actuator_controls_message(msg.time_usec, c, 0, 1)
            self.answers.append(a)

    def recv_from(self, timeout_s=0.0, time_s=None, max_messages=4096):
        out, self.answers = self.answers, []
        return [(m, None) for m in out]


def _run_link(faults, n=2000, dt=0.004):
    inner = LoopbackAutopilot()
    ft = FaultyTransport(inner, faults, dt, np.full(7, -1.0))
    got = []
    for k in range(n):
        t_us = int(round(k * dt * 1e6))
        ft.send(M.MAVLink_heartbeat_message(0, 8, 0, 0, 4, 3), time_s=k * dt)
        ft.send(M.MAVLink_hil_sensor_message(t_us, *([0.0] * 12), 0, 0), time_s=k * dt)
        msgs = [m for m in ft.recv(1.0) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
        assert len(msgs) == 1 and msgs[0].time_usec == t_us  # one answer per period, stamped for it
        got.append(msgs[0].controls[0])
    return inner, ft, np.array(got)


def test_link_without_faults_is_transparent():
    inner, ft, got = _run_link(LinkFaults(), n=200)
    np.testing.assert_allclose(got, np.arange(200) * 0.004)  # each period's own answer
    assert len(inner.sensors_seen) == 200


def test_packet_loss_fraction_and_hold_last():
    p, n = 0.2, 4000
    inner, ft, got = _run_link(LinkFaults(loss_fraction=p, seed=11), n=n)
    down_lost = n - len(inner.sensors_seen)
    c = ft.counters_faults
    assert c.down_lost == down_lost
    sd = math.sqrt(n * p * (1 - p))
    assert abs(down_lost - n * p) < 4 * sd
    assert abs(c.up_lost - c.up_received * p) < 4 * math.sqrt(c.up_received * p * (1 - p))
    t = np.arange(n) * 0.004
    assert np.all(got <= t + 1e-12)  # never a command from the future
    held = np.mean(np.abs(got - t) > 1e-9)  # a period without its own command holds an older one
    expected = 1 - (1 - p) ** 2  # the sensor or the command lost
    assert abs(held - expected) < 4 * math.sqrt(expected * (1 - expected) / n)
    _, _, again = _run_link(LinkFaults(loss_fraction=p, seed=11), n=n)
    np.testing.assert_array_equal(got, again)  # seeded: the same losses


class RepeatingAutopilot(LoopbackAutopilot):
    """Answers some periods twice, as an autopilot does when the plant sends a period again after a
    lockstep timeout (which periods depends on the machine's load, not on the simulation)."""

    def __init__(self, repeat_every):
        super().__init__()
        self.repeat_every = repeat_every

    def send(self, msg, time_s=None, peer=None):
        super().send(msg, time_s, peer)
        if msg.get_type() == "HIL_SENSOR" and len(self.sensors_seen) % self.repeat_every == 0:
            self.answers.append(self.answers[-1])


def test_an_answer_received_twice_does_not_change_the_losses_that_follow():
    """Losses are drawn per packet and period, not per message received: a duplicate answer (after a
    re-send under load) must not shift the draws of later periods, or a replay stops being
    deterministic (seen: packet_loss_20's truth digest differed between --jobs 1 and --jobs 2)."""
    faults = LinkFaults(loss_fraction=0.2, latency_s=0.004, jitter_s=0.008, seed=5)
    _, _, reference = _run_link(faults, n=1500)
    for every in (3, 7):
        dt = 0.004
        inner = RepeatingAutopilot(every)
        ft = FaultyTransport(inner, faults, dt, np.full(7, -1.0))
        got = []
        for k in range(1500):
            t_us = int(round(k * dt * 1e6))
            ft.send(M.MAVLink_hil_sensor_message(t_us, *([0.0] * 12), 0, 0), time_s=k * dt)
            got.append([m for m in ft.recv(1.0) if m.get_type() == "HIL_ACTUATOR_CONTROLS"][0].controls[0])
        assert ft.counters_faults.up_received > len(inner.sensors_seen)  # duplicates were received
        np.testing.assert_array_equal(got, reference)


def test_latency_in_periods_and_fifo_jitter():
    dt = 0.004
    inner, ft, got = _run_link(LinkFaults(latency_s=0.01), n=300)  # 10 ms each way -> 3 periods each
    t = np.arange(300) * dt
    lag = t - got
    np.testing.assert_allclose(lag[20:], 6 * dt, atol=1e-9)  # the command in use is 6 periods old
    assert np.all(got[:6] == -1.0)  # the initial command until the first arrives
    inner, ft, got = _run_link(LinkFaults(latency_s=0.004, jitter_s=0.02, seed=2), n=1000)
    assert np.all(np.diff(got) >= 0)  # FIFO: jitter never reorders
    assert np.all(np.diff(inner.sensors_seen) > 0)
    lag = (np.arange(1000) * dt - got)[50:]
    assert lag.min() >= 2 * dt - 1e-9 and lag.max() <= 2 * (0.004 + 0.02) + 2 * dt + 1e-9


def test_outage_drops_both_ways_and_returns():
    dt = 0.004
    inner, ft, got = _run_link(LinkFaults(outages=((0.4, 1.0),)), n=500)
    seen = np.array(inner.sensors_seen) * 1e-6
    assert not np.any((seen >= 0.4 - 1e-9) & (seen < 1.4 - 1e-9))
    t = np.arange(500) * dt
    during = (t >= 0.4) & (t < 1.4)
    assert np.all(got[during] == pytest.approx(0.4 - dt))  # the last command before the outage
    after = t >= 1.4 + 1e-9
    np.testing.assert_allclose(got[after], t[after])
    assert ft.counters_faults.outage_wall_s > 0.8  # played at real time (1 s)


def test_link_fault_validation():
    with pytest.raises(ValueError, match="length >= 1.0"):
        LinkFaults(outages=((1.0, 0.5),))
    with pytest.raises(ValueError, match="loss_fraction"):
        LinkFaults(loss_fraction=1.0)
