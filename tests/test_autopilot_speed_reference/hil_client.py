"""The autopilot's end of the HIL link, as a PX4 build in HIL/SITL mode.

Connects to the plant's URL (the plant serves ``udpin:``/``tcpin:``; we are
``udpout:`` / ``tcp:``), sends HEARTBEAT (1 Hz of simulation time), asks
the plant for HIL_STATE_QUATERNION and the ELASTIC message at the rates the
feedback needs (MAV_CMD_SET_MESSAGE_INTERVAL, re-sent until acknowledged),
and collects each period's messages.  The plant sends HIL_SENSOR last in a
period, so a HIL_SENSOR completes a :class:`Frame`; the autopilot answers it
with HIL_ACTUATOR_CONTROLS stamped with the same ``time_usec`` (lockstep
flag set).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as M

from hale_sitl.mavlink import channels, codec, elastic, fastcodec, wingsens
from hale_sitl.mavlink.streams import StreamScheduler
from hale_sitl.mavlink.transport import open_link

ELASTIC_MSG_ID = M.MAVLINK_MSG_ID_DEBUG_FLOAT_ARRAY
REQUEST_RETRY_S = 0.5


@dataclass
class Frame:
    """One sensor period as received (SI records of hale_sitl.records)."""

    time_usec: int
    imu: object
    state: object | None
    """Ground truth (HIL_STATE_QUATERNION) with the same time, if requested."""
    elastic: object | None
    gps: object | None
    state_age_s: float = 0.0
    elastic_age_s: float = 0.0
    wing: object | None = None
    """Wing sensor readings (WINGSENS) of the same period, None if none came."""
    wing_layout: int = -1
    """Layout id the plant sent with them (CRC-24 of the channel names)."""


class HilClient:
    """Autopilot end of the HIL link.

    Parameters
    ----------
    url : str
        ``udpout:HOST:PORT`` for a plant on ``udpin:``; ``tcp:HOST:PORT``
        for a plant on ``tcpin:``.
    state_rate_hz, elastic_rate_hz : float or None
        Rates to ask of HIL_STATE_QUATERNION and ELASTIC (None: don't ask).
    """

    def __init__(self, url: str, *, tlog=None, system_id: int = 1, component_id: int = 1,
                 state_rate_hz: float | None = None, elastic_rate_hz: float | None = None) -> None:
        self.transport = open_link(url, system_id=system_id, component_id=component_id, tlog=tlog)
        self._heartbeat = StreamScheduler({M.MAVLINK_MSG_ID_HEARTBEAT: 1.0})
        self.requests = {}
        if state_rate_hz:
            self.requests[M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION] = 1e6 / state_rate_hz
        if elastic_rate_hz:
            self.requests[ELASTIC_MSG_ID] = 1e6 / elastic_rate_hz
        self._acked: set[int] = set()
        self.request_results: dict[int, int] = {}
        """MAV_RESULT of each rate request, by message id."""
        self._last_request_wall = -1e9
        self._decoder = elastic.ElasticDecoder()
        self.state = self.elastic = self.gps = None
        self._wing = None  # (time_usec, layout, readings) of the newest WINGSENS
        self.malformed = 0
        """Messages dropped as malformed (e.g. a WINGSENS with an impossible channel count)."""
        self._gps_fresh = None
        self.frames = 0
        self.plant_heartbeats = 0
        self.last_frame_wall: float | None = None
        self.time_s = 0.0
        self.base_mode = 0
        self.custom_mode = 0

    @property
    def counters(self):
        return self.transport.counters

    def _send(self, msg) -> None:
        self.transport.send(msg, time_s=self.time_s)

    def heartbeat(self, *, armed: bool, critical: bool = False) -> None:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_HIL_ENABLED
        if armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        status = M.MAV_STATE_CRITICAL if critical else (M.MAV_STATE_ACTIVE if armed else M.MAV_STATE_STANDBY)
        self._send(M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_GENERIC, base,
                                               self.custom_mode, status, 3))

    def forget_acks(self) -> None:
        """Ask again for every rate in :attr:`requests` (after adding some)."""
        self._acked = {i for i in self._acked if i in self.requests and self.request_results.get(i) == 0}

    def _request_rates(self) -> None:
        now = time.monotonic()
        if now - self._last_request_wall < REQUEST_RETRY_S:
            return
        self._last_request_wall = now
        for msg_id, interval_us in self.requests.items():
            if msg_id not in self._acked:
                self._send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                                                          interval_us, 0, 0, 0, 0, 0))

    def poll(self, timeout_s: float, *, armed: bool = True, critical: bool = False) -> list[Frame]:
        """Receive for up to ``timeout_s`` [s]; return the frames completed (oldest first)."""
        if len(self._acked) < len(self.requests):
            self._request_rates()
        frames = []
        for msg in self.transport.recv(timeout_s, time_s=self.time_s):
            kind = msg.get_type()
            if kind == "HIL_STATE_QUATERNION":
                self.state = codec.decode_hil_state_quaternion(msg)
            elif kind == "DEBUG_FLOAT_ARRAY":
                if wingsens.is_wingsens(msg):
                    try:
                        _t, lay, values = wingsens.decode_wingsens(msg)
                    except ValueError:
                        self.malformed += 1
                        continue
                    self._wing = (msg.time_usec, lay, values)
                    continue
                sample = self._decoder.feed(msg)
                if sample is not None:
                    self.elastic = sample
            elif kind == "HIL_GPS":
                self.gps = self._gps_fresh = codec.decode_hil_gps(msg)
            elif kind == "HIL_SENSOR":
                imu = codec.decode_hil_sensor(msg)
                self.time_s = msg.time_usec * 1e-6
                if self._heartbeat.due(self.time_s):
                    self.heartbeat(armed=armed, critical=critical)
                w = self._wing
                fresh = w is not None and w[0] == msg.time_usec
                frames.append(Frame(msg.time_usec, imu, self.state, self.elastic, self._gps_fresh,
                                    self.time_s - self.state.time_s if self.state is not None else 0.0,
                                    self.time_s - self.elastic.time_s if self.elastic is not None else 0.0,
                                    w[2] if fresh else None, w[1] if fresh else -1))
                self._gps_fresh = None
                self.frames += 1
                self.last_frame_wall = time.monotonic()
            elif kind == "COMMAND_ACK":
                if msg.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
                    # the ack does not say which message; the plant answers in order
                    pending = [i for i in self.requests if i not in self._acked]
                    if pending:
                        self._acked.add(pending[0])
                        self.request_results[pending[0]] = msg.result
            elif kind == "HEARTBEAT":
                self.plant_heartbeats += 1
        return frames

    def send_controls(self, time_usec: int, controls, *, armed: bool = True) -> None:
        """HIL_ACTUATOR_CONTROLS answering the HIL_SENSOR of ``time_usec`` (lockstep flag)."""
        mode = M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        # the precompiled framing of hale_sitl.mavlink.fastcodec: pymavlink's bytes, faster
        self._send(fastcodec.fast(channels.encode_hil_actuator_controls(time_usec * 1e-6, controls, lockstep=True,
                                                                        mode=mode)))

    def close(self) -> None:
        self.transport.close()
