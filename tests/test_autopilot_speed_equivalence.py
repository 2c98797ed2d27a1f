"""The faster autopilot step (issue 9) against the autopilot as it was (tests/test_autopilot_speed_reference/,
a frozen copy of the package before the change: the second implementation), on recorded inputs.

Two flights of the plant with the bundled autopilot (full feedback, and estimated feedback on the
sensors alone) are recorded once; the plant's datagrams of every period (the autopilot's HIL tlog)
are then fed, without sockets, to the new autopilot and to the frozen one.  Everything they send
(HIL_ACTUATOR_CONTROLS every period, heartbeats, rate requests: the bytes) and their logs must agree
bit for bit, in full, rigid and estimated feedback.  Pieces with paths a flight does not take (a
stuck or missing sensor, NaN and infinite commands) are compared directly.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from autopilot import hil_client
from autopilot.modal_kf import ModalFilter
from autopilot.schedule import GainSchedule
from hale_sitl.mavlink import channels, fastcodec
from hale_sitl.mavlink.framing import FrameParser, LinkCounters

from .helpers import bundled_schedule
from .test_autopilot_speed_reference import modal_kf as ref_modal_kf

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = "tests.test_autopilot_speed_reference"
SPEEDS = [40.0, 45.0, 50.0, 55.0, 60.0]


SHARED = pytest.mark.xdist_group("speed_equivalence_recorded")
"""The tests of the two recorded flights (``recorded``, a module fixture) run on one xdist worker
(``--dist loadgroup``): split, both would be flown once in each worker."""


def _bench():
    spec = importlib.util.spec_from_file_location("bench_autopilot", ROOT / "tools" / "bench_autopilot.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def gains(tmp_path_factory):
    path = tmp_path_factory.mktemp("gains") / "gains.json"
    path.write_text(json.dumps(bundled_schedule(SPEEDS, 18000.0)))
    return path


@pytest.fixture(scope="module")
def recorded(gains, tmp_path_factory):
    """{feedback: the plant's datagrams, one per period} of two short flights with a perturbation
    (estimated: past the modal filter's settling time, so its consistency checks run)."""
    out = {}
    for feedback, duration in (("full", "6"), ("estimated", "12")):
        log_dir = tmp_path_factory.mktemp(f"rec-{feedback}")
        p = subprocess.run([sys.executable, "-m", "hale_sitl.cli", "fly", "--fast", "--no-gcs", "--gains", str(gains),
                            "--duration", duration, "--perturb", "v=8", "--seed", "5", "--feedback", feedback,
                            "--log-dir", str(log_dir)], capture_output=True, text=True, timeout=300,
                           stdin=subprocess.DEVNULL, cwd=ROOT)
        assert p.returncode == 0, p.stderr[-3000:]
        out[feedback] = (log_dir, _bench().tlog_periods(log_dir / "autopilot-hil.tlog"))
    return out


def _frames(datagram: bytes) -> list[bytes]:
    """The MAVLink 2 frames of one datagram."""
    out, i = [], 0
    while i + 3 <= len(datagram):
        n = 10 + datagram[i + 1] + 2 + (13 if datagram[i + 2] & 1 else 0)
        out.append(datagram[i:i + n])
        i += n
    return out


def _without(periods: list[bytes], drop, first: int, last: int) -> list[bytes]:
    """The periods with the frames ``drop(frame)`` says to drop left out of periods first..last-1."""
    return [b"".join(f for f in _frames(d) if not (first <= k < last and drop(f))) for k, d in enumerate(periods)]


def _is_gps(frame: bytes) -> bool:
    return (frame[7] | frame[8] << 8 | frame[9] << 16) == M.MAVLINK_MSG_ID_HIL_GPS


def _is_wingsens(frame: bytes) -> bool:
    return (frame[7] | frame[8] << 8 | frame[9] << 16) == M.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY and \
        frame[20:30].rstrip(b"\x00") == b"WINGSENS"


def _first_answers(answers: list) -> list:
    """Each period's first answer: the answers stamped newer than every one before (the answers of a
    lockstep flight are in time order; a second answer to a period has its stamp, a failsafe trim an
    older one)."""
    out = []
    for a in answers:
        if not out or a[0] > out[-1][0]:
            out.append(a)
    return out


def _controls(frames: list[bytes]) -> list:
    parser = FrameParser(LinkCounters())
    msgs = [m for f in frames for m, _ in parser.feed(f)]
    return [(m.time_usec, tuple(m.controls), m.mode, m.flags) for m in msgs if m.get_type() == "HIL_ACTUATOR_CONTROLS"]


@SHARED
@pytest.mark.parametrize("feedback, recording", [("full", "full"), ("rigid", "full"), ("estimated", "estimated")])
def test_the_faster_step_sends_and_logs_what_the_frozen_one_does(gains, recorded, feedback, recording, tmp_path):
    from autopilot.log import read_autopilot_log

    bench = _bench()
    _log_dir, periods = recorded[recording]
    assert len(periods) >= 6 * 250
    sent = {}
    logs = {}
    for package in ("autopilot", REFERENCE):
        d = tmp_path / package
        d.mkdir()
        sent[package] = bench.replay_autopilot(package, periods, gains, feedback, d)
        logs[package] = read_autopilot_log(d)
    new, ref = sent["autopilot"], sent[REFERENCE]
    assert len(_controls(ref)) == len(periods)  # one answer per period
    assert new == ref  # byte for byte: every frame, in order
    a, b = logs["autopilot"], logs[REFERENCE]
    assert list(a["columns"]) == list(b["columns"])
    for name in b["columns"]:
        assert np.array_equal(a[name], b[name], equal_nan=True), name
    assert np.ptp(a["cmd_4"]) > 0.01  # the commands moved: the perturbation was flown, not a steady trim


@SHARED
@pytest.mark.parametrize("lost", ["gps", "wing"])
def test_estimated_feedback_through_lost_sensors_is_the_frozen_one(gains, recorded, lost, tmp_path):
    """Paths a plain flight does not take: GPS lost for 4 s (dead reckoning on airspeed and wind,
    then the fix regained) or the wing sensors missing for 2 s (their channels left out of the
    modal filter's update): the same bytes and logs as the frozen autopilot."""
    from autopilot.log import read_autopilot_log

    bench = _bench()
    periods = recorded["estimated"][1]
    if lost == "gps":
        periods = _without(periods, _is_gps, 3 * 250, 7 * 250)
    else:
        periods = _without(periods, _is_wingsens, 4 * 250, 6 * 250)
    sent, logs = {}, {}
    for package in ("autopilot", REFERENCE):
        d = tmp_path / package
        d.mkdir()
        sent[package] = bench.replay_autopilot(package, periods, gains, "estimated", d)
        logs[package] = read_autopilot_log(d)
    assert sent["autopilot"] == sent[REFERENCE]
    a, b = logs["autopilot"], logs[REFERENCE]
    for name in b["columns"]:
        assert np.array_equal(a[name], b[name], equal_nan=True), name
    t = a["t"]
    if lost == "gps":
        assert np.any(a["gps_ok"][(t > 5.0) & (t < 7.0)] == 0) and a["gps_ok"][-1] == 1  # lost, then regained
    else:
        assert np.all(a["sensors_in_use"] > 0)


@SHARED
def test_the_replay_is_the_flight(recorded, gains, tmp_path):
    """The harness itself: replaying a recording in its own feedback answers every period with the
    commands the live autopilot sent (the tlog's HIL_ACTUATOR_CONTROLS)."""
    bench = _bench()
    for feedback, (log_dir, periods) in recorded.items():
        data = (log_dir / "autopilot-hil.tlog").read_bytes()
        parser = FrameParser(LinkCounters())
        live, i = [], 0
        while i + 11 <= len(data):
            j = i + 8
            n = 10 + data[j + 1] + 2 + (13 if data[j + 2] & 1 else 0)
            for m, _ in parser.feed(data[j:j + n]):
                if m.get_type() == "HIL_ACTUATOR_CONTROLS":
                    live.append((m.time_usec, tuple(m.controls), m.mode, m.flags))
            i = j + n
        d = tmp_path / feedback
        d.mkdir()
        replayed = _controls(bench.replay_autopilot("autopilot", periods, gains, feedback, d))
        # each period's first answer: on a loaded machine the live autopilot may also have held the trim
        # (its 0.5 s wall-clock sensor-loss failsafe, stamped just before the last period's time) or answered a
        # period the plant sent again; neither is the step's answer, and a replay has no wall clock
        live, replayed = _first_answers(live), _first_answers(replayed)
        assert replayed == live[:len(replayed)] and len(replayed) >= len(live) - 2


def test_actuator_values_are_clip_controls():
    """channels.clip_controls (numpy) and the scalar version of the autopilot's answer agree on
    random and awkward values: NaN, infinities, signed zeros, the range ends, short and long vectors."""
    rng = np.random.default_rng(3)
    awkward = [np.nan, np.inf, -np.inf, -0.0, 0.0, 1.0, -1.0, 1.0 + 1e-16, -1e-300]
    for n in (0, 1, 7, 16, 19):
        for _ in range(2000):
            c = rng.normal(0.0, 1.5, n)
            for k in rng.integers(0, max(n, 1), 2) if n else ():
                c[k] = rng.choice(awkward)
            want = channels.clip_controls(c)
            got = np.array(hil_client.actuator_values(c))
            assert got.shape == (16,)
            assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want)), (c, got, want)


@pytest.mark.parametrize("signed", [False, True])
def test_payload_packer_frames_are_pymavlinks(signed):
    """HIL_ACTUATOR_CONTROLS packed from its fields (fastcodec.payload_packer) is the frame pymavlink
    packs of the same message, signed or not, sequence number and signing timestamp advancing alike."""
    from hale_sitl.mavlink.signing import passphrase_to_key

    rng = np.random.default_rng(4)
    pack = fastcodec.payload_packer(M.MAVLink_hil_actuator_controls_message)
    a, b = M.MAVLink(None, srcSystem=1, srcComponent=1), M.MAVLink(None, srcSystem=1, srcComponent=1)
    if signed:
        key = passphrase_to_key("speed")
        for mav in (a, b):
            mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.timestamp = key, True, 1234
    for k in range(300):
        t = int(rng.integers(0, 2**40))
        controls = [float(x) for x in rng.uniform(-1.0, 1.0, 16)]
        if k % 7 == 0:
            controls[-3:] = [0.0, 0.0, 0.0]  # trailing zeros are dropped on the wire
        mode, flags = int(rng.choice([0, 128])), int(rng.integers(0, 2))
        msg = M.MAVLink_hil_actuator_controls_message(t, controls, mode, flags)
        want = msg.pack(a)
        a.seq = (a.seq + 1) % 256
        got = pack(t, flags, *controls, mode).pack(b)
        b.seq = (b.seq + 1) % 256
        assert got == want
    m = pack(5, 1, *([0.25] * 16), 128).message()
    assert (m.time_usec, m.flags, m.mode, list(m.controls)) == (5, 1, 128, [0.25] * 16)


def test_modal_filter_with_failing_sensors_is_the_frozen_one(gains):
    """The modal filter's rarer paths (a channel stuck, one missing, one inconsistent: excluded, the
    gains recomputed for the channels left) give the frozen filter's estimates bit for bit."""
    sched = GainSchedule.load(gains).estimator
    new, ref = ModalFilter(sched), ref_modal_kf.ModalFilter(sched)
    rng = np.random.default_rng(5)
    m = len(sched.measurement_names)
    excluded = set()
    y0 = sched.design(2).y0
    for k in range(5000):
        t = k * sched.dt_s
        y = y0 + rng.normal(0.0, 0.01, m)
        if 500 <= k < 1500:
            y[m - 1] = 0.125  # stuck: excluded after 50 samples, back once it varies
        if k % 97 == 0:
            y[3] = np.nan  # missing for one sample
        if 3000 <= k < 3600:
            y[m - 2] += 100.0 * np.sqrt(ref._S[m - 2])  # inconsistent: a 100-sigma bias (after the settling time)
        u1 = rng.normal(0.0, 0.01, 7)
        speed = 50.0 + 3.0 * np.sin(k / 400.0)
        e_new, e_ref = new.step(t, y, u1, speed).copy(), ref.step(t, y, u1, speed).copy()
        assert np.array_equal(e_new, e_ref), k
        assert np.array_equal(new.mask, ref.mask) and new.failed == ref.failed, k
        assert np.array_equal(new.innovation, ref.innovation) and np.array_equal(new.nis, ref.nis), k
        excluded |= set(new.failed)
    assert {m - 1, m - 2} <= excluded  # the stuck and the inconsistent channel were both excluded


class _PlantEnd:
    """The plant's end of the HIL link (hale_sitl.mavlink.hil.HilLink) reads these messages once."""

    system_id, component_id = 1, 1

    def __init__(self, msgs) -> None:
        self.msgs, self.counters = list(msgs), LinkCounters()

    def recv(self, timeout_s=0.0, time_s=None, max_messages=4096):
        out, self.msgs = self.msgs, []
        return out

    def send(self, msg, time_s=None, peer=None) -> None:
        pass


@SHARED
def test_the_failsafe_trim_is_no_answer_to_the_last_period(gains, recorded, tmp_path, monkeypatch):
    """After its sensor-loss timeout the autopilot holds the trim (issue 13's note).  That command must
    not read as the answer to the last period it stepped: a lockstep plant whose answer to that period
    was lost sends it again and takes the first lockstep command stamped at or after it.  The receiver
    here is the plant's own end of the link (HilLink's pairing); a plant in real time still gets the
    trim as its newest command.  (The old autopilot stamped the trim with that period's time.)"""
    import autopilot.main as apm
    from hale_sitl.mavlink.hil import HilLink

    bench = _bench()
    periods = recorded["full"][1][:400]
    monkeypatch.setattr(apm, "SENSOR_TIMEOUT_S", 0.05)
    args = apm.build_parser().parse_args(["--hil", "udpout:127.0.0.1:9", "--gains", str(gains), "--feedback",
                                          "full", "--airspeed", "50.0", "--no-gcs", "--log-dir", str(tmp_path)])
    ap = apm.Autopilot(args, apm.GainSchedule.load(gains), tmp_path)
    ap.hil.transport.close()
    fake = bench.ReplayTransport(periods, light_messages=True)
    ap.hil.transport = fake
    say, polls = ap.events.say, [0]

    def said(text, *a, **k):  # the failsafe's notice: its trim follows in the same pass of the loop
        say(text, *a, **k)
        if "data lost" in text:
            ap.stop_reason = "test"

    def recv(*a, _recv=fake.recv, **k):
        polls[0] += 1
        if polls[0] > 10**7:
            ap.stop_reason = "no failsafe"
        return _recv(*a, **k)

    ap.events.say, fake.recv = said, recv
    try:
        ap.run()
    finally:
        ap.close()
    assert ap.stop_reason == "test"
    parser = FrameParser(LinkCounters(), light=True)
    sent = [m for f in fake.sent for m, _ in parser.feed(f) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
    assert len(sent) == len(periods) + 1
    answer, trim = sent[-2], sent[-1]
    want = np.float32(hil_client.actuator_values(ap.controller.trim_controls(ap.meas.airspeed_m_s))).tolist()
    assert list(trim.controls) == want and list(answer.controls) != want
    last_us = answer.time_usec  # the last period stepped (its real answer, lost on the way)

    plant = HilLink(transport=_PlantEnd([trim]))
    plant.poll(0.0)
    assert plant.wait_for_actuators(last_us, timeout_s=0.0) is None  # not that period's answer
    assert list(plant.latest.controls[:7]) == want[:7]  # the newest command, for a plant in real time
    plant = HilLink(transport=_PlantEnd([answer]))  # the harness: the real answer is taken
    plant.poll(0.0)
    assert plant.wait_for_actuators(last_us, timeout_s=0.0) is not None


@SHARED
def test_the_replay_answers_a_period_sent_again_without_stepping_it(gains, recorded, tmp_path):
    """The harness as the live loop (Autopilot.run): a period the plant sends again after its lockstep
    timeout (a loaded machine) is answered again with the same commands and not stepped a second time,
    so a replay of such a flight stays the flight."""
    bench = _bench()
    periods = recorded["full"][1][:600]
    for d in ("once", "again"):
        (tmp_path / d).mkdir()
    once = _controls(bench.replay_autopilot("autopilot", periods, gains, "full", tmp_path / "once"))
    again = _controls(bench.replay_autopilot("autopilot", periods[:300] + [periods[299]] + periods[300:], gains,
                                             "full", tmp_path / "again"))
    assert again[300] == again[299] == once[299]
    assert again[:300] + again[301:] == once
