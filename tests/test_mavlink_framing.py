"""Bounded cost of bad input: framing and receiving.

A datagram full of start bytes (0xFE / 0xFD) used to cost one CRC check per
byte (174 ms for 65 kB of 0xFE); the parser now finds start bytes with
``bytes.find`` and gives up after a few dozen rejected ones.  The checks are
relative (the cost of a 65 kB datagram against a 6.5 kB one, and against one
good frame) with a generous absolute bound, so a slow shared machine does not
make them flaky.  ``recv(timeout)`` must return on time while a sender floods.
"""

import io
import os
import socket
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from hale_sitl.mavlink import framing  # noqa: E402
from hale_sitl.mavlink.framing import FrameParser, LinkCounters  # noqa: E402
from hale_sitl.mavlink.transport import RCVBUF_BYTES, open_link  # noqa: E402


def packet(msg, v1=False):
    buf = io.BytesIO()
    mav = M.MAVLink(buf, srcSystem=1, srcComponent=1)
    if v1:
        mav.WIRE_PROTOCOL_VERSION = "1.0"
    mav.send(msg, force_mavlink1=v1)
    return buf.getvalue()


GOOD = packet(M.MAVLink_hil_actuator_controls_message(123, [0.25] * 16, 0, 1))


def cost_s(data, repeat=7):
    """Best-of-``repeat`` wall time [s] of parsing one datagram."""
    best = np.inf
    for _ in range(repeat):
        parser = FrameParser(LinkCounters())
        t0 = time.perf_counter()
        parser.feed(data)
        best = min(best, time.perf_counter() - t0)
    return best


def good_frame_cost_s():
    parser = FrameParser(LinkCounters())
    best = np.inf
    for _ in range(7):
        t0 = time.perf_counter()
        for _ in range(100):
            parser.feed(GOOD)
        best = min(best, (time.perf_counter() - t0) / 100)
    return best


def no_magic(data):
    return data.replace(b"\xfe", b"\x00").replace(b"\xfd", b"\x00")


@pytest.mark.parametrize("kind", ["fe", "fd", "random"])
def test_a_65_kB_bad_datagram_costs_a_bounded_time(kind):
    rng = np.random.default_rng(7)

    def make(n):
        if kind == "random":
            return rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        return bytes([0xFE if kind == "fe" else 0xFD]) * n

    big, small = make(65000), make(6500)
    c_big, c_small, c_good = cost_s(big), cost_s(small), good_frame_cost_s()
    # the cost does not grow with the number of candidate start bytes (it did: x10)
    assert c_big < 3 * c_small + 2e-4, (c_big, c_small)
    # a few dozen frame checks, not thousands (before: ~20000 good-frame costs)
    assert c_big < 100 * c_good + 2e-4, (c_big, c_good)
    assert c_big < 5e-3  # generous: under 1 ms on an idle machine
    counters = LinkCounters()
    assert FrameParser(counters).feed(big) == []
    assert counters.received == 0 and counters.dropped > 0


def test_the_cut_short_datagram_is_counted():
    counters = LinkCounters()
    FrameParser(counters).feed(b"\xfe" * 65000)
    assert counters.scan_limited == 1
    assert counters.dropped_bad_crc + counters.dropped_malformed <= framing.MAX_BAD_CANDIDATES_DATAGRAM + 1


def test_the_datagram_budget_of_bad_start_bytes_is_exact_and_a_stream_has_more():
    """A datagram: a good frame behind MAX_BAD_CANDIDATES_DATAGRAM - 1 lone
    start bytes is found, behind that many it is dropped with the rest
    (counted); a TCP chunk resynchronises through up to MAX_BAD_CANDIDATES."""
    k = framing.MAX_BAD_CANDIDATES_DATAGRAM
    for lone, found in ((k - 1, True), (k, False)):
        counters = LinkCounters()
        got = FrameParser(counters).feed(b"\xfe" * lone + GOOD)
        assert bool(got) == found and counters.scan_limited == (0 if found else 1), (lone, counters)
    assert framing.MAX_BAD_CANDIDATES > k
    # complete frames of an unknown message id: each is one rejected candidate
    unknown = bytes([0xFD, 1, 0, 0, 0, 1, 1, 0xFF, 0xFF, 0xFF, 0, 0, 0])
    data = unknown * (framing.MAX_BAD_CANDIDATES - 1) + GOOD
    counters = LinkCounters()
    got = FrameParser(counters).feed(data, stream=True)
    assert [m.get_type() for m, _ in got] == ["HIL_ACTUATOR_CONTROLS"] and counters.scan_limited == 0
    counters = LinkCounters()
    assert FrameParser(counters).feed(data) == [] and counters.scan_limited == 1  # the same bytes as a datagram


def test_a_good_frame_after_garbage_in_the_same_datagram_is_found():
    rng = np.random.default_rng(3)
    truncated = GOOD[:-5]
    v1 = packet(M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, 4, 3), v1=True)
    cases = [
        truncated + GOOD,                                   # a truncated frame hides nothing
        b"\xfe" * 3 + b"\xfd" * 4 + GOOD,                   # a few lone start bytes (under the datagram budget)
        no_magic(rng.integers(0, 256, 60000, dtype=np.uint8).tobytes()) + GOOD,  # 60 kB of garbage
        v1[:-1] + b"\x00" + v1 + GOOD,                      # a bad-CRC v1 frame, a good v1, a good v2
    ]
    for data in cases:
        counters = LinkCounters()
        got = FrameParser(counters).feed(data)
        assert [m.get_type() for m, _ in got][-1] == "HIL_ACTUATOR_CONTROLS"
        assert got[-1][1] == GOOD
        assert counters.dropped > 0 and counters.scan_limited == 0
    # and the garbage before the good frame costs no more than the good frame
    # plus a bounded scan, however long it is
    long_garbage = no_magic(rng.integers(0, 256, 65000, dtype=np.uint8).tobytes()) + GOOD
    assert cost_s(long_garbage) < 50 * good_frame_cost_s() + 2e-4


def test_frames_per_datagram_are_capped():
    counters = LinkCounters()
    got = FrameParser(counters).feed(GOOD * (framing.MAX_FRAMES_PER_DATAGRAM + 10))
    assert len(got) == framing.MAX_FRAMES_PER_DATAGRAM and counters.scan_limited == 1
    # a TCP stream is not cut: every frame of a chunk is taken
    counters = LinkCounters()
    got = FrameParser(counters).feed(GOOD * (framing.MAX_FRAMES_PER_DATAGRAM + 10), stream=True)
    assert len(got) == framing.MAX_FRAMES_PER_DATAGRAM + 10 and counters.scan_limited == 0


def test_a_stream_of_start_bytes_is_dropped_and_the_stream_recovers():
    counters = LinkCounters()
    parser = FrameParser(counters)
    assert parser.feed(b"\xfe" * 65000, stream=True) == []
    got = parser.feed(GOOD, stream=True)
    assert len(got) == 1 and got[0][1] == GOOD


def flood(addr, stop, payload, max_s=10.0):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    end = time.monotonic() + max_s
    try:
        while not stop.is_set() and time.monotonic() < end:
            try:
                s.sendto(payload, addr)
            except OSError:
                time.sleep(0.001)
    finally:
        s.close()


@pytest.mark.parametrize("payload", [b"\xfe" * 65000, GOOD], ids=["start-bytes", "good-frames"])
def test_recv_returns_on_time_while_a_sender_floods(payload):
    link = open_link("udpin:127.0.0.1:0")
    stop = threading.Event()
    sender = threading.Thread(target=flood, args=(link.local_address, stop, payload), daemon=True)
    sender.start()
    try:
        time.sleep(0.2)  # the socket's queue is full by now
        for timeout in (0.0, 0.05, 0.3):
            t0, cpu0 = time.monotonic(), time.thread_time()
            link.recv(timeout)
            elapsed, cpu = time.monotonic() - t0, time.thread_time() - cpu0
            # The work recv does is bounded by its timeout: this thread's CPU time, which waiting for the
            # GIL (the flooding thread) or for a core (load 5 on the two shared cores: 0.24 s of wall
            # time for recv(0.05)) does not count.  A recv that drained the flood would work on for the
            # sender's 10 s, and one that slept past its timeout is caught by the wall-time bound.
            assert cpu < timeout + 0.1, (timeout, cpu)
            assert elapsed < timeout + 1.0, (timeout, elapsed)
        assert link.counters.received > 0 if payload == GOOD else link.counters.dropped > 0
    finally:
        stop.set()
        sender.join(timeout=5)
        link.close()


def test_udp_receive_buffer_is_large():
    link = open_link("udpin:127.0.0.1:0")
    try:
        size = link._sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    finally:
        link.close()
    try:
        rmem_max = int(open("/proc/sys/net/core/rmem_max").read())
    except OSError:
        pytest.skip("no /proc/sys/net/core/rmem_max: the buffer size is the OS's")
    assert size >= min(RCVBUF_BYTES, rmem_max)
