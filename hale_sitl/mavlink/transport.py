"""MAVLink links opened from a pymavlink-style connection string.

========================  ===================================================
``udpin:HOST:PORT``       we bind and listen; we answer EVERY peer that has
                          sent us a well-formed MAVLink frame (several
                          ground stations at once; up to 16, silent ones
                          forgotten after 5 s, pinned ones never; a sender
                          of garbage only is never a peer)
``udpout:HOST:PORT``      we send first to HOST:PORT and receive its replies
``tcpin:HOST:PORT``       we are the TCP server (PX4's simulator default,
                          port 4560); several clients may connect
========================  ===================================================

Default ``udpin:127.0.0.1:4560``.  Port 0 asks the OS for a free port (see
``local_address``).  Receiving never raises for bad input: bad packets are
dropped and counted in :class:`LinkCounters`.  Socket waits are bounded by
``timeout_s`` (wall clock, the only use of it: message content and tlog
stamps come from the simulation time given by the caller).

Signing.  ``open_link(url, signing_key=KEY)`` (or
:meth:`Transport.set_signing_key`) signs every frame we send and refuses
received frames that need a signature and lack a good one (see
:mod:`.signing`); refused frames are neither returned nor logged.

Peers.  :meth:`Transport.recv_from` returns ``(message, peer)`` pairs (and
:meth:`Transport.recv` marks each message, see :func:`peer_of`);
``send(msg, time_s, peer=peer)`` sends to that peer only, ``peer=None`` to
every peer.  A peer is the remote ``(host, port)`` address (``udpout``: its
one remote).  Every peer has its own MAVLink sequence counter, so a message
sent to one ground station never shows up as a gap (packet loss) at another.
"""

from __future__ import annotations

import math
import os
import select
import socket
import sys
import time
from collections import OrderedDict

from pymavlink.dialects.v20 import common as mavlink

from .framing import FrameParser, LinkCounters
from .signing import LinkSigning
from .tlog import TlogWriter

DEFAULT_URL = "udpin:127.0.0.1:4560"
MAX_DATAGRAM = 65535
MAX_UDP_PEERS = 16
DEFAULT_PEER_TIMEOUT_S = 5.0
"""``udpin``: a peer silent this long [s, wall clock] is forgotten (unless pinned)."""
READ_BATCH = 16
"""Datagrams read from a UDP socket before they are parsed (and the
deadline checked again)."""
MIN_DRAIN = 64
"""Datagrams / chunks a receive call reads at least when data is queued,
even with ``timeout_s = 0``."""
MAX_READ_CALLS = 10**7
LANES_AVAILABLE = hasattr(socket, "SO_REUSEPORT") and sys.platform.startswith("linux")
"""Lanes need Linux, where the kernel's choice between ``SO_REUSEPORT`` sockets
is documented (the most specific match wins)."""
LANES = LANES_AVAILABLE and os.environ.get("HALE_SITL_LANES", "") == "1"
"""``udpin``: a pinned peer gets its own connected socket on the same port (see
:class:`UdpServerTransport`).  Off unless ``HALE_SITL_LANES=1``: they halve the
plant's wake-ups under a garbage flood on the HIL port, but cost ~10 % of the
lockstep rate of a clean link (two sockets to poll a read), and with them a
replay under packet loss once stalled 0.9 s and lost its bit-for-bit truth
(not understood yet; docs/mavlink.md)."""
RCVBUF_BYTES = 4 << 20
"""Socket receive buffer asked for (best effort; Linux caps it at
``net.core.rmem_max``)."""
PEER_ATTR = "_link_peer"
"""Attribute set on every received message: the peer it came from."""


def peer_of(msg):
    """The peer a received message came from (None if not known)."""
    return getattr(msg, PEER_ATTR, None)


class _PeerSink:
    """``write()`` target of one peer's pymavlink packer."""

    def __init__(self, transport: "Transport", peer) -> None:
        self.transport, self.peer = transport, peer

    def write(self, packet: bytes) -> None:
        self.transport._emit(packet, self.peer)


def parse_url(url: str) -> tuple[str, str, int]:
    """Split ``"kind:host:port"`` -> ``(kind, host, port)``.

    Raises
    ------
    ValueError
        For an unknown kind or a malformed address.
    """
    parts = url.split(":")
    if len(parts) != 3 or parts[0] not in ("udpin", "udpout", "tcpin"):
        raise ValueError(f"connection string {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT or tcpin:HOST:PORT")
    try:
        port = int(parts[2])
    except ValueError:
        raise ValueError(f"connection string {url!r}: port {parts[2]!r} is not an integer") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"connection string {url!r}: port {port} out of range")
    return parts[0], parts[1] or "127.0.0.1", port


class Transport:
    """Base class: packing, counters, tlog; subclasses move bytes.

    Parameters
    ----------
    system_id, component_id : int
        Our MAVLink identity in outgoing packets.
    tlog : TlogWriter, optional
        Records every sent packet and the valid received ones (those signing
        refuses are not; a flood beyond the tlog's budget is only counted,
        see :mod:`.tlog`).
    light_messages : bool
        Received frames of the HIL period's messages come as
        :class:`~hale_sitl.mavlink.fastcodec.LightMessage` records instead of
        pymavlink message objects (see :class:`~.framing.FrameParser`).
    """

    def __init__(self, system_id: int = 1, component_id: int = 1, tlog: TlogWriter | None = None,
                 light_messages: bool = False) -> None:
        self.counters = LinkCounters()
        self.light_messages = bool(light_messages)
        self._read_drained = False
        """Set by :meth:`_read`: the socket was found empty after what it returned (no need to
        ask it again before returning what came)."""
        self.tlog = tlog
        self.time_s = 0.0
        """Latest simulation time [s] given to send/recv (stamps the tlog)."""
        self._mav = mavlink.MAVLink(self, srcSystem=system_id, srcComponent=component_id)
        self._packers: dict = {}  # peer -> MAVLink packer (own sequence number)
        self._recorded = False  # this send() call's packet already counted / logged
        self._coalesce: dict | None = None  # peer -> frames waiting for the end of a coalesced() block
        self._tlog_pending: list = []  # (time_s, frame) sent in a coalesced() block, logged at its end
        self.signing: LinkSigning | None = None
        """MAVLink 2 signing of this link (None: unsigned, see :meth:`set_signing_key`)."""
        self._signing_tick = 0.0
        self.spin: SpinWait | None = None
        """Spin-then-block receive (UDP; :class:`SpinWait`), None: block at once.  Set for a
        lockstep link (:meth:`lockstep_spin`)."""

    def lockstep_spin(self, enabled: bool = True) -> SpinWait | None:
        """Poll before blocking in every receive wait (:class:`SpinWait`, budget
        ``HALE_SITL_SPIN_US`` or :data:`DEFAULT_SPIN_US`; 0: never), or not (``enabled``
        False).  Returns the :class:`SpinWait` (None when off)."""
        budget = _spin_budget_s() if enabled else 0.0
        self.spin = SpinWait(budget) if budget > 0 else None
        return self.spin

    def set_signing_key(self, key: bytes | None, initial_timestamp: int | None = None,
                        unsigned_allowed: frozenset | None = None) -> None:
        """Sign what we send and check what we receive with ``key`` (32 bytes,
        :func:`~hale_sitl.mavlink.signing.passphrase_to_key`); None or all
        zeros: signing off.  See :mod:`.signing` for what is refused
        (``unsigned_allowed``: message ids taken unsigned, default
        :data:`~hale_sitl.mavlink.signing.UNSIGNED_ALLOWED`)."""
        if key is None or not any(key):
            self.signing = None
            for mav in (self._mav, *self._packers.values()):
                mav.signing = mavlink.MAVLinkSigning()
            return
        if self.signing is None:
            self.signing = LinkSigning(key, initial_timestamp) if unsigned_allowed is None else \
                LinkSigning(key, initial_timestamp, unsigned_allowed)
        else:
            self.signing.set_key(key, initial_timestamp)
            if unsigned_allowed is not None:
                self.signing.unsigned_allowed = frozenset(unsigned_allowed)
        for mav in (self._mav, *self._packers.values()):
            self.signing.attach(mav)

    @property
    def system_id(self) -> int:
        return self._mav.srcSystem

    @property
    def component_id(self) -> int:
        return self._mav.srcComponent

    # -- sending
    def send(self, msg, time_s: float | None = None, peer=None) -> None:
        """Pack ``msg`` with our ids and send it to ``peer`` (None: every peer).

        Counted once in ``counters.sent`` and recorded once in the tlog
        (the copy of the first peer) however many peers receive it.  An
        unknown ``peer`` on a TCP link is a send error.
        """
        if time_s is not None:
            self.time_s = time_s
        targets = self._targets(peer)
        self._recorded = False
        if not targets:
            if peer is not None:
                self.counters.send_errors += 1
                return
            self._mav.send(msg)  # no peer yet: counted and logged, sent nowhere
            return
        coalesce = self._coalesce
        if coalesce is not None and len(targets) == 1:
            # a period's message in a coalesced block (every HIL message of the lockstep loop): what
            # the general loop below does through _emit / _out / _record, in one place
            p = targets[0]
            mav = self._packers.get(p) or self._packer(p)
            buf = bytes(msg.pack(mav))  # (bytes: no copy of a fast frame)
            mav.seq = (mav.seq + 1) % 256
            mav.total_packets_sent += 1
            mav.total_bytes_sent += len(buf)
            chunks = coalesce.get(p)
            if chunks is None:
                coalesce[p] = [buf]
            else:
                chunks.append(buf)
            self._recorded = True
            self.counters.sent += 1
            if self.tlog is not None:
                self._tlog_pending.append((self.time_s, buf))
            return
        for p in targets:
            mav = self._packers.get(p) or self._packer(p)
            # pymavlink's MAVLink.send (no send callback is ever set here), then straight to _emit
            buf = msg.pack(mav)
            mav.seq = (mav.seq + 1) % 256
            mav.total_packets_sent += 1
            mav.total_bytes_sent += len(buf)
            self._emit(buf, p)

    def _packer(self, peer):
        mav = self._packers.get(peer)
        if mav is None:
            mav = mavlink.MAVLink(_PeerSink(self, peer), srcSystem=self.system_id, srcComponent=self.component_id)
            if self.signing is not None:
                self.signing.attach(mav)
            self._packers[peer] = mav
        return mav

    def _forget(self, peer) -> None:
        self._packers.pop(peer, None)

    def _record(self, packet: bytes) -> None:
        if self._recorded:
            return
        self._recorded = True
        self.counters.sent += 1
        if self.tlog is not None:
            if self._coalesce is not None:  # logged once the block's datagram has left (same records)
                self._tlog_pending.append((self.time_s, bytes(packet)))
            else:
                self.tlog.write(self.time_s, packet)

    def _emit(self, packet: bytes, peer) -> None:
        # the datagram first, then the count and the tlog record (the same record: the tlog's
        # write is off the path to the peer, which is waiting for it in lockstep)
        self._out(bytes(packet), peer)
        self._record(packet)

    def write(self, packet: bytes) -> None:
        """Send one packed frame to every peer as it is (pymavlink file API)."""
        self._recorded = False
        self._record(packet)
        for p in self._targets(None):
            self._out(bytes(packet), p)

    def _out(self, data: bytes, peer) -> None:
        if self._coalesce is None:
            self._send_to(data, peer)
        else:
            self._coalesce.setdefault(peer, []).append(data)

    def coalesced(self):
        """Within the block, the frames to each peer leave as one datagram (UDP)
        or one write (TCP) when the block ends: one system call and one wake-up
        of the receiver per period instead of one per message.  MAVLink
        receivers (PX4, pymavlink, this package) parse every frame of a
        datagram.  Nested blocks join the outer one.  (A context manager: ``with
        link.coalesced(): ...``, the block's value the transport.)"""
        return _Coalesced(self)

    def _end_coalesce(self) -> None:
        pending, self._coalesce = self._coalesce, None
        for peer, chunks in pending.items():
            self._send_to(b"".join(chunks), peer)
        # the tlog records of the block after the datagram: off the receiver's critical path
        logged, self._tlog_pending = self._tlog_pending, []
        if logged:
            self._log_sent(logged)

    def _log_sent(self, logged: list) -> None:
        """The tlog records of a coalesced block's frames, ``(time_s, frame)`` in order: one
        :meth:`TlogWriter.write_many` per run of frames with the same stamp (the records of a
        ``write`` each)."""
        tlog = self.tlog
        many = getattr(tlog, "write_many", None)
        if many is None:
            for t, packet in logged:
                tlog.write(t, packet)
            return
        start = 0
        for i in range(1, len(logged) + 1):
            if i == len(logged) or logged[i][0] != logged[start][0]:
                many(logged[start][0], [packet for _, packet in logged[start:i]])
                start = i

    def _targets(self, peer) -> list:
        """Peers a message for ``peer`` (None: all) goes to."""
        raise NotImplementedError

    def _send_to(self, data: bytes, peer) -> None:
        raise NotImplementedError

    # -- receiving
    def recv_from(self, timeout_s: float = 0.0, time_s: float | None = None,
                  max_messages: int = 4096) -> list[tuple[object, object]]:
        """``(message, peer)`` for every message that arrives within
        ``timeout_s`` [s].

        Waits at most ``timeout_s`` for the first message, then drains what
        is already queued (bounded by ``max_messages``).  The deadline holds
        while data keeps arriving, and a flood does not hold back what came:
        reading stops once at least :data:`MIN_DRAIN` datagrams / chunks were
        read and either a message is in hand or ``timeout_s`` has passed (a
        flood of datagrams delays the return by at most that many parses,
        each bounded, see :mod:`.framing`).  Never raises for bad input.
        Each message also carries its peer (:func:`peer_of`).
        """
        if time_s is not None:
            self.time_s = time_s
        signing = self.signing
        if signing is not None and time.monotonic() - self._signing_tick > 1.0:
            self._signing_tick = time.monotonic()
            signing.tick()
        out: list = []
        deadline = time.monotonic() + max(timeout_s, 0.0)
        chunks_read = 0
        for _ in range(MAX_READ_CALLS):  # bounded by the deadline in practice
            now = time.monotonic()
            if chunks_read >= MIN_DRAIN and (out or now >= deadline):
                break  # a flood that never lets the queue empty holds back neither what came nor the deadline
            wait = max(deadline - now, 0.0) if not out else 0.0
            chunks = self._read(wait)
            drained = self._read_drained
            if not chunks:
                if out or time.monotonic() >= deadline:
                    break
                continue
            chunks_read += len(chunks)
            tlog = self.tlog
            for parser, data, stream, peer in chunks:
                frames = parser.feed(data, stream=stream)
                if not frames:
                    continue
                self._heard(peer)
                if signing is not None:  # refused: counted in signing.counters, never logged nor handled
                    frames = [(msg, frame) for msg, frame in frames if signing.accept(msg.get_msgId(), frame)]
                if tlog is not None and frames:
                    record = getattr(tlog, "write_received_many", None)
                    if record is not None:
                        record(self.time_s, [frame for _, frame in frames])  # a flood is counted there, not stored
                    else:
                        one = getattr(tlog, "write_received", tlog.write)
                        for _, frame in frames:
                            one(self.time_s, frame)
                for msg, _ in frames:
                    setattr(msg, PEER_ATTR, peer)
                    out.append((msg, peer))
            if len(out) >= max_messages or (out and drained):
                break  # (drained: the queue was empty after these; asking again costs a system call)
        return out

    def recv(self, timeout_s: float = 0.0, time_s: float | None = None, max_messages: int = 4096) -> list:
        """Messages only (see :meth:`recv_from`; :func:`peer_of` gives each
        one's peer)."""
        return [m for m, _ in self.recv_from(timeout_s, time_s, max_messages)]

    def _read(self, wait_s: float) -> list[tuple[FrameParser, bytes, bool, object]]:
        """``(parser, data, is_stream, peer)`` chunks received within ``wait_s``."""
        raise NotImplementedError

    def _heard(self, peer) -> None:
        """``peer`` sent at least one well-formed frame (``udpin``: it joins or
        refreshes the peer table; elsewhere peers are connections or the one
        remote)."""

    def pin_peer(self, peer) -> None:
        """Never forget ``peer`` (``udpin``'s peer table; a no-op where peers
        are connections or the one remote)."""

    def unpin_peer(self, peer) -> None:
        """Undo :meth:`pin_peer`."""

    @property
    def local_address(self) -> tuple[str, int]:
        raise NotImplementedError

    @property
    def peers(self) -> list:
        raise NotImplementedError

    def close(self) -> None:
        if self.tlog is not None:
            self.tlog.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Coalesced:
    """:meth:`Transport.coalesced`'s block (a class: a generator's context manager costs ~1.5 us a
    period more)."""

    __slots__ = ("transport", "outer")

    def __init__(self, transport: Transport) -> None:
        self.transport, self.outer = transport, False

    def __enter__(self) -> Transport:
        t = self.transport
        self.outer = t._coalesce is not None  # nested: joins the outer block
        if not self.outer:
            t._coalesce = {}
            t._tlog_pending = []
        return t

    def __exit__(self, *exc) -> bool:
        if not self.outer:
            self.transport._end_coalesce()
        return False


def _spin_budget_s() -> float:
    """The spin budget [s]: ``HALE_SITL_SPIN_US`` (microseconds; 0: no spin), else :data:`DEFAULT_SPIN_US`."""
    text = os.environ.get("HALE_SITL_SPIN_US", "").strip()
    if not text:
        return DEFAULT_SPIN_US * 1e-6
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"HALE_SITL_SPIN_US={text!r}: expected a number of microseconds (0: no spin)") from None
    if not (value >= 0 and value <= 1e6):
        raise ValueError(f"HALE_SITL_SPIN_US={text!r}: expected 0 .. 1000000 microseconds")
    return value * 1e-6


DEFAULT_SPIN_US = 1000.0
"""Lockstep receive: how long a wait for the peer polls the socket before it blocks [us]
(:class:`SpinWait`). On by default: a blocking wake-up costs ~35-45 us a wait on this VM, and on
a quiet 2-core machine the spin took ``fly --fast`` from ~4.5x to ~6x (full) and ~8x (estimated),
with two flies at once no slower and the test suite 13 % faster (docs/runtime.md).
``HALE_SITL_SPIN_US=0`` turns it off, ``=N`` sets N us (both processes of ``hale-sitl fly``
inherit it)."""
SPIN_MISS_LIMIT = 8
"""Consecutive waits outlasting the spin after which the spin pauses (the peer answers slower
than the budget: real time, a paused or silent peer)."""
SPIN_PROBE_EVERY = 64
"""While paused, one wait in this many spins again (and a caught datagram resumes the spin)."""


class SpinWait:
    """Bounded spin-then-block receive of a lockstep link.

    A blocking wait for the peer's answer costs a scheduler wake-up (tens of microseconds on a
    VM, and on a busy machine the woken process may have to wait for a CPU); polling the
    non-blocking socket for up to ``budget_s`` first finds an answer that comes within the budget
    without one.  Each empty poll yields the CPU (``os.sched_yield``), so a peer runnable on the
    same CPU goes first.  After :data:`SPIN_MISS_LIMIT` consecutive waits longer than the budget
    the spin pauses (only one wait in :data:`SPIN_PROBE_EVERY` spins) until a spin catches a
    datagram again: a peer that answers slower than the budget (real time, a silent peer) costs
    no CPU.  Message content and order never depend on it: only when a datagram is read.
    """

    def __init__(self, budget_s: float) -> None:
        if not (budget_s >= 0 and math.isfinite(budget_s)):
            raise ValueError(f"spin budget must be a finite time >= 0 s (got {budget_s})")
        self.budget_s = float(budget_s)
        self.misses = 0
        """Consecutive waits that outlasted the spin."""
        self.caught = 0
        """Datagrams the spin found (no blocking wait)."""
        self.blocked = 0
        """Waits that went on to block."""
        self._paused = 0

    def first(self, sock, wait_s: float):
        """A datagram ``(data, address)`` that arrived within ``min(budget, wait_s)``, or None
        (then the caller blocks for the rest of ``wait_s``); returns the time spent too."""
        if self.budget_s <= 0:
            return None, 0.0
        if self.misses >= SPIN_MISS_LIMIT:
            self._paused += 1
            if self._paused % SPIN_PROBE_EVERY:
                return None, 0.0
        clock, recv, yield_cpu = time.perf_counter, sock.recvfrom, os.sched_yield
        t0 = clock()
        stop = t0 + min(self.budget_s, wait_s)
        for _ in range(10**9):  # bounded by the budget
            try:
                got = recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                got = None
            except ConnectionError:
                continue
            if got is not None:
                self.misses = 0
                self.caught += 1
                return got, clock() - t0
            now = clock()
            if now >= stop:
                break
            yield_cpu()
        self.misses += 1
        self.blocked += 1
        return None, clock() - t0


def _datagrams(sock, wait_s, spin: SpinWait | None = None):
    """Up to READ_BATCH datagrams (data, address) waiting on a UDP socket.

    Waits at most ``wait_s`` for the first (``wait_s <= 0``: no wait, and no
    ``select`` either: the socket is asked directly); with ``spin`` it polls
    the socket first (:class:`SpinWait`), then blocks for the rest.  An ICMP
    error from an earlier send (port unreachable) is skipped, never raised.
    Fewer than READ_BATCH datagrams returned means the socket was found empty
    after them.
    """
    out = []
    if wait_s > 0:
        got, spent = spin.first(sock, wait_s) if spin is not None else (None, 0.0)
        if got is not None:
            out.append(got)
        else:
            ready, _, _ = select.select([sock], [], [], max(wait_s - spent, 0.0))
            if not ready:
                return []
    for _ in range(READ_BATCH - len(out)):
        try:
            out.append(sock.recvfrom(MAX_DATAGRAM))
        except (BlockingIOError, InterruptedError):
            break
        except ConnectionError:
            continue
    return out


def _big_receive_buffer(sock) -> None:
    """Ask for a :data:`RCVBUF_BYTES` receive buffer (best effort)."""
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
    except OSError:
        pass  # a smaller buffer only means earlier drops under a flood


def _bound_udp_socket(host: str, port: int, shared: bool) -> socket.socket:
    """A non-blocking UDP socket bound to ``host:port`` (port 0: any free one).

    ``shared``: bound with ``SO_REUSEPORT`` so that lanes can join it, after
    a plain socket has taken the port first: that bind fails exactly as an
    exclusive one would ("address in use") if anybody holds the port, and it
    fixes the port a request for port 0 gets.
    """
    if shared:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind((host, port))
            host, port = probe.getsockname()[:2]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        if shared:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        _big_receive_buffer(sock)
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    sock.setblocking(False)
    return sock


def _lane_socket(main: socket.socket, peer) -> socket.socket:
    """A socket on ``main``'s port connected to ``peer``: the kernel gives it
    ``peer``'s datagrams (a connected socket is the most specific match)."""
    lane = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        lane.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        _big_receive_buffer(lane)
        lane.bind(main.getsockname())
        lane.connect(peer)
    except OSError:
        lane.close()
        raise
    lane.setblocking(False)
    return lane


class _UdpTransport(Transport):
    """What both UDP transports share: one socket."""

    _sock: socket.socket

    @property
    def local_address(self):
        return self._sock.getsockname()

    def close(self):
        super().close()
        self._sock.close()


class UdpServerTransport(_UdpTransport):
    """``udpin``: bind HOST:PORT, answer every peer that has sent to us.

    The peer table holds at most ``max_peers`` addresses: a peer silent for
    ``peer_timeout_s`` [s of wall time] is forgotten, and when a new one
    arrives at a full table the least recently heard is forgotten first.  A
    pinned peer (:meth:`pin_peer`, e.g. the HIL link's autopilot) is never
    forgotten, so a flood of other senders cannot push it out.

    Lanes (Linux, ``HALE_SITL_LANES=1``; :data:`LANES`).  A pinned peer also gets a *lane*: a second socket bound
    to the same port (``SO_REUSEPORT``) and connected to the peer, so the
    kernel hands the peer's datagrams to the lane and everybody else's to
    the main socket.  A receive waits on the lanes only: what other senders
    send is read (and counted, parsed, dropped or handled) without a wait,
    in bounded batches, whenever the link is read, so a garbage flood on the
    port no longer wakes a lockstep wait once per datagram.  The port stays
    exclusive: before binding, a plain socket checks that nobody holds it,
    and a plain bind of a later program fails as before.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 4560, *, max_peers: int = MAX_UDP_PEERS,
                 peer_timeout_s: float = DEFAULT_PEER_TIMEOUT_S, **kwargs) -> None:
        if not (isinstance(max_peers, int) and max_peers >= 1):
            raise ValueError(f"max_peers must be an integer >= 1 (got {max_peers!r})")
        if not peer_timeout_s > 0:
            raise ValueError(f"peer_timeout_s must be > 0 s (got {peer_timeout_s})")
        super().__init__(**kwargs)
        self._sock = _bound_udp_socket(host, port, shared=LANES)
        self.max_peers, self.peer_timeout_s = max_peers, peer_timeout_s
        self._peers: OrderedDict = OrderedDict()  # address -> wall time last heard, oldest first
        self._pinned: set = set()
        self._lanes: dict = {}  # pinned address -> its connected socket (see the class doc)
        self._backlog: list = []  # chunks read from a lane as it closed, returned by the next read
        self._parser = FrameParser(self.counters, light=self.light_messages)

    def pin_peer(self, peer) -> None:
        """Keep ``peer`` in the table whatever the silence or the other peers
        (it is added if not there yet; pinned peers count against
        ``max_peers`` but are never the ones forgotten)."""
        self._pinned.add(peer)
        if peer not in self._peers:
            self._peers[peer] = time.monotonic()
            self._trim(time.monotonic())
        if LANES and peer not in self._lanes:
            try:
                self._lanes[peer] = _lane_socket(self._sock, peer)
            except OSError:
                pass  # no lane: the peer's datagrams come on the main socket, as without lanes

    def unpin_peer(self, peer) -> None:
        """Let ``peer`` expire / be replaced like any other again."""
        self._pinned.discard(peer)
        lane = self._lanes.pop(peer, None)
        if lane is not None:
            # datagrams already queued on the lane are read before it closes
            for data, _ in _datagrams(lane, 0.0):
                self._backlog.append((self._parser, data, False, peer))
            lane.close()

    @property
    def pinned_peers(self) -> list:
        return list(self._pinned)

    def _trim(self, now: float) -> None:
        """Forget silent peers, then the least recently heard over ``max_peers``."""
        stale = now - self.peer_timeout_s
        for addr, heard in list(self._peers.items()):  # oldest first: stop at the first fresh one
            if heard > stale:
                break
            if addr not in self._pinned:
                del self._peers[addr]
                self._forget(addr)
        if len(self._peers) > self.max_peers:
            for addr in list(self._peers):
                if len(self._peers) <= self.max_peers:
                    break
                if addr not in self._pinned:
                    del self._peers[addr]
                    self._forget(addr)

    def _read(self, wait_s):
        chunks, self._backlog = self._backlog, []
        if self._lanes:
            # only the pinned peers wake a wait; the others are read as they come.  The main
            # socket's datagrams go first: a pinned peer's datagrams queued there before its lane
            # opened are older than any on the lane, and its order is the lockstep's
            self._read_drained = False
            ready, _, _ = select.select(list(self._lanes.values()), [], [], 0.0 if chunks else wait_s)
            chunks += [(self._parser, data, False, addr) for data, addr in _datagrams(self._sock, 0.0)]
            for peer, lane in self._lanes.items():
                if lane in ready:
                    chunks += [(self._parser, data, False, peer) for data, _ in _datagrams(lane, 0.0)]
        else:
            got = _datagrams(self._sock, wait_s, self.spin)
            self._read_drained = len(got) < READ_BATCH
            chunks += [(self._parser, data, False, addr) for data, addr in got]
        self._trim(time.monotonic())
        return chunks

    def _heard(self, peer) -> None:
        # Only a sender of a well-formed frame becomes a peer: garbage never
        # earns telemetry, a reply or a place in the table.
        self._peers.pop(peer, None)
        self._peers[peer] = time.monotonic()
        if len(self._peers) > self.max_peers:
            self._trim(self._peers[peer])

    def _targets(self, peer):
        return list(self._peers) if peer is None else [peer]

    def _send_to(self, data, peer):
        try:
            self._sock.sendto(data, peer)
        except OSError:
            self.counters.send_errors += 1

    @property
    def peers(self):
        return list(self._peers)

    @property
    def lanes(self) -> list:
        """Pinned peers that have their own socket (see the class doc)."""
        return list(self._lanes)

    def close(self):
        for lane in self._lanes.values():
            lane.close()
        self._lanes.clear()
        super().close()


class UdpClientTransport(_UdpTransport):
    """``udpout``: send to HOST:PORT; receive only from it."""

    def __init__(self, host: str, port: int, **kwargs) -> None:
        super().__init__(**kwargs)
        self._remote = (host, port)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        _big_receive_buffer(self._sock)
        self._sock.bind((host if host in ("127.0.0.1", "localhost") else "0.0.0.0", 0))
        self._sock.setblocking(False)
        self._parser = FrameParser(self.counters, light=self.light_messages)

    def _read(self, wait_s):
        got = _datagrams(self._sock, wait_s, self.spin)
        self._read_drained = len(got) < READ_BATCH
        return [(self._parser, data, False, self._remote) for data, addr in got if addr[1] == self._remote[1]]

    def _targets(self, peer):
        return [self._remote]  # one remote: every message goes to it

    def _send_to(self, data, peer):
        try:
            self._sock.sendto(data, self._remote)
        except OSError:
            self.counters.send_errors += 1

    @property
    def peers(self):
        return [self._remote]



class TcpServerTransport(Transport):
    """``tcpin``: listen on HOST:PORT; accept clients; send to all of them
    (or to one: its peer is the client's address)."""

    SEND_TIMEOUT_S = 1.0

    def __init__(self, host: str = "127.0.0.1", port: int = 4560, **kwargs) -> None:
        super().__init__(**kwargs)
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listen.bind((host, port))
        self._listen.listen(4)
        self._listen.setblocking(False)
        self._clients: dict = {}  # socket -> (FrameParser, peer address)
        self._by_peer: dict = {}  # peer address -> socket

    def _accept(self):
        for _ in range(8):
            try:
                conn, addr = self._listen.accept()
            except (BlockingIOError, InterruptedError):
                return
            conn.settimeout(self.SEND_TIMEOUT_S)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            _big_receive_buffer(conn)
            self._clients[conn] = (FrameParser(self.counters, light=self.light_messages), addr)
            self._by_peer[addr] = conn

    def _drop(self, conn):
        entry = self._clients.pop(conn, None)
        if entry is not None:
            self._by_peer.pop(entry[1], None)
            self._forget(entry[1])
        conn.close()

    def wait_for_client(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` [s] for a first client; True if one is
        connected."""
        if not self._clients:
            select.select([self._listen], [], [], max(timeout_s, 0.0))
            self._accept()
        return bool(self._clients)

    def _read(self, wait_s):
        ready, _, _ = select.select([self._listen, *self._clients], [], [], wait_s)
        chunks = []
        for sock in ready:
            if sock is self._listen:
                self._accept()
                continue
            try:
                data = sock.recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError, socket.timeout):
                continue
            except OSError:
                self._drop(sock)
                continue
            if not data:
                self._drop(sock)
                continue
            parser, addr = self._clients[sock]
            chunks.append((parser, data, True, addr))
        return chunks

    def _targets(self, peer):
        if peer is None:
            return list(self._by_peer)
        return [peer] if peer in self._by_peer else []

    def _send_to(self, data, peer):
        conn = self._by_peer.get(peer)
        if conn is None:
            self.counters.send_errors += 1
            return
        try:
            conn.sendall(data)
        except OSError:
            self.counters.send_errors += 1
            self._drop(conn)

    @property
    def local_address(self):
        return self._listen.getsockname()

    @property
    def peers(self):
        return list(self._by_peer)

    def close(self):
        super().close()
        for conn in list(self._clients):
            self._drop(conn)
        self._listen.close()


def open_link(url: str = DEFAULT_URL, *, system_id: int = 1, component_id: int = 1,
              tlog: TlogWriter | None = None, peer_timeout_s: float = DEFAULT_PEER_TIMEOUT_S,
              max_peers: int = MAX_UDP_PEERS, signing_key: bytes | None = None,
              light_messages: bool = False) -> Transport:
    """Open a link from a connection string (see module docstring).

    Parameters
    ----------
    url : str
        ``udpin:HOST:PORT``, ``udpout:HOST:PORT`` or ``tcpin:HOST:PORT``.
    system_id, component_id : int
        Our MAVLink identity.
    tlog : TlogWriter, optional
        Records both directions.
    peer_timeout_s, max_peers
        ``udpin`` only: the peer table (see :class:`UdpServerTransport`).
    signing_key : bytes, optional
        MAVLink 2 signing key (32 bytes; :meth:`Transport.set_signing_key`).
    light_messages : bool
        The HIL period's messages received as light records (see :class:`Transport`).
    """
    kind, host, port = parse_url(url)
    kwargs = dict(system_id=system_id, component_id=component_id, tlog=tlog, light_messages=light_messages)
    if kind == "udpin":
        link = UdpServerTransport(host, port, max_peers=max_peers, peer_timeout_s=peer_timeout_s, **kwargs)
    elif kind == "udpout":
        link = UdpClientTransport(host, port, **kwargs)
    else:
        link = TcpServerTransport(host, port, **kwargs)
    if signing_key is not None:
        link.set_signing_key(signing_key)
    return link
