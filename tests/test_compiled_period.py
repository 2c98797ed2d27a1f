"""The compiled sensor periods of ``Plant.run`` (hale_sitl/runtime/period.py, issue 9) against the
reference path, one ``Plant.step`` per period (``compiled_period=False``, the code as it was):
the same truth log bit for bit, the same sensor streams, the same outputs, the same divergences."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hale_sitl.model.model import FlexibleAircraft
from hale_sitl.runtime import period
from hale_sitl.runtime.actuators import ActuatorFault
from hale_sitl.runtime.plant import DivergenceError, PlantConfig, make_plant
from hale_sitl.runtime.recorder import read_truth


@pytest.fixture(scope="module")
def fa():
    return FlexibleAircraft.from_file()


def _pair(fa, tmp_path, config=PlantConfig(seed=7, perturb_velocity={"w": 1.0, "p": 0.05}), log=True):
    """(reference plant, compiled plant), both from ``config``, each with its own truth log."""
    ref = make_plant(config, fa=fa, log_dir=tmp_path / "ref" if log else None)
    ref.compiled_period = False
    new = make_plant(config, fa=fa, log_dir=tmp_path / "new" if log else None)
    assert new.compiled_period
    return ref, new


def _same(a, b, path=""):
    """Exact equality of two outputs (dataclasses of floats and arrays), field by field."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            _same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert np.array_equal(np.asarray(a), np.asarray(b)), path
    else:
        assert a == b or (a != a and b != b), path


def _truth_equal(tmp_path):
    ra, rb = read_truth(tmp_path / "ref"), read_truth(tmp_path / "new")
    assert ra.keys() == rb.keys()
    for k in ra:
        assert ra[k].shape == rb[k].shape, k
        if ra[k].dtype.kind == "f":
            assert ra[k].tobytes() == rb[k].tobytes(), k  # bit for bit
        else:
            assert np.array_equal(ra[k], rb[k]), k
    return ra


def test_compiled_run_gives_the_reference_truth_log_bit_for_bit(fa, tmp_path):
    ref, new = _pair(fa, tmp_path)
    new.set_wind((3.0, -2.0, 0.5))
    ref.set_wind((3.0, -2.0, 0.5))
    for p in (ref, new):
        p.run(3.0)
    assert new.counters.steps == ref.counters.steps == 750
    assert new.counters.rhs_calls == ref.counters.rhs_calls
    _same(ref.output, new.output)
    # the streams and the actuators are where the reference leaves them: the next periods agree too
    cmd = ref.trim_command.copy()
    cmd[5] += 0.1
    for _ in range(30):
        _same(ref.step(cmd), new.step(cmd))
    ref.close(), new.close()
    truth = _truth_equal(tmp_path)
    assert truth["t"].size == 1 + 2 * 780 and np.ptp(truth["x"][:, fa.layout.index("theta")]) > 1e-3  # it moved


def test_decimated_truth_log_and_noise_off_are_unchanged(fa, tmp_path):
    ref, new = _pair(fa, tmp_path)
    for p in (ref, new):
        p.recorder.set_rate(10.0)
        p.set_noise(False)
        p.run(1.5)
        p.set_noise(True)
        p.run(0.5)
    _same(ref.output, new.output)
    ref.close(), new.close()
    assert _truth_equal(tmp_path)["t"].size == 21


def test_sensor_rows_are_the_reference_readings(fa, tmp_path):
    ref, new = _pair(fa, tmp_path, log=False)
    outs = [ref.step(None) for _ in range(300)]
    log = []
    new.run(300 * new.dt, sample_log=log)
    rows = np.vstack(log)
    assert rows.shape == (299, len(new.sample_names()))
    names = new.sample_names()
    col = {n: i for i, n in enumerate(names)}
    gps_rows = 0
    for o, r in zip(outs, rows):
        # to the bit: IMU specific force and rate, barometer, thermometer, GPS position, wing sensors
        assert np.array_equal(r[period.S_ACCEL:period.S_ACCEL + 3], o.imu.accel_b_m_s2)
        assert np.array_equal(r[period.S_GYRO:period.S_GYRO + 3], o.imu.gyro_b_rad_s)
        assert r[col["abs_pressure_pa"]] == o.imu.abs_pressure_pa
        assert r[col["temperature_c"]] == o.imu.temperature_c
        assert np.array_equal(r[period.S_WING:], o.wing)
        # to round-off (numpy's small products fuse multiply-adds): magnetometer, pitot, ELASTIC gauges
        np.testing.assert_allclose(r[period.S_MAG:period.S_MAG + 3], o.imu.mag_b_gauss, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(r[col["diff_pressure_pa"]], o.imu.diff_pressure_pa, rtol=1e-12)
        el = o.elastic
        np.testing.assert_allclose(r[period.S_ELASTIC:period.S_ELASTIC + 4],
                                   [el.tip_accel_z_r_m_s2, el.tip_accel_z_l_m_s2, el.root_bending_moment_r_nm,
                                    el.root_bending_moment_l_nm], rtol=1e-12, atol=1e-9)
        if o.gps is None:
            assert np.isnan(r[period.S_GPS_POS:period.S_GPS_VEL + 3]).all()
        else:
            gps_rows += 1
            lat, lon, alt = new.origin.to_geodetic(*r[period.S_GPS_POS:period.S_GPS_POS + 3])
            assert (lat, lon, alt) == (o.gps.lat_deg, o.gps.lon_deg, o.gps.alt_m)
            np.testing.assert_allclose(r[period.S_GPS_VEL:period.S_GPS_VEL + 3], o.gps.vel_ned_m_s, rtol=1e-12,
                                       atol=1e-12)
    assert gps_rows == 11
    _same(outs[-1], new.output)


@pytest.mark.parametrize("channel, value, quantity", [(5, 1.0, "pitch"), (5, -1.0, "airspeed")])
def test_divergence_is_the_same(fa, tmp_path, channel, value, quantity):
    """The screens let the period at a bound through to the exact checks: the same error, the same
    time, the same truth log up to it."""
    ref, new = _pair(fa, tmp_path, PlantConfig(seed=1))
    errors = []
    for p in (ref, new):
        c = p.trim_command.copy()
        c[channel] = value
        p.step(c)
        with pytest.raises(DivergenceError) as e:
            p.run(20.0)
        errors.append((str(e.value), e.value.time_s, e.value.quantity))
        p.close()
    assert errors[0] == errors[1] and errors[0][2] == quantity
    _truth_equal(tmp_path)


def test_actuator_fault_periods_run_through_step(fa, tmp_path):
    ref, new = _pair(fa, tmp_path)
    faults = [ActuatorFault(channel=5, kind="stuck", start_s=0.5, end_s=1.2), ActuatorFault(channel=0, kind="engine_out",
                                                                                           start_s=1.5)]
    for p in (ref, new):
        p.actuators.set_faults(faults)
        p.run(2.0)
    _same(ref.output, new.output)
    ref.close(), new.close()
    _truth_equal(tmp_path)


def test_a_refused_state_falls_back_to_the_steps(fa, tmp_path, monkeypatch):
    """A kernel that raises (a singular mass matrix) makes the plant redo the call's periods by step()."""
    ref, new = _pair(fa, tmp_path)
    kern = period.compiled()

    def refused(*args):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(kern, "run_periods", refused)
    for p in (ref, new):
        p.run(0.5)
    _same(ref.output, new.output)
    ref.close(), new.close()
    _truth_equal(tmp_path)


def test_noise_take_is_the_draws_one_by_one(fa):
    a = make_plant(PlantConfig(seed=5), fa=fa)
    b = make_plant(PlantConfig(seed=5), fa=fa)
    za, zb = a.sensors.accel, b.sensors.accel
    one = np.array([za._draw().copy() for _ in range(600)])
    snap = zb.snapshot()
    many = zb.take(600)
    assert np.array_equal(one, many)
    zb.restore(snap)
    assert np.array_equal(np.vstack([zb.take(7), zb.take(593)]), one)
    assert np.array_equal(za._draw(), zb._draw())


def test_the_compiled_periods_cache_is_dropped_when_a_kernel_source_changes(tmp_path):
    """numba keys a cache on the function's own file; the period inlines dynamics.py and wing.py."""
    from types import SimpleNamespace

    from hale_sitl.sensors import wing

    flushed = []
    fake = [SimpleNamespace(_cache=SimpleNamespace(_cache_path=str(tmp_path), flush=lambda i=i: flushed.append(i)))
            for i in range(3)]
    period._drop_stale_cache(fake, wing)  # no stamp yet: dropped, stamped
    assert flushed == [0, 1, 2]
    period._drop_stale_cache(fake, wing)  # the same sources: kept
    assert flushed == [0, 1, 2]
    (tmp_path / "period_kernel_sources.sha256").write_text("an older kernel")
    period._drop_stale_cache(fake, wing)
    assert flushed == [0, 1, 2, 0, 1, 2]


# ------------------------------------------------------------------ step(): the one-period kernel
def test_step_runs_the_compiled_period_with_the_reference_numbers(fa, tmp_path):
    """Plant.step (the lockstep / real-time path) on the compiled one-period kernel against the
    per-period path: the same outputs (every field of every PlantOutput) and truth log bit for
    bit, through command changes (the first RK4 stage recomputed), held commands (the auxiliary
    stage's x_dot reused), a wind change, noise off and on, GPS and non-GPS periods."""
    ref, new = _pair(fa, tmp_path)
    calls = []
    kern = period.compiled()
    real = kern.step_period
    rng = np.random.default_rng(4)
    cmds = [ref.trim_command + 0.05 * rng.normal(size=7) * (i % 3 == 0) for i in range(400)]
    for i, c in enumerate(cmds):
        if i == 150:
            for p in (ref, new):
                p.set_wind((2.0, -1.0, 0.4))
        if i == 200:
            for p in (ref, new):
                p.set_noise(False)
        if i == 260:
            for p in (ref, new):
                p.set_noise(True)
        cmd = np.clip(c, -1.0, 1.0) if i % 3 == 0 else None
        a = ref.step(cmd)
        kern.step_period = lambda *args: (calls.append(1), real(*args))[1]
        try:
            b = new.step(cmd)
        finally:
            kern.step_period = real
        _same(a, b)
        _same(ref.aux, new.aux)
    assert len(calls) == 400  # every period on the kernel
    assert new.counters == ref.counters
    assert np.array_equal(ref.env, new.env)
    ref.close(), new.close()
    truth = _truth_equal(tmp_path)
    assert np.ptp(truth["x"][:, fa.layout.index("phi")]) > 1e-3


def test_step_after_compiled_run_and_with_faults_and_a_sensor_filter(fa, tmp_path):
    """step() after run()'s compiled periods (the auxiliary record not at hand), with an actuator
    fault active and an output filter (both outside the kernel's stages): the reference numbers."""
    from hale_sitl.runtime.actuators import ActuatorFault

    ref, new = _pair(fa, tmp_path)
    faults = [ActuatorFault(channel=5, kind="stuck", start_s=0.3, end_s=0.8)]

    def filt(out):
        return dataclasses.replace(out, imu=dataclasses.replace(out.imu, gyro_b_rad_s=out.imu.gyro_b_rad_s + 0.01))

    for p in (ref, new):
        p.actuators.set_faults(faults)
        p.run(0.25)
        p.output_filter = filt
    cmd = ref.trim_command.copy()
    cmd[6] += 0.05
    for i in range(200):
        _same(ref.step(cmd if i == 5 else None), new.step(cmd if i == 5 else None))
    ref.close(), new.close()
    _truth_equal(tmp_path)


def test_step_at_a_bound_and_a_refused_state_take_the_per_period_path(fa, tmp_path, monkeypatch):
    ref, new = _pair(fa, tmp_path, PlantConfig(seed=1))
    errors = []
    for p in (ref, new):
        c = p.trim_command.copy()
        c[5] = 1.0
        with pytest.raises(DivergenceError) as e:
            for _ in range(5000):
                p.step(c)
        errors.append((str(e.value), e.value.time_s, p.counters.steps))
        p.close()
    assert errors[0] == errors[1]
    _truth_equal(tmp_path)
    ref, new = _pair(fa, tmp_path / "refused")
    kern = period.compiled()

    def refused(*args):
        raise ZeroDivisionError("division by zero")

    monkeypatch.setattr(kern, "step_period", refused)
    for _ in range(60):
        _same(ref.step(None), new.step(None))


def test_step_path_switched_on_after_the_plant_is_built(fa, tmp_path):
    """A plant built without the compiled periods, switched on later: the same numbers."""
    from hale_sitl.runtime.plant import Plant

    ref = Plant(fa, PlantConfig(seed=2), compiled_period=False)
    new = Plant(fa, PlantConfig(seed=2), compiled_period=False)
    assert new._holder is None
    for _ in range(5):
        _same(ref.step(None), new.step(None))
    new.compiled_period = True
    for _ in range(30):
        _same(ref.step(None), new.step(None))
    assert new._holder is not None


def test_step_after_the_state_is_changed_in_place(fa, tmp_path):
    """A state changed in place between steps (the auxiliary record's x is the same object): the
    compiled step does not reuse the old record's velocities or x_dot."""
    ref, new = _pair(fa, tmp_path, log=False)
    L = fa.layout
    for p in (ref, new):
        p.step(None)
    for p in (ref, new):
        p.x[L.p_v] *= 1.01  # in place
    for _ in range(20):
        _same(ref.step(None), new.step(None))
