"""Fast MAVLink 2 framing of the HIL link's per-period messages (issue 9).

Every sensor period the plant sends HIL_SENSOR, WINGSENS (DEBUG_FLOAT_ARRAY), HIL_GPS,
HIL_STATE_QUATERNION and ELASTIC (DEBUG_FLOAT_ARRAY), and the autopilot answers with
HIL_ACTUATOR_CONTROLS.  pymavlink's ``pack`` of those costs 5-14 us a message, most of it Python
bookkeeping (a header object, a byte-by-byte loop stripping the payload's trailing zeros, copies);
:func:`fast` wraps a pymavlink message of those types in a :class:`FastMessage` whose ``pack`` does
the same framing with a struct layout precompiled per message type (payload in wire order, then
the MAVLink 2 header, pymavlink's CRC with the message's CRC extra, and the signature when the
link signs): the same bytes as pymavlink's ``pack`` (tests/test_fastcodec.py compares them over
random field values, with and without signing).  It plugs into anything that sends pymavlink
messages (``MAVLink.send`` calls ``msg.pack(mav)``), so the transports are unchanged.

:func:`decode_frame` is the receiving half: a checked frame (CRC already verified by the framing
layer) of those types to a pymavlink message object without pymavlink's generic decode.

pymavlink stays the codec for everything else; MAVLink 1 (``force_mavlink1``) falls back to it.
"""

from __future__ import annotations

import hashlib
import struct

from pymavlink.dialects.v20 import common as mavlink

HOT_MESSAGES = (mavlink.MAVLink_hil_sensor_message, mavlink.MAVLink_hil_gps_message,
                mavlink.MAVLink_hil_state_quaternion_message, mavlink.MAVLink_debug_float_array_message,
                mavlink.MAVLink_hil_actuator_controls_message)
"""The message types framed here: what crosses the HIL link every sensor period."""

_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIGN_TAIL = struct.Struct("<BQ")
_V2 = float(mavlink.WIRE_PROTOCOL_VERSION) == 2.0


def _crc_python(data: bytes) -> int:
    crc = mavlink.x25crc(data)
    return crc.crc


_mcrf4xx = getattr(mavlink, "mcrf4xx", None)  # pymavlink's own CRC (fastcrc) when installed


def _crc(data: bytes) -> int:
    """CRC-16/MCRF4XX of ``data`` (MAVLink's X.25 CRC, as pymavlink's ``x25crc``)."""
    return _mcrf4xx(data, 0xFFFF) if _mcrf4xx is not None else _crc_python(data)


class _Layout:
    """One message type: id, CRC extra, payload struct (pymavlink's own ``unpacker``) and a
    generated function extracting the payload fields of a message object in wire order."""

    def __init__(self, cls) -> None:
        self.cls, self.msg_id, self.crc_extra, self.name = cls, cls.id, cls.crc_extra, cls.msgname
        self.struct = cls.unpacker
        self.crc_extra_byte = bytes((cls.crc_extra,))
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))  # array_lengths is in wire order
        chars = {name for name, t in zip(cls.fieldnames, cls.fieldtypes) if t == "char"}
        parts = []
        for name in cls.ordered_fieldnames:
            n = lengths[name]
            if name in chars:
                parts.append(f"m._{name}_raw")  # pymavlink keeps the bytes of char fields there
            elif n:
                parts.extend(f"m.{name}[{i}]" for i in range(n))
            else:
                parts.append(f"m.{name}")
        ns = {"S": self.struct.pack}
        exec(f"def payload(m):\n    return S({', '.join(parts)})\n", ns)  # noqa: S102 -- generated from the dialect
        self.payload = ns["payload"]
        self._unpack_plan = self._plan(cls, lengths, chars)

    @staticmethod
    def _plan(cls, lengths, chars):
        """(constructor argument -> slice of the unpacked wire tuple) for :func:`decode_frame`."""
        at, where = 0, {}
        for name in cls.ordered_fieldnames:
            n = lengths[name]
            width = 1 if (n == 0 or name in chars) else n
            where[name] = (at, width, n > 0 and name not in chars, name in chars)
            at += width
        return [where[name] for name in cls.fieldnames]


_LAYOUTS = {cls.id: _Layout(cls) for cls in HOT_MESSAGES}


def frame_v2(layout: _Layout, payload: bytes, mav) -> bytes:
    """One MAVLink 2 frame of ``payload`` from ``mav``'s identity and sequence number, signed if
    ``mav`` signs: the bytes of pymavlink's ``MAVLink_message._pack`` (and, when signing, its
    ``sign_packet``, which advances ``mav.signing.timestamp`` by one)."""
    p = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 drops trailing zeros, keeps one byte
    signing = mav.signing
    signed = signing.sign_outgoing
    mid = layout.msg_id
    buf = _HEADER_V2.pack(253, len(p), mavlink.MAVLINK_IFLAG_SIGNED if signed else 0, 0, mav.seq, mav.srcSystem,
                          mav.srcComponent, mid & 0xFFFF, mid >> 16) + p
    buf += _CRC.pack(_crc(buf[1:] + layout.crc_extra_byte))
    if signed:
        buf += _SIGN_TAIL.pack(signing.link_id, signing.timestamp)[:7]
        h = hashlib.sha256(signing.secret_key)
        h.update(buf)
        buf += h.digest()[:6]
        signing.timestamp += 1
    return buf


class FastMessage:
    """A pymavlink message of a :data:`HOT_MESSAGES` type, packed by :func:`frame_v2`.

    Reads like the message it wraps (attribute access goes to it) so loggers and callbacks see
    the usual fields."""

    __slots__ = ("msg", "_layout")

    def __init__(self, msg, layout: _Layout) -> None:
        self.msg, self._layout = msg, layout

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        if force_mavlink1 or not _V2:
            return self.msg.pack(mav, force_mavlink1=force_mavlink1)
        return frame_v2(self._layout, self._layout.payload(self.msg), mav)

    def get_type(self) -> str:
        return self._layout.name

    def get_msgId(self) -> int:  # noqa: N802 -- pymavlink's name
        return self._layout.msg_id

    def __getattr__(self, name):
        return getattr(self.msg, name)


def fast(msg):
    """``msg`` ready to be sent with the fast framing when its type is one of
    :data:`HOT_MESSAGES` (else ``msg`` itself)."""
    layout = _LAYOUTS.get(type(msg).id)  # (an instance's .id may be a field: HIL_SENSOR's sensor id)
    return msg if layout is None or type(msg) is not layout.cls else FastMessage(msg, layout)


def decode_frame(frame: bytes):
    """A checked MAVLink 2 frame of a :data:`HOT_MESSAGES` type -> its pymavlink message (the fields
    pymavlink's ``decode`` gives, header fields set), or None for any other frame (decode those with
    pymavlink).  The CRC and signature are the caller's to check (the framing layer does)."""
    if len(frame) < 12 or frame[0] != 253:
        return None
    mid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
    layout = _LAYOUTS.get(mid)
    if layout is None:
        return None
    plen = frame[1]
    size = layout.struct.size
    body = frame[10:10 + plen]
    if len(body) < size:
        body = body + bytes(size - len(body))  # MAVLink 2 trailing zeros
    t = layout.struct.unpack(body[:size])
    args = []
    for at, width, is_array, is_char in layout._unpack_plan:
        if is_array:
            args.append(list(t[at:at + width]))
        elif is_char:
            args.append(t[at].rstrip(b"\x00"))
        else:
            args.append(t[at])
    m = layout.cls(*args)
    signed = bool(frame[2] & mavlink.MAVLINK_IFLAG_SIGNED)
    sig_len = 13 if signed else 0
    m._msgbuf = bytearray(frame)
    m._payload = frame[6:len(frame) - 2 - sig_len]  # what pymavlink's decode stores
    m._crc = _CRC.unpack_from(frame, len(frame) - 2 - sig_len)[0]
    m._header = mavlink.MAVLink_header(mid, frame[2], frame[3], plen, frame[4], frame[5], frame[6])
    return m


__all__ = ["FastMessage", "HOT_MESSAGES", "decode_frame", "fast", "frame_v2"]


# ---------------------------------------------------------------------------------------------
# Added for the bundled autopilot's answer (issue 9): a hot message given by its field values in
# wire order, without a pymavlink message object.  The functions above are unchanged.

class PayloadMessage:
    """A :data:`HOT_MESSAGES` message given as its packed payload (wire order, full length), sent
    with :func:`frame_v2`: the bytes of pymavlink's ``pack`` of the same fields.  MAVLink 1
    (``force_mavlink1``) builds the pymavlink message from the payload and packs that."""

    __slots__ = ("payload", "_layout", "_decoded")

    def __init__(self, layout: _Layout, payload: bytes) -> None:
        self.payload, self._layout, self._decoded = payload, layout, None

    def __getattr__(self, name):
        # a field read (e.g. a link-fault filter's time_usec): from the pymavlink message of the payload
        if name.startswith("__"):
            raise AttributeError(name)
        if self._decoded is None:
            self._decoded = self.message()
        return getattr(self._decoded, name)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        if force_mavlink1 or not _V2:
            return self.message().pack(mav, force_mavlink1=force_mavlink1)
        return frame_v2(self._layout, self.payload, mav)

    def message(self):
        """The pymavlink message of these fields."""
        layout = self._layout
        t = layout.struct.unpack(self.payload)
        args = []
        for at, width, is_array, is_char in layout._unpack_plan:
            args.append(list(t[at:at + width]) if is_array else t[at].rstrip(b"\x00") if is_char else t[at])
        return layout.cls(*args)

    def get_type(self) -> str:
        return self._layout.name

    def get_msgId(self) -> int:  # noqa: N802 -- pymavlink's name
        return self._layout.msg_id


def payload_packer(cls):
    """``pack(*fields in wire order) -> PayloadMessage`` for a :data:`HOT_MESSAGES` type ``cls``
    (wire order: pymavlink's ``ordered_fieldnames``, arrays flattened)."""
    layout = _LAYOUTS[cls.id]
    if layout.cls is not cls:
        raise ValueError(f"{cls.__name__} is not one of the hot messages")
    pack = layout.struct.pack

    def packer(*fields) -> PayloadMessage:
        return PayloadMessage(layout, pack(*fields))

    return packer


__all__ += ["PayloadMessage", "payload_packer"]


# ---------------------------------------------------------------------------------------------
# Added for the bundled autopilot's receiving end (issue 9): the hot messages decoded into light
# records instead of pymavlink message objects.  The functions above are unchanged.

def crc_x25(data: bytes) -> int:
    """MAVLink's CRC-16/MCRF4XX of ``data`` (what pymavlink's ``x25crc(data).crc`` gives)."""
    return _crc(data)


class LightMessage:
    """A received :data:`HOT_MESSAGES` message as a plain record: the fields pymavlink's ``decode``
    sets (arrays as lists, char fields as pymavlink's ``str``), ``get_type``/``get_msgId`` and the
    header's ids, without pymavlink's message object (its header object, field bookkeeping)."""

    _type = ""
    _msg_id = -1

    def get_type(self) -> str:
        return self._type

    def get_msgId(self) -> int:  # noqa: N802 -- pymavlink's names
        return self._msg_id

    def get_srcSystem(self) -> int:  # noqa: N802
        return self._frame[5]

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._frame[6]

    def get_seq(self) -> int:
        return self._frame[4]

    def get_msgbuf(self) -> bytearray:
        return bytearray(self._frame)

    def get_signed(self) -> bool:
        return bool(self._frame[2] & mavlink.MAVLINK_IFLAG_SIGNED)

    def get_header(self):
        """pymavlink's header object of the frame (built on demand)."""
        f = self._frame
        return mavlink.MAVLink_header(self._msg_id, f[2], f[3], f[1], f[4], f[5], f[6])

    _header = property(get_header)
    """As on a pymavlink message (code that copies the sender's ids from a message reads it)."""

    def wire_fields(self) -> tuple:
        """The payload's values in wire order (pymavlink's ``ordered_fieldnames``, arrays flattened,
        char fields as their raw bytes): what the message's ``struct`` unpacks."""
        return self._t


def _char_field(raw: bytes) -> str:
    """pymavlink's ``str`` of a char field (its message constructors' conversion)."""
    return raw.rstrip(b"\x00").split(b"\x00", 1)[0].decode("ascii", errors="replace")


_LAZY_FIELDS = (mavlink.MAVLink_hil_sensor_message, mavlink.MAVLink_hil_gps_message,
                mavlink.MAVLink_hil_state_quaternion_message, mavlink.MAVLink_debug_float_array_message)
"""Hot messages whose light records set their fields on the first read of one: what the plant sends
the autopilot every period, which the autopilot's HIL client decodes from :meth:`LightMessage.wire_fields`
(the unpacked payload) without reading the fields (a 58-float list, a name string, a dozen
attributes a message it would build for nothing)."""


def _light_maker(layout: _Layout):
    """A generated ``make(wire_tuple, frame) -> LightMessage subclass instance`` for ``layout``."""
    lines = ["def fill(m, t):"]
    for name, (at, width, is_array, is_char) in zip(layout.cls.fieldnames, layout._unpack_plan):
        if is_array:
            lines.append(f"    m.{name} = list(t[{at}:{at + width}])")
        elif is_char:
            lines.append(f"    m._{name}_raw = t[{at}].rstrip(b'\\x00')")
            lines.append(f"    m.{name} = char(t[{at}])")
        else:
            lines.append(f"    m.{name} = t[{at}]")
    ns = {"char": _char_field}
    exec("\n".join(lines) + "\n", ns)  # noqa: S102 -- generated from the dialect
    fill = ns["fill"]
    attrs = {"_type": layout.name, "_msg_id": layout.msg_id}
    lazy = layout.cls in _LAZY_FIELDS
    if lazy:
        def __getattr__(self, name, _fill=fill):  # noqa: N807 -- the fields, set on the first read of one
            if name.startswith("__") or "_t" not in self.__dict__ or "_filled" in self.__dict__:
                raise AttributeError(name)
            self._filled = True
            _fill(self, self._t)
            return getattr(self, name)

        attrs["__getattr__"] = __getattr__
    cls = type(f"Light_{layout.name}", (LightMessage,), attrs)
    ns = {"new": object.__new__, "C": cls, "fill": fill}
    exec("def make(t, frame):\n    m = new(C)\n    m._frame = frame\n    m._t = t\n"
         + ("" if lazy else "    fill(m, t)\n") + "    return m\n", ns)  # noqa: S102
    return ns["make"]


_LIGHT = {mid: _light_maker(layout) for mid, layout in _LAYOUTS.items()}


def decode_frame_light(frame: bytes):
    """A checked MAVLink 2 frame of a :data:`HOT_MESSAGES` type -> its :class:`LightMessage` (the
    field values :func:`decode_frame` gives), or None for any other frame.  The CRC and signature
    are the caller's to check."""
    if len(frame) < 12 or frame[0] != 253:
        return None
    mid = frame[7] | (frame[8] << 8) | (frame[9] << 16)
    layout = _LAYOUTS.get(mid)
    if layout is None:
        return None
    size = layout.struct.size
    body = frame[10:10 + frame[1]]
    if len(body) < size:
        body = body + bytes(size - len(body))  # MAVLink 2 trailing zeros
    return _LIGHT[mid](layout.struct.unpack(body[:size]), frame)


_CHECKED = {mid: (layout.crc_extra_byte, layout.struct.unpack, layout.struct.size, _LIGHT[mid])
            for mid, layout in _LAYOUTS.items()}


def decode_checked_light(frame: bytes):
    """A MAVLink 2 frame of a :data:`HOT_MESSAGES` type whose incompatibility flags are at most
    "signed" and whose CRC checks -> its :class:`LightMessage` (as :func:`decode_frame_light`);
    None for anything else (another type, other flags, short, bad CRC), to be checked and counted
    the long way.  One lookup per frame: what :func:`crc_extra`, :func:`crc_x25` and
    :func:`decode_frame_light` do, in one call (the signature is the caller's to check)."""
    n = len(frame)
    if n < 12 or frame[0] != 253:
        return None
    entry = _CHECKED.get(frame[7] | (frame[8] << 8) | (frame[9] << 16))
    flags = frame[2]
    if entry is None or flags & ~mavlink.MAVLINK_IFLAG_SIGNED:
        return None
    extra, unpack, size, make = entry
    crc_at = n - (13 if flags & mavlink.MAVLINK_IFLAG_SIGNED else 0) - 2
    if crc_at < 10 or _crc(frame[1:crc_at] + extra) != (frame[crc_at] | (frame[crc_at + 1] << 8)):
        return None
    body = frame[10:10 + frame[1]]
    if len(body) < size:
        body = body + bytes(size - len(body))  # MAVLink 2 trailing zeros
    return make(unpack(body[:size]), frame)


def crc_extra(msg_id: int) -> int | None:
    """The CRC extra of a :data:`HOT_MESSAGES` message id (None for the others)."""
    layout = _LAYOUTS.get(msg_id)
    return None if layout is None else layout.crc_extra


__all__ += ["LightMessage", "crc_extra", "crc_x25", "decode_checked_light", "decode_frame_light"]


# ---------------------------------------------------------------------------------------------
# Added for the plant's per-period messages (issue 9): a hot message given by its pymavlink
# constructor's arguments, without the message object.  The functions above are unchanged.

def fields_packer(cls):
    """``pack(*args) -> PayloadMessage`` for a :data:`HOT_MESSAGES` type ``cls``, ``args`` what its
    pymavlink constructor takes, in its order (arrays as sequences, char fields as bytes): the
    payload its ``pack`` would frame, in wire order, without building the message."""
    layout = _LAYOUTS[cls.id]
    if layout.cls is not cls:
        raise ValueError(f"{cls.__name__} is not one of the hot messages")
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    chars = {name for name, t in zip(cls.fieldnames, cls.fieldtypes) if t == "char"}
    parts = []
    for name in cls.ordered_fieldnames:
        n = lengths[name]
        # an array's first n items (fewer: an error, as an index would raise), unpacked in C
        parts.append(f"*a_{name}[:{n}]" if n and name not in chars else f"a_{name}")
    args = ", ".join(f"a_{name}" for name in cls.fieldnames)
    ns = {"S": layout.struct.pack, "P": PayloadMessage, "L": layout}
    exec(f"def pack({args}):\n    return P(L, S({', '.join(parts)}))\n", ns)  # noqa: S102 -- from the dialect
    return ns["pack"]


__all__ += ["fields_packer"]
