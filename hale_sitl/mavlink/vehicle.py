"""Vehicle services on the GCS link, written once and shared.

Used by the plant when it runs without an autopilot and by the bundled
autopilot.  Given a transport (``udpin:`` serves several ground stations),
a :class:`ParameterStore` and a callable returning the latest
:class:`VehicleSnapshot`, :meth:`VehicleServices.update` at simulation time
``time_s`` answers what has arrived and sends what is due:

* ``HEARTBEAT`` 1 Hz (MAV_TYPE_FIXED_WING, autopilot type configurable);
* streams SYS_STATUS, ATTITUDE, ATTITUDE_QUATERNION, GLOBAL_POSITION_INT,
  GPS_RAW_INT, VFR_HUD, SERVO_OUTPUT_RAW at :data:`DEFAULT_RATES_HZ`,
  changed by MAV_CMD_SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM;
* parameter protocol, mission protocol (any mission is stored and can be
  downloaded again; empty by default), COMMAND_LONG/COMMAND_INT with
  COMMAND_ACK, TIMESYNC (tc1 = simulation time [ns]).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

import hale_sitl
from hale_sitl.sensors.samples import StateTruth

from . import codec
from .params import ParameterStore
from .streams import StreamScheduler

M = mavlink
DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 2.0,
}
"""Default stream rates [Hz]."""

DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT),
    M.MAV_DATA_STREAM_RC_CHANNELS: (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
}
"""REQUEST_DATA_STREAM groups (as ArduPilot groups them); ALL = every stream."""

CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
)

MAX_MISSION_ITEMS = 1000


@dataclass(frozen=True)
class VehicleSnapshot:
    """What the vehicle shows a ground station at one instant (SI).

    Attributes
    ----------
    truth : StateTruth
        Rigid-body state.
    controls : numpy.ndarray
        Normalised actuator outputs per :mod:`hale_sitl.mavlink.channels`.
    battery_voltage_v : float
        [V].
    battery_current_a : float or None
        [A], None if unknown.
    battery_remaining_pct : float or None
        [%], None if unknown.
    armed : bool
        Shown in HEARTBEAT base_mode / system_status.
    """

    truth: StateTruth
    controls: np.ndarray = field(default_factory=lambda: np.zeros(16))
    battery_voltage_v: float = 0.0
    battery_current_a: float | None = None
    battery_remaining_pct: float | None = None
    armed: bool = True


def _version_word(version: str) -> int:
    parts = [int(p) for p in (version.split(".") + ["0", "0"])[:3] if p.isdigit()]
    while len(parts) < 3:
        parts.append(0)
    return (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL


def _int_param(value: float) -> int:
    """COMMAND_LONG float parameter holding an id; -1 if not a finite number."""
    return int(value) if np.isfinite(value) else -1


def _name(value) -> str:
    if isinstance(value, (bytes, bytearray)):
        value = value.decode("ascii", "replace")
    return value.split("\x00", 1)[0]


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
        HEARTBEAT ``custom_mode``.
    home_alt_m : float or None
        Home altitude MSL [m] for GLOBAL_POSITION_INT.relative_alt; None:
        the altitude of the first snapshot.
    """

    def __init__(self, transport, params: ParameterStore, snapshot: Callable[[], VehicleSnapshot | None], *,
                 autopilot: int = M.MAV_AUTOPILOT_GENERIC, custom_mode: int = 0,
                 home_alt_m: float | None = None, rates_hz: dict[int, float] | None = None) -> None:
        self.transport = transport
        self.params = params
        self.snapshot = snapshot
        self.autopilot = autopilot
        self.custom_mode = custom_mode
        self.home_alt_m = home_alt_m
        self.streams = StreamScheduler(dict(rates_hz or DEFAULT_RATES_HZ))
        self.missions: dict[int, list] = {}
        """Stored missions by MAV_MISSION_TYPE (MISSION_ITEM_INT messages)."""
        self._upload: dict | None = None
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
        """
        self.time_s = time_s
        msgs = self.transport.recv(timeout_s, time_s=time_s)
        for msg in msgs:
            self.handle(msg, time_s)
        self.send_due(time_s)
        return len(msgs)

    def send_due(self, time_s: float) -> None:
        """Send the HEARTBEAT and stream messages due at ``time_s`` [s]."""
        self.time_s = time_s
        due = self.streams.due(time_s)
        if not due:
            return
        snap = self.snapshot()
        for msg_id in due:
            msg = self.build(msg_id, snap)
            if msg is not None:
                self._send(msg)

    def _send(self, msg) -> None:
        self.transport.send(msg, time_s=self.time_s)

    # --------------------------------------------------------- messages
    def build(self, msg_id: int, snap: VehicleSnapshot | None = None):
        """Build message ``msg_id`` from a snapshot; None if not available."""
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat(snap)
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self.autopilot_version()
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            c = self.transport.counters
            total = c.received + c.dropped
            return codec.encode_sys_status(
                snap.battery_voltage_v if snap else 0.0,
                snap.battery_current_a if snap else None,
                snap.battery_remaining_pct if snap else None,
                drop_rate=c.dropped / total if total else 0.0,
                errors_comm=c.dropped,
            )
        if snap is None:
            return None
        t = snap.truth
        if self.home_alt_m is None:
            self.home_alt_m = float(t.alt_m)
        builders = {
            M.MAVLINK_MSG_ID_ATTITUDE: lambda: codec.encode_attitude(t),
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: lambda: codec.encode_attitude_quaternion(t),
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: lambda: codec.encode_global_position_int(t, self.home_alt_m),
            M.MAVLINK_MSG_ID_GPS_RAW_INT: lambda: codec.encode_gps_raw_int(t),
            M.MAVLINK_MSG_ID_VFR_HUD: lambda: codec.encode_vfr_hud(t, snap.controls),
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: lambda: codec.encode_servo_output_raw(t, snap.controls),
        }
        build = builders.get(msg_id)
        return build() if build else None

    def heartbeat(self, snap: VehicleSnapshot | None = None):
        """HEARTBEAT of a fixed-wing vehicle."""
        armed = bool(snap.armed) if snap is not None else False
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        status = M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, self.autopilot, base, self.custom_mode, status, 3)

    def autopilot_version(self):
        """AUTOPILOT_VERSION: capabilities and hale_sitl's version."""
        return M.MAVLink_autopilot_version_message(
            CAPABILITIES, _version_word(hale_sitl.__version__), 0, 0, 0,
            [0] * 8, [0] * 8, [0] * 8, 0, 0, 0, [0] * 18,
        )

    # --------------------------------------------------------- dispatch
    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.transport.system_id) and tc in (0, self.transport.component_id)

    def handle(self, msg, time_s: float) -> None:
        """Answer one received message (anything unknown is ignored)."""
        self.time_s = time_s
        kind = msg.get_type()
        handler = getattr(self, "_on_" + kind.lower(), None)
        if handler is None or not self._for_us(msg):
            self.ignored += 1
            return
        handler(msg)

    # parameters
    def _param_value(self, name: str):
        p = self.params.get(name)
        return M.MAVLink_param_value_message(
            name.encode("ascii"), float(p.value), p.mav_type, len(self.params), self.params.index_of(name)
        )

    def _on_param_request_list(self, msg) -> None:
        for name in self.params.names():
            self._send(self._param_value(name))

    def _on_param_request_read(self, msg) -> None:
        if msg.param_index >= 0:
            p = self.params.by_index(msg.param_index)
            name = p.name if p is not None else None
        else:
            name = _name(msg.param_id)
        if name is not None and name in self.params:
            self._send(self._param_value(name))

    def _on_param_set(self, msg) -> None:
        name = _name(msg.param_id)
        if name in self.params:
            self.params.set(name, float(msg.param_value))
            self._send(self._param_value(name))

    # missions
    def _mission_ack(self, msg, result: int, mission_type: int) -> None:
        self._send(M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type))

    def _on_mission_request_list(self, msg) -> None:
        items = self.missions.get(msg.mission_type, [])
        self._send(M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), len(items), msg.mission_type))

    def _on_mission_request_int(self, msg) -> None:
        items = self.missions.get(msg.mission_type, [])
        if not 0 <= msg.seq < len(items):
            self._mission_ack(msg, M.MAV_MISSION_INVALID_SEQUENCE, msg.mission_type)
            return
        it = items[msg.seq]
        self._send(M.MAVLink_mission_item_int_message(
            msg.get_srcSystem(), msg.get_srcComponent(), msg.seq, it.frame, it.command, int(msg.seq == 0),
            it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, msg.mission_type))

    _on_mission_request = _on_mission_request_int

    def _on_mission_count(self, msg) -> None:
        if msg.count > MAX_MISSION_ITEMS:
            self._mission_ack(msg, M.MAV_MISSION_NO_SPACE, msg.mission_type)
            return
        if msg.count == 0:
            self.missions[msg.mission_type] = []
            self._upload = None
            self._mission_ack(msg, M.MAV_MISSION_ACCEPTED, msg.mission_type)
            return
        self._upload = {"type": msg.mission_type, "count": msg.count, "items": []}
        self._request_item(msg, 0)

    def _request_item(self, msg, seq: int) -> None:
        self._send(M.MAVLink_mission_request_int_message(msg.get_srcSystem(), msg.get_srcComponent(), seq, self._upload["type"]))

    def _on_mission_item_int(self, msg) -> None:
        up = self._upload
        if up is None or msg.mission_type != up["type"]:
            self.ignored += 1
            return
        expected = len(up["items"])
        if msg.seq != expected:
            self._request_item(msg, expected)
            return
        if msg.get_type() == "MISSION_ITEM":  # float lat/lon [deg] -> degE7
            msg = M.MAVLink_mission_item_int_message(
                msg.target_system, msg.target_component, msg.seq, msg.frame, msg.command, msg.current,
                msg.autocontinue, msg.param1, msg.param2, msg.param3, msg.param4,
                codec.deg_e7(msg.x), codec.deg_e7(msg.y), msg.z, msg.mission_type)
        up["items"].append(msg)
        if len(up["items"]) == up["count"]:
            self.missions[up["type"]] = up["items"]
            self._upload = None
            self._mission_ack(msg, M.MAV_MISSION_ACCEPTED, up["type"])
        else:
            self._request_item(msg, expected + 1)

    _on_mission_item = _on_mission_item_int

    def _on_mission_clear_all(self, msg) -> None:
        if msg.mission_type == M.MAV_MISSION_TYPE_ALL:
            self.missions.clear()
        else:
            self.missions.pop(msg.mission_type, None)
        self._mission_ack(msg, M.MAV_MISSION_ACCEPTED, msg.mission_type)

    # commands
    def _ack(self, msg, command: int, result: int) -> None:
        self._send(M.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def set_message_interval(self, msg_id: int, interval_us: float) -> int:
        """Apply MAV_CMD_SET_MESSAGE_INTERVAL semantics; returns MAV_RESULT."""
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return M.MAV_RESULT_DENIED
        return M.MAV_RESULT_ACCEPTED if self.streams.set_interval(msg_id, interval_us) else M.MAV_RESULT_DENIED

    def _command(self, msg, command: int, p1: float, p2: float) -> None:
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            reply = self.build(_int_param(p1), self.snapshot())
            self._ack(msg, command, M.MAV_RESULT_ACCEPTED if reply is not None else M.MAV_RESULT_DENIED)
            if reply is not None:
                self._send(reply)
        elif command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(msg, command, M.MAV_RESULT_ACCEPTED)
            self._send(self.autopilot_version())
        elif command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(msg, command, self.set_message_interval(_int_param(p1), p2 if np.isfinite(p2) else -2))
        elif command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = _int_param(p1)
            if msg_id not in self.streams:
                self._ack(msg, command, M.MAV_RESULT_DENIED)
                return
            self._ack(msg, command, M.MAV_RESULT_ACCEPTED)
            interval = self.streams.interval_us(msg_id)
            self._send(M.MAVLink_message_interval_message(msg_id, -1 if interval is None else interval))
        else:
            self._ack(msg, command, M.MAV_RESULT_UNSUPPORTED)

    def _on_command_long(self, msg) -> None:
        self._command(msg, msg.command, msg.param1, msg.param2)

    def _on_command_int(self, msg) -> None:
        self._command(msg, msg.command, msg.param1, msg.param2)

    def _on_request_data_stream(self, msg) -> None:
        ids = DATA_STREAM_GROUPS.get(msg.req_stream_id)
        if msg.req_stream_id == M.MAV_DATA_STREAM_ALL:
            ids = tuple(i for i in self.streams.message_ids() if i != M.MAVLINK_MSG_ID_HEARTBEAT)
        if ids is None:
            self.ignored += 1
            return
        for msg_id in ids:
            if not msg.start_stop:
                self.streams.set_interval(msg_id, -1)
            elif msg.req_message_rate > 0:
                self.streams.set_interval(msg_id, 1e6 / msg.req_message_rate)
            else:
                self.streams.set_interval(msg_id, 0)

    # time
    def _on_timesync(self, msg) -> None:
        if msg.tc1 == 0:
            self._send(M.MAVLink_timesync_message(int(round(self.time_s * 1e9)), msg.ts1))

    def _on_heartbeat(self, msg) -> None:
        """Ground-station heartbeats need no answer."""
