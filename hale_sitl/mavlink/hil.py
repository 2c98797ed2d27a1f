"""The plant side of the HIL link (PX4's simulator-interface message set).

Plant -> autopilot: HEARTBEAT (1 Hz), HIL_SENSOR (every
:meth:`HilLink.send_sensors` call; the plant calls at 250 Hz), HIL_GPS (every
:meth:`HilLink.send_gps` call; the plant schedules 10 Hz),
HIL_STATE_QUATERNION (at the interval the autopilot asks with
MAV_CMD_SET_MESSAGE_INTERVAL; off by default as in PX4) and the elastic state
(``DEBUG_FLOAT_ARRAY`` "ELASTIC", scheduled under DEBUG_FLOAT_ARRAY's id 350:
50 Hz by default, settable by the autopilot the same way).  Autopilot ->
plant: HIL_ACTUATOR_CONTROLS (``flags`` bit 0 = lockstep) or
SERVO_OUTPUT_RAW.

The link belongs to one autopilot: it locks onto the first system that sends
an autopilot's HEARTBEAT (or the ``autopilot_sysid`` given) and from then on
drops and counts (``stats.foreign_dropped``) actuator messages and commands
of any other system id.  A restarted autopilot with the same system id is
the same autopilot, whatever its new address.

Order within a sensor period (the run loop's): HIL_GPS, HIL_STATE_QUATERNION,
ELASTIC, then HIL_SENSOR last, all with the same ``time_usec``; HIL_SENSOR
marks the period's data as complete.

Lockstep pairing: an autopilot in lockstep stamps its HIL_ACTUATOR_CONTROLS
with the ``time_usec`` of the HIL_SENSOR it answers (PX4's clock *is* the
sensor time), so the answer to the sensor sent at ``t`` is the first lockstep
command with ``time_usec >= t``.  A command without the lockstep flag answers
if it arrived after the last HIL_SENSOR was sent.  Older commands are stale
(counted, still recorded as the newest command).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections import deque
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from hale_sitl.records import ActuatorCommand, ElasticSample, GpsSample, ImuSample, StateTruth

from . import channels, codec, elastic, fastcodec, hil_payloads, wingsens
from .streams import StreamScheduler
from .tlog import TlogWriter
from .transport import (DEFAULT_URL, TcpServerTransport, Transport, UdpClientTransport, UdpServerTransport, open_link,
                        peer_of)

M = mavlink
MAX_PENDING = 64
DEFAULT_ELASTIC_RATE_HZ = 50.0
ELASTIC_MSG_ID = mavlink.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY  # 350
FOREIGN_DROPPED = frozenset({"HIL_ACTUATOR_CONTROLS", "SERVO_OUTPUT_RAW", "COMMAND_LONG", "COMMAND_INT"})
"""Messages taken only from the autopilot's system id once the link is locked."""


@dataclass
class HilCounters:
    """HIL-level counters (packet-level ones are in ``link.counters``)."""

    sensors_sent: int = 0
    actuators_received: int = 0
    stale_actuators: int = 0
    lockstep_timeouts: int = 0
    commands_rejected: int = 0
    foreign_dropped: int = 0
    """HIL_ACTUATOR_CONTROLS / SERVO_OUTPUT_RAW / COMMAND_LONG / COMMAND_INT
    from a system id other than the autopilot's (after the lock), dropped."""


class HilLink:
    """Plant end of the HIL link.

    Parameters
    ----------
    url : str
        Connection string (``udpin:``/``udpout:``/``tcpin:``), default
        ``udpin:127.0.0.1:4560``.  Ignored when ``transport`` is given.
    transport : Transport, optional
        An already opened link.
    system_id, component_id : int
        Our identity in packets.
    tlog : TlogWriter, optional
        Records both directions.
    mag_rate_hz, baro_rate_hz : float, optional
        If given, the magnetometer / barometer+airspeed fields of HIL_SENSOR
        are flagged fresh in ``fields_updated`` only at this rate [Hz]; by
        default every HIL_SENSOR carries fresh values of all fields.
    elastic_rate_hz : float, optional
        Default rate of the ELASTIC message [Hz of simulation time] (50);
        None or 0: off by default.  The autopilot changes it with
        MAV_CMD_SET_MESSAGE_INTERVAL, param1 = 350.
    truth : bool
        False (``hale-sitl plant --no-truth``): neither HIL_STATE_QUATERNION
        nor ELASTIC is ever sent and requests for them are denied; the
        autopilot has what flight hardware has.
    wing_channels : tuple of str
        Names of the wing sensor channels (the aircraft file's order): the
        layout id of the WINGSENS message.
    coalesce : bool
        True (default): :meth:`coalesced` gathers a period's messages into one datagram (their
        frames back to back, as MAVLink allows and pymavlink, MAVProxy, MAVSDK and PX4 parse);
        False: every message in its own datagram, for a client that reads one message per
        datagram (``hale-sitl plant --hil-datagram-per-message``).
    autopilot_sysid : int, optional
        The autopilot's MAVLink system id: the link is locked to it from the
        start.  Default: the link locks onto the first system that sends a
        HEARTBEAT of an autopilot (``autopilot`` not MAV_AUTOPILOT_INVALID,
        ``type`` not MAV_TYPE_GCS); before that, actuator messages from
        anyone are taken.  Once locked, actuator messages and commands of
        other systems are dropped (``stats.foreign_dropped``).
    """

    def __init__(self, url: str = DEFAULT_URL, *, transport: Transport | None = None,
                 system_id: int = 1, component_id: int = 1, tlog: TlogWriter | None = None,
                 mag_rate_hz: float | None = None, baro_rate_hz: float | None = None,
                 elastic_rate_hz: float | None = DEFAULT_ELASTIC_RATE_HZ,
                 autopilot_sysid: int | None = None, truth: bool = True,
                 wing_channels: tuple[str, ...] = (), coalesce: bool = True) -> None:
        if autopilot_sysid is not None and not (isinstance(autopilot_sysid, int) and 1 <= autopilot_sysid <= 255):
            raise ValueError(f"autopilot system id must be an integer 1..255 (got {autopilot_sysid!r})")
        if elastic_rate_hz is not None and not (math.isfinite(elastic_rate_hz) and elastic_rate_hz >= 0):
            raise ValueError(f"elastic rate must be a finite rate >= 0 Hz (got {elastic_rate_hz})")
        self.url = url
        self.coalesce = bool(coalesce)
        self.truth = bool(truth)
        self.wing_layout = wingsens.layout_id(wing_channels)
        # the autopilot's answers as light records (framing.FrameParser, light=True): fields only are read
        self.transport = transport or open_link(url, system_id=system_id, component_id=component_id, tlog=tlog,
                                                light_messages=True)
        self.stats = HilCounters()
        self._heartbeat = StreamScheduler({M.MAVLINK_MSG_ID_HEARTBEAT: 1.0})
        self._ticked: float | None = None  # the simulation time _tick last asked the heartbeat's scheduler
        self.streams = StreamScheduler({M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: None,
                                        M.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY: elastic_rate_hz or None})
        """Rates settable by the autopilot: HIL_STATE_QUATERNION (off by
        default) and the ELASTIC DEBUG_FLOAT_ARRAY (``elastic_rate_hz``)."""
        self._due_time: float | None = None
        self._due: set = set()  # ids of self.streams due at _due_time, not sent yet
        self._fields = StreamScheduler({1: mag_rate_hz, 2: baro_rate_hz})
        self._mag_every_call = mag_rate_hz is None
        self._baro_every_call = baro_rate_hz is None
        self.latest: ActuatorCommand | None = None
        """Newest actuator command received."""
        self.latest_wall_s: float | None = None
        """``time.monotonic()`` when :attr:`latest` arrived (the run loop's
        silence detection in real time; never used for message content)."""
        self.autopilot_heartbeat: object | None = None
        """Last HEARTBEAT received from the autopilot."""
        self.autopilot_sysid: int | None = autopilot_sysid
        """System id the link is locked to (None: not yet; see the class doc)."""
        self.autopilot_peer = None
        """Transport address of the autopilot's latest HEARTBEAT (pinned in
        the transport's peer table when it has one)."""
        self.last_sensor_time_usec: int | None = None
        self._sensor_seq = 0
        self._pending: deque = deque(maxlen=MAX_PENDING)  # (time_usec, lockstep, seq, cmd)
        self.elastic_decoder = elastic.ElasticDecoder()

    def coalesced(self):
        """Context manager: one period's messages leave in one datagram (see Transport.coalesced);
        with ``coalesce=False`` a block that changes nothing (one datagram per message)."""
        return self.transport.coalesced() if self.coalesce else contextlib.nullcontext()

    @property
    def counters(self):
        """Packet counters of the link (received, sent, dropped_*)."""
        return self.transport.counters

    def lockstep_spin(self, enabled: bool = True):
        """Lockstep waits for the autopilot's answer poll before they block
        (:class:`~hale_sitl.mavlink.transport.SpinWait`; the run loop asks for it in lockstep).
        Returns the SpinWait, None when off (``HALE_SITL_SPIN_US=0``; default 1000 us, ``=N`` for N us;
        never on a TCP link)."""
        spin = getattr(self.transport, "lockstep_spin", None)
        return spin(enabled) if spin is not None else None

    # ---------------------------------------------------------- sending
    def _send(self, msg, time_s: float) -> None:
        # the per-period messages with the precompiled framing (the same bytes as pymavlink's)
        self.transport.send(fastcodec.fast(msg), time_s=time_s)

    def _tick(self, time_s: float) -> None:
        # each send_* of a period asks: the scheduler once per simulation time (a second ask at
        # the same time is never due)
        if time_s == self._ticked:
            return
        self._ticked = time_s
        if self._heartbeat.due(time_s):
            self._send(M.MAVLink_heartbeat_message(
                M.MAV_TYPE_GENERIC, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3), time_s)

    def _take_due(self, msg_id: int, time_s: float) -> bool:
        """Whether ``msg_id`` of :attr:`streams` is due at ``time_s`` (each
        stream once per simulation time; the scheduler is asked once per time
        for all of them)."""
        if time_s != self._due_time:
            self._due_time, self._due = time_s, set(self.streams.due(time_s))
        if msg_id in self._due:
            self._due.discard(msg_id)
            return True
        return False

    def stream_due(self, kind: str, time_s: float) -> bool:
        """Whether :meth:`send_state` (``kind`` "state") or :meth:`send_elastic` ("elastic") would
        send at ``time_s`` (False on a link without truth): the caller builds the record only then
        (nothing is taken from the schedule here)."""
        if not self.truth:
            return False
        if time_s != self._due_time:
            self._due_time, self._due = time_s, set(self.streams.due(time_s))
        return (M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION if kind == "state" else ELASTIC_MSG_ID) in self._due

    def send_sensors(self, time_s: float, imu: ImuSample, fields_updated: int | None = None) -> int:
        """Send one HIL_SENSOR stamped ``time_s`` [s] (and a due HEARTBEAT).

        Parameters
        ----------
        time_s : float
            Simulation time [s]; ``time_usec`` of the message.
        imu : ImuSample
            The reading (its own ``time_s`` is not used for the stamp).
        fields_updated : int, optional
            Explicit bitmask; default: accel+gyro always, mag and baro/diff
            pressure as scheduled by ``mag_rate_hz``/``baro_rate_hz``.

        Returns
        -------
        int
            The ``time_usec`` sent, to pass to :meth:`wait_for_actuators`.
        """
        self._tick(time_s)
        if fields_updated is None:
            due = () if self._mag_every_call and self._baro_every_call else self._fields.due(time_s)
            fields_updated = codec.HIL_SENSOR_ACCEL | codec.HIL_SENSOR_GYRO
            if self._mag_every_call or 1 in due:
                fields_updated |= codec.HIL_SENSOR_MAG
            if self._baro_every_call or 2 in due:
                fields_updated |= codec.HIL_SENSOR_BARO | codec.HIL_SENSOR_DIFF_PRESSURE
        t_us = codec.time_usec(time_s)
        # the payload of codec.encode_hil_sensor's message stamped t_us, without the message object
        self.transport.send(hil_payloads.hil_sensor(t_us, imu, fields_updated), time_s=time_s)
        self.last_sensor_time_usec = t_us
        self._sensor_seq += 1
        self.stats.sensors_sent += 1
        return t_us

    def send_gps(self, time_s: float, gps: GpsSample) -> None:
        """Send one HIL_GPS (stamped with ``gps.time_s``)."""
        self._tick(time_s)
        self.transport.send(hil_payloads.hil_gps(gps), time_s=time_s)  # codec.encode_hil_gps's payload

    def send_state(self, time_s: float, truth: StateTruth) -> bool:
        """Send HIL_STATE_QUATERNION if due at the interval the autopilot
        requested (off until it asks); True if sent."""
        self._tick(time_s)
        if not self.truth or not self._take_due(M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, time_s):
            return False
        self.transport.send(hil_payloads.hil_state_quaternion(truth), time_s=time_s)  # codec.encode_hil_state_quaternion's
        return True

    def send_elastic(self, time_s: float, sample: ElasticSample, force: bool = False) -> bool:
        """Send the elastic state (one or more DEBUG_FLOAT_ARRAY "ELASTIC")
        if due at simulation time ``time_s`` [s] on its schedule (id 350;
        ``elastic_rate_hz`` or the autopilot's interval; at most once per
        call, so an interval shorter than the caller's period means every
        call), or always with ``force``.  True if sent."""
        self._tick(time_s)
        if not self.truth:
            return False
        due = self._take_due(ELASTIC_MSG_ID, time_s)
        if not (due or force):
            return False
        for msg in hil_payloads.elastic(sample):  # elastic.encode_elastic's payloads
            self.transport.send(msg, time_s=time_s)
        return True

    def send_wing(self, time_s: float, readings) -> None:
        """Send the wing sensors' readings (one DEBUG_FLOAT_ARRAY "WINGSENS"), every period."""
        if readings is None or len(readings) == 0:
            return
        self.transport.send(hil_payloads.wingsens(time_s, readings, self.wing_layout), time_s=time_s)

    # -------------------------------------------------------- receiving
    def _foreign(self, msg) -> bool:
        """Whether ``msg`` comes from a system other than the locked autopilot."""
        return self.autopilot_sysid is not None and msg.get_srcSystem() != self.autopilot_sysid

    def _autopilot_heartbeat(self, msg) -> None:
        if msg.autopilot == M.MAV_AUTOPILOT_INVALID or msg.type == M.MAV_TYPE_GCS or self._foreign(msg):
            return  # a ground station, another simulator, or not our autopilot
        self.autopilot_sysid = msg.get_srcSystem()
        self.autopilot_heartbeat = msg
        peer = peer_of(msg)
        if peer is not None and peer != self.autopilot_peer:
            # a restarted autopilot (new address) takes the pin over
            if self.autopilot_peer is not None:
                self.transport.unpin_peer(self.autopilot_peer)
            self.transport.pin_peer(peer)
            self.autopilot_peer = peer

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind in FOREIGN_DROPPED and self._foreign(msg):
            self.stats.foreign_dropped += 1
            return
        if kind in ("HIL_ACTUATOR_CONTROLS", "SERVO_OUTPUT_RAW"):
            cmd = channels.decode_actuators(msg)
            self.stats.actuators_received += 1
            self.latest = cmd
            self.latest_wall_s = time.monotonic()
            self._pending.append((msg.time_usec, cmd.lockstep, self._sensor_seq, cmd))
        elif kind == "HEARTBEAT":
            self._autopilot_heartbeat(msg)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg)

    def _command(self, msg) -> None:
        if getattr(msg, "target_system", 0) not in (0, self.transport.system_id):
            return
        mid = _message_id(msg.param1)
        if msg.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = (mid in self.streams and math.isfinite(msg.param2) and (self.truth or msg.param2 < 0)
                  and self.streams.set_interval(mid, msg.param2))
            result = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED
        elif msg.command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            result = M.MAV_RESULT_ACCEPTED if mid in self.streams else M.MAV_RESULT_DENIED
            if result == M.MAV_RESULT_ACCEPTED:
                interval = self.streams.interval_us(mid)
                self._send(M.MAVLink_message_interval_message(mid, -1 if interval is None else interval),
                           self.transport.time_s)
        else:
            result = M.MAV_RESULT_UNSUPPORTED
        if result != M.MAV_RESULT_ACCEPTED:
            self.stats.commands_rejected += 1
        self._send(M.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(),
                                                 msg.get_srcComponent()), self.transport.time_s)

    @property
    def bound_url(self) -> str:
        """The link's connection string with the real port (see :func:`bound_url`)."""
        return bound_url(self.transport, self.url)

    def poll(self, timeout_s: float = 0.0) -> ActuatorCommand | None:
        """Process what arrives within ``timeout_s`` [s]; return the newest
        actuator command ever received (None before the first)."""
        for msg in self.transport.recv(timeout_s):
            self._handle(msg)
        return self.latest

    def _take_answer(self, after_time_usec: int) -> ActuatorCommand | None:
        while self._pending:
            t_us, lockstep, seq, cmd = self._pending.popleft()
            if (lockstep and t_us >= after_time_usec) or (not lockstep and seq == self._sensor_seq):
                return cmd
            self.stats.stale_actuators += 1
        return None

    def wait_for_actuators(self, after_time_usec: int | None = None, timeout_s: float = 1.0) -> ActuatorCommand | None:
        """Lockstep: wait for the command answering the last HIL_SENSOR.

        Parameters
        ----------
        after_time_usec : int, optional
            ``time_usec`` of the HIL_SENSOR to be answered (default: the
            last one sent).
        timeout_s : float
            Longest wait [s] (wall clock).

        Returns
        -------
        ActuatorCommand or None
            None on timeout (counted in ``stats.lockstep_timeouts``).
        """
        if after_time_usec is None:
            after_time_usec = self.last_sensor_time_usec or 0
        deadline = time.monotonic() + max(timeout_s, 0.0)
        for _ in range(100000):
            answer = self._take_answer(after_time_usec)
            if answer is not None:
                return answer
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            for msg in self.transport.recv(remaining):
                self._handle(msg)
        self.stats.lockstep_timeouts += 1
        return None

    def close(self) -> None:
        self.transport.close()


def bound_url(transport: Transport, url: str = "") -> str:
    """Connection string of an open link with the address it really has:
    ``tcpin:``/``udpin:`` with the bound host and port (port 0 asks the OS
    for one), ``udpout:`` with the remote address."""
    if isinstance(transport, UdpClientTransport):
        host, port = transport.peers[0][:2]
        return f"udpout:{host}:{port}"
    kind = "tcpin" if isinstance(transport, TcpServerTransport) else \
        "udpin" if isinstance(transport, UdpServerTransport) else url.split(":")[0]
    host, port = transport.local_address[:2]
    return f"{kind}:{host}:{port}"


def _message_id(param) -> int | None:
    """A message id from a COMMAND_LONG float parameter (None if not an integer)."""
    if not math.isfinite(param) or param != int(param) or param < 0:
        return None
    return int(param)
