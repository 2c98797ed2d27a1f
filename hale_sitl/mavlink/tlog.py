"""``.tlog`` writer in pymavlink's format: for every packet, an 8-byte
big-endian timestamp [us] followed by the raw packet bytes.

Readable by ``mavlogdump.py`` and ``mavutil.mavlink_connection(path)``.  The
timestamp is simulation time plus an optional epoch offset, so a
deterministic run writes a deterministic log.

Floods are counted, not stored: at most :data:`MAX_RECEIVED_PER_S` received
packets per second of simulation time are recorded (:meth:`TlogWriter.write_received`);
the rest only count in ``TlogWriter.dropped``.  What a link refuses (bad
CRC, garbage, refused by signing) never reaches the tlog; what we send is
always recorded (its rate is ours).
"""

from __future__ import annotations

import math
import struct

BUFFER_BYTES = 1 << 16
"""Bytes held in memory before a write to disk (about 0.2 s of a HIL link at 250 Hz): one system
call per buffer instead of a small write per packet.  :meth:`TlogWriter.flush` and ``close`` write
what is held; a hard kill loses at most this much of the end of the log."""
_STAMP = struct.Struct(">Q")
MAX_RECEIVED_PER_S = 2500
"""Received packets recorded per second of simulation time: 2.5 times the
busiest legitimate link (the autopilot's HIL link at --state-rate 250:
HIL_SENSOR, HIL_STATE_QUATERNION, ELASTIC and WINGSENS at 250 Hz, HIL_GPS,
HEARTBEAT: about 1,010; the plant's HIL link about 260; a ground station a
few dozen)."""


class TlogWriter:
    """Append packets to a ``.tlog`` file.

    Parameters
    ----------
    path : str or os.PathLike
        File to create (truncated).
    epoch_s : float
        Added to the simulation time [s] before writing (0: log time = sim
        time).  Callers should pass the run's wall-clock start (UNIX time
        [s], taken once) so that tools that expect dates show the real day;
        the same value goes to ``VehicleServices(epoch_s=...)`` for
        SYSTEM_TIME.
    """

    def __init__(self, path, epoch_s: float = 0.0, max_received_per_s: int = MAX_RECEIVED_PER_S) -> None:
        self._file = open(path, "wb", buffering=BUFFER_BYTES)
        self.epoch_s = float(epoch_s)
        self.packets = 0
        self.max_received_per_s = int(max_received_per_s)
        self.dropped = 0
        """Received packets not recorded (over the budget of their second)."""
        self._second: int | None = None
        self._in_second = 0

    def write_received(self, time_s: float, packet: bytes) -> bool:
        """Record a received packet unless this simulated second already has
        ``max_received_per_s`` of them; True if recorded."""
        second = math.floor(time_s) if math.isfinite(time_s) else 0
        if second != self._second:
            self._second, self._in_second = second, 0
        if self._in_second >= self.max_received_per_s:
            self.dropped += 1
            return False
        self._in_second += 1
        self.write(time_s, packet)
        return True

    def write_received_many(self, time_s: float, packets) -> int:
        """:meth:`write_received` of each of ``packets`` in turn (one datagram's frames, one
        stamp), in one write; the number recorded."""
        second = math.floor(time_s) if math.isfinite(time_s) else 0
        if second != self._second:
            self._second, self._in_second = second, 0
        room = self.max_received_per_s - self._in_second
        n = len(packets)
        take = n if n <= room else max(room, 0)
        self.dropped += n - take
        if take:
            self._in_second += take
            self.write_many(time_s, packets[:take] if take < n else packets)
        return take

    def write(self, time_s: float, packet: bytes) -> None:
        """Record one raw packet stamped at simulation time ``time_s`` [s]."""
        usec = max(0, int(round((time_s + self.epoch_s) * 1e6)))
        self._file.write(_STAMP.pack(usec) + packet)
        self.packets += 1

    def write_many(self, time_s: float, packets) -> None:
        """Record several raw packets, all stamped at ``time_s`` [s] (what :meth:`write` of each
        writes), in one write."""
        stamp = _STAMP.pack(max(0, int(round((time_s + self.epoch_s) * 1e6))))
        self._file.write(stamp + stamp.join(packets))
        self.packets += len(packets)

    def flush(self) -> None:
        if not self._file.closed:
            self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
