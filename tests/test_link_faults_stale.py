"""Stale actuator answers at the faulty link (issue 13): an answer the plant reads in a later period
than the one it answers -- the autopilot's duplicate answer to a period the plant sent again after a
lockstep timeout, or its sensor-loss failsafe trim stamped with the last frame it had -- arrives in
whichever period the machine's load puts it.  It must change nothing: neither the controls applied
nor the loss draws of the periods that follow.  Reference: the same link and seed without the
late messages (tests/test_faults.py's loopback autopilot)."""

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from hale_sitl.mavlink.link_faults import FaultyTransport, LinkFaults
from tests.test_faults import LoopbackAutopilot, _run_link

DT = 0.004
TRIM = -7.0  # controls[0] of the failsafe trim: no period's own answer has it


class LateAnswersAutopilot(LoopbackAutopilot):
    """The loopback autopilot, plus, after every ``every``-th sensor it answers, one late message read
    ``lag`` periods later: a second copy of that answer ("duplicate") or a lockstep trim command
    stamped with that sensor's time ("trim", what the bundled autopilot sends after 0.5 s wall
    without HIL_SENSOR).  ``period`` is set by the test driver: the plant's current period."""

    def __init__(self, every, kind, lag):
        super().__init__()
        self.every, self.kind, self.lag = every, kind, lag
        self.period = 0
        self.late = []  # (period it is read in, message)
        self.late_sent = 0

    def send(self, msg, time_s=None, peer=None):
        super().send(msg, time_s, peer)
        if msg.get_type() == "HIL_SENSOR" and len(self.sensors_seen) % self.every == 0:
            if self.kind == "duplicate":
                late = self.answers[-1]
            else:
                late = M.MAVLink_hil_actuator_controls_message(msg.time_usec, [TRIM] + [0.0] * 15, 0, 1)
            self.late.append((self.period + self.lag, late))

    def recv_from(self, timeout_s=0.0, time_s=None, max_messages=4096):
        due = [m for k, m in self.late if k <= self.period]
        self.late = [(k, m) for k, m in self.late if k > self.period]
        self.late_sent += len(due)
        return [(m, None) for m in due] + super().recv_from(timeout_s, time_s, max_messages)


def _run_with_late(faults, every, kind, lag, n):
    inner = LateAnswersAutopilot(every, kind, lag)
    ft = FaultyTransport(inner, faults, DT, np.full(7, -1.0))
    got = []
    for k in range(n):
        inner.period = k
        t_us = int(round(k * DT * 1e6))
        ft.send(M.MAVLink_hil_sensor_message(t_us, *([0.0] * 12), 0, 0), time_s=k * DT)
        answers = [m for m in ft.recv(1.0) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
        assert len(answers) == 1 and answers[0].time_usec == t_us
        got.append(answers[0].controls[0])
    return inner, ft, np.array(got)


@pytest.mark.parametrize("kind", ["duplicate", "trim"])
@pytest.mark.parametrize("lag", [1, 3])
def test_a_late_answer_changes_neither_the_controls_nor_the_later_losses(kind, lag):
    faults = LinkFaults(loss_fraction=0.2, latency_s=0.004, jitter_s=0.008, seed=5)
    n = 1500
    _, ref_ft, reference = _run_link(faults, n=n)
    inner, ft, got = _run_with_late(faults, 5, kind, lag, n)
    assert inner.late_sent > 200  # late messages were read, in later periods
    np.testing.assert_array_equal(got, reference)
    assert TRIM not in got
    c, r = ft.counters_faults, ref_ft.counters_faults
    assert c.up_stale == inner.late_sent  # each dropped and counted, none drew a loss
    assert (c.up_received, c.up_lost, c.down_lost) == (r.up_received + inner.late_sent, r.up_lost, r.down_lost)


def test_a_late_answer_on_a_clean_link_is_dropped_too():
    # no loss, only jitter: a late trim read in a period that has no answer of its own (its sensor
    # packet still on its way) drew a delay of its own and could become the command
    faults = LinkFaults(latency_s=0.004, jitter_s=0.012, seed=1)
    _, _, reference = _run_link(faults, n=400)
    inner, ft, got = _run_with_late(faults, 4, "trim", 1, 400)
    np.testing.assert_array_equal(got, reference)
    assert ft.counters_faults.up_stale == inner.late_sent > 50


def test_answers_to_periods_delivered_late_are_not_stale():
    # latency: each answer is read periods after the sensor time it carries, in stamp order; none
    # of them is stale (only a stamp no newer than one already taken is)
    inner, ft, got = _run_link(LinkFaults(latency_s=0.01, jitter_s=0.02, seed=3), n=600)
    assert ft.counters_faults.up_stale == 0
    assert ft.counters_faults.up_received == len(inner.sensors_seen)


def test_the_plain_lockstep_link_skips_late_answers_too():
    # HilLink without faults: the answer to the period sent at t is the first lockstep command
    # stamped t or later, so a duplicate of the previous period's answer or a trim stamped with the
    # previous frame, read first, is skipped and counted; each period gets its own answer
    from hale_sitl.mavlink.hil import HilLink
    from hale_sitl.records import ImuSample

    z = np.zeros(3)
    link = HilLink("udpin:127.0.0.1:0")
    try:
        previous = None
        for k in range(50):
            t = k * DT
            t_us = link.send_sensors(t, ImuSample(t, z, z, z, 1e4, 0.0, 1e4, -50.0))
            if previous is not None:
                link._handle(previous)  # the previous period's answer again
                link._handle(M.MAVLink_hil_actuator_controls_message(previous.time_usec, [TRIM] + [0.0] * 15, 0, 1))
            answer = M.MAVLink_hil_actuator_controls_message(t_us, [t] + [0.0] * 15, 0, 1)
            link._handle(answer)
            cmd = link.wait_for_actuators(t_us, timeout_s=0.0)
            assert cmd is not None and cmd.controls[0] == t
            previous = answer
        assert link.stats.stale_actuators == 2 * 49 and link.stats.lockstep_timeouts == 0
    finally:
        link.close()


class RecordingAutopilot(LoopbackAutopilot):
    """The loopback autopilot, keeping (type, time_usec) of every message it is sent."""

    def __init__(self):
        super().__init__()
        self.received = []

    def send(self, msg, time_s=None, peer=None):
        self.received.append((msg.get_type(), int(getattr(msg, "time_usec", -1))))
        super().send(msg, time_s, peer)


def _gps_msg(t_us):
    return M.MAVLink_hil_gps_message(t_us, 3, 0, 0, 0, 100, 100, 0, 0, 0, 0, 0, 10, 0, 0)


def _run_resending(faults, resend_at, n=300):
    """``n`` periods (HIL_GPS every 25th), each in ``resend_at`` sent twice as the plant's loop re-sends
    it: what the autopilot received ((type, time_usec) in order), the commands used, the counters."""
    inner = RecordingAutopilot()
    ft = FaultyTransport(inner, faults, DT, np.full(7, -1.0))
    got = []
    for k in range(n):
        t_us = int(round(k * DT * 1e6))
        for _ in range(2 if k in resend_at else 1):
            if k % 25 == 0:
                ft.send(_gps_msg(t_us), time_s=k * DT)
            ft.send(M.MAVLink_hil_sensor_message(t_us, *([0.0] * 12), 0, 0), time_s=k * DT)
        answers = [m for m in ft.recv(1.0) if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
        assert len(answers) == 1
        got.append(answers[0].controls[0])
    return inner.received, got, ft.counters_faults


def test_a_resent_period_leaves_nothing_behind_for_the_next():
    # the plant sends a GPS period again (HIL_GPS + HIL_SENSOR) after a lockstep timeout, which
    # depends on the wall clock: the re-send's HIL_GPS goes out with its HIL_SENSOR, not with the
    # next period's packet (the autopilot would take it as the next frame's fresh fix)
    plain, plain_controls, _ = _run_resending(LinkFaults(), ())
    resent, controls, _ = _run_resending(LinkFaults(), set(range(0, 300, 25)))
    for i, (kind, t_us) in enumerate(resent):
        if kind == "HIL_GPS":
            assert resent[i + 1] == ("HIL_SENSOR", t_us)  # each fix goes with its own period's sensors
    # the same messages in the same order, each re-sent pair (right after its first) taken out
    again = [i for i in range(2, len(resent) - 1) if resent[i - 2:i] == resent[i:i + 2] and resent[i][0] == "HIL_GPS"]
    assert len(again) == 12
    assert [m for i, m in enumerate(resent) if not any(j <= i < j + 2 for j in again)] == plain
    assert controls == plain_controls


def test_a_resent_period_still_on_its_way_is_not_sent_past_the_faults():
    # latency: the plant waits, in period k, for the answer to the sensor packet of k - 2 delivered
    # now; a re-send of period k (whenever the wall clock says) must not hand the autopilot period k
    # ahead of its packet (nor, lost, at all): the autopilot gets exactly what it gets without re-sends
    faults = LinkFaults(latency_s=0.008, loss_fraction=0.1, seed=4)
    plain, plain_controls, _ = _run_resending(faults, ())
    resent, controls, counters = _run_resending(faults, set(range(0, 300, 5)))
    assert resent == plain and controls == plain_controls
    assert counters.resends_held == 60
