"""Split raw bytes into MAVLink frames, dropping and counting bad ones.

pymavlink's stream parser carries state from one datagram to the next, so a
truncated datagram can swallow the start of the following one.  Here each
UDP datagram is framed on its own (``stream=False``) and TCP keeps its
partial frame (``stream=True``).  Every frame is checked before decoding:
unknown message id, CRC (with the message's CRC_EXTRA) and then pymavlink's
own decode; nothing raises out of :meth:`FrameParser.feed`, and its cost per
datagram is bounded (start bytes found with ``bytes.find``, at most
:data:`MAX_BAD_CANDIDATES` (a stream chunk) or
:data:`MAX_BAD_CANDIDATES_DATAGRAM` (a datagram) rejected start bytes and
:data:`MAX_FRAMES_PER_DATAGRAM` frames per datagram).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from . import fastcodec
from .fastcodec import decode_frame

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
HEADER_V1 = 6
HEADER_V2 = 10
SIGNATURE_LEN = 13
MAX_STREAM_BUFFER = 4096
MAX_BAD_CANDIDATES = 32
"""Rejected start bytes (bad CRC, truncated, malformed, unknown id) after
which the rest of a stream chunk is dropped: bounds the cost of a chunk full
of 0xFE / 0xFD to a few dozen frame checks.  A TCP stream resynchronises
after a break, so it may meet several bad candidates in a row."""
MAX_BAD_CANDIDATES_DATAGRAM = 8
"""The same for one UDP datagram.  A MAVLink sender fills a datagram with
whole frames back to back (UDP's checksum drops corrupted ones), so a
datagram whose first eight start bytes lead nowhere is garbage; each
rejected candidate costs ~3 us of Python, and a flood of start-byte salad at
32 candidates a datagram cost the plant ~30 us per datagram (issue 12's
soak), at 8 about 9 us."""
MAX_FRAMES_PER_DATAGRAM = 64
"""Good frames taken from one datagram (UDP); the rest is dropped."""
_B_V1, _B_V2 = bytes([0xFE]), bytes([0xFD])
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED


@dataclass
class LinkCounters:
    """Packet counters of one link (monotonic)."""

    received: int = 0
    """Valid messages decoded."""
    sent: int = 0
    """Messages sent (counted once per message, not per peer)."""
    dropped_bad_crc: int = 0
    dropped_malformed: int = 0
    """Garbage bytes (counted per run), truncated frames, undecodable ones."""
    dropped_unknown: int = 0
    """Well-formed frames whose message id is not in the common dialect."""
    send_errors: int = 0
    scan_limited: int = 0
    """Datagrams / stream chunks cut short at :data:`MAX_BAD_CANDIDATES(_DATAGRAM)` or
    :data:`MAX_FRAMES_PER_DATAGRAM` (their rest also counts once in
    ``dropped_malformed``)."""

    @property
    def dropped(self) -> int:
        return self.dropped_bad_crc + self.dropped_malformed + self.dropped_unknown


class FrameParser:
    """Frame and decode MAVLink 1/2 packets.

    Parameters
    ----------
    counters : LinkCounters
        Updated in place.
    light : bool
        Decode the frames of every HIL period (:data:`~hale_sitl.mavlink.fastcodec.HOT_MESSAGES`)
        into :class:`~hale_sitl.mavlink.fastcodec.LightMessage` records (the field values
        pymavlink's decode gives, ``get_type``, ``get_srcSystem`` ...; no pymavlink message
        object); every other frame is a pymavlink message as without.  For links whose users
        read fields only (the HIL link's two ends); off by default.

    A datagram is first walked frame by frame while it holds well-formed MAVLink 2 frames back
    to back (what a MAVLink sender writes, one frame or a period's several): each frame's length
    from its header, its CRC checked, decoded; at the first byte that is not such a frame the
    general scan below takes over from there, so what is counted and dropped is the same.
    """

    def __init__(self, counters: LinkCounters, light: bool = False) -> None:
        self.counters = counters
        self.light = bool(light)
        self._mav = mavlink.MAVLink(None)
        self._pending = b""

    def _walk(self, buf: bytes, out: list) -> int:
        """Take the well-formed MAVLink 2 frames at the start of a datagram ``buf`` (appended to
        ``out`` as ``(message, frame)``, counted received); the index of the first byte that is
        not one (``len(buf)`` when all are), from where the general scan goes on."""
        i, n = 0, len(buf)
        check = self._check_and_decode
        light = fastcodec.decode_checked_light if self.light else None  # (_check_and_decode's first try)
        taken = len(out)
        while i + 12 <= n and buf[i] == MAGIC_V2 and len(out) < MAX_FRAMES_PER_DATAGRAM:
            flags = buf[i + 2]
            if flags & ~_SIGNED:
                break
            total = 12 + buf[i + 1] + (SIGNATURE_LEN if flags & _SIGNED else 0)
            if i + total > n:
                break
            frame = buf[i:i + total]
            msg = light(frame) if light is not None else None
            if msg is None:
                msg, _reason = check(frame)
                if msg is None:
                    break  # the general scan counts it, as without the walk
            out.append((msg, frame))
            i += total
        self.counters.received += len(out) - taken
        return i

    def feed(self, data: bytes, stream: bool = False) -> list[tuple[object, bytes]]:
        """Parse bytes; return ``(message, raw_frame)`` for every valid frame.

        The cost is bounded whatever the bytes: start bytes are found with
        ``bytes.find`` (garbage between them costs nothing per byte), and
        after :data:`MAX_BAD_CANDIDATES` (stream) /
        :data:`MAX_BAD_CANDIDATES_DATAGRAM` rejected start bytes, or (a
        datagram) :data:`MAX_FRAMES_PER_DATAGRAM` good frames, the rest of
        the input is dropped (``counters.scan_limited``).

        Parameters
        ----------
        data : bytes
            One datagram (``stream=False``) or the next chunk of a stream.
        stream : bool
            Keep an incomplete trailing frame for the next call.
        """
        buf = self._pending + bytes(data) if stream else bytes(data)
        self._pending = b""
        c = self.counters
        out = []
        i, n = (self._walk(buf, out) if not stream else 0), len(buf)
        if i == n:
            return out
        covered = 0  # bytes before this belong to a bad frame already counted
        bad = 0  # rejected start bytes in this call
        max_bad = MAX_BAD_CANDIDATES if stream else MAX_BAD_CANDIDATES_DATAGRAM
        next_v1, next_v2 = buf.find(_B_V1), buf.find(_B_V2)
        while i < n:
            if 0 <= next_v1 < i:
                next_v1 = buf.find(_B_V1, i)
            if 0 <= next_v2 < i:
                next_v2 = buf.find(_B_V2, i)
            j = min(next_v1 if next_v1 >= 0 else n, next_v2 if next_v2 >= 0 else n)
            if j > i:  # garbage up to the next start byte (or the end)
                if j > covered:
                    c.dropped_malformed += 1
                i = j
                continue
            if bad >= max_bad or (not stream and len(out) >= MAX_FRAMES_PER_DATAGRAM):
                c.scan_limited += 1
                if n > covered:
                    c.dropped_malformed += 1
                break
            total = self._frame_length(buf, i)
            if total is None or i + total > n:
                if stream and n - i < MAX_STREAM_BUFFER:
                    self._pending = buf[i:]
                    break
                if i >= covered:
                    c.dropped_malformed += 1
                covered = n
                bad += 1
                i += 1  # a truncated frame may still hide a complete one
                continue
            frame = buf[i : i + total]
            msg, reason = self._check_and_decode(frame)
            if msg is not None:
                i += total
                c.received += 1
                out.append((msg, frame))
                continue
            bad += 1
            if i >= covered:
                setattr(c, reason, getattr(c, reason) + 1)
            if reason == "dropped_unknown":  # CRC unverifiable: skip it whole
                i += total
                continue
            # resynchronise on the next magic byte inside the bad frame, so a
            # truncated packet cannot hide the good one that follows it
            covered = max(covered, i + total)
            i += 1
        return out

    @staticmethod
    def _frame_length(buf: bytes, i: int) -> int | None:
        if len(buf) - i < 3:
            return None
        length = buf[i + 1]
        if buf[i] == MAGIC_V1:
            return HEADER_V1 + length + 2
        signed = buf[i + 2] & mavlink.MAVLINK_IFLAG_SIGNED
        return HEADER_V2 + length + 2 + (SIGNATURE_LEN if signed else 0)

    def _check_and_decode(self, frame: bytes) -> tuple[object, str]:
        """(message, "") or (None, name of the counter to increment)."""
        if self.light:
            # the hot messages' short path: CRC by fastcodec, a LightMessage; anything it does
            # not take as it is (bad CRC, unknown flags, short, another type) goes the long way
            msg = fastcodec.decode_checked_light(frame)
            if msg is not None:
                return msg, ""
        v2 = frame[0] == MAGIC_V2
        header = HEADER_V2 if v2 else HEADER_V1
        if v2:
            incompat = frame[2]
            if incompat & ~mavlink.MAVLINK_IFLAG_SIGNED:
                return None, "dropped_malformed"
            msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
            sig_len = SIGNATURE_LEN if incompat & mavlink.MAVLINK_IFLAG_SIGNED else 0
        else:
            msg_id = frame[5]
            sig_len = 0
        if len(frame) < header + 2 + sig_len:
            return None, "dropped_malformed"
        msg_type = mavlink.mavlink_map.get(msg_id)
        if msg_type is None:
            return None, "dropped_unknown"
        crc_at = len(frame) - sig_len - 2
        (crc_wire,) = struct.unpack_from("<H", frame, crc_at)
        crc = mavlink.x25crc(bytearray(frame[1:crc_at]) + bytearray([msg_type.crc_extra]))
        if crc.crc != crc_wire:
            return None, "dropped_bad_crc"
        try:
            # the messages of every sensor period by precompiled layouts, the rest by pymavlink
            msg = decode_frame(frame) if v2 else None
            return (msg if msg is not None else self._mav.decode(bytearray(frame))), ""
        except (mavlink.MAVError, struct.error, ValueError, TypeError):
            return None, "dropped_malformed"
