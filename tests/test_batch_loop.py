"""``RunLoop`` in batch with nothing in the loop runs the plant's compiled periods
(``Plant.run``): the same flight as one ``step`` per period through the loop, bit for bit."""

import numpy as np
import pytest

from hale_sitl.runtime.loop import BATCH_CHUNK, RunLoop
from hale_sitl.runtime.plant import PlantConfig, make_plant
from hale_sitl.runtime.recorder import read_truth


def _flight(fa, log_dir, hold_by_controller: bool):
    plant = make_plant(PlantConfig(perturb_velocity={"v": 1.0}, wind_ned_m_s=(1.0, -2.0, 0.0), seed=3),
                       fa=fa, log_dir=log_dir)
    # a controller that never commands makes the loop step period by period, holding the command
    loop = RunLoop(plant, "batch", controller=(lambda out: None) if hold_by_controller else None)
    statuses = []
    loop.status = lambda lp, out: statuses.append(out.time_s)
    runs = []
    plant_run = plant.run
    plant.run = lambda *a, **k: (runs.append(a), plant_run(*a, **k))[1]
    try:
        first = loop.run(1.5).steps  # the loop's stats add up over its runs
        second = loop.run(1.0)
        out = plant.output
    finally:
        plant.close()
    return read_truth(log_dir), first, second, out, statuses, len(runs)


def test_batch_with_nothing_in_the_loop_is_the_step_by_step_flight(fa, tmp_path):
    fast = _flight(fa, tmp_path / "fast", False)
    slow = _flight(fa, tmp_path / "slow", True)
    for key in ("t", "x", "u"):
        np.testing.assert_array_equal(fast[0][key], slow[0][key], err_msg=key)
    assert fast[0]["t"][-1] == pytest.approx(2.5)
    assert (fast[1], fast[2].steps) == (slow[1], slow[2].steps) == (375, 625)
    assert fast[2].stopped_by == slow[2].stopped_by == "duration reached"
    assert fast[3].time_s == slow[3].time_s
    np.testing.assert_array_equal(fast[3].imu.accel_b_m_s2, slow[3].imu.accel_b_m_s2)
    assert slow[5] == 0 and fast[5] >= 2  # the compiled periods were flown, and only by the fast path
    # the status callback is still served, once a chunk
    assert len(fast[4]) >= int(2.5 * 250 / BATCH_CHUNK)


def test_a_stop_request_ends_the_batch_within_a_chunk(fa, tmp_path):
    plant = make_plant(PlantConfig(), fa=fa, log_dir=tmp_path)
    loop = RunLoop(plant, "batch")
    loop.status = lambda lp, out: lp.stop("enough") if out.time_s >= 2.0 else None
    try:
        st = loop.run(60.0)
    finally:
        plant.close()
    assert 2.0 <= st.sim_time_s <= 2.0 + BATCH_CHUNK * plant.dt + 1e-9
    assert st.stopped_by == "enough"


class _FeedbackLink:
    """A HIL link stand-in for the lockstep loop (duck-typed as RunLoop uses it), in-process: it
    keeps every message the loop sends and answers each HIL_SENSOR with a command computed from
    the readings (roll and pitch rate damping, a doublet): a closed loop whose commands depend on
    the sensor outputs bit for bit."""

    def __init__(self, trim):
        from types import SimpleNamespace

        self.trim = np.array(trim, dtype=float)
        self.transport = SimpleNamespace(peers={("fake", 0)})
        self.autopilot_sysid = 1
        self.sent = []
        self._last = None

    def send_gps(self, t, gps):
        self.sent.append(("gps", t, gps))

    def send_state(self, t, truth):
        self.sent.append(("state", t, truth))

    def send_elastic(self, t, el):
        self.sent.append(("elastic", t, el))

    def send_wing(self, t, wing):
        self.sent.append(("wing", t, wing))

    def send_sensors(self, t, imu):
        from types import SimpleNamespace

        self.sent.append(("sensor", t, imu))
        c = self.trim.copy()
        c[4] += -0.2 * imu.gyro_b_rad_s[0] + (0.05 if 0.2 <= t < 0.4 else 0.0)
        c[5] += -0.3 * imu.gyro_b_rad_s[1] + 1e-4 * (imu.diff_pressure_pa - 300.0)
        self._last = SimpleNamespace(controls=np.clip(c, -1.0, 1.0))
        return int(round(t * 1e6))

    def wait_for_actuators(self, t_us, timeout_s):
        return self._last

    def poll(self, timeout_s):
        return self._last


def _lockstep_flight(fa, log_dir, compiled_step: bool):
    plant = make_plant(PlantConfig(perturb_velocity={"p": 0.03}, wind_ned_m_s=(1.0, -2.0, 0.0), seed=5),
                       fa=fa, log_dir=log_dir)
    plant.compiled_period = compiled_step
    link = _FeedbackLink(plant.trim_command)
    from hale_sitl.runtime import period

    kern, calls = period.compiled(), []
    real = kern.step_period
    kern.step_period = lambda *a: (calls.append(1), real(*a))[1]
    try:
        st = RunLoop(plant, "lockstep", hil=link, notice=lambda line: None).run(1.0)
    finally:
        kern.step_period = real
        plant.close()
    return read_truth(log_dir), link.sent, st, len(calls)


def test_lockstep_steps_on_the_compiled_period_are_the_per_period_flight(fa, tmp_path):
    """The lockstep loop with a link, step by step: Plant.step on the compiled one-period kernel
    against its per-period path -- the same truth log and the same messages' contents bit for bit,
    the commands fed back from the readings."""
    import dataclasses

    fast = _lockstep_flight(fa, tmp_path / "fast", True)
    slow = _lockstep_flight(fa, tmp_path / "slow", False)
    assert fast[3] == 250 and slow[3] == 0
    for key in fast[0]:
        if fast[0][key].dtype.kind == "f":
            assert fast[0][key].tobytes() == slow[0][key].tobytes(), key
    assert fast[2].steps == slow[2].steps == 250
    assert len(fast[1]) == len(slow[1])
    for (ka, ta, a), (kb, tb, b) in zip(fast[1], slow[1]):
        assert (ka, ta) == (kb, tb)
        if dataclasses.is_dataclass(a):
            for f in dataclasses.fields(a):
                va, vb = getattr(a, f.name), getattr(b, f.name)
                assert np.asarray(va).tobytes() == np.asarray(vb).tobytes(), (ka, f.name)
        else:
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes(), ka
    assert np.ptp(fast[0]["u"][:, 4]) > 0.01  # the loop did command something
