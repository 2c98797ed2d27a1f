#!/usr/bin/env python3
"""The HIL link's per-period Python work on the plant side, without sockets (not a test).

Per sensor period the plant builds HIL_SENSOR, WINGSENS, ELASTIC and, when due, HIL_GPS and
HIL_STATE_QUATERNION (``hale_sitl.mavlink.hil_payloads``) and takes the autopilot's
HIL_ACTUATOR_CONTROLS (``HilLink._handle`` of the light record its frame decodes to).  Each is
timed alone over realistic records (float64 arrays as the plant gives them), thread CPU time per
call [us], best of ``--repeat`` rounds of ``--n`` calls; ``period`` is their sum with GPS and
truth every period (the plant's worst period).

Usage: ``PYTHONPATH=TREE python tools/bench_link.py [--n 20000] [--repeat 7]``; for a before/after,
run it with PYTHONPATH on each tree in turn (it uses only APIs both have) and compare the ratios
within one session: the machine is shared.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

if not os.environ.get("PYTHONPATH"):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from hale_sitl.mavlink import fastcodec, hil_payloads  # noqa: E402
from hale_sitl.mavlink.hil import HilLink  # noqa: E402
from hale_sitl.records import ElasticSample, GpsSample, ImuSample, StateTruth  # noqa: E402


def records(rng):
    t = 123.456
    imu = ImuSample(t, rng.normal(size=3), rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.3, 7500.0, 150.0,
                    18000.0, -56.5)
    gps = GpsSample(t, 47.1, 8.5, 18000.0, np.array([50.0, 1.0, -0.2]), 1.0, 1.5)
    truth = StateTruth(t, 47.1, 8.5, 18000.0, np.array([50.0, 1.0, -0.2]), np.array([0.99, 0.01, 0.05, 0.1]),
                       rng.normal(size=3) * 0.01, rng.normal(size=3), 50.3, 16.2, rng.normal(size=3) * 0.1)
    elastic = ElasticSample(t, *(rng.normal(size=2) for _ in range(8)), 1.2, 1.2, 0.01, 0.01, 0.5, 0.5, 1e4, 1e4)
    wing = rng.normal(size=6)
    return t, imu, gps, truth, elastic, wing


def best_us(fn, n: int, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        c0 = time.thread_time()
        for _ in range(n):
            fn()
        best = min(best, time.thread_time() - c0)
    return round(best / n * 1e6, 3)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(1)
    t, imu, gps, truth, elastic, wing = records(rng)
    t_us = int(t * 1e6)
    answer = fastcodec.decode_frame_light(M.MAVLink_hil_actuator_controls_message(
        t_us, [0.5] * 4 + [0.01, -0.02, 0.0] + [0.0] * 9, 128, 1).pack(M.MAVLink(None, 1, 1)))
    link = HilLink("udpin:127.0.0.1:0")
    try:
        cases = {
            "hil_sensor": lambda: hil_payloads.hil_sensor(t_us, imu, 0x1FFF),
            "hil_gps": lambda: hil_payloads.hil_gps(gps),
            "hil_state_quaternion": lambda: hil_payloads.hil_state_quaternion(truth),
            "elastic": lambda: hil_payloads.elastic(elastic),
            "wingsens": lambda: hil_payloads.wingsens(t, wing, 0x123456),
            "handle_actuators": lambda: link._handle(answer),
        }
        us = {name: best_us(fn, args.n, args.repeat) for name, fn in cases.items()}
    finally:
        link.close()
    us["period"] = round(sum(us.values()), 3)
    print(json.dumps({"tree": os.environ.get("PYTHONPATH", "."), "us_per_call": us,
                      "load": os.getloadavg()[0]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
