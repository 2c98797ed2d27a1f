#!/usr/bin/env python3
"""What a garbage flood on the HIL port costs the plant per lockstep round trip (not a test).

A stand-in autopilot (another process, echoing one HEARTBEAT for every datagram it gets) answers
an ``udpin`` link the way the bundled autopilot answers the plant; the link pins it as the HIL
link pins its autopilot.  A third process sends the soak's garbage pool (tools/soak.py: random,
mutated, truncated, framed-in-garbage, start-byte salad) to the port at ``--rate`` datagrams/s.
For each case (no flood / flood) x (lane off / lane on: docs/mavlink.md, transport) it prints the
link side's CPU and wall time per round trip and, per flood case, the extra CPU per garbage
datagram.  The parse alone (``FrameParser.feed`` on the pool, best of 7) is printed first.

Usage: ``python tools/bench_flood.py [--rate 5000] [--trips 3000] [--json]`` (loopback only,
bounded by ``--trips``).  Compare figures as ratios within one run: the machine is shared.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import socket
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from hale_sitl.mavlink import transport  # noqa: E402
from hale_sitl.mavlink.framing import FrameParser, LinkCounters  # noqa: E402

HOST = "127.0.0.1"
LANES_AVAILABLE = transport.LANES_AVAILABLE


def _heartbeat(sysid: int) -> bytes:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_GENERIC, 0, 0, 4, 3).pack(mav)


def _pool():
    import soak

    return soak.garbage_pool(np.random.default_rng(12))


def _echo(port: int, stop) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(0.2)
    pkt = _heartbeat(1)
    s.sendto(pkt, (HOST, port))
    while not stop.is_set():
        try:
            s.recv(4096)
        except socket.timeout:
            continue
        s.sendto(pkt, (HOST, port))


def _garbage(port: int, rate: float, stop) -> None:
    pool = _pool()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t0, n = time.monotonic(), 0
    while not stop.is_set():
        target = rate * (time.monotonic() - t0)
        while n < target:
            s.sendto(pool[n % len(pool)], (HOST, port))
            n += 1
        time.sleep(0.001)


def round_trips(lanes: bool, rate: float, trips: int) -> dict:
    transport.LANES = lanes
    link = transport.open_link(f"udpin:{HOST}:0")
    port = link.local_address[1]
    stop = mp.Event()
    echo = mp.Process(target=_echo, args=(port, stop))
    echo.start()
    flood = mp.Process(target=_garbage, args=(port, rate, stop)) if rate > 0 else None
    try:
        deadline = time.monotonic() + 10.0
        while not link.peers and time.monotonic() < deadline:
            link.recv(0.1)
        peer = link.peers[0]
        link.pin_peer(peer)
        if flood is not None:
            flood.start()
        time.sleep(0.3)
        frame = _heartbeat(9)
        c0, w0 = time.process_time(), time.monotonic()
        for _ in range(trips):
            link._send_to(frame, peer)
            for _ in range(100):
                if link.recv(1.0):
                    break
        c1, w1 = time.process_time(), time.monotonic()
    finally:
        stop.set()
        echo.join(timeout=5)
        if flood is not None:
            flood.join(timeout=5)
        link.close()
    return {"lanes": lanes, "rate": rate, "cpu_us": (c1 - c0) / trips * 1e6, "wall_us": (w1 - w0) / trips * 1e6}


def parse_cost_us() -> float:
    pool, parser = _pool(), FrameParser(LinkCounters())
    costs = []
    for data in pool:
        best = 1e9
        for _ in range(7):
            t = time.perf_counter()
            parser.feed(data)
            best = min(best, time.perf_counter() - t)
        costs.append(best)
    return float(np.mean(costs)) * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate", type=float, default=5000.0, help="garbage datagrams per second (5000)")
    ap.add_argument("--trips", type=int, default=3000, help="round trips per case (3000)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if not (0 < args.rate <= 50_000 and 10 <= args.trips <= 100_000):
        ap.error("--rate must be in (0, 50000] and --trips in 10 .. 100000")
    if not LANES_AVAILABLE:
        print("note: this OS has no lanes (Linux SO_REUSEPORT); 'lane on' equals 'lane off'")
    load0 = os.getloadavg()[0]
    res = {"parse_us_per_datagram": parse_cost_us(), "cases": []}
    for rate in (0.0, args.rate):
        for lanes in (False, True):
            res["cases"].append(round_trips(lanes and LANES_AVAILABLE, rate, args.trips))
    transport.LANES = False
    res["load"] = (load0, os.getloadavg()[0])
    clean = {c["lanes"]: c for c in res["cases"] if c["rate"] == 0}
    for c in res["cases"]:
        if c["rate"] > 0:
            per_trip = c["rate"] * c["wall_us"] * 1e-6  # garbage datagrams per round trip
            c["extra_cpu_us_per_datagram"] = (c["cpu_us"] - clean[c["lanes"]]["cpu_us"]) / max(per_trip, 1e-9)
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    print(f"machine: {os.cpu_count()} cores, load {res['load'][0]:.2f} -> {res['load'][1]:.2f}")
    print(f"parse of the soak's garbage pool: {res['parse_us_per_datagram']:.1f} us per datagram (best of 7)")
    print(f"{'flood /s':>9s} {'lane':>5s} {'CPU us/trip':>12s} {'wall us/trip':>13s} {'extra CPU us/datagram':>22s}")
    for c in res["cases"]:
        extra = c.get("extra_cpu_us_per_datagram")
        print(f"{c['rate']:9.0f} {'on' if c['lanes'] else 'off':>5s} {c['cpu_us']:12.1f} {c['wall_us']:13.1f} "
              f"{'' if extra is None else f'{extra:22.1f}'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
