"""The plant's side of the lockstep period, stage by stage (issue 9) -- a benchmark, not a test.

The plant of ``hale-sitl fly --fast --no-gcs --feedback F`` runs in this process
(``tools/bench.py``'s :func:`live_plant`: ``hale-sitl plant --lockstep`` against the bundled
autopilot in a subprocess, as ``fly`` starts them).  Its stages are wrapped by a tracer that stamps
every entry and exit (``time.perf_counter``) and charges the time since the last stamp to the
innermost stage running (its *exclusive* wall time; the stack empty: ``loop``, the run loop's own
Python).  Each period is cut in two at two instants:

* **critical** -- from the moment the autopilot's answer is read (``HilLink.wait_for_actuators``
  returns it) to the moment the next period's sensor datagram has left (the socket's ``sendto``
  returns): what the autopilot waits for;
* **off** -- from there to the next answer: the plant's wait (spin, receive, parse) and whatever it
  does meanwhile (the tlog records, the truth rows).

Printed: per stage, its exclusive wall time per period in each part [us] (mean), and the critical
part's total (mean, p50, p90) and thread CPU.  ``--minimal`` wraps only the two instants (the
critical window without the tracer's own cost, ~0.3 us a wrapped call, to compare).

``--offline N``: no autopilot -- the same run loop (``RunLoop.run``, lockstep) in this process for N
periods with a real UDP socket (to a sink socket of this process), the truth log and the HIL tlog,
the HIL link's ``wait_for_actuators`` replaced by one that hands out the next command of a
changing sequence at once: the plant's side alone, without the machine's scheduling of two
processes (``--repeat R``: R runs, each figure's best; the critical part is then mostly CPU).

Usage: ``PYTHONPATH=TREE python tools/bench_plant_side.py [--feedback full] [--sim-s 20]
[--minimal] [--offline N [--repeat R]] [--json]``.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MAVLINK20", "1")

from bench import live_plant, load_average  # noqa: E402  (tools/bench.py)


_WRAPPED: list = []  # (owner, attribute, the original) of every wrap, for _unwrap_all


def _unwrap_all() -> None:
    while _WRAPPED:
        owner, attr, original = _WRAPPED.pop()
        setattr(owner, attr, original)


class Tracer:
    """Exclusive wall time of wrapped callables, split at the two instants of the module doc."""

    def __init__(self) -> None:
        self.stack: list = []
        self.last = time.perf_counter()
        self.phase = "off"
        self.acc = {"critical": {}, "off": {}}
        self.windows: list = []  # critical part of each period [s]
        self.window_cpu: list = []
        self._opened = self._opened_cpu = None

    def _charge(self, now: float) -> None:
        name = self.stack[-1] if self.stack else "loop"
        acc = self.acc[self.phase]
        acc[name] = acc.get(name, 0.0) + (now - self.last)
        self.last = now

    def wrap(self, owner, attr: str, name: str, instant=None) -> None:
        """Trace ``owner.attr`` as stage ``name``; ``instant``: "answer" (a non-None result opens the
        critical part) or "sent" (its return closes it)."""
        static = inspect.getattr_static(owner, attr)
        kind = type(static) if isinstance(static, (classmethod, staticmethod)) else None
        f = static.__func__ if kind is not None else getattr(owner, attr)
        stack, clock, tracer = self.stack, time.perf_counter, self

        def traced(*a, **k):
            tracer._charge(clock())
            stack.append(name)
            try:
                result = f(*a, **k)
            finally:
                now = clock()
                tracer._charge(now)
                stack.pop()
            if instant == "answer" and result is not None:
                tracer._open(now)
            elif instant == "sent" and tracer.phase == "critical":
                tracer._close(now)
            return result

        traced.__wrapped__ = f
        _WRAPPED.append((owner, attr, static))
        setattr(owner, attr, kind(traced) if kind is not None else traced)

    def _open(self, now: float) -> None:
        self.phase, self._opened, self._opened_cpu = "critical", now, time.thread_time()

    def _close(self, now: float) -> None:
        self.phase = "off"
        self.windows.append(now - self._opened)
        self.window_cpu.append(time.thread_time() - self._opened_cpu)


class _KernelProxy:
    """The one-period kernel's namespace with ``step_period`` traced."""

    def __init__(self, kern, tracer: Tracer) -> None:
        self._kern = kern
        tracer.wrap(self, "step_period", "step.kernel")

    def step_period(self, *a):
        return self._kern.step_period(*a)

    def __getattr__(self, name):
        return getattr(self._kern, name)


def instrument(tracer: Tracer, minimal: bool) -> None:
    from hale_sitl.mavlink import codec, elastic, fastcodec, hil, hil_payloads, tlog, transport, wingsens
    from hale_sitl.runtime import actuators, loop, plant

    tracer.wrap(hil.HilLink, "wait_for_actuators", "wait", instant="answer")
    tracer.wrap(transport.UdpServerTransport, "_send_to", "sendto", instant="sent")
    if minimal:
        return
    P = plant.Plant
    for attr, name in (("step", "step"), ("_step_compiled", "step.compiled_py"), ("_record_truth", "step.record_truth"),
                       ("commit_truth", "commit_truth"), ("_check", "step.check (per-period path)"),
                       ("_measure", "step.measure (per-period path)")):
        if hasattr(P, attr):
            tracer.wrap(P, attr, name)
    if hasattr(P, "_step_constants"):
        make = P._step_constants

        def step_constants(self, kern):
            noises = make(self, kern)
            self._step_kernel = _KernelProxy(self._step_kernel, tracer)
            return noises

        _WRAPPED.append((P, "_step_constants", make))
        P._step_constants = step_constants
    tracer.wrap(actuators.ActuatorModel, "set_command", "step.set_command")
    tracer.wrap(actuators.ActuatorModel, "advance", "step.advance")
    O = plant.PlantOutput
    if hasattr(O, "_lazy"):
        tracer.wrap(O, "_lazy", "step.output")
    getter = O.__dict__.get("__getattr__")
    if getter is not None:
        def lazy_read(self, name):  # the lazy records' first read, by name
            tracer._charge(time.perf_counter())
            tracer.stack.append(f"records.{name}")
            try:
                return getter(self, name)
            finally:
                tracer._charge(time.perf_counter())
                tracer.stack.pop()

        _WRAPPED.append((O, "__getattr__", getter))
        O.__getattr__ = lazy_read
    L = loop.RunLoop
    for attr, name in (("_send", "send (loop)"), ("_while_peer_computes", "while_peer (loop)"),
                       ("_lockstep_command", "lockstep_command (loop)")):
        tracer.wrap(L, attr, name)
    H = hil.HilLink
    for attr in ("send_gps", "send_state", "send_elastic", "send_wing", "send_sensors", "_handle", "_tick"):
        if hasattr(H, attr):
            tracer.wrap(H, attr, f"hil.{attr}")
    for attr in ("hil_sensor", "hil_gps", "hil_state_quaternion", "elastic", "wingsens",
                 "hil_sensor_fields", "hil_gps_fields", "hil_state_quaternion_fields", "elastic_fields",
                 "wingsens_fields"):
        if hasattr(hil_payloads, attr):
            tracer.wrap(hil_payloads, attr, f"encode.{attr}")
    tracer.wrap(fastcodec, "frame_v2", "encode.frame_v2")
    T = transport.Transport
    for attr in ("send", "_emit", "_record", "recv_from"):
        tracer.wrap(T, attr, f"transport.{attr}")
    tracer.wrap(transport.UdpServerTransport, "_read", "transport._read")
    for attr in ("write", "write_many", "write_received_many"):
        tracer.wrap(tlog.TlogWriter, attr, f"tlog.{attr}")
    del codec, elastic, wingsens


def offline_run(feedback: str, periods: int, tracer: Tracer) -> dict:
    """The run loop's lockstep periods without an autopilot (``--offline``; see the module doc)."""
    import socket
    import tempfile

    import numpy as np

    from hale_sitl.mavlink.hil import HilLink
    from hale_sitl.mavlink.tlog import TlogWriter
    from hale_sitl.runtime.loop import RunLoop
    from hale_sitl.runtime.plant import PlantConfig, make_plant
    from hale_sitl.records import ActuatorCommand

    with tempfile.TemporaryDirectory() as d:
        plant = make_plant(PlantConfig(), log_dir=d)
        trim = np.zeros(16)
        trim[:7] = plant.trim_command
        # a command that changes every period, as the autopilot's does (float32 values, as decoded)
        cmds = [ActuatorCommand(time_s=0.0, controls=(trim + np.where(np.arange(16) < 7, 0.002, 0.0)
                                                      * np.sin(0.05 * i + np.arange(16))).astype(np.float32)
                                .astype(float), lockstep=True) for i in range(97)]
        sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        sink.bind(("127.0.0.1", 0))
        sink.setblocking(False)
        state = {"i": 0}

        class Echo(HilLink):
            def wait_for_actuators(self, after_time_usec=None, timeout_s=1.0):
                i = state["i"] = state["i"] + 1
                if i % 32 == 0:  # the sink drained now and then (its buffer holds ~0.5 s)
                    for _ in range(64):
                        try:
                            sink.recv(65535)
                        except BlockingIOError:
                            break
                return cmds[i % len(cmds)]

        tracer.wrap(Echo, "wait_for_actuators", "wait (echo)", instant="answer")
        tlog = TlogWriter(Path(d) / "plant-hil.tlog")
        hil = Echo("udpin:127.0.0.1:0", tlog=tlog, truth=feedback != "estimated",
                   wing_channels=plant.sensors.wing_set.names)
        addr = sink.getsockname()
        hil.transport._heard(addr)
        hil.transport.pin_peer(addr)
        hil.autopilot_sysid = 1
        if feedback != "estimated":  # what the bundled autopilot asks for (--state-rate 250)
            hil.streams.set_interval(115, 4000.0)
        if feedback == "full":
            hil.streams.set_interval(350, 4000.0)
        loop = RunLoop(plant, "lockstep", hil=hil)
        c0 = time.process_time()
        st = loop.run(periods * plant.dt)
        cpu = time.process_time() - c0
        plant.close()
        hil.close()
        tlog.close()
        sink.close()
    return {"real_time_factor": round(st.real_time_factor, 2), "process_cpu_us_per_period": round(cpu / periods * 1e6, 1)}


def _summary(tracer: Tracer, skip: int = 50) -> dict:
    import numpy as np

    w = np.array(tracer.windows[skip:])
    n = max(len(tracer.windows), 1)
    return {"periods": len(tracer.windows),
            "critical_us": {"mean": round(float(w.mean()) * 1e6, 1), "p50": round(float(np.percentile(w, 50)) * 1e6, 1),
                            "p90": round(float(np.percentile(w, 90)) * 1e6, 1),
                            "cpu_mean": round(float(np.mean(tracer.window_cpu[skip:])) * 1e6, 1)},
            "stages_us": {part: {k: round(v / n * 1e6, 1) for k, v in sorted(acc.items(), key=lambda kv: -kv[1])}
                          for part, acc in tracer.acc.items()}}


def _best(runs: list) -> dict:
    """Each figure's best (lowest) over the runs."""
    out = dict(runs[0])
    out["critical_us"] = {k: min(r["critical_us"][k] for r in runs) for k in runs[0]["critical_us"]}
    out["stages_us"] = {part: {k: min(r["stages_us"][part].get(k, 0.0) for r in runs) for k in stages}
                        for part, stages in runs[0]["stages_us"].items()}
    out["runs"] = len(runs)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--feedback", default="full", choices=("full", "rigid", "estimated"))
    ap.add_argument("--sim-s", type=float, default=20.0, help="simulated seconds (20)")
    ap.add_argument("--minimal", action="store_true", help="wrap only the two instants")
    ap.add_argument("--offline", type=int, default=0, metavar="N", help="N periods without an autopilot")
    ap.add_argument("--repeat", type=int, default=1, metavar="R", help="with --offline: R runs, each figure's best")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    import hale_sitl

    load0 = load_average()
    code = 0
    res = {"tree": str(Path(hale_sitl.__file__).resolve().parents[1]), "feedback": args.feedback}
    if args.offline:
        runs = []
        for _ in range(max(args.repeat, 1)):
            tracer = Tracer()
            instrument(tracer, args.minimal)
            extra = offline_run(args.feedback, args.offline, tracer)
            runs.append(dict(_summary(tracer), **extra))
            _unwrap_all()
        res.update(_best(runs))
        res["round_trip_p50_ms"] = None
    else:
        tracer = Tracer()
        instrument(tracer, args.minimal)
        code, summary = live_plant(args.feedback, args.sim_s)
        res.update(_summary(tracer), real_time_factor=summary.get("real_time_factor"),
                   round_trip_p50_ms=summary.get("round_trip_p50_ms"))
    res["load"] = [load0, load_average()]
    if args.json:
        print(json.dumps(res))
        return code
    print(f"tree {res['tree']}  feedback {args.feedback}  load {res['load']}  periods {res['periods']}  "
          f"RTF {res['real_time_factor']}  round trip p50 {res['round_trip_p50_ms']} ms"
          + (f"  process CPU {res['process_cpu_us_per_period']} us/period (best of {res['runs']})"
             if args.offline else ""))
    c = res["critical_us"]
    print(f"critical part (answer read -> next datagram sent): mean {c['mean']} us, p50 {c['p50']}, p90 {c['p90']}, "
          f"thread CPU {c['cpu_mean']} us")
    for part in ("critical", "off"):
        print(f"  {part}: exclusive wall per period [us]")
        for k, v in res["stages_us"][part].items():
            if v >= 0.05:
                print(f"    {k:34s} {v:8.1f}")
    return code


if __name__ == "__main__":
    sys.exit(main())
