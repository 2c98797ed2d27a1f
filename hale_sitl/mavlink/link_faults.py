"""Link faults at the bridge: packet loss, added latency and jitter, outages.

:class:`FaultyTransport` wraps the plant's HIL transport (any
:class:`~hale_sitl.mavlink.transport.Transport`; ``transport.py`` is not
changed) and is handed to :class:`~hale_sitl.mavlink.hil.HilLink` as its
``transport``.  Everything is decided on **simulation time** and drawn from
generators seeded by the scenario seed, so a lockstep replay stays
deterministic, bit for bit:

* **Packets.**  Plant -> autopilot, one sensor period's messages (HEARTBEAT,
  HIL_GPS, HIL_STATE_QUATERNION, ELASTIC, HIL_SENSOR: one datagram on the
  wire, ``Transport.coalesced``) are one packet; autopilot -> plant, each
  actuator message (HIL_ACTUATOR_CONTROLS / SERVO_OUTPUT_RAW) is one.
  Other autopilot messages (HEARTBEAT, commands) pass at once (dropped in
  an outage).
* **Loss.**  Each packet is lost with probability ``loss_fraction``, each
  direction on its own generator (``default_rng([seed, 0x11F7, direction])``,
  two draws per packet: loss, jitter).  The draws belong to the period, not
  to the message: two answers read in one period (two sensor packets
  delivered together after jitter) share one fate.
* **Stale answers.**  A lockstep HIL_ACTUATOR_CONTROLS stamped no newer than
  one already read is dropped before any draw and counted (``up_stale``):
  the autopilot's second answer to a period the plant sent again after a
  lockstep timeout, or its failsafe trim stamped with the last frame it had
  (sent after 0.5 s wall without HIL_SENSOR).  Both come from wall-clock
  waits and are read in whichever period the machine's load puts them: had
  they drawn a fate or become the command, the losses of every later
  period and the flight would depend on that load.  (The plain lockstep
  link skips them the same way: ``HilLink`` answers a period only with a
  command stamped for it or later, ``stats.stale_actuators``.)
* **Re-sends.**  A period the plant sends again while it waits for its answer
  (HIL_GPS and HIL_SENSOR once more after a lockstep timeout, when the wall
  clock says so) goes out at once, as it is, if its packet was delivered and
  is not answered yet (the autopilot answers it again: a stale answer,
  above); a period whose packet is still on its way or lost is not sent
  again (``resends_held``): sent, it would pass the faults.
* **Latency and jitter.**  A packet sent at t arrives at
  t + ``latency_s`` + U(0, ``jitter_s``), rounded up to the next sensor
  period (the loop's resolution), never before the packet sent ahead of it
  (FIFO: jitter does not reorder).
* **Outage** (``outages``: (start [s], length [s]) pairs): every packet of
  both directions is lost.  An outage is played at real time (at least one
  wall second per simulated second) so that an autopilot's wall-clock
  failsafe sees it as it would in flight (the bundled one's: 0.5 s);
  outages shorter than 1 s are refused, since whether such a failsafe fires
  would depend on the machine's speed.
* **Lockstep.**  The plant still waits, every period, for the autopilot's
  answers to the sensor packets *delivered* that period (as without faults);
  it then receives one HIL_ACTUATOR_CONTROLS stamped for this period holding
  the newest command that has *arrived* by now (the initial command before
  any has).  So a lost or late command means the actuators hold the last
  one that arrived -- what a flight computer's servo output would do.

The plant's HIL tlog records what really went over the socket (after the
faults); the synthesized answers are not in it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from . import channels

ACTUATOR_TYPES = ("HIL_ACTUATOR_CONTROLS", "SERVO_OUTPUT_RAW")
MIN_OUTAGE_S = 1.0


@dataclass(frozen=True)
class LinkFaults:
    """What a :class:`FaultyTransport` does (SI, simulation time)."""

    loss_fraction: float = 0.0
    latency_s: float = 0.0
    jitter_s: float = 0.0
    outages: tuple = ()
    """(start_s, length_s) pairs."""
    start_s: float = 0.0
    """Loss, latency and jitter act from this time on (outages have their own)."""
    seed: int = 0

    def __post_init__(self):
        if not 0.0 <= self.loss_fraction < 1.0:
            raise ValueError(f"loss_fraction {self.loss_fraction}: expected 0 <= value < 1")
        for name in ("latency_s", "jitter_s", "start_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} {v}: expected a finite value >= 0")
        object.__setattr__(self, "outages", tuple((float(a), float(b)) for a, b in self.outages))
        for a, b in self.outages:
            if not (math.isfinite(a) and a >= 0 and math.isfinite(b) and b >= MIN_OUTAGE_S):
                raise ValueError(f"outage ({a}, {b}): start >= 0 and length >= {MIN_OUTAGE_S} s expected")

    def in_outage(self, time_s: float):
        """The outage (start, length) that ``time_s`` lies in, or None (compared in whole
        microseconds, the resolution of ``time_usec``)."""
        t = round(time_s * 1e6)
        for a, b in self.outages:
            if round(a * 1e6) <= t < round((a + b) * 1e6):
                return (a, b)
        return None


@dataclass
class LinkFaultCounters:
    down_sent: int = 0
    down_lost: int = 0
    up_received: int = 0
    up_lost: int = 0
    up_stale: int = 0
    """Lockstep answers stamped no newer than one already read (duplicates, failsafe trims): dropped."""
    outage_dropped: int = 0
    resends_held: int = 0
    """Re-sends of a period not delivered yet (in flight or lost): not sent."""
    answers_synthesized: int = 0
    delay_periods_max: int = 0
    outage_wall_s: float = 0.0
    extra: dict = field(default_factory=dict)


class FaultyTransport:
    """A transport with :class:`LinkFaults` (see the module docstring).

    Parameters
    ----------
    inner : Transport
        The real link (its socket, tlog and counters).
    faults : LinkFaults
    sensor_period_s : float
        The plant's sensor period [s]: delays are rounded up to it.
    initial_controls : array_like
        Normalised command (>= 7 channels) held until the first command arrives.
    """

    def __init__(self, inner, faults: LinkFaults, sensor_period_s: float, initial_controls) -> None:
        self.inner = inner
        self.faults = faults
        self.period_us = int(round(sensor_period_s * 1e6))
        c = np.zeros(channels.N_CONTROLS)
        ic = np.asarray(initial_controls, float)
        c[:ic.size] = ic
        self.current = c
        self.counters_faults = LinkFaultCounters()
        self._rng = [np.random.default_rng([int(faults.seed), 0x11F7, d]) for d in (0, 1)]
        self._pending: list = []  # plant -> autopilot messages waiting for the period's HIL_SENSOR
        self._down: list = []  # (deliver_us, [(msg, time_s)])
        self._up: list = []  # (deliver_us, controls)
        self._last_deliver = [0, 0]
        self._drawn = [None, None]  # per direction: (period [us], its decision) of the latest draw
        self._awaiting: set = set()
        self._newest_answer_us = -1  # the newest lockstep answer's stamp read so far
        self._now_us = 0
        self._periods = 0  # sensor periods sent so far
        self._answer_due = False
        self._src = (1, 1)
        self._header = None
        self._outage_anchor = None  # (wall, sim_s) of the outage being played
        self._outage_counted_s = 0.0  # of the outage being played, already in counters_faults.outage_wall_s

    # -------------------------------------------------------- delegation
    def __getattr__(self, name):
        return getattr(self.inner, name)

    def coalesced(self):
        return self.inner.coalesced()

    def close(self) -> None:
        self.inner.close()

    # -------------------------------------------------------- decisions
    def _decide(self, direction: int, now_us: int) -> int | None:
        """Arrival time [us] of a packet sent at ``now_us``, or None if lost."""
        f = self.faults
        t = now_us * 1e-6
        if f.in_outage(t):
            self.counters_faults.outage_dropped += 1
            return None
        if now_us < round(f.start_s * 1e6):
            return now_us
        drawn = self._drawn[direction]
        if drawn is not None and drawn[0] == now_us:
            return drawn[1]  # a packet again in this period (a duplicate): the same fate, no new draw
        deliver = self._draw(direction, now_us)
        self._drawn[direction] = (now_us, deliver)
        return deliver

    def _draw(self, direction: int, now_us: int) -> int | None:
        f = self.faults
        u_loss, u_jit = self._rng[direction].random(2)
        if u_loss < f.loss_fraction:
            return None
        delay_us = (f.latency_s + f.jitter_s * u_jit) * 1e6
        periods = math.ceil(delay_us / self.period_us - 1e-9) if delay_us > 0 else 0
        deliver = max(now_us + periods * self.period_us, self._last_deliver[direction])
        self._last_deliver[direction] = deliver
        self.counters_faults.delay_periods_max = max(self.counters_faults.delay_periods_max,
                                                     (deliver - now_us) // self.period_us)
        return deliver

    # -------------------------------------------------------- plant -> autopilot
    def send(self, msg, time_s: float | None = None, peer=None) -> None:
        if msg.get_type() != "HIL_SENSOR":
            self._pending.append((msg, time_s, peer))
            return
        t_us = int(msg.time_usec)
        if self._periods and t_us <= self._now_us:  # (the first period's re-send included)
            self._resend(t_us, self._pending + [(msg, time_s, peer)])
            self._pending = []
            return
        self._now_us = t_us
        self._periods += 1
        bundle = self._pending + [(msg, time_s, peer)]
        self._pending = []
        self.counters_faults.down_sent += 1
        deliver = self._decide(0, t_us)
        if deliver is None:
            if not self.faults.in_outage(t_us * 1e-6):
                self.counters_faults.down_lost += 1
        else:
            self._down.append((deliver, bundle))
        keep = []
        for deliver_us, packet in self._down:
            if deliver_us <= t_us:
                for m, _ts, p in packet:
                    self.inner.send(m, time_s=time_s, peer=p)
                    if m.get_type() == "HIL_SENSOR":
                        self._awaiting.add(int(m.time_usec))
            else:
                keep.append((deliver_us, packet))
        self._down = keep
        self._answer_due = True

    def _resend(self, t_us: int, bundle: list) -> None:
        """A period the plant sends again while it waits (the wall clock decides when): sent as it is
        if the autopilot has it and has not answered it yet, with its HIL_GPS (left pending, that
        would reach the autopilot with the next period's packet as that frame's fresh fix); else not
        sent (still on its way or lost: sent now, it would pass the faults)."""
        if t_us not in self._awaiting:
            self.counters_faults.resends_held += 1
            return
        for m, ts, p in bundle:
            self.inner.send(m, time_s=ts, peer=p)

    # -------------------------------------------------------- autopilot -> plant
    def _incoming(self, msg, out: list) -> None:
        kind = msg.get_type()
        now_us = self._now_us
        if kind in ACTUATOR_TYPES:
            self._src = (msg.get_srcSystem(), msg.get_srcComponent())
            self._header = msg._header
            self.counters_faults.up_received += 1
            if kind == "HIL_ACTUATOR_CONTROLS" and int(msg.flags) & channels.LOCKSTEP_FLAG:
                t_us = int(msg.time_usec)
                self._awaiting.discard(t_us)  # (first: a stale stamp still answers a sensor re-delivered)
                if t_us <= self._newest_answer_us:
                    self.counters_faults.up_stale += 1  # a duplicate or a failsafe trim: see the module doc
                    return
                self._newest_answer_us = t_us
            deliver = self._decide(1, now_us)
            if deliver is None:
                if not self.faults.in_outage(now_us * 1e-6):
                    self.counters_faults.up_lost += 1
                return
            cmd = channels.decode_actuators(msg)
            self._up.append((deliver, np.asarray(cmd.controls, float).copy()))
            return
        if kind == "HEARTBEAT" and self._header is None and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
            self._header = msg._header  # the autopilot's ids, for answers before its first command
        if self.faults.in_outage(now_us * 1e-6):
            self.counters_faults.outage_dropped += 1
            return
        out.append(msg)

    def _synthesize(self):
        now_us = self._now_us
        keep = []
        for deliver_us, controls in self._up:
            if deliver_us <= now_us:
                self.current = controls
            else:
                keep.append((deliver_us, controls))
        self._up = keep
        msg = mavlink.MAVLink_hil_actuator_controls_message(now_us, [float(v) for v in self.current], 0,
                                                            channels.LOCKSTEP_FLAG)
        if self._header is not None:
            msg._header = self._header
        self.counters_faults.answers_synthesized += 1
        self._pace_outage(now_us * 1e-6)
        return msg

    def _pace_outage(self, t: float) -> None:
        outage = self.faults.in_outage(t)
        if outage is None:
            self._outage_anchor = None
            return
        if self._outage_anchor is None or self._outage_anchor[2] != outage:
            self._outage_anchor = (time.monotonic(), t, outage)
            self._outage_counted_s = 0.0
            return
        wall0, t0, _ = self._outage_anchor
        wait = wall0 + (t - t0) - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        # the wall time the outage has lasted so far (its sleeps and the work between them alike)
        elapsed = time.monotonic() - wall0
        self.counters_faults.outage_wall_s += elapsed - self._outage_counted_s
        self._outage_counted_s = elapsed

    def recv_from(self, timeout_s: float = 0.0, time_s: float | None = None, max_messages: int = 4096):
        out: list = []
        deadline = time.monotonic() + max(timeout_s, 0.0)
        for _ in range(100000):  # bounded by the deadline
            wait = max(deadline - time.monotonic(), 0.0) if self._awaiting else 0.0
            for msg, _peer in self.inner.recv_from(wait, time_s, max_messages):
                self._incoming(msg, out)
            if not self._awaiting or time.monotonic() >= deadline:
                break
        if self._answer_due and not self._awaiting:
            self._answer_due = False
            out.append(self._synthesize())
        from .transport import peer_of

        return [(m, peer_of(m)) for m in out]

    def recv(self, timeout_s: float = 0.0, time_s: float | None = None, max_messages: int = 4096) -> list:
        return [m for m, _ in self.recv_from(timeout_s, time_s, max_messages)]
