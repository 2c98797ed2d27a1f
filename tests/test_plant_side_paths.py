"""The plant side's shortcuts of the lockstep period (issue 9) against the general paths they skip:
ActuatorModel.set_command's in-range array path and advance without np.clip against the general
path and np.clip; Transport.send's coalesced one-peer path and the block's tlog records against one
datagram per message; the run loop's send builds no record for a message not due, and sends the same
bytes as with every record built."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from hale_sitl.mavlink import hil_payloads
from hale_sitl.mavlink.hil import HilLink
from hale_sitl.mavlink.tlog import TlogWriter
from hale_sitl.mavlink.transport import UdpServerTransport
from hale_sitl.model.model import FlexibleAircraft
from hale_sitl.runtime.actuators import ActuatorModel
from hale_sitl.runtime.loop import RunLoop
from hale_sitl.runtime.plant import Plant, PlantConfig
from hale_sitl.records import ImuSample

pytestmark = pytest.mark.xdist_group("plant_side_paths")


@pytest.fixture(scope="module")
def fa():
    return FlexibleAircraft.from_file()


def _commands(rng, n=300):
    """In-range commands (the bounds themselves now and then), as float32 values like a decoded answer."""
    out = []
    for _ in range(n):
        c = np.concatenate([rng.uniform(0.0, 1.0, 4), rng.uniform(-1.0, 1.0, 3), rng.uniform(-1, 1, 9)])
        edge = rng.random(16) < 0.1
        c = np.where(edge, rng.choice([0.0, 1.0, -1.0], 16), c)
        c[:4] = np.abs(c[:4])
        out.append(c.astype(np.float32).astype(float))
    return out


def test_set_command_on_an_array_is_the_general_path(fa):
    rng = np.random.default_rng(3)
    fast, general = ActuatorModel(fa.aircraft, np.zeros(7)), ActuatorModel(fa.aircraft, np.zeros(7))
    cmds = _commands(rng)
    # out of range and non-finite too (the general path either way, counted)
    cmds[5][4], cmds[9][0], cmds[11][6] = 1.5, -0.2, np.nan
    for c in cmds:
        a = fast.set_command(c)
        b = general.set_command(c.tolist())  # a list: the general path
        assert a.tobytes() == b.tobytes() and fast.target.tobytes() == general.target.tobytes()
        assert fast.command is a and a is not c  # a copy: the caller's buffer may change
    assert vars(fast.counters) == vars(general.counters)
    assert fast.counters.out_of_range == 2 and fast.counters.nonfinite == 1


def test_advance_is_np_clip_of_the_lag(fa):
    rng = np.random.default_rng(4)
    act = ActuatorModel(fa.aircraft, np.zeros(7))
    u = act.u.copy()
    for c in _commands(rng, 100):
        act.set_command(c)
        k, dmax = act.lag_factors(0.004)
        expected = u + np.clip(k * (act.target - u), -dmax, dmax)
        u = act.advance(0.004, 0.0)
        assert u.tobytes() == expected.tobytes()


def _link(tmp_path, name):
    tlog = TlogWriter(tmp_path / f"{name}.tlog")
    t = UdpServerTransport("127.0.0.1", 0, tlog=tlog)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(2.0)
    t._heard(sink.getsockname())
    return t, tlog, sink


def _messages(rng, k):
    imu = ImuSample(time_s=k * 0.004, accel_b_m_s2=rng.normal(size=3), gyro_b_rad_s=rng.normal(size=3),
                    mag_b_gauss=rng.normal(size=3), abs_pressure_pa=7000.0 + k, diff_pressure_pa=300.0,
                    pressure_alt_m=18000.0, temperature_c=-56.5)
    return [hil_payloads.wingsens(k * 0.004, rng.normal(size=6), 77), hil_payloads.hil_sensor(4000 * k, imu, 0x1FFF)]


def test_a_coalesced_block_is_the_frames_of_one_send_each(tmp_path):
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    a, tlog_a, sink_a = _link(tmp_path, "a")
    b, tlog_b, sink_b = _link(tmp_path, "b")
    for k in range(20):
        with a.coalesced() as inner:
            assert inner is a
            with a.coalesced():  # nested: joins the outer block
                for m in _messages(rng_a, k):
                    a.send(m, time_s=k * 0.004)
        datagram = sink_a.recv(65535)
        frames = []
        for m in _messages(rng_b, k):
            b.send(m, time_s=k * 0.004)
            frames.append(sink_b.recv(65535))
        assert datagram == b"".join(frames)
    with pytest.raises(RuntimeError):  # an error inside the block: what was sent so far still leaves
        with a.coalesced():
            a.send(_messages(rng_a, 20)[0], time_s=0.08)
            raise RuntimeError("in the block")
    assert sink_a.recv(65535)
    assert a.counters.sent == b.counters.sent + 1
    for t in (a, b):
        t.close()
    tlog_a.close()
    tlog_b.close()
    ta, tb = (tmp_path / "a.tlog").read_bytes(), (tmp_path / "b.tlog").read_bytes()
    assert len(ta) > len(tb) and ta.startswith(tb)


def _loop(fa, tmp_path, name, state_hz, elastic_hz):
    plant = Plant(fa, PlantConfig(seed=2))
    tlog = TlogWriter(tmp_path / f"{name}.tlog")
    hil = HilLink("udpin:127.0.0.1:0", tlog=tlog, wing_channels=plant.sensors.wing_set.names,
                  elastic_rate_hz=elastic_hz)
    if state_hz:
        hil.streams.set_interval(115, 1e6 / state_hz)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(2.0)
    hil.transport._heard(sink.getsockname())
    return plant, RunLoop(plant, "lockstep", hil=hil), hil, tlog, sink


@pytest.mark.parametrize("state_hz, elastic_hz", [(250.0, None), (None, 50.0), (250.0, 250.0)])
def test_the_loop_builds_only_the_records_it_sends(fa, tmp_path, state_hz, elastic_hz):
    lazy = _loop(fa, tmp_path, "lazy", state_hz, elastic_hz)
    eager = _loop(fa, tmp_path, "eager", state_hz, elastic_hz)
    cmd = lazy[0].trim_command
    built = {"truth": 0, "elastic": 0}
    for k in range(30):
        for plant, loop, hil, tlog, sink in (lazy, eager):
            out = plant.step(cmd)
            if plant is eager[0]:
                out.truth, out.elastic  # every record built before the send
            loop._send(out)
        for name in built:
            built[name] += name in vars(lazy[0].output)
        assert lazy[4].recv(65535) == eager[4].recv(65535)
    # a record is built in the periods its message is due, only then
    assert built["truth"] == (30 if state_hz else 0)
    assert built["elastic"] == (30 if elastic_hz == 250.0 else 6 if elastic_hz else 0)
    for plant, loop, hil, tlog, sink in (lazy, eager):
        hil.close()
        tlog.close()
        sink.close()
    assert (tmp_path / "lazy.tlog").read_bytes() == (tmp_path / "eager.tlog").read_bytes()
