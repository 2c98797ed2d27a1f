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
