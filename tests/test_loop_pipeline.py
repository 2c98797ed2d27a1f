"""The lockstep pipeline and the spin-then-block receive change when things happen, never what.

* The run loop writes a step's truth-log rows (and serves the ground station) between the next
  sensor datagram and the autopilot's answer (``RunLoop(pipeline=True)``, the default) instead of
  after the answer: the same truth log bit for bit, the same plant tlog byte for byte and the same
  messages at a pymavlink autopilot in its own process, against ``pipeline=False`` (the old order)
  and against a plant stepped by hand with the commands of the flight (no deferral at all).
* :class:`~hale_sitl.mavlink.transport.SpinWait` on a real UDP socket: a datagram that arrives
  within the budget is read without blocking, a wait with nothing arriving ends empty at its
  timeout, the spin pauses after consecutive misses and resumes when it catches one again,
  malformed datagrams read by a spin are dropped and counted, and ``HALE_SITL_SPIN_US`` is
  checked.
"""

import multiprocessing
import os
import socket
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hale_sitl.mavlink import transport as tr  # noqa: E402
from hale_sitl.mavlink.hil import HilLink  # noqa: E402
from hale_sitl.mavlink.tlog import TlogWriter  # noqa: E402
from hale_sitl.runtime.loop import RunLoop  # noqa: E402
from hale_sitl.runtime.plant import PlantConfig, make_plant  # noqa: E402
from hale_sitl.runtime.recorder import read_truth  # noqa: E402
from hale_sitl.sensors.models import SensorConfig  # noqa: E402

EPOCH_S = 1.7e9
DT = 0.004


def same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind == "f" and b.dtype.kind == "f":
        return np.array_equal(a, b, equal_nan=True)
    return np.array_equal(a, b)


def client(url, out_path, trim, duration_s, max_wall_s=120.0):
    """A pymavlink autopilot stand-in in its own process: asks for HIL_STATE_QUATERNION, answers
    every HIL_SENSOR with a command that depends on what it received (its roll rate, and a
    doublet), records the sensor messages and the commands it sent."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as M

    c = None
    for _ in range(1500):
        try:
            c = mavutil.mavlink_connection(url, source_system=1, source_component=1, dialect="common")
            break
        except OSError:
            time.sleep(0.02)
    # the state stream asked for and acknowledged before the HEARTBEAT starts the run: it then starts
    # with the first period in every run (the same messages, a deterministic tlog)
    c.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
                            4000, 0, 0, 0, 0, 0)
    assert c.recv_match(type="COMMAND_ACK", blocking=True, timeout=20.0) is not None
    c.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE)
    sensors, sent = [], []
    states = 0
    deadline = time.monotonic() + max_wall_s
    idle_since = time.monotonic()
    while time.monotonic() < deadline and time.monotonic() - idle_since < 3.0:
        m = c.recv_match(blocking=True, timeout=0.1)
        if m is None:
            continue
        idle_since = time.monotonic()
        kind = m.get_type()
        if kind == "HIL_STATE_QUATERNION":
            states += 1
        elif kind == "HIL_SENSOR":
            sensors.append([m.time_usec, m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro, m.xmag,
                            m.abs_pressure, m.diff_pressure, m.temperature])
            t = m.time_usec * 1e-6
            u = list(trim) + [0.0] * (16 - len(trim))
            # (the HIL_SENSOR's own roll rate: when the state stream starts depends on when the plant
            # handled the request, a race of the start-up)
            u[4] = (0.3 if 0.2 <= t < 0.5 else -0.3 if 0.5 <= t < 0.8 else 0.0) - 0.5 * m.xgyro
            sent.append(u[:7])
            c.mav.hil_actuator_controls_send(m.time_usec, u, M.MAV_MODE_FLAG_SAFETY_ARMED, 1)
            if t >= duration_s - 1.5 * DT:  # the loop's last period starts at duration - DT
                break
    np.savez(out_path, sensors=np.array(sensors), sent=np.array(sent), states=np.array(states))
    c.close()


def fly(tmp_path, name, fa, duration_s, *, pipeline, spin=True, seed=3):
    log_dir = tmp_path / name
    plant = make_plant(PlantConfig(sensors=SensorConfig(noise=True), seed=seed), log_dir=log_dir, fa=fa)
    commands = []
    step = plant.step

    def recording_step(command=None):
        commands.append(None if command is None else np.array(command, dtype=float))
        return step(command)

    plant.step = recording_step
    tlog = TlogWriter(log_dir / "plant-hil.tlog", epoch_s=EPOCH_S)
    hil = HilLink("udpin:127.0.0.1:0", tlog=tlog)
    if not spin:
        hil.lockstep_spin = lambda enabled=True: None  # the loop asks; this link says no
    port = hil.transport.local_address[1]
    out = tmp_path / f"{name}_client.npz"
    proc = multiprocessing.get_context("fork").Process(
        target=client, args=(f"udpout:127.0.0.1:{port}", str(out), [float(v) for v in plant.trim_command],
                             duration_s))
    proc.start()
    try:
        loop = RunLoop(plant, "lockstep", hil=hil, connect_timeout_s=20.0, lockstep_timeout_s=5.0,
                       stall_timeout_s=30.0, pipeline=pipeline)
        loop.run(duration_s)
    finally:
        plant.close()
        proc.join(timeout=30.0)
        if proc.is_alive():
            proc.terminate()
        hil.close()
        tlog.close()
    assert proc.exitcode == 0
    return dict(np.load(out)), read_truth(log_dir), (log_dir / "plant-hil.tlog").read_bytes(), commands


def test_pipelined_lockstep_gives_the_same_logs_and_messages(tmp_path, fa, monkeypatch):
    monkeypatch.setenv("HALE_SITL_SPIN_US", "1000")  # the plant's waits spin (the pymavlink client has no spin)
    piped = fly(tmp_path, "piped", fa, 1.2, pipeline=True)
    serial = fly(tmp_path, "serial", fa, 1.2, pipeline=False, spin=False)
    (c1, t1, tlog1, cmds), (c2, t2, tlog2, _) = piped, serial
    assert t1["x"].shape == (601, fa.layout.n_state)
    assert set(t1) == set(t2)
    for key in t1:
        assert same(t1[key], t2[key]), key
    assert tlog1 == tlog2  # every frame both ways, the same bytes, stamps and order
    assert np.array_equal(c1["sensors"], c2["sensors"]) and np.array_equal(c1["sent"], c2["sent"])
    assert c1["states"] > 250 and c2["states"] > 250
    assert np.ptp(c1["sent"][:, 4]) > 0.5  # the commands moved the aircraft: a real closed loop
    # and against a plant stepped by hand with the flight's commands (the truth log written at once)
    ref_dir = tmp_path / "by_hand"
    ref = make_plant(PlantConfig(sensors=SensorConfig(noise=True), seed=3), log_dir=ref_dir, fa=fa)
    assert not ref.defer_truth
    for command in cmds:
        ref.step(command)
    ref.close()
    t3 = read_truth(ref_dir)
    for key in t1:
        assert same(t1[key], t3[key]), key


def test_deferred_truth_rows_are_written_by_the_next_step_run_and_close(tmp_path, fa):
    """Plant.defer_truth on its own: the rows wait for commit_truth, step, run or close, never lost
    nor reordered (a plant stepped with and without it gives the same log)."""
    logs = []
    for defer in (False, True):
        d = tmp_path / f"defer{int(defer)}"
        p = make_plant(PlantConfig(sensors=SensorConfig(noise=True), seed=5), log_dir=d, fa=fa)
        p.defer_truth = defer
        p.step(p.trim_command)
        assert p.recorder.rows == (1 if defer else 3)  # the initial row, and the period's two unless held
        p.step(None)
        p.run(0.02)  # the batch path writes the held rows first
        p.step(None)
        p.close()  # and close the last ones
        logs.append(read_truth(d))
    assert logs[0]["x"].shape[0] == 1 + 2 * (3 + 5)
    for key in logs[0]:
        assert same(logs[0][key], logs[1][key]), key


# ------------------------------------------------------------------ SpinWait
@pytest.fixture
def pair():
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    a.setblocking(False)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b.bind(("127.0.0.1", 0))
    yield a, b
    a.close()
    b.close()


def test_spin_reads_a_datagram_that_comes_within_the_budget_without_blocking(pair):
    a, b = pair
    spin = tr.SpinWait(0.5)
    timer = threading.Timer(0.01, lambda: b.sendto(b"hello", a.getsockname()))
    timer.start()
    got = tr._datagrams(a, 2.0, spin)
    timer.join()
    assert [d for d, _ in got] == [b"hello"]
    assert spin.caught == 1 and spin.blocked == 0 and spin.misses == 0


def test_spin_then_block_waits_out_the_timeout_and_then_blocks(pair):
    a, b = pair
    spin = tr.SpinWait(0.002)
    t0 = time.monotonic()
    assert tr._datagrams(a, 0.05, spin) == []
    assert time.monotonic() - t0 >= 0.045  # the full wait: spin, then the blocking rest
    assert spin.blocked == 1 and spin.misses == 1
    # a datagram after the spin's budget is read by the blocking wait
    timer = threading.Timer(0.03, lambda: b.sendto(b"late", a.getsockname()))
    timer.start()
    got = tr._datagrams(a, 2.0, spin)
    timer.join()
    assert [d for d, _ in got] == [b"late"] and spin.blocked == 2


def test_spin_pauses_after_misses_and_resumes_when_it_catches(pair):
    a, b = pair
    spin = tr.SpinWait(0.001)
    for _ in range(tr.SPIN_MISS_LIMIT):
        tr._datagrams(a, 0.002, spin)
    assert spin.misses == tr.SPIN_MISS_LIMIT
    blocked = spin.blocked
    for _ in range(tr.SPIN_PROBE_EVERY - 1):  # paused: straight to the blocking wait
        got, spent = spin.first(a, 0.01)
        assert got is None and spent == 0.0
    assert spin.blocked == blocked
    b.sendto(b"x", a.getsockname())
    time.sleep(0.01)
    got, _ = spin.first(a, 0.01)  # the probe spins, catches it: the spin is back
    assert got is not None and got[0] == b"x" and spin.misses == 0


def test_malformed_datagrams_read_by_the_spin_are_dropped_and_counted(monkeypatch):
    from pymavlink.dialects.v20 import common as M

    monkeypatch.setenv("HALE_SITL_SPIN_US", "1000")
    server = tr.open_link("udpin:127.0.0.1:0", light_messages=True)
    server.lockstep_spin(True)
    assert server.spin is not None
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        good = M.MAVLink_heartbeat_message(1, 8, 0, 0, 4, 3).pack(M.MAVLink(None, srcSystem=7, srcComponent=1))
        bad = bytearray(good)
        bad[-1] ^= 0xFF
        threading.Timer(0.005, lambda: [raw.sendto(d, server.local_address) for d in
                                        (bytes(bad), b"\xfd\x09garbage", bytes(good))]).start()
        got = []
        deadline = time.monotonic() + 5.0
        while not got and time.monotonic() < deadline:
            got = server.recv(1.0)
        assert [m.get_type() for m in got] == ["HEARTBEAT"]
        assert server.counters.received == 1 and server.counters.dropped >= 2
    finally:
        raw.close()
        server.close()


def test_spin_budget_from_the_environment(monkeypatch):
    monkeypatch.setenv("HALE_SITL_SPIN_US", "0")
    link = tr.open_link("udpin:127.0.0.1:0")
    try:
        assert link.lockstep_spin(True) is None and link.spin is None
        monkeypatch.setenv("HALE_SITL_SPIN_US", "250")
        assert link.lockstep_spin(True).budget_s == pytest.approx(250e-6)
        assert link.lockstep_spin(False) is None
        for bad in ("fast", "-1", "nan", "2e6"):
            monkeypatch.setenv("HALE_SITL_SPIN_US", bad)
            with pytest.raises(ValueError, match="HALE_SITL_SPIN_US"):
                link.lockstep_spin(True)
        monkeypatch.delenv("HALE_SITL_SPIN_US")
        assert link.lockstep_spin(True).budget_s == pytest.approx(1000e-6)  # on by default: 1000 us
    finally:
        link.close()


def _records_equal(a, b) -> None:
    import dataclasses

    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if dataclasses.is_dataclass(va):
            _records_equal(va, vb)
        elif isinstance(va, dict):
            assert va.keys() == vb.keys() and all(same(va[k], vb[k]) for k in va), f.name
        elif va is None or vb is None:
            assert va is None and vb is None, f.name
        else:
            assert same(va, vb), f.name


def test_lazy_truth_and_elastic_records_read_late_are_the_per_period_ones(fa):
    """Plant.step's compiled path builds an output's truth and elastic records when first read:
    read many steps later (or pickled) they are still the per-period path's, bit for bit."""
    import pickle

    fast = make_plant(PlantConfig(sensors=SensorConfig(noise=True), seed=9), fa=fa)
    slow = make_plant(PlantConfig(sensors=SensorConfig(noise=True), seed=9), fa=fa)
    slow.compiled_period = False  # the per-period path: eager records
    kept_fast, kept_slow = [], []
    command = np.array(fast.trim_command)
    for k in range(60):
        command[4] = 0.2 if 10 <= k < 30 else 0.0
        kept_fast.append(fast.step(command))
        kept_slow.append(slow.step(command))
    assert "truth" not in vars(kept_fast[0])  # not built yet
    for a, b in zip(kept_fast, kept_slow):
        _records_equal(a, b)
    out = fast.step(command)
    _records_equal(pickle.loads(pickle.dumps(out)), slow.step(command))
