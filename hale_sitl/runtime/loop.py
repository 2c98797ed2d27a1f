"""Run loops: lockstep, real time and batch, around one :class:`Plant`.

The loop knows the MAVLink side only through two duck-typed objects that the
caller builds (this package does not import :mod:`hale_sitl.mavlink`, which
sits above it):

* ``hil`` -- a :class:`hale_sitl.mavlink.hil.HilLink` (``send_sensors``,
  ``send_gps``, ``send_state``, ``send_elastic`` (each sends only when due),
  ``wait_for_actuators``, ``poll``,
  ``latest_wall_s``, ``transport`` with ``peers``);
* ``gcs`` -- anything with ``update(time_s, timeout_s)``, e.g. the shared
  :class:`hale_sitl.mavlink.vehicle.VehicleServices` when the plant is the
  vehicle.

One iteration k (simulation time t_k = k / sensor_rate):

1. ``hil``: the period's messages, all stamped t_k, in this order: HEARTBEAT
   if due, HIL_GPS on GPS steps, HIL_STATE_QUATERNION if the autopilot asked
   for it, the elastic DEBUG_FLOAT_ARRAY when its schedule (kept by the HIL
   link, settable by the autopilot) says so, and HIL_SENSOR LAST -- so an
   autopilot can take HIL_SENSOR as "this period's data is complete" and
   answer it at once;
2. the command: **lockstep** -- wait for the HIL_ACTUATOR_CONTROLS answering
   HIL_SENSOR(t_k) (no wall-clock dependence of the simulation: a missing
   answer is waited for; after ``lockstep_timeout_s`` the loop says the
   autopilot is silent (``notice``), re-sends HIL_GPS + HIL_SENSOR every
   ``lockstep_timeout_s`` and at once when a new peer appears on the link (a
   restarted autopilot), says when it is back, and stops with
   :class:`LinkLostError` after ``stall_timeout_s`` (``inf``: never));
   **real time** -- the newest command received (trim until the first; trim
   again while no actuator message has arrived for ``link_timeout_s`` of
   wall time, as a failsafe); **batch** -- ``controller(output)`` (default:
   hold the trim);
3. ``gcs.update`` at ``gcs_rate_hz`` of simulation time (lockstep, ``pipeline`` on: between
   step 1 and the wait of step 2, with the previous step's truth-log rows -- what the autopilot
   does not wait for runs while it computes; the same simulation time and plant state, the
   same logs);
4. real time only: wait until the wall-clock deadline t_wall0 + t_k / speed;
   a step that starts more than ``late_tolerance_s`` after its deadline is
   counted late (and run anyway: nothing is ever skipped);
5. ``plant.step(command)``.

Stopping: ``duration_s`` of simulation time, :meth:`RunLoop.stop` (e.g. from
the SIGTERM / SIGINT handler of :func:`stop_on_signals`, so that no
KeyboardInterrupt lands inside a compiled call), or an exception
(:class:`~hale_sitl.runtime.plant.DivergenceError`, :class:`LinkLostError`).
The caller closes the plant's recorder and the tlogs in a ``finally``.
"""

from __future__ import annotations

import collections
import contextlib
import itertools
import math
import signal
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .plant import Plant, PlantOutput

ROUND_TRIP_SAMPLES = 100_000
UNLOCKED_START_S = 1.0
MODES = ("lockstep", "realtime", "batch")
SILENT_SLICE_S = 0.05
FLOOD_MESSAGES_PER_S = 2000.0
"""Other traffic on the HIL link above this rate while the autopilot's answer is late: "flooded"
(a lockstep autopilot itself sends ~1 message per sensor period, 250/s)."""
"""Lockstep, while the autopilot is silent: how often the GCS is served and
the link is checked for a new peer [s of wall time]."""


BATCH_CHUNK = 250
"""Batch with nothing in the loop: sensor periods per :meth:`Plant.run` call (1 s at 250 Hz);
a stop request or a status line waits at most that long."""


def stderr_notice(line: str) -> None:
    """Default ``notice``: the line on stderr."""
    sys.stderr.write(line + "\n")
    sys.stderr.flush()


class LinkLostError(TimeoutError):
    """Lockstep: no actuator answer within ``stall_timeout_s``, or no
    autopilot connected within ``connect_timeout_s``."""


@dataclass
class LoopStats:
    """What a run did (wall-clock figures are for information only)."""

    steps: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    late_steps: int = 0
    lockstep_resends: int = 0
    commands_used: int = 0
    autopilot_silences: int = 0
    """Times the autopilot went silent (lockstep: no answer within
    ``lockstep_timeout_s``; real time: no actuator message for
    ``link_timeout_s``)."""
    floods: int = 0
    """Of those, the ones during which the HIL link was flooded by other traffic ("HIL link flooded")."""
    silent_wall_s: float = 0.0
    """Wall time spent with a silent autopilot [s] (completed silences)."""
    lateness_s: list = field(default_factory=list)
    """Real time: lateness of every step start [s] (0 when on time)."""
    round_trip_s: collections.deque = field(default_factory=lambda: collections.deque(maxlen=ROUND_TRIP_SAMPLES))
    """Lockstep: wall time from sending HIL_SENSOR to its answer [s] (the latest samples;
    answers after a silence are not counted)."""
    stopped_by: str = ""

    @property
    def real_time_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else float("inf")

    def round_trip_percentiles_ms(self, q=(50, 99)) -> tuple:
        if not self.round_trip_s:
            return tuple(float("nan") for _ in q)
        return tuple(float(v) * 1e3 for v in np.percentile(np.asarray(self.round_trip_s), q))

    def lateness_percentiles_ms(self, q=(50, 99)) -> tuple:
        if not self.lateness_s:
            return tuple(float("nan") for _ in q)
        return tuple(float(v) * 1e3 for v in np.percentile(self.lateness_s, q))


class RunLoop:
    """Drive a plant in one of :data:`MODES`.

    Parameters
    ----------
    plant : Plant
    mode : str
        "lockstep", "realtime" or "batch".
    hil : HilLink, optional
        Required for lockstep; optional in real time (without it the plant
        holds the trim, e.g. as a vehicle for a ground station).
    gcs : object, optional
        ``gcs.update(time_s, timeout_s)``.
    controller : callable, optional
        Batch: ``controller(output) -> command``.
    speed_factor : float
        Real time: simulated seconds per wall second.
    lockstep_timeout_s, stall_timeout_s, connect_timeout_s : float
        Lockstep waits [s] (wall clock): silence threshold and re-send
        interval, give-up time (``math.inf``: wait forever), and the wait for
        the autopilot's first packet.
    link_timeout_s : float
        Real time with a HIL link: no actuator message for this long [s of
        wall time] -> the autopilot is silent and the trim command is held
        until commands return.
    gcs_rate_hz : float
        Rate of the GCS service [Hz of simulation time].  (The elastic-state
        rate is the HIL link's: ``HilLink(elastic_rate_hz=...)``, settable
        by the autopilot.)
    late_tolerance_s : float
        Real time: lateness above which a step counts as late [s].
    status : callable, optional
        ``status(loop, output)`` about every ``status_period_s`` of wall time.
    notice : callable, optional
        ``notice(line)`` for the one-line reports of a silent / returning
        autopilot; default :func:`stderr_notice`.
    pipeline : bool
        Lockstep: what the autopilot does not wait for (the truth-log rows of the last step, the
        ground station) runs between the sensor datagram and the answer, while the autopilot
        computes (default); False: after the answer, as before.  The same logs and messages.
    """

    def __init__(self, plant: Plant, mode: str = "batch", *, hil=None, gcs=None, controller=None,
                 speed_factor: float = 1.0, lockstep_timeout_s: float = 0.5, stall_timeout_s: float = 10.0,
                 connect_timeout_s: float = 30.0, link_timeout_s: float = 0.5, gcs_rate_hz: float = 50.0,
                 late_tolerance_s: float = 1e-3, status=None, status_period_s: float = 0.25, notice=None,
                 pipeline: bool = True) -> None:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r}: expected one of {', '.join(MODES)}")
        if mode == "lockstep" and hil is None:
            raise ValueError("lockstep needs a HIL link (an autopilot to wait for)")
        if not speed_factor > 0:
            raise ValueError(f"speed factor must be > 0 (got {speed_factor})")
        for name, value in (("lockstep_timeout_s", lockstep_timeout_s), ("stall_timeout_s", stall_timeout_s),
                            ("link_timeout_s", link_timeout_s)):
            if not value > 0:
                raise ValueError(f"{name} must be > 0 (got {value})")
        self.plant, self.mode, self.hil, self.gcs, self.controller = plant, mode, hil, gcs, controller
        self.pipeline = bool(pipeline)
        self.speed_factor = float(speed_factor)
        self.lockstep_timeout_s, self.stall_timeout_s = lockstep_timeout_s, stall_timeout_s
        self.connect_timeout_s, self.link_timeout_s = connect_timeout_s, link_timeout_s
        sr = plant.config.sensor_rate_hz
        self.gcs_every = max(1, int(round(sr / gcs_rate_hz)))
        self.late_tolerance_s = late_tolerance_s
        self.status, self.status_period_s = status, status_period_s
        self.notice = notice if notice is not None else stderr_notice
        self.stats = LoopStats()
        self._trim_command = plant.trim_command
        self.command = self._trim_command
        """Command applied in the current step (normalised, 7)."""
        self.stop_signal: int | None = None
        """The signal that stopped the loop (set by :func:`stop_on_signals`)."""
        self._stop = False
        self._rebase = False
        self._silent_since: float | None = None  # real time: wall time of the last command heard
        self._heard_last: float | None = None
        self._traffic_at_heard = 0
        self._gcs_due = False

    # ------------------------------------------------------------ control
    def stop(self, reason: str = "stop requested") -> None:
        """Ask the loop to end after the current step (signal-safe)."""
        self._stop = True
        self.stats.stopped_by = reason

    def set_speed_factor(self, factor: float) -> None:
        if not factor > 0:
            raise ValueError("speed factor must be > 0")
        self.speed_factor = float(factor)
        self._rebase = True

    def parameter_specs(self) -> list[dict]:
        """The loop's parameters (same form as :meth:`Plant.parameter_specs`)."""
        return [dict(name="SIM_SPEEDUP", default=self.speed_factor, min=0.01, max=100.0, is_int=False,
                     description="Real-time mode: simulated seconds per wall second", apply=self.set_speed_factor)]

    # ------------------------------------------------------------ the loop
    def wait_for_autopilot(self) -> None:
        """Block until an autopilot is on the HIL link (lockstep runs call this
        first; real time may): the link has locked onto one (its HEARTBEAT), or
        a peer has been there for ``UNLOCKED_START_S`` without a HEARTBEAT
        (autopilots that send none).  A peer that only sends garbage does not
        start the run before that.

        Raises
        ------
        LinkLostError
            After ``connect_timeout_s``.
        """
        hil = self.hil
        deadline = time.monotonic() + self.connect_timeout_s
        wait_client = getattr(hil.transport, "wait_for_client", None)
        first_peer = None
        for _ in range(10**9):  # bounded by connect_timeout_s or the stop flag
            if hil.transport.peers:
                first_peer = first_peer or time.monotonic()
                locked = getattr(hil, "autopilot_sysid", None) is not None
                if locked or time.monotonic() - first_peer >= UNLOCKED_START_S:
                    return
            if self._stop:
                return
            if time.monotonic() > deadline:
                raise LinkLostError(f"no autopilot connected to the HIL link within {self.connect_timeout_s} s")
            if wait_client is not None:
                wait_client(0.05)
            hil.poll(0.05)
            if self.gcs is not None:  # the ground station sees the vehicle meanwhile
                self.gcs.update(self.plant.time_s, 0.0)

    def _send(self, out: PlantOutput, resend: bool = False) -> int:
        """The period's messages, HIL_SENSOR last (see the module docstring);
        a re-send repeats HIL_GPS (on GPS steps) and HIL_SENSOR."""
        hil, t = self.hil, out.time_s
        batch = hil.coalesced() if hasattr(hil, "coalesced") else contextlib.nullcontext()
        with batch:  # one datagram a period
            if out.gps is not None:  # each send_* sends a due HEARTBEAT first
                hil.send_gps(t, out.gps)
            if not resend:
                # a link without truth (--no-truth) sends neither and reads neither, nor a message not
                # due now: the plant's lazy record is then never built (each call still sends a due
                # HEARTBEAT first)
                truth = getattr(hil, "truth", True)
                due = getattr(hil, "stream_due", None)
                hil.send_state(t, out.truth if truth and (due is None or due("state", t)) else None)
                hil.send_elastic(t, out.elastic if truth and (due is None or due("elastic", t)) else None)
                if out.wing is not None and hasattr(hil, "send_wing"):
                    hil.send_wing(t, out.wing)
            return hil.send_sensors(t, out.imu)

    def _peers(self) -> set:
        return set(getattr(self.hil.transport, "peers", ()))

    def _link_traffic(self) -> int:
        """Datagrams' worth of everything that reached the HIL link: decoded, dropped, foreign."""
        hil = self.hil
        c = getattr(hil, "counters", None)
        if c is None:
            return 0
        foreign = getattr(getattr(hil, "stats", None), "foreign_dropped", 0)
        return int(c.received + c.dropped + foreign)

    def _silence_words(self, traffic_before: int, waited_s: float) -> str:
        """'autopilot silent', or 'HIL link flooded' when the link was busy with other traffic meanwhile
        (the autopilot's answer queues behind a flood: it has not stopped)."""
        extra = self._link_traffic() - traffic_before
        if extra > FLOOD_MESSAGES_PER_S * max(waited_s, 1e-3):
            return (f"HIL link flooded ({extra} other messages or dropped datagrams in {waited_s:.2f} s wall; "
                    f"the autopilot's answer is queued behind them)")
        return "autopilot silent"

    def _lockstep_command(self, out: PlantOutput, t_us: int):
        hil, st = self.hil, self.stats
        start = time.monotonic()
        traffic0 = self._link_traffic()
        cmd = hil.wait_for_actuators(t_us, timeout_s=self.lockstep_timeout_s)
        if cmd is not None:
            st.round_trip_s.append(time.monotonic() - start)
            return cmd.controls
        st.autopilot_silences += 1
        words = self._silence_words(traffic0, time.monotonic() - start)
        if words != "autopilot silent":
            st.floods += 1
        self.notice(f"plant: {words} at t = {out.time_s:.3f} s, holding the last command, waiting (lockstep)")
        peers = self._peers()
        next_resend = time.monotonic()
        for _ in range(10**9):  # bounded by stall_timeout_s, or by the stop flag
            if self._stop:
                return None
            now = time.monotonic()
            if now - start > self.stall_timeout_s:
                raise LinkLostError(f"lockstep: no HIL_ACTUATOR_CONTROLS answering t = {out.time_s:.3f} s "
                                    f"within {self.stall_timeout_s} s")
            current = self._peers()
            if now >= next_resend or current - peers:  # a restarted autopilot gets this period at once
                st.lockstep_resends += 1
                t_us = self._send(out, resend=True)
                next_resend = now + self.lockstep_timeout_s
            peers = current
            if self.gcs is not None:
                self.gcs.update(out.time_s, 0.0)
            cmd = hil.wait_for_actuators(t_us, timeout_s=min(SILENT_SLICE_S, max(next_resend - now, 0.0)))
            if cmd is not None:
                waited = time.monotonic() - start
                st.silent_wall_s += waited
                self.notice(f"plant: autopilot back after {waited:.1f} s wall")
                return cmd.controls
        raise LinkLostError("lockstep: wait loop exhausted")

    def run(self, duration_s: float) -> LoopStats:
        """Run for ``duration_s`` [s] of simulation time (or until stopped)."""
        plant, st = self.plant, self.stats
        dt = plant.dt
        n = int(round(duration_s / dt)) if math.isfinite(duration_s) else None
        if self.mode == "lockstep":
            spin = getattr(self.hil, "lockstep_spin", None)
            if spin is not None:  # poll for the answer before blocking (the transport's SpinWait)
                spin(True)
            self.wait_for_autopilot()
        wall0 = time.monotonic()
        anchor_wall, anchor_k = wall0, 0
        next_status = wall0
        k0 = plant.step_index
        if self.mode == "batch" and self.controller is None and self.hil is None and self.gcs is None and n:
            return self._run_plant_alone(n, wall0, k0)
        # lockstep pipeline: the truth-log rows of a step are written after the next sensor
        # datagram has left, while the autopilot computes (Plant.defer_truth: the same log)
        pipelined = self.pipeline and self.mode == "lockstep" and hasattr(plant, "defer_truth")
        if pipelined:
            plant.defer_truth = True
        try:
            for i in itertools.count():
                if n is not None and i >= n:
                    st.stopped_by = st.stopped_by or "duration reached"
                    break
                if self._stop:
                    break
                out = plant.output
                k = plant.step_index
                if self.mode == "realtime":
                    if self._rebase:
                        anchor_wall, anchor_k, self._rebase = time.monotonic(), i, False
                    deadline = anchor_wall + (i - anchor_k) * dt / self.speed_factor
                    self._wait_until(deadline)
                    late = time.monotonic() - deadline
                    st.lateness_s.append(max(late, 0.0))
                    if late > self.late_tolerance_s:
                        st.late_steps += 1
                self._gcs_due = self.gcs is not None and k % self.gcs_every == 0
                command = self._command(out)
                if command is not None:
                    self.command = command
                    st.commands_used += 1
                elif self._stop:
                    break
                if self._gcs_due:  # (lockstep: served while the autopilot computed)
                    self.gcs.update(out.time_s, 0.0)
                plant.step(self.command)
                st.steps += 1
                if self.status is not None and time.monotonic() >= next_status:
                    next_status = time.monotonic() + self.status_period_s
                    st.wall_time_s = time.monotonic() - wall0
                    st.sim_time_s = (plant.step_index - k0) * dt
                    self.status(self, plant.output)
        except KeyboardInterrupt:
            st.stopped_by = "interrupted"
            raise
        finally:
            st.wall_time_s = time.monotonic() - wall0
            st.sim_time_s = (plant.step_index - k0) * dt
            if pipelined:
                plant.defer_truth = False
                plant.commit_truth()
        return st

    def _while_peer_computes(self, out: PlantOutput) -> None:
        """Lockstep, between the period's sensor datagram and the autopilot's answer: what the
        autopilot does not wait for -- the previous step's truth-log rows, and the ground
        station when due (at the same simulation time and plant state as after the answer)."""
        commit = getattr(self.plant, "commit_truth", None)
        if commit is not None:
            commit()
        if self._gcs_due:
            self._gcs_due = False
            self.gcs.update(out.time_s, 0.0)

    def _run_plant_alone(self, n: int, wall0: float, k0: int) -> LoopStats:
        """Batch with nothing in the loop (no link, controller or ground station): the plant's
        compiled periods (:meth:`Plant.run`, the same truth log and outputs as one step a period),
        in chunks of :data:`BATCH_CHUNK` periods between which a stop request and the status
        callback are served."""
        plant, st = self.plant, self.stats
        done = 0
        try:
            if not self._stop:
                plant.step(self.command)  # the loop's command, held from then on
                done += 1
            while done < n and not self._stop:
                m = min(BATCH_CHUNK, n - done)
                plant.run(m * plant.dt)
                done += m
                if self.status is not None:
                    st.wall_time_s = time.monotonic() - wall0
                    st.sim_time_s = (plant.step_index - k0) * plant.dt
                    self.status(self, plant.output)
            if done >= n:
                st.stopped_by = st.stopped_by or "duration reached"
        except KeyboardInterrupt:
            st.stopped_by = "interrupted"
            raise
        finally:
            st.steps += plant.step_index - k0
            st.wall_time_s = time.monotonic() - wall0
            st.sim_time_s = (plant.step_index - k0) * plant.dt
        return st

    def _command(self, out: PlantOutput):
        if self.mode == "batch":
            if self.hil is not None:
                self._send(out)
                self.hil.poll(0.0)
            return self.controller(out) if self.controller is not None else None
        if self.hil is None:
            return None
        t_us = self._send(out)
        if self.mode == "lockstep":
            if self.pipeline:
                self._while_peer_computes(out)
            return self._lockstep_command(out, t_us)
        return self._realtime_command(out)

    def _realtime_command(self, out: PlantOutput):
        """Newest command; the trim while the autopilot is silent (failsafe)."""
        hil = self.hil
        cmd = hil.poll(0.0)
        if cmd is None:
            return None  # the trim until the first command
        heard = getattr(hil, "latest_wall_s", None)
        now = time.monotonic()
        if heard is not None and now - heard > self.link_timeout_s:
            if self._silent_since is None:
                self._silent_since = heard
                self.stats.autopilot_silences += 1
                words = self._silence_words(self._traffic_at_heard, now - heard)
                if words != "autopilot silent":
                    self.stats.floods += 1
                self.notice(f"plant: {words} at t = {out.time_s:.3f} s (no actuator message for "
                            f"{self.link_timeout_s:g} s wall), holding the trim command (real time)")
            return self._trim_command
        if self._silent_since is not None:
            silent = now - self._silent_since
            self.stats.silent_wall_s += silent
            self._silent_since = None
            self.notice(f"plant: autopilot back after {silent:.1f} s wall")
        if heard != self._heard_last:  # traffic count at the newest answer: the baseline of a silence
            self._heard_last, self._traffic_at_heard = heard, self._link_traffic()
        return cmd.controls

    def _wait_until(self, deadline: float) -> None:
        for _ in range(100000):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return
            if self.hil is not None:
                self.hil.poll(remaining)  # handles packets while waiting
            else:
                time.sleep(remaining)


@contextlib.contextmanager
def stop_on_signals(loop: RunLoop, signals=(signal.SIGTERM, signal.SIGINT)):
    """Within the block, the given signals make ``loop`` stop cleanly after
    the current step (so the caller's ``finally`` closes the logs);
    ``loop.stop_signal`` tells which one (the CLI exits 130 for SIGINT).

    SIGINT is handled too: Python's default handler raises KeyboardInterrupt
    wherever the main thread is, and inside a compiled (numba) call that
    becomes ``SystemError: ... returned a result with an exception set``.  A
    second SIGINT while the loop is stopping raises KeyboardInterrupt (the
    user insists).
    """
    previous = {}

    def handler(signum, frame):
        if signum == signal.SIGINT and loop.stop_signal == signal.SIGINT:
            raise KeyboardInterrupt
        if loop.stop_signal is None:
            loop.stop_signal = signum
            loop.stop(f"signal {signal.Signals(signum).name}")

    for s in signals:
        previous[s] = signal.signal(s, handler)
    try:
        yield loop
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
