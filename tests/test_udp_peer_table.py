"""``udpin``'s peer table: silent peers expire, the autopilot is pinned.

Without pinning, a flood of other senders (20 ground stations sending
HEARTBEAT as fast as they can) fills the 16-entry table between two of the
autopilot's messages, pushes the autopilot out, and the plant's HIL_SENSOR
no longer reaches it: the lockstep run stalls and ends "link lost".  The HIL
link pins the address of the autopilot it locked onto.
"""

import multiprocessing
import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")

import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from hale_sitl.mavlink import HilLink  # noqa: E402
from hale_sitl.mavlink import transport  # noqa: E402
from hale_sitl.mavlink.transport import LANES_AVAILABLE, MAX_UDP_PEERS, open_link  # noqa: E402
from hale_sitl.runtime.loop import RunLoop  # noqa: E402
from hale_sitl.runtime.plant import PlantConfig, make_plant  # noqa: E402
from hale_sitl.sensors.models import SensorConfig  # noqa: E402
from tests.test_hil_loop import px4_client  # noqa: E402

N_FLOODERS = 20


def heartbeat_packet(sysid):
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=190)
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3).pack(mav)


def senders(link, n):
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    return socks


def pump(link, pred, timeout_s=3.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not pred():
        link.recv(0.01)
    return pred()


def test_silent_peers_expire_pinned_ones_stay():
    link = open_link("udpin:127.0.0.1:0", peer_timeout_s=0.3)
    a, b = senders(link, 2)
    try:
        for s in (a, b):
            s.sendto(heartbeat_packet(200), link.local_address)
        assert pump(link, lambda: len(link.peers) == 2)
        pinned = a.getsockname()
        link.pin_peer(pinned)
        time.sleep(0.4)
        link.recv(0.01)
        assert link.peers == [pinned]  # b expired, a is pinned
        link.unpin_peer(pinned)
        time.sleep(0.4)
        link.recv(0.01)
        assert link.peers == []
        # a pinned address is a peer at once, even before it has sent anything
        link.pin_peer(("127.0.0.1", 9))
        assert link.peers == [("127.0.0.1", 9)]
    finally:
        a.close()
        b.close()
        link.close()
    with pytest.raises(ValueError, match="peer_timeout_s"):
        open_link("udpin:127.0.0.1:0", peer_timeout_s=0.0)


def test_a_full_table_forgets_the_least_recently_heard_but_never_a_pinned_peer():
    link = open_link("udpin:127.0.0.1:0")
    socks = senders(link, MAX_UDP_PEERS + 5)
    try:
        pinned = socks[0].getsockname()
        socks[0].sendto(heartbeat_packet(200), link.local_address)
        assert pump(link, lambda: pinned in link.peers)
        link.pin_peer(pinned)
        for s in socks[1:]:
            s.sendto(heartbeat_packet(201), link.local_address)
            link.recv(0.05)
        assert len(link.peers) == MAX_UDP_PEERS and pinned in link.peers
        assert link.peers[-1] == socks[-1].getsockname()  # the newest is there
        assert socks[1].getsockname() not in link.peers  # the oldest unpinned went first
    finally:
        for s in socks:
            s.close()
        link.close()


def test_a_sender_of_garbage_only_never_becomes_a_peer():
    """Garbage earns no telemetry: only a well-formed frame admits a sender."""
    link = open_link("udpin:127.0.0.1:0")
    junk, gcs = senders(link, 2)
    try:
        for payload in (b"\x00" * 40, b"\xfd" + bytes(range(60)), heartbeat_packet(7)[:-3], b"\xfe" * 2000):
            junk.sendto(payload, link.local_address)
        gcs.sendto(heartbeat_packet(200), link.local_address)
        assert pump(link, lambda: gcs.getsockname() in link.peers)
        link.recv(0.05)
        assert link.peers == [gcs.getsockname()]
        assert link.counters.dropped > 0
        # what the vehicle broadcasts reaches the station, not the junk sender
        link.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_GENERIC, 0, 0, 4, 3))
        gcs.settimeout(1.0)
        assert gcs.recv(512)[0] == 0xFD
        junk.settimeout(0.2)
        with pytest.raises(socket.timeout):
            junk.recv(512)
    finally:
        for s in (junk, gcs):
            s.close()
        link.close()


def flood(port, stop_path, n, max_wall_s=60.0):
    """``n`` ground stations, each sending HEARTBEAT, round after round."""
    socks = senders(None, n)
    packets = [heartbeat_packet(100 + i) for i in range(n)]
    deadline = time.monotonic() + max_wall_s
    try:
        while not os.path.exists(stop_path) and time.monotonic() < deadline:
            for s, pkt in zip(socks, packets):
                try:
                    s.sendto(pkt, ("127.0.0.1", port))
                except OSError:
                    pass
            time.sleep(0.001)
    finally:
        for s in socks:
            s.close()


def test_twenty_extra_heartbeat_senders_do_not_push_the_autopilot_out(tmp_path):
    plant = make_plant(PlantConfig(sensors=SensorConfig(noise=False)), log_dir=tmp_path / "log")
    hil = HilLink("udpin:127.0.0.1:0")
    port = hil.transport.local_address[1]
    stop = str(tmp_path / "stop")
    ctx = multiprocessing.get_context("fork")
    ap = ctx.Process(target=px4_client, args=(f"udpout:127.0.0.1:{port}", str(tmp_path / "c.npz"),
                                              [float(v) for v in plant.trim_command], 2.0))
    ap.start()
    flooders = None
    notes = []
    try:
        deadline = time.monotonic() + 20.0
        while hil.autopilot_sysid is None and time.monotonic() < deadline:
            hil.poll(0.01)
        assert hil.autopilot_sysid == 1
        flooders = ctx.Process(target=flood, args=(port, stop, N_FLOODERS))
        flooders.start()
        deadline = time.monotonic() + 10.0
        while len(hil.transport.peers) < MAX_UDP_PEERS and time.monotonic() < deadline:
            hil.poll(0.01)
        assert len(hil.transport.peers) == MAX_UDP_PEERS  # the table is full of flooders
        # lockstep_timeout_s 3 s, not the default 0.5: on a loaded machine (load 7, xdist) draining the
        # flood queued ahead of the autopilot's answer took longer than 0.5 s of wall time and counted as a
        # silence although the answer came.  An autopilot pushed out of the table never answers: that is
        # still a silence (3 s), and the stall timeout ends the run.
        loop = RunLoop(plant, "lockstep", hil=hil, connect_timeout_s=20.0, lockstep_timeout_s=3.0,
                       stall_timeout_s=15.0, notice=notes.append)
        stats = loop.run(2.0)
        peers = hil.transport.peers
    finally:
        open(stop, "w").close()
        plant.close()
        for proc in (ap, flooders):
            if proc is not None:
                proc.join(timeout=30.0)
                if proc.is_alive():
                    proc.terminate()
        hil.close()
    assert ap.exitcode == 0
    assert stats.steps == 500 and stats.autopilot_silences == 0, notes
    assert hil.autopilot_peer in peers and len(peers) <= MAX_UDP_PEERS
    assert hil.transport.pinned_peers == [hil.autopilot_peer]
    assert hil.stats.foreign_dropped == 0  # heartbeats only: nothing to drop


def _reads_during_a_wait(link, wait_s=0.4, n_garbage=1500):
    """How many waiting socket reads (wake-ups) one ``recv(wait_s)`` makes
    while another socket sends ``n_garbage`` datagrams of garbage to the link,
    spread over the wait (reads without a wait, the bounded drain of what is
    queued, are not wake-ups)."""
    calls = []
    read = link._read

    def counted(wait):
        if wait > 0:
            calls.append(wait)
        return read(wait)

    link._read = counted
    junk = senders(link, 1)[0]
    stop = [False]

    def spray():
        for i in range(n_garbage):
            if stop[0]:
                break
            junk.sendto(b"\x00\x01garbage" * 8, link.local_address)
            if i % 50 == 0:
                time.sleep(wait_s / (n_garbage / 50) * 0.8)

    import threading

    thread = threading.Thread(target=spray)
    dropped_before = link.counters.dropped
    thread.start()
    try:
        assert link.recv(wait_s) == []  # garbage only: no message
    finally:
        stop[0] = True
        thread.join()
        junk.close()
        link._read = read
    link.recv(0.05)  # the rest of the garbage, read without waiting
    return len(calls), link.counters.dropped - dropped_before


@pytest.fixture
def lanes(monkeypatch):
    """Lanes on (they are off unless HALE_SITL_LANES=1), for the link opened in the test."""
    monkeypatch.setattr(transport, "LANES", True)


@pytest.mark.skipif(not LANES_AVAILABLE, reason="lanes need Linux's SO_REUSEPORT")
def test_garbage_from_others_does_not_wake_a_wait_for_the_pinned_peer(lanes):
    """The autopilot's lane: a flood on the port is read in batches, not one
    wake-up per datagram (the per-datagram wake-up was the plant's cost of a
    5,000 datagrams/s flood, issue 12); without a pin, every datagram wakes
    the wait (the control that shows the count can tell the difference)."""
    link = open_link("udpin:127.0.0.1:0")
    autopilot = senders(link, 1)[0]
    address = autopilot.getsockname()
    try:
        unpinned_reads, unpinned_dropped = _reads_during_a_wait(link)
        link.pin_peer(address)
        assert link.lanes == [address]
        pinned_reads, pinned_dropped = _reads_during_a_wait(link)
        # the pinned peer is still heard, on its lane, as itself
        autopilot.sendto(heartbeat_packet(1), link.local_address)
        got = link.recv_from(1.0)
    finally:
        autopilot.close()
        link.close()
    assert unpinned_reads > 30, unpinned_reads  # woken again and again
    assert pinned_reads <= 2, pinned_reads  # one wait that times out
    assert unpinned_dropped > 0 and pinned_dropped > 0  # the garbage was read and counted both times
    assert [(m.get_type(), peer) for m, peer in got] == [("HEARTBEAT", address)]


@pytest.mark.skipif(not LANES_AVAILABLE, reason="lanes need Linux's SO_REUSEPORT")
def test_the_port_stays_exclusive_and_others_are_still_heard_beside_a_lane(lanes):
    link = open_link("udpin:127.0.0.1:0")
    autopilot, station = senders(link, 2)
    try:
        link.pin_peer(autopilot.getsockname())
        # nobody else can bind the port: not a plain socket, not a second link
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
            with pytest.raises(OSError):
                other.bind(link.local_address)
        with pytest.raises(OSError):
            open_link(f"udpin:127.0.0.1:{link.local_address[1]}")
        # a station beside the pinned autopilot is heard on the main socket
        station.sendto(heartbeat_packet(200), link.local_address)
        autopilot.sendto(heartbeat_packet(1), link.local_address)
        got = []
        deadline = time.monotonic() + 2.0
        while len(got) < 2 and time.monotonic() < deadline:
            got += [(m.get_srcSystem(), peer) for m, peer in link.recv_from(0.1)]
        assert sorted(got) == [(1, autopilot.getsockname()), (200, station.getsockname())]
        # unpinning closes the lane; what was queued on it is not lost
        autopilot.sendto(heartbeat_packet(1), link.local_address)
        time.sleep(0.05)
        link.unpin_peer(autopilot.getsockname())
        assert link.lanes == []
        assert [m.get_srcSystem() for m in link.recv(0.5)] == [1]
        autopilot.sendto(heartbeat_packet(1), link.local_address)  # and later ones come on the main socket
        assert [m.get_srcSystem() for m in link.recv(0.5)] == [1]
    finally:
        autopilot.close()
        station.close()
        link.close()


@pytest.mark.skipif(not LANES_AVAILABLE, reason="lanes need Linux's SO_REUSEPORT")
def test_a_flood_that_never_lets_the_queue_empty_does_not_hold_back_the_autopilot(lanes):
    """A flat-out flood keeps the socket's queue full; the receive used to read
    on until its deadline once it had the answer (the lockstep period then
    took the whole wait: 0 simulated s in a 10 s flat-out phase of the soak).
    Now it returns once the answer is in hand and a bounded drain is done.
    (With a lane: without one the kernel drops the autopilot's datagrams with
    the flood's once the shared queue is full.)"""
    link = open_link("udpin:127.0.0.1:0")
    autopilot = senders(link, 1)[0]
    address = autopilot.getsockname()
    link.pin_peer(address)
    stop = [False]

    def flat_out():
        junk = senders(link, 1)[0]
        try:
            while not stop[0]:
                try:
                    junk.sendto(b"\xfd\x00garbage" * 20, link.local_address)
                except OSError:
                    pass
        finally:
            junk.close()

    import threading

    thread = threading.Thread(target=flat_out, daemon=True)
    thread.start()
    try:
        time.sleep(0.3)  # the queue is full by now
        returns = []
        for _ in range(3):
            autopilot.sendto(heartbeat_packet(1), link.local_address)
            t0 = time.monotonic()
            got = []
            while not got and time.monotonic() - t0 < 10.0:
                got = [m for m in link.recv(5.0) if m.get_srcSystem() == 1]
            returns.append(time.monotonic() - t0)
            assert got, "the autopilot's message was lost in the flood"
    finally:
        stop[0] = True
        thread.join(timeout=5)
        autopilot.close()
        link.close()
    assert max(returns) < 2.5, returns  # it was the whole 5 s deadline
    assert link.counters.dropped > 0
