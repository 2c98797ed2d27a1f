"""Vehicle services on the GCS link, written once and shared.

Used by the plant when it runs without an autopilot and by the bundled
autopilot.  Given a transport (``udpin:`` serves several ground stations),
a :class:`ParameterStore` and a callable returning the latest
:class:`VehicleSnapshot`, :meth:`VehicleServices.update` at simulation time
``time_s`` answers what has arrived and sends what is due:

* ``HEARTBEAT`` 1 Hz (MAV_TYPE_FIXED_WING, autopilot type configurable);
* the streams of :data:`DEFAULT_RATES_HZ`, changed per ground station by
  MAV_CMD_SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM (groups
  :data:`DATA_STREAM_GROUPS`);
* parameter protocol, mission protocol (any mission is stored and can be
  downloaded again; empty by default), COMMAND_LONG/COMMAND_INT with
  COMMAND_ACK, home position, PROTOCOL_VERSION, TIMESYNC (tc1 = simulation
  time [ns]) and PING.

Rates per peer.  Every ground station (transport peer) starts on the shared
default schedule :attr:`VehicleServices.streams`; the first time it changes
a rate it gets its own copy, so one station's REQUEST_DATA_STREAM never
changes what another receives.  Replies to a request (PARAM_VALUE for a
read or list, MISSION_*, COMMAND_ACK and what a command asked for,
TIMESYNC, PING, MESSAGE_INTERVAL) go to the requester only; PARAM_VALUE
after an accepted PARAM_SET, STATUSTEXT, HOME_POSITION after a change,
MISSION_CURRENT after a change and MISSION_ITEM_REACHED go to everyone.

What one peer can make us send is bounded (:class:`ReplyLimits`): each
peer has a bucket of reply messages refilled at
:data:`REPLY_RATE_PER_S` per second of wall time (capacity
:data:`REPLY_BURST`, or a whole parameter list if larger); a reply, or a
broadcast caused by its request, takes one; with the bucket empty it is not
sent (``limits.replies_dropped``).  A PARAM_REQUEST_LIST repeated by the
same peer within :data:`LIST_MIN_INTERVAL_S`, or one the bucket cannot hold
whole, is not answered (``limits.requests_dropped``); MISSION_REQUEST_LIST
(one reply) and the item requests draw on the bucket.  Streams are bounded by the call
rate of :meth:`VehicleServices.update` (one of each per call).

Signing.  With a key on the transport (:meth:`Transport.set_signing_key`),
what changes anything must be signed (:mod:`.signing`); SETUP_SIGNING is
taken unsigned only while no key is set (as on a vehicle's USB port), and
then only signed: an all-zero key removes signing.

The autopilot plugs in with a ``handler`` object (every method optional):
``command``, ``set_mode``, ``guided_item``, ``manual``, ``mission_changed``,
``set_current`` (see :class:`VehicleServices`).
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

import hale_sitl
from hale_sitl.records import ImuSample, StateTruth

from . import codec
from .params import ParameterStore
from .streams import StreamScheduler
from .transport import peer_of

M = mavlink
DEFAULT_RATES_HZ: dict[int, float | None] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 2.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 2.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_ALTITUDE: 2.0,
    M.MAVLINK_MSG_ID_SCALED_PRESSURE: 2.0,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: None,
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 2.0,
}
"""Default stream rates [Hz] (None: off until a ground station asks)."""

DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_RAW_SENSORS: (M.MAVLINK_MSG_ID_SCALED_PRESSURE, M.MAVLINK_MSG_ID_HIGHRES_IMU),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT,
        M.MAVLINK_MSG_ID_MISSION_CURRENT, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
    M.MAV_DATA_STREAM_RC_CHANNELS: (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_ALTITUDE),
}
"""REQUEST_DATA_STREAM groups, after ArduPlane's (RAW_SENSORS has
SCALED_PRESSURE and, for RAW_IMU, HIGHRES_IMU; EXTENDED_STATUS has SYS_STATUS,
GPS_RAW_INT, NAV_CONTROLLER_OUTPUT, MISSION_CURRENT (+ EXTENDED_SYS_STATE);
EXTRA3 has SYSTEM_TIME (+ ALTITUDE)).  MAV_DATA_STREAM_ALL = every group.
HEARTBEAT, HOME_POSITION and NAMED_VALUE_FLOAT are in no group (only
SET_MESSAGE_INTERVAL changes them)."""

CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
)
"""AUTOPILOT_VERSION.capabilities: integer parameters are C-cast to float."""

SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
"""SYS_STATUS sensors always present and enabled; healthy once a snapshot
exists.  PREARM_CHECK is present too (healthy when ``prearm_ok``); BATTERY
when the snapshot gives a voltage; RC_RECEIVER once manual input was seen
(healthy while it keeps coming, :data:`RC_TIMEOUT_S`)."""

RC_TIMEOUT_S = 1.0
"""Manual input older than this [s of simulation time] is RC unhealthy."""

REPLY_RATE_PER_S = 200.0
"""Replies [messages per wall second] one peer can draw on average."""
REPLY_BURST = 100
"""Replies one peer can draw at once (the bucket holds at least one whole
parameter list more)."""
LIST_MIN_INTERVAL_S = 1.0
"""A peer's PARAM_REQUEST_LIST repeated sooner [s of wall time] is not answered."""
MAX_LIMITED_PEERS = 64
"""Peers whose buckets are remembered (the oldest is forgotten first)."""

MAX_MISSION_ITEMS = 1000
MISSION_TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)
GLOBAL_RELATIVE_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


@dataclass(frozen=True)
class NavOutput:
    """Navigation controller state for NAV_CONTROLLER_OUTPUT (SI).

    Attributes
    ----------
    nav_roll_rad, nav_pitch_rad : float
        Commanded roll and pitch [rad].
    nav_bearing_rad : float
        Current desired heading [rad].
    target_bearing_rad : float
        Bearing to the current waypoint/target [rad].
    wp_dist_m : float
        Distance to the active waypoint [m].
    alt_error_m : float
        Current altitude error [m].
    aspd_error_m_s : float
        Current airspeed error [m/s].
    xtrack_error_m : float
        Crosstrack error on the x-y plane [m].
    """

    nav_roll_rad: float = 0.0
    nav_pitch_rad: float = 0.0
    nav_bearing_rad: float = 0.0
    target_bearing_rad: float = 0.0
    wp_dist_m: float = 0.0
    alt_error_m: float = 0.0
    aspd_error_m_s: float = 0.0
    xtrack_error_m: float = 0.0


@dataclass(frozen=True)
class VehicleSnapshot:
    """What the vehicle shows a ground station at one instant (SI).

    Attributes
    ----------
    truth : StateTruth
        Rigid-body state.
    controls : numpy.ndarray
        Normalised actuator outputs per :mod:`hale_sitl.mavlink.channels`.
    battery_voltage_v : float or None
        [V], None if there is no battery (SYS_STATUS then says unknown).
    battery_current_a : float or None
        [A], None if unknown.
    battery_remaining_pct : float or None
        [%], None if unknown.
    armed : bool
        Shown in HEARTBEAT base_mode / system_status.
    custom_mode : int or None
        HEARTBEAT custom_mode; None -> ``VehicleServices.custom_mode``.
    system_status : int or None
        HEARTBEAT MAV_STATE (e.g. MAV_STATE_CRITICAL in a failsafe); None ->
        ACTIVE if armed else STANDBY.
    landed_state : int
        MAV_LANDED_STATE for EXTENDED_SYS_STATE.
    imu : ImuSample or None
        Air data and inertial sensors for SCALED_PRESSURE and HIGHRES_IMU
        (not sent while None).
    nav : NavOutput or None
        For NAV_CONTROLLER_OUTPUT (not sent while None).
    mission_seq : int or None
        Current mission item for MISSION_CURRENT (not streamed while None
        and no :meth:`VehicleServices.mission_current_changed` was called).
    named_values : tuple of (str, float)
        Each pair is one NAMED_VALUE_FLOAT every time that stream is due
        (name: at most 10 characters).
    prearm_ok : bool
        SYS_STATUS MAV_SYS_STATUS_PREARM_CHECK healthy bit (armable).
    """

    truth: StateTruth
    controls: np.ndarray = field(default_factory=lambda: np.zeros(16))
    battery_voltage_v: float | None = None
    battery_current_a: float | None = None
    battery_remaining_pct: float | None = None
    armed: bool = True
    custom_mode: int | None = None
    system_status: int | None = None
    landed_state: int = M.MAV_LANDED_STATE_IN_AIR
    imu: ImuSample | None = None
    nav: NavOutput | None = None
    mission_seq: int | None = None
    named_values: tuple = ()
    prearm_ok: bool = True


@dataclass
class LimitCounters:
    """What the per-peer reply limits withheld (monotonic)."""

    replies_dropped: int = 0
    """Replies (or broadcasts caused by a request) not sent: bucket empty."""
    requests_dropped: int = 0
    """List requests not answered (repeated too soon, or too big for the bucket)."""


class ReplyLimits:
    """Per-peer token buckets of reply messages (wall clock).

    Parameters
    ----------
    rate_per_s : float
        Refill rate [messages/s].
    burst : int
        Capacity [messages].
    clock : callable
        Wall clock [s] (``time.monotonic``).
    """

    def __init__(self, rate_per_s: float = REPLY_RATE_PER_S, burst: int = REPLY_BURST,
                 list_interval_s: float = LIST_MIN_INTERVAL_S, clock: Callable[[], float] = time.monotonic) -> None:
        self.rate_per_s, self.burst, self.list_interval_s = float(rate_per_s), int(burst), float(list_interval_s)
        self.clock = clock
        self.counters = LimitCounters()
        self._buckets: dict = {}  # peer -> [tokens, wall time of the last refill], oldest first
        self._lists: dict = {}  # (peer, kind) -> wall time of the last answered list

    def _bucket(self, peer, capacity: int) -> list:
        now = self.clock()
        b = self._buckets.pop(peer, None)
        if b is None:
            b = [float(capacity), now]
        else:
            b[0] = min(float(capacity), b[0] + (now - b[1]) * self.rate_per_s)
            b[1] = now
        self._buckets[peer] = b  # most recent last
        while len(self._buckets) > MAX_LIMITED_PEERS:
            self._buckets.pop(next(iter(self._buckets)))
        return b

    def take(self, peer, capacity: int) -> bool:
        """One reply to ``peer``: True if it may be sent (counted if not)."""
        b = self._bucket(peer, capacity)
        if b[0] >= 1.0:
            b[0] -= 1.0
            return True
        self.counters.replies_dropped += 1
        return False

    def allow_list(self, peer, kind: str, size: int, capacity: int) -> bool:
        """A list request of ``size`` replies from ``peer``: True if it is answered."""
        now = self.clock()
        last = self._lists.get((peer, kind))
        if (last is not None and now - last < self.list_interval_s) or self._bucket(peer, capacity)[0] < size:
            self.counters.requests_dropped += 1
            return False
        self._lists.pop((peer, kind), None)
        self._lists[(peer, kind)] = now
        while len(self._lists) > 2 * MAX_LIMITED_PEERS:
            self._lists.pop(next(iter(self._lists)))
        return True

    def forget(self, peers) -> None:
        """Drop the state of peers no longer on the link (all but ``peers``)."""
        keep = set(peers)
        for p in [p for p in self._buckets if p not in keep and p is not None]:
            del self._buckets[p]
        for k in [k for k in self._lists if k[0] not in keep and k[0] is not None]:
            del self._lists[k]


def _version_word(version: str) -> int:
    parts = [int(p) for p in (version.split(".") + ["0", "0"])[:3] if p.isdigit()]
    while len(parts) < 3:
        parts.append(0)
    return (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL


def vehicle_uid(vehicle_name: str) -> int:
    """AUTOPILOT_VERSION ``uid``: the first 8 bytes (little-endian) of the
    SHA-256 of the name; never 0."""
    uid = int.from_bytes(hashlib.sha256(vehicle_name.encode("utf-8")).digest()[:8], "little")
    return uid or 1


def _int_param(value: float) -> int:
    """COMMAND_LONG float parameter holding an id; -1 if not a finite number."""
    return int(value) if np.isfinite(value) else -1


def _name(value) -> str:
    if isinstance(value, (bytes, bytearray)):
        value = value.decode("ascii", "replace")
    return value.split("\x00", 1)[0]


def _valid_position(lat: float, lon: float, alt: float) -> bool:
    return all(math.isfinite(v) for v in (lat, lon, alt)) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0


class VehicleServices:
    """MAVLink vehicle on a GCS link.

    Parameters
    ----------
    transport : Transport
        Opened with system 1, component 1 (our identity in packets).
    params : ParameterStore
        Served through the parameter protocol.
    snapshot : callable
        ``snapshot() -> VehicleSnapshot or None`` (None before the first
        state: only HEARTBEAT and SYS_STATUS are sent).
    autopilot : int
        HEARTBEAT ``autopilot`` (MAV_AUTOPILOT_GENERIC by default).
    custom_mode : int
        HEARTBEAT ``custom_mode`` when the snapshot gives none.
    home_alt_m : float or None
        Altitude MSL [m] of the home set from the first snapshot; None: the
        first snapshot's altitude.
    rates_hz : dict, optional
        Default rate [Hz] per message id, overriding :data:`DEFAULT_RATES_HZ`
        (None or 0: off by default).
    handler : object, optional
        The autopilot's hooks; each method is optional (looked up with
        getattr):

        ``command(command, params, msg) -> int or None``
            COMMAND_LONG/COMMAND_INT not handled here.  ``params`` =
            (param1 .. param7); for COMMAND_INT params[4], params[5] are
            x, y / 1e7 (lat/lon [deg]) and params[6] = z, and ``msg.frame``
            is its frame; for COMMAND_LONG ``msg.frame`` is set to None.
            Return a MAV_RESULT, or None (not handled: UNSUPPORTED).
        ``set_mode(base_mode, custom_mode) -> bool``
            SET_MODE and MAV_CMD_DO_SET_MODE (acked ACCEPTED/DENIED, the
            message with COMMAND_ACK for MAV_CMD_DO_SET_MODE as ArduPilot).
        ``guided_item(item, current) -> MAV_MISSION_RESULT``
            MISSION_ITEM(_INT) with current 2 (guided target) or 3 (change
            altitude), as a MISSION_ITEM_INT (x, y degE7); not stored; the
            result is sent as MISSION_ACK.
        ``manual(msg)``
            MANUAL_CONTROL and RC_CHANNELS_OVERRIDE addressed to us.
        ``mission_changed(mission_type, items)``
            After an upload completes or a clear (items = [], once per
            mission type cleared).
        ``set_current(seq) -> bool``
            MISSION_SET_CURRENT and MAV_CMD_DO_SET_MISSION_CURRENT.
    epoch_s : float
        UNIX time [s] of simulation time 0 for SYSTEM_TIME (pass the run's
        wall-clock start, as for the tlog).
    vehicle_name : str
        Source of the AUTOPILOT_VERSION ``uid`` (:func:`vehicle_uid`).

    Notes
    -----
    Not thread-safe: call :meth:`update` and the public actions
    (:meth:`statustext`, :meth:`set_home`, ...) from one thread; the
    handler's hooks run inside :meth:`update`.
    """

    def __init__(self, transport, params: ParameterStore, snapshot: Callable[[], VehicleSnapshot | None], *,
                 autopilot: int = M.MAV_AUTOPILOT_GENERIC, custom_mode: int = 0,
                 home_alt_m: float | None = None, rates_hz: dict[int, float | None] | None = None,
                 handler=None, epoch_s: float = 0.0, vehicle_name: str = "hale-sitl") -> None:
        self.transport = transport
        self.params = params
        self.snapshot = snapshot
        self.autopilot = autopilot
        self.custom_mode = custom_mode
        self.handler = handler
        self.epoch_s = float(epoch_s)
        self.vehicle_name = vehicle_name
        self.uid = vehicle_uid(vehicle_name)
        self.home: tuple[float, float, float] | None = None
        """Home (lat [deg], lon [deg], alt MSL [m]); None until the first
        snapshot (or :meth:`set_home`)."""
        self._home_alt_default = home_alt_m
        self.streams = StreamScheduler({**DEFAULT_RATES_HZ, **(rates_hz or {})})
        """Default schedule, shared by every peer that never changed a rate."""
        self.peer_streams: dict = {}
        """Own schedules of the peers that changed a rate (peer -> scheduler)."""
        self.missions: dict[int, list] = {t: [] for t in MISSION_TYPES}
        """Stored missions by MAV_MISSION_TYPE (MISSION_ITEM_INT messages)."""
        self._upload: dict | None = None
        self._mission_seq: int | None = None
        self._statustext_id = 0
        self._manual_time_s: float | None = None
        self._peer = None  # requester of the message being handled
        self._handling = False  # inside handle(): what is sent is charged to the requester
        self.limits = ReplyLimits()
        """Per-peer reply budget (:class:`ReplyLimits`; replace to change the rates)."""
        self.time_s = 0.0
        self.ignored = 0
        """Messages addressed to another system or not handled."""

    # ------------------------------------------------------------- loop
    def update(self, time_s: float, timeout_s: float = 0.0) -> int:
        """Handle every message that has arrived, then send what is due.

        Parameters
        ----------
        time_s : float
            Simulation time [s].
        timeout_s : float
            Longest wait for incoming data [s] (wall clock).

        Returns
        -------
        int
            Number of messages handled.

        Notes
        -----
        A stream is sent at most once per call, so the rate of calls bounds
        the delivered rate (e.g. 50 calls per simulated second deliver at
        most 50 Hz whatever a ground station asks).
        """
        self.time_s = time_s
        pairs = self.transport.recv_from(timeout_s, time_s=time_s)
        for msg, peer in pairs:
            self.handle(msg, time_s, peer)
        self.send_due(time_s)
        return len(pairs)

    def send_due(self, time_s: float) -> None:
        """Send the HEARTBEAT and stream messages due at ``time_s`` [s]."""
        self.time_s = time_s
        self._forget_gone_peers()
        shared_due = self.streams.due(time_s)
        own_due = {peer: s.due(time_s) for peer, s in self.peer_streams.items()}
        if not shared_due and not any(own_due.values()):
            return
        snap = self._take_snapshot()
        built: dict[int, list] = {}

        def msgs(msg_id: int) -> list:
            if msg_id not in built:
                built[msg_id] = self.messages(msg_id, snap)
            return built[msg_id]

        if shared_due:
            if self.peer_streams:
                targets = [p for p in self.transport.peers if p not in self.peer_streams]
            else:
                targets = [None]  # everyone, in one send
            for msg_id in shared_due:
                for m in msgs(msg_id) if targets else ():
                    for peer in targets:
                        self._send(m, peer)
        for peer, due in own_due.items():
            for msg_id in due:
                for m in msgs(msg_id):
                    self._send(m, peer)

    def _forget_gone_peers(self) -> None:
        alive = set(self.transport.peers)
        if self.peer_streams:
            for peer in [p for p in self.peer_streams if p not in alive]:
                del self.peer_streams[peer]
        self.limits.forget(alive)

    def _capacity(self) -> int:
        return max(self.limits.burst, len(self.params) + 16)

    def _send(self, msg, peer=None) -> None:
        """To ``peer`` (None: every peer); while a request is handled, charged
        to the requester's reply budget (dropped if it is spent)."""
        if self._handling and not self.limits.take(self._peer, self._capacity()):
            return
        self.transport.send(msg, time_s=self.time_s, peer=peer)

    def _reply(self, msg) -> None:
        """To the peer whose message is being handled."""
        self._send(msg, self._peer)

    def streams_for(self, peer=None) -> StreamScheduler:
        """The schedule ``peer`` receives (None: the shared default)."""
        return self.peer_streams.get(peer, self.streams) if peer is not None else self.streams

    def _own_streams(self, peer) -> StreamScheduler:
        if peer is None:
            return self.streams
        s = self.peer_streams.get(peer)
        if s is None:
            s = self.peer_streams[peer] = self.streams.copy()
        return s

    def _take_snapshot(self) -> VehicleSnapshot | None:
        snap = self.snapshot()
        if snap is not None:
            if self.home is None:
                t = snap.truth
                alt = self._home_alt_default if self._home_alt_default is not None else float(t.alt_m)
                self.home = (float(t.lat_deg), float(t.lon_deg), float(alt))
            if snap.mission_seq is not None:
                self._mission_seq = int(snap.mission_seq)
        return snap

    @property
    def home_alt_m(self) -> float | None:
        """Home altitude MSL [m] (None before home is known)."""
        return self.home[2] if self.home is not None else self._home_alt_default

    # --------------------------------------------------- public actions
    def set_home(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """Set home (WGS-84 [deg], MSL [m]) and send HOME_POSITION to every
        peer at once."""
        self.home = (float(lat_deg), float(lon_deg), float(alt_m))
        self._send(self._home_position())

    def statustext(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        """Send STATUSTEXT to every peer at once (over 50 characters: MAVLink 2
        chunks sharing a non-zero ``id``, ``chunk_seq`` 0, 1, ...)."""
        chunk_id = 0
        if len(str(text)) > codec.STATUSTEXT_CHUNK:
            self._statustext_id = self._statustext_id % 65535 + 1
            chunk_id = self._statustext_id
        for m in codec.encode_statustext(text, severity, chunk_id):
            self._send(m)

    def send_mission_item_reached(self, seq: int) -> None:
        """MISSION_ITEM_REACHED ``seq`` to every peer."""
        self._send(M.MAVLink_mission_item_reached_message(int(seq)))

    def mission_current_changed(self, seq: int) -> None:
        """The current mission item is now ``seq``: MISSION_CURRENT to every
        peer at once; the stream keeps ``seq`` until a snapshot gives one."""
        self._mission_seq = int(seq)
        self._send(self._mission_current(self._mission_seq))

    def set_message_interval(self, msg_id: int, interval_us: float, peer=None) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics for ``peer``'s schedule
        (None: the shared default); returns MAV_RESULT."""
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT or msg_id not in self.streams:
            return M.MAV_RESULT_DENIED
        if not np.isfinite(interval_us) or interval_us < -1:
            return M.MAV_RESULT_DENIED
        return M.MAV_RESULT_ACCEPTED if self._own_streams(peer).set_interval(msg_id, interval_us) \
            else M.MAV_RESULT_DENIED

    # --------------------------------------------------------- messages
    def build(self, msg_id: int, snap: VehicleSnapshot | None = None):
        """Build message ``msg_id`` from a snapshot; None if not available
        (NAMED_VALUE_FLOAT: the first pair; see :meth:`messages`)."""
        out = self.messages(msg_id, snap)
        return out[0] if out else None

    def messages(self, msg_id: int, snap: VehicleSnapshot | None = None) -> list:
        """Messages ``msg_id`` from a snapshot ([] if not available)."""
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return [self.heartbeat(snap)]
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return [self.autopilot_version()]
        if msg_id == codec.MAVLINK_MSG_ID_PROTOCOL_VERSION:
            return [codec.encode_protocol_version()]
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            return [self.sys_status(snap)]
        if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            return [self._home_position()] if self.home is not None else []
        if msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            return [self._mission_current(self._mission_seq)] if self._mission_seq is not None else []
        if msg_id == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            return [codec.encode_system_time(self.time_s, self.epoch_s)]
        if snap is None:
            return []
        t = snap.truth
        home_alt = self.home_alt_m if self.home_alt_m is not None else float(t.alt_m)
        if msg_id == M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
            return [codec.encode_named_value_float(t.time_s, n, v) for n, v in snap.named_values]
        builders = {
            M.MAVLINK_MSG_ID_ATTITUDE: lambda: codec.encode_attitude(t),
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: lambda: codec.encode_attitude_quaternion(t),
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: lambda: codec.encode_global_position_int(t, home_alt),
            M.MAVLINK_MSG_ID_GPS_RAW_INT: lambda: codec.encode_gps_raw_int(t),
            M.MAVLINK_MSG_ID_VFR_HUD: lambda: codec.encode_vfr_hud(t, snap.controls),
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: lambda: codec.encode_servo_output_raw(t, snap.controls),
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: lambda: codec.encode_extended_sys_state(snap.landed_state),
            M.MAVLINK_MSG_ID_ALTITUDE: lambda: codec.encode_altitude(t, home_alt, snap.imu),
            M.MAVLINK_MSG_ID_SCALED_PRESSURE: lambda: codec.encode_scaled_pressure(snap.imu) if snap.imu else None,
            M.MAVLINK_MSG_ID_HIGHRES_IMU: lambda: codec.encode_highres_imu(snap.imu) if snap.imu else None,
            M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT:
                lambda: codec.encode_nav_controller_output(snap.nav) if snap.nav else None,
        }
        build = builders.get(msg_id)
        msg = build() if build else None
        return [msg] if msg is not None else []

    def heartbeat(self, snap: VehicleSnapshot | None = None):
        """HEARTBEAT of a fixed-wing vehicle."""
        armed = bool(snap.armed) if snap is not None else False
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        status = M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY
        mode = self.custom_mode
        if snap is not None:
            if snap.system_status is not None:
                status = int(snap.system_status)
            if snap.custom_mode is not None:
                mode = int(snap.custom_mode)
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, self.autopilot, base, mode, status, 3)

    def sys_status(self, snap: VehicleSnapshot | None = None):
        """SYS_STATUS: sensors (:data:`SENSORS`), pre-arm check, battery,
        RC receiver, link drops."""
        present = SENSORS | M.MAV_SYS_STATUS_PREARM_CHECK
        health = 0
        if snap is not None:
            health |= SENSORS | (M.MAV_SYS_STATUS_PREARM_CHECK if snap.prearm_ok else 0)
        voltage = snap.battery_voltage_v if snap is not None else None
        if voltage is not None:
            present |= M.MAV_SYS_STATUS_SENSOR_BATTERY
            health |= M.MAV_SYS_STATUS_SENSOR_BATTERY
        if self._manual_time_s is not None:
            present |= M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
            if 0.0 <= self.time_s - self._manual_time_s <= RC_TIMEOUT_S:
                health |= M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        c = self.transport.counters
        total = c.received + c.dropped
        return codec.encode_sys_status(
            voltage,
            snap.battery_current_a if snap is not None and voltage is not None else None,
            snap.battery_remaining_pct if snap is not None and voltage is not None else None,
            drop_rate=c.dropped / total if total else 0.0,
            errors_comm=c.dropped,
            present=present, enabled=present, health=health,
        )

    def autopilot_version(self):
        """AUTOPILOT_VERSION: capabilities, hale_sitl's version, uid."""
        return M.MAVLink_autopilot_version_message(
            CAPABILITIES, _version_word(hale_sitl.__version__), 0, 0, 0,
            [0] * 8, [0] * 8, [0] * 8, 0, 0, self.uid, [0] * 18,
        )

    def _home_position(self):
        lat, lon, alt = self.home
        return codec.encode_home_position(lat, lon, alt, self.time_s)

    def _mission_current(self, seq: int):
        total = len(self.missions.get(M.MAV_MISSION_TYPE_MISSION, []))
        state = M.MISSION_STATE_NO_MISSION if total == 0 else M.MISSION_STATE_UNKNOWN
        return codec.encode_mission_current(seq, total, state)

    # --------------------------------------------------------- dispatch
    def _for_us(self, msg) -> bool:
        if msg.get_type() == "MANUAL_CONTROL":
            return msg.target in (0, self.transport.system_id)
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.transport.system_id) and tc in (0, self.transport.component_id)

    def handle(self, msg, time_s: float, peer=None) -> None:
        """Answer one received message (anything unknown is ignored).

        ``peer`` is the requester (default: the one the transport marked on
        the message, :func:`~hale_sitl.mavlink.transport.peer_of`; None:
        replies go to every peer).
        """
        self.time_s = time_s
        self._peer = peer if peer is not None else peer_of(msg)
        kind = msg.get_type()
        on = getattr(self, "_on_" + kind.lower(), None)
        if on is None or not self._for_us(msg):
            self.ignored += 1
            return
        self._handling = True
        try:
            on(msg)
        finally:
            self._peer = None
            self._handling = False

    def _hook(self, name: str):
        return getattr(self.handler, name, None) if self.handler is not None else None

    # parameters
    def _param_value(self, name: str):
        p = self.params.get(name)
        return M.MAVLink_param_value_message(
            name.encode("ascii"), float(p.value), p.mav_type, len(self.params), self.params.index_of(name)
        )

    def _on_param_request_list(self, msg) -> None:
        if not self.limits.allow_list(self._peer, "param", len(self.params), self._capacity()):
            return
        for name in self.params.names():
            self._reply(self._param_value(name))

    def _on_param_request_read(self, msg) -> None:
        if msg.param_index >= 0:
            p = self.params.by_index(msg.param_index)
            name = p.name if p is not None else None
        else:
            name = _name(msg.param_id)
        if name is not None and name in self.params:
            self._reply(self._param_value(name))

    def _on_param_set(self, msg) -> None:
        name = _name(msg.param_id)
        if name in self.params:
            if self.params.set(name, float(msg.param_value)):
                self._send(self._param_value(name))  # everyone learns the new value
            else:
                self._reply(self._param_value(name))  # the unchanged value, to the requester

    # missions
    def _mission_ack(self, msg, result: int, mission_type: int) -> None:
        self._reply(M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type))

    def _on_mission_request_list(self, msg) -> None:
        items = self.missions.get(msg.mission_type, [])
        self._reply(M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), len(items),
                                                    msg.mission_type))

    def _on_mission_request_int(self, msg) -> None:
        items = self.missions.get(msg.mission_type, [])
        if not 0 <= msg.seq < len(items):
            self._mission_ack(msg, M.MAV_MISSION_INVALID_SEQUENCE, msg.mission_type)
            return
        it = items[msg.seq]
        current = self._mission_seq if self._mission_seq is not None else 0
        self._reply(M.MAVLink_mission_item_int_message(
            msg.get_srcSystem(), msg.get_srcComponent(), msg.seq, it.frame, it.command,
            int(msg.seq == current and msg.mission_type == M.MAV_MISSION_TYPE_MISSION),
            it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, msg.mission_type))

    _on_mission_request = _on_mission_request_int

    def _mission_changed(self, mission_type: int, items: list) -> None:
        hook = self._hook("mission_changed")
        if hook is not None:
            hook(mission_type, items)

    def _on_mission_count(self, msg) -> None:
        if msg.count > MAX_MISSION_ITEMS:
            self._mission_ack(msg, M.MAV_MISSION_NO_SPACE, msg.mission_type)
            return
        if msg.count == 0:
            self.missions[msg.mission_type] = []
            self._upload = None
            self._mission_ack(msg, M.MAV_MISSION_ACCEPTED, msg.mission_type)
            self._mission_changed(msg.mission_type, [])
            return
        self._upload = {"type": msg.mission_type, "count": msg.count, "items": []}
        self._request_item(msg, 0)

    def _request_item(self, msg, seq: int) -> None:
        self._reply(M.MAVLink_mission_request_int_message(msg.get_srcSystem(), msg.get_srcComponent(), seq,
                                                          self._upload["type"]))

    @staticmethod
    def _as_item_int(msg):
        if msg.get_type() == "MISSION_ITEM_INT":
            return msg
        # MISSION_ITEM: float lat/lon [deg] -> degE7
        item = M.MAVLink_mission_item_int_message(
            msg.target_system, msg.target_component, msg.seq, msg.frame, msg.command, msg.current,
            msg.autocontinue, msg.param1, msg.param2, msg.param3, msg.param4,
            codec.deg_e7(msg.x), codec.deg_e7(msg.y), msg.z, msg.mission_type)
        item._header = msg._header  # keep the sender's ids
        return item

    def _on_mission_item_int(self, msg) -> None:
        if msg.current in (2, 3):  # guided target / change altitude: not a mission item
            hook = self._hook("guided_item")
            result = M.MAV_MISSION_UNSUPPORTED if hook is None else int(hook(self._as_item_int(msg), msg.current))
            self._mission_ack(msg, result, msg.mission_type)
            return
        up = self._upload
        if up is None or msg.mission_type != up["type"]:
            self.ignored += 1
            return
        expected = len(up["items"])
        if msg.seq != expected:
            self._request_item(msg, expected)
            return
        up["items"].append(self._as_item_int(msg))
        if len(up["items"]) == up["count"]:
            self.missions[up["type"]] = up["items"]
            self._upload = None
            self._mission_ack(msg, M.MAV_MISSION_ACCEPTED, up["type"])
            self._mission_changed(up["type"], up["items"])
        else:
            self._request_item(msg, expected + 1)

    _on_mission_item = _on_mission_item_int

    def _on_mission_clear_all(self, msg) -> None:
        types = MISSION_TYPES if msg.mission_type == M.MAV_MISSION_TYPE_ALL else (msg.mission_type,)
        for t in types:
            self.missions[t] = []
        self._upload = None
        self._mission_ack(msg, M.MAV_MISSION_ACCEPTED, msg.mission_type)
        for t in types:
            self._mission_changed(t, [])

    def _set_current(self, seq: int) -> bool | None:
        """The handler's answer (None: no handler); MISSION_CURRENT to all
        when accepted."""
        hook = self._hook("set_current")
        if hook is None:
            return None
        ok = bool(hook(seq))
        if ok:
            self.mission_current_changed(seq)
        return ok

    def _on_mission_set_current(self, msg) -> None:
        ok = self._set_current(int(msg.seq))
        if ok is None:
            self.ignored += 1
        elif not ok and self._mission_seq is not None:
            self._reply(self._mission_current(self._mission_seq))  # unchanged

    # modes, manual input
    def _set_mode(self, base_mode: int, custom_mode: int) -> int | None:
        hook = self._hook("set_mode")
        if hook is None:
            return None
        if hook(int(base_mode), int(custom_mode)):
            self.custom_mode = int(custom_mode)
            return M.MAV_RESULT_ACCEPTED
        return M.MAV_RESULT_DENIED

    def _on_set_mode(self, msg) -> None:
        result = self._set_mode(msg.base_mode, msg.custom_mode)
        self._ack(msg, M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_UNSUPPORTED if result is None else result)

    def _on_manual_control(self, msg) -> None:
        self._manual_time_s = self.time_s
        hook = self._hook("manual")
        if hook is not None:
            hook(msg)

    _on_rc_channels_override = _on_manual_control

    # commands
    def _ack(self, msg, command: int, result: int) -> None:
        self._reply(M.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                  msg.get_srcComponent()))

    def _answer(self, msg, command: int, replies: list, broadcast: bool = False) -> None:
        """ACCEPTED + the replies, or DENIED if there are none."""
        self._ack(msg, command, M.MAV_RESULT_ACCEPTED if replies else M.MAV_RESULT_DENIED)
        for r in replies:
            self._send(r) if broadcast else self._reply(r)

    def _command(self, msg, command: int, params: tuple) -> None:
        p = params
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            msg_id = _int_param(p[0])
            snap = self._take_snapshot()
            replies = self.messages(msg_id, snap) if msg_id >= 0 else []
            self._answer(msg, command, replies, broadcast=_int_param(p[6]) == 2)
        elif command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._answer(msg, command, [self.autopilot_version()])
        elif command == M.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            self._answer(msg, command, [codec.encode_protocol_version()])
        elif command == M.MAV_CMD_GET_HOME_POSITION:
            self._take_snapshot()
            self._answer(msg, command, [self._home_position()] if self.home is not None else [])
        elif command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval = _int_param(p[0]), p[1] if np.isfinite(p[1]) else -2
            if _int_param(p[6]) == 2:  # response target: broadcast -> every schedule
                result = self.set_message_interval(msg_id, interval)
                for peer in list(self.peer_streams):
                    self.set_message_interval(msg_id, interval, peer)
            else:
                result = self.set_message_interval(msg_id, interval, self._peer)
            self._ack(msg, command, result)
        elif command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = _int_param(p[0])
            streams = self.streams_for(self._peer)
            if msg_id not in streams:
                self._ack(msg, command, M.MAV_RESULT_DENIED)
                return
            self._ack(msg, command, M.MAV_RESULT_ACCEPTED)
            interval = streams.interval_us(msg_id)
            self._reply(M.MAVLink_message_interval_message(msg_id, -1 if interval is None else interval))
        elif command == M.MAV_CMD_DO_SET_HOME:
            self._ack(msg, command, self._do_set_home(msg, p))
        else:
            result = None
            if command == M.MAV_CMD_DO_SET_MODE and np.isfinite(p[0]) and np.isfinite(p[1]):
                result = self._set_mode(int(p[0]), int(p[1]))
            elif command == M.MAV_CMD_DO_SET_MISSION_CURRENT and np.isfinite(p[0]):
                ok = self._set_current(int(p[0]))
                result = None if ok is None else (M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED)
            if result is None:
                hook = self._hook("command")
                if hook is not None:
                    result = hook(command, p, msg)
            self._ack(msg, command, M.MAV_RESULT_UNSUPPORTED if result is None else int(result))

    def _do_set_home(self, msg, p: tuple) -> int:
        """MAV_CMD_DO_SET_HOME: param1 = 1 current position, else params 5-7
        (COMMAND_INT: x, y degE7 and z; z relative to home in a
        GLOBAL_RELATIVE_ALT frame)."""
        if p[0] == 1:
            snap = self._take_snapshot()
            if snap is None:
                return M.MAV_RESULT_FAILED
            t = snap.truth
            lat, lon, alt = float(t.lat_deg), float(t.lon_deg), float(t.alt_m)
        else:
            lat, lon, alt = p[4], p[5], p[6]
            if getattr(msg, "frame", None) in GLOBAL_RELATIVE_FRAMES:
                if self.home is None:
                    return M.MAV_RESULT_DENIED
                alt = alt + self.home[2]
        if not _valid_position(lat, lon, alt):
            return M.MAV_RESULT_DENIED
        self.set_home(lat, lon, alt)
        return M.MAV_RESULT_ACCEPTED

    def _on_command_long(self, msg) -> None:
        msg.frame = None
        self._command(msg, msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                         msg.param5, msg.param6, msg.param7))

    def _on_command_int(self, msg) -> None:
        self._command(msg, msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                         msg.x * 1e-7, msg.y * 1e-7, msg.z))

    def _on_request_data_stream(self, msg) -> None:
        if msg.req_stream_id == M.MAV_DATA_STREAM_ALL:
            ids = tuple(dict.fromkeys(i for group in DATA_STREAM_GROUPS.values() for i in group))
        else:
            ids = DATA_STREAM_GROUPS.get(msg.req_stream_id)
        if ids is None:
            self.ignored += 1
            return
        streams = self._own_streams(self._peer)
        for msg_id in ids:
            if not msg.start_stop:
                streams.set_interval(msg_id, -1)
            elif msg.req_message_rate > 0:
                streams.set_interval(msg_id, 1e6 / msg.req_message_rate)
            else:
                streams.set_interval(msg_id, 0)

    # time
    def _on_timesync(self, msg) -> None:
        if msg.tc1 == 0:
            self._reply(M.MAVLink_timesync_message(int(round(self.time_s * 1e9)), msg.ts1))

    def _on_ping(self, msg) -> None:
        """A request (target 0/0) is answered to the sender with its
        time_usec and seq; a response addressed to us is not for us to
        answer."""
        if msg.target_system == 0 and msg.target_component == 0:
            self._reply(M.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    # signing
    def _on_setup_signing(self, msg) -> None:
        """SETUP_SIGNING: unsigned only while no key is set (the transport
        refuses it unsigned once one is); an all-zero key removes signing."""
        key = bytes(msg.secret_key)
        if self.transport.signing is None and not any(key):
            self.ignored += 1
            return
        self.transport.set_signing_key(key if any(key) else None, int(msg.initial_timestamp) or None)
        self.statustext("MAVLink 2 signing " + ("key set" if any(key) else "removed"),
                        M.MAV_SEVERITY_NOTICE if any(key) else M.MAV_SEVERITY_WARNING)

    def link_counters(self, prefix: str = "gcs") -> dict:
        """The GCS link's counters for a run summary: packets, drops, signing
        refusals, reply limits, tlog drops (keys ``<prefix>_...``)."""
        t = self.transport
        c = t.counters
        out = {"received": c.received, "sent": c.sent, "dropped": c.dropped, "send_errors": c.send_errors,
               "scan_limited": c.scan_limited, "ignored": self.ignored, "signing": t.signing is not None,
               "replies_limited": self.limits.counters.replies_dropped,
               "requests_limited": self.limits.counters.requests_dropped}
        if t.signing is not None:
            sc = t.signing.counters
            out.update(signed_accepted=sc.accepted_signed, unsigned_accepted=sc.accepted_unsigned,
                       refused_unsigned=sc.refused_unsigned, refused_bad_signature=sc.refused_bad_signature,
                       refused_replay=sc.refused_replay)
        if t.tlog is not None:
            out["tlog_dropped"] = getattr(t.tlog, "dropped", 0)
        return {f"{prefix}_{k}": v for k, v in out.items()}

    def _on_heartbeat(self, msg) -> None:
        """Ground-station heartbeats need no answer."""
