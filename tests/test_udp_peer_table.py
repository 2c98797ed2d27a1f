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
from hale_sitl.mavlink.transport import MAX_UDP_PEERS, open_link  # noqa: E402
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
