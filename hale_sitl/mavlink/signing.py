"""MAVLink 2 message signing on a link (the GCS link of the plant and of the
bundled autopilot).

Key.  The 32-byte secret key is the SHA-256 of the passphrase (ASCII), as
MAVProxy's ``signing key PASSPHRASE`` / ``signing setup PASSPHRASE`` make it
(``MAVProxy/modules/mavproxy_signing.py``, ``passphrase_to_key``), so a
MAVProxy given the same passphrase just works.  ``--signing-passphrase-file
FILE`` holds the passphrase (surrounding white space and the newline are
stripped; MAVProxy's passphrase is one word, so is ours).

Policy with a key (:class:`LinkSigning`):

* every incoming signed frame is checked (SHA-256 of key + frame, first 48
  bits, MAVLink 2 signing spec) and its 48-bit timestamp [10 us since
  2015-01-01] must be newer than the last one accepted from the same
  (link id, system, component) stream, and a new stream may be at most one
  minute behind our clock: replays are refused;
* unsigned or badly signed frames are refused unless their message is one of
  :data:`UNSIGNED_ALLOWED` (heartbeat, read-only parameter requests, time
  sync, ping, radio status): everything that changes anything (PARAM_SET,
  COMMAND_LONG/INT, MISSION_*, SET_MODE, REQUEST_DATA_STREAM,
  MANUAL_CONTROL, RC_CHANNELS_OVERRIDE, SET_POSITION_TARGET_*,
  SETUP_SIGNING, ...) needs a good signature;
* refused frames never reach the vehicle nor the tlog; they are counted in
  :class:`SigningCounters`;
* outgoing frames are signed (pymavlink's signing, one timestamp shared by
  every peer's packer, link id 0).

Unlike pymavlink's ``check_signature`` the signature is verified BEFORE the
stream's timestamp is advanced: a forged frame with a far-future timestamp
cannot lock the real station out.

The HIL link can be signed too (``--hil-signing-passphrase-file`` of the
plant and the bundled autopilot): there nothing is taken unsigned, not even
HEARTBEAT, so no one can spoof the autopilot's system id.  PX4 does not sign
its simulator link.

Without a key nothing is checked; SETUP_SIGNING (then unsigned, as on a
vehicle's USB port) installs one (see
:meth:`hale_sitl.mavlink.vehicle.VehicleServices`).

The signing timestamp is wall-clock based (the protocol's clock, not the
simulation's): it is the one thing on the wire that depends on the wall
clock, so a signed run's tlog is not bit-for-bit repeatable.
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import socket
import struct
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

KEY_LEN = 32
SIGNATURE_BLOCK_LEN = 13
EPOCH_2015_S = 1420070400
"""UNIX time of the signing epoch (2015-01-01 00:00 UTC)."""
NEW_STREAM_MAX_LAG = 6000 * 1000
"""A new stream's first timestamp may be this far behind ours [10 us] (one
minute, as pymavlink and ArduPilot)."""
MAX_STREAMS = 256
"""Remembered (link id, system, component) streams; the oldest is forgotten first."""

UNSIGNED_ALLOWED: frozenset[int] = frozenset({
    mavlink.MAVLINK_MSG_ID_HEARTBEAT,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
    mavlink.MAVLINK_MSG_ID_TIMESYNC,
    mavlink.MAVLINK_MSG_ID_PING,
    mavlink.MAVLINK_MSG_ID_RADIO_STATUS,
})
"""Messages taken unsigned (or badly signed) when a key is set: they change
nothing (MAVProxy's own allow list has RADIO_STATUS, and RADIO, which the
common dialect does not know).  Everything else is refused."""


def passphrase_to_key(passphrase: str) -> bytes:
    """32-byte key = SHA-256 of the ASCII passphrase (MAVProxy's ``passphrase_to_key``).

    Raises
    ------
    ValueError
        Empty or not ASCII (MAVProxy encodes it as ASCII).
    """
    if not passphrase:
        raise ValueError("the signing passphrase is empty")
    try:
        raw = passphrase.encode("ascii")
    except UnicodeEncodeError:
        raise ValueError("the signing passphrase must be ASCII (as MAVProxy's)") from None
    return hashlib.sha256(raw).digest()


def key_from_file(path) -> bytes:
    """The key of the passphrase in file ``path`` (white space around it stripped).

    Raises
    ------
    ValueError
        One line naming the file: unreadable, empty, several words, not ASCII.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="strict")
    except (OSError, UnicodeDecodeError) as e:
        reason = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
        raise ValueError(f"--signing-passphrase-file {p}: cannot read it ({reason})") from None
    passphrase = text.strip()
    if not passphrase:
        raise ValueError(f"--signing-passphrase-file {p}: the file is empty")
    if len(passphrase.split()) != 1:
        raise ValueError(f"--signing-passphrase-file {p}: the passphrase must be one word (as MAVProxy's "
                         "`signing key PASSPHRASE`)")
    try:
        return passphrase_to_key(passphrase)
    except ValueError as e:
        raise ValueError(f"--signing-passphrase-file {p}: {e}") from None


def signing_timestamp(now_s: float | None = None) -> int:
    """Signing timestamp [10 us since 2015-01-01] of UNIX time ``now_s`` (default: now)."""
    now = time.time() if now_s is None else now_s
    return int((max(now, EPOCH_2015_S) - EPOCH_2015_S) * 1e5)


def is_loopback_host(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and names resolving only to them."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    return bool(infos) and all(ipaddress.ip_address(i[4][0]).is_loopback for i in infos)


def exposure_warning(opt: str, url: str | None, key: bytes | None,
                     remedy: str = "give --signing-passphrase-file") -> str | None:
    """A one-line warning if ``url`` reaches beyond loopback without a key, else None."""
    if url is None or key is not None:
        return None
    parts = url.split(":")
    host = parts[1] if len(parts) == 3 else ""
    if not host or is_loopback_host(host):
        return None
    return (f"warning: {opt} {url} is reachable beyond this machine without MAVLink 2 signing: anyone who can "
            f"send to it can set parameters, change modes, missions and streams ({remedy})")


def warn_if_exposed(prog: str, opt: str, url: str | None, key: bytes | None, stream=None,
                    remedy: str = "give --signing-passphrase-file") -> None:
    """Print :func:`exposure_warning` (if any) on ``stream`` (stderr)."""
    text = exposure_warning(opt, url, key, remedy)
    if text:
        print(f"{prog}: {text}", file=stream or sys.stderr, flush=True)


@dataclass
class SigningCounters:
    """What signing did on one link (monotonic)."""

    accepted_signed: int = 0
    """Frames with a good signature and a fresh timestamp."""
    accepted_unsigned: int = 0
    """Unsigned frames of :data:`UNSIGNED_ALLOWED` messages."""
    refused_unsigned: int = 0
    refused_bad_signature: int = 0
    """Signed with another key, or altered."""
    refused_replay: int = 0
    """Good signature, old timestamp (a replay, or a stream too far behind)."""

    @property
    def refused(self) -> int:
        return self.refused_unsigned + self.refused_bad_signature + self.refused_replay


class LinkSigning:
    """Signing state of one link: the key, the outgoing pymavlink signing
    object (shared by the link's packers), the incoming stream timestamps.

    Parameters
    ----------
    key : bytes
        32-byte secret key (:func:`passphrase_to_key`).
    initial_timestamp : int, optional
        First outgoing timestamp [10 us since 2015]; default now.
    unsigned_allowed : frozenset of int
        Message ids taken without a good signature (default
        :data:`UNSIGNED_ALLOWED`; the HIL link takes none).
    """

    def __init__(self, key: bytes, initial_timestamp: int | None = None,
                 unsigned_allowed: frozenset = UNSIGNED_ALLOWED) -> None:
        self.unsigned_allowed = frozenset(unsigned_allowed)
        self.counters = SigningCounters()
        self.outgoing = mavlink.MAVLinkSigning()
        self._streams: dict = {}
        self.set_key(key, initial_timestamp)

    def set_key(self, key: bytes, initial_timestamp: int | None = None) -> None:
        """Install ``key`` (streams forgotten); the outgoing timestamp never goes back."""
        key = bytes(key)
        if len(key) != KEY_LEN:
            raise ValueError(f"a MAVLink signing key has {KEY_LEN} bytes (got {len(key)})")
        self.key = key
        ts = signing_timestamp() if initial_timestamp is None else int(initial_timestamp)
        o = self.outgoing
        o.secret_key = key
        o.sign_outgoing = True
        o.link_id = 0
        o.timestamp = max(o.timestamp, ts)
        self._streams.clear()

    def tick(self, now_s: float | None = None) -> None:
        """Keep the outgoing timestamp at least the wall clock (as MAVProxy does
        every 10 s): new streams are judged against it, and a station that
        reconnects accepts ours."""
        self.outgoing.timestamp = max(self.outgoing.timestamp, signing_timestamp(now_s))

    def attach(self, mav) -> None:
        """Make pymavlink packer ``mav`` sign with this state."""
        mav.signing = self.outgoing

    def accept(self, msg_id: int, frame: bytes) -> bool:
        """Whether a received frame (raw bytes, CRC already checked) is taken;
        counts the answer."""
        c = self.counters
        signed = len(frame) > 2 and frame[0] == mavlink.PROTOCOL_MARKER_V2 and frame[2] & mavlink.MAVLINK_IFLAG_SIGNED
        verdict = self._verify(frame) if signed else "unsigned"
        if verdict == "ok":
            c.accepted_signed += 1
            return True
        if msg_id in self.unsigned_allowed:
            c.accepted_unsigned += 1
            return True
        if verdict == "unsigned":
            c.refused_unsigned += 1
        elif verdict == "replay":
            c.refused_replay += 1
        else:
            c.refused_bad_signature += 1
        return False

    def _verify(self, frame: bytes) -> str:
        """"ok", "bad" (signature) or "replay" (timestamp) for a signed frame."""
        if len(frame) < 10 + 2 + SIGNATURE_BLOCK_LEN:
            return "bad"
        expected = hashlib.sha256(self.key + bytes(frame[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(frame[-6:])):
            return "bad"
        link_id = frame[-13]
        tlow, thigh = struct.unpack_from("<IH", frame, len(frame) - 12)
        timestamp = tlow | (thigh << 32)
        stream = (link_id, frame[5], frame[6])
        last = self._streams.get(stream)
        if last is not None:
            if timestamp <= last:
                return "replay"
            del self._streams[stream]  # re-insert: most recent last
        elif timestamp + NEW_STREAM_MAX_LAG < self.outgoing.timestamp:
            return "replay"
        self._streams[stream] = timestamp
        while len(self._streams) > MAX_STREAMS:
            self._streams.pop(next(iter(self._streams)))
        self.outgoing.timestamp = max(self.outgoing.timestamp, timestamp)
        return "ok"
