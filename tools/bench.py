"""Benchmark of the plant and its run loops (not a test).

Prints the machine and, measured in this one run:

* cost of one compiled (numba) rhs call vs one plain-numpy rhs call;
* cost of one sensor period (``Plant.step``, sensors with noise and a truth
  log) split into the physics (the compiled RK4 sub-steps) and the rest;
  the same with a disturbance (the wind at every aerodynamic point);
* real-time factor of the plant alone (batch, no network);
* real-time factor of a lockstep loop over UDP on loopback against a trivial
  pymavlink controller process answering each HIL_SENSOR with
  HIL_ACTUATOR_CONTROLS (trim commands);
* real-time mode step lateness p50 / p99 at 250 Hz over ``--span`` seconds.

Usage: ``python tools/bench.py [--span 60] [--batch-s 20] [--lockstep-s 20] [--json]``
(``--span 0 --lockstep-s 0``: skip those parts).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import sys
import tempfile
import time

os.environ.setdefault("MAVLINK20", "1")


def trivial_controller(url: str, trim, max_wall_s: float) -> None:
    """Answer every HIL_SENSOR with the trim command (lockstep flag set)."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as M

    c = mavutil.mavlink_connection(url, source_system=1, source_component=1, dialect="common")
    c.mav.heartbeat_send(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_GENERIC, 0, 0, M.MAV_STATE_ACTIVE)
    u = list(trim) + [0.0] * (16 - len(trim))
    end = time.monotonic() + max_wall_s
    idle = time.monotonic()
    while time.monotonic() < end and time.monotonic() - idle < 2.0:
        m = c.recv_match(type="HIL_SENSOR", blocking=True, timeout=0.1)
        if m is None:
            continue
        idle = time.monotonic()
        c.mav.hil_actuator_controls_send(m.time_usec, u, 0, 1)
    c.close()


def per_call_us(f, args, n):
    f(*args)
    t0 = time.perf_counter()
    for _ in range(n):
        f(*args)
    return (time.perf_counter() - t0) / n * 1e6


def period_split_us(plant, n=500, repeats=7):
    """Best-of-``repeats`` cost [us] of one ``Plant.step`` (trim command held)
    and of its physics alone (``rk4_trajectory`` over the period's sub-steps)."""
    cmd = plant.trim_command.copy()
    for _ in range(100):
        plant.step(cmd)
    step = min(per_call_us(plant.step, (cmd,), n) for _ in range(repeats))
    args = (0.0, plant.x, plant.actuators.u, plant.env, plant.fa.tensors, plant.h, plant.config.substeps)
    rk4 = min(per_call_us(plant.kernel.rk4_trajectory, args, n) for _ in range(repeats))
    return step, rk4


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--span", type=float, default=60.0, help="real-time lateness span [s] (60)")
    ap.add_argument("--batch-s", type=float, default=20.0, help="simulated seconds of the batch run (20)")
    ap.add_argument("--lockstep-s", type=float, default=20.0, help="simulated seconds of the lockstep run (20)")
    ap.add_argument("--json", action="store_true", help="print one JSON document instead of a table")
    args = ap.parse_args(argv)

    import numba
    import numpy as np

    from hale_sitl.mavlink.hil import HilLink
    from hale_sitl.model import dynamics
    from hale_sitl.model.model import FlexibleAircraft
    from hale_sitl.runtime.loop import RunLoop
    from hale_sitl.runtime.plant import PlantConfig, make_plant

    res = {"machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                       "cpu_count": os.cpu_count(), "python": platform.python_version(),
                       "numpy": np.__version__, "numba": numba.__version__}}
    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731

    fa = FlexibleAircraft.from_file()
    log("compiling / loading the kernel ...")
    plant = make_plant(PlantConfig(), fa=fa)
    k = dynamics.compiled()
    a = (0.0, plant.x, plant.trim.u0, plant.env, fa.tensors)
    c_us = per_call_us(k.rhs, a, 20000)
    n_us = per_call_us(dynamics.rhs, a, 2000)
    res["rhs_call_us"] = {"compiled": round(c_us, 2), "numpy": round(n_us, 2), "numpy_over_compiled": round(n_us / c_us, 2)}

    log("sensor period: Plant.step vs its physics ...")
    with tempfile.TemporaryDirectory() as log_dir:
        plant = make_plant(PlantConfig(), fa=fa, log_dir=log_dir)
        step_us, rk4_us = period_split_us(plant)
        plant.close()
    res["period_us"] = {"step": round(step_us, 1), "physics_rk4": round(rk4_us, 1), "rest": round(step_us - rk4_us, 1),
                        "step_real_time_factor": round(1e6 / plant.config.sensor_rate_hz / step_us, 2)}

    log("sensor period with per-point wind (a 1-cosine gust at every aerodynamic point) ...")
    from hale_sitl.environment.disturbances import OneMinusCosineGust

    with tempfile.TemporaryDirectory() as log_dir:
        plant = make_plant(PlantConfig(), fa=fa, log_dir=log_dir)
        plant.set_disturbance(OneMinusCosineGust.of_kind("vertical", 1e6, 1.0, front_position_ned_m=(-1e3, 0, 0)))
        g_step_us, g_rk4_us = period_split_us(plant)
        plant.close()
    res["period_gust_us"] = {"step": round(g_step_us, 1), "physics_rk4": round(g_rk4_us, 1),
                             "rest": round(g_step_us - g_rk4_us, 1)}

    log(f"batch: {args.batch_s} s simulated ...")
    plant = make_plant(PlantConfig(), fa=fa)
    st = RunLoop(plant, "batch").run(args.batch_s)
    res["batch_real_time_factor"] = round(st.real_time_factor, 2)
    res["physics_rate_hz"] = plant.config.physics_rate_hz
    res["sensor_rate_hz"] = plant.config.sensor_rate_hz

    if args.lockstep_s > 0:
        log(f"lockstep over UDP: {args.lockstep_s} s simulated ...")
        plant = make_plant(PlantConfig(), fa=fa)
        hil = HilLink("udpin:127.0.0.1:0")
        url = f"udpout:127.0.0.1:{hil.transport.local_address[1]}"
        proc = multiprocessing.get_context("fork").Process(
            target=trivial_controller, args=(url, [float(v) for v in plant.trim_command], args.lockstep_s * 10 + 30))
        proc.start()
        try:
            st = RunLoop(plant, "lockstep", hil=hil, connect_timeout_s=20.0).run(args.lockstep_s)
        finally:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
            hil.close()
        res["lockstep_udp_real_time_factor"] = round(st.real_time_factor, 2)

    if args.span > 0:
        log(f"real time at 250 Hz: {args.span} s ...")
        plant = make_plant(PlantConfig(), fa=fa)
        st = RunLoop(plant, "realtime").run(args.span)
        p50, p99 = st.lateness_percentiles_ms((50, 99))
        res["realtime"] = {"span_s": args.span, "steps": st.steps, "late_steps_over_1ms": st.late_steps,
                           "lateness_p50_ms": round(p50, 3), "lateness_p99_ms": round(p99, 3),
                           "lateness_max_ms": round(max(st.lateness_s) * 1e3, 3),
                           "real_time_factor": round(st.real_time_factor, 4)}
    if args.json:
        print(json.dumps(res, indent=1))
        return 0
    m = res["machine"]
    print(f"machine   {m['platform']} | {m['processor']} | {m['cpu_count']} CPUs | Python {m['python']} "
          f"| numpy {m['numpy']} | numba {m['numba']}")
    r = res["rhs_call_us"]
    print(f"rhs call  compiled {r['compiled']:.1f} us, numpy {r['numpy']:.1f} us  (numpy / compiled = {r['numpy_over_compiled']:.1f})")
    pu = res["period_us"]
    print(f"period    Plant.step {pu['step']:.1f} us = physics (RK4) {pu['physics_rk4']:.1f} us + rest {pu['rest']:.1f} us "
          f"(noise on, truth log; step alone {pu['step_real_time_factor']:.1f} x real time)")
    pg = res["period_gust_us"]
    print(f"gust      Plant.step {pg['step']:.1f} us = physics (RK4) {pg['physics_rk4']:.1f} us + rest {pg['rest']:.1f} us "
          f"(wind at every aerodynamic point)")
    print(f"batch     real-time factor {res['batch_real_time_factor']:.2f}  "
          f"(physics {res['physics_rate_hz']:.0f} Hz, sensors {res['sensor_rate_hz']:.0f} Hz)")
    if "lockstep_udp_real_time_factor" in res:
        print(f"lockstep  real-time factor {res['lockstep_udp_real_time_factor']:.2f}  (UDP loopback, trivial pymavlink controller process)")
    if "realtime" in res:
        rt = res["realtime"]
        print(f"realtime  {rt['steps']} steps over {rt['span_s']:.0f} s: lateness p50 {rt['lateness_p50_ms']:.3f} ms, "
              f"p99 {rt['lateness_p99_ms']:.3f} ms, max {rt['lateness_max_ms']:.3f} ms, late (> 1 ms) {rt['late_steps_over_1ms']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
