#!/usr/bin/env python3
"""Soak / hardening probe of the plant and the bundled autopilot on loopback.

Reproduces the probe of issue 12, bounded in count and time, 127.0.0.1 only::

    python tools/soak.py            # 10 s phases, 5,000 garbage datagrams/s on each port
    python tools/soak.py --short    # 3 s phases, 2,000 datagrams/s (about a minute in all)
    python tools/soak.py --pairs 3  # first 3 clean / garbage pairs back to back: the median ratio

It starts ``hale-sitl plant --hil udpin:127.0.0.1:0 --gcs udpin:127.0.0.1:0
--lockstep`` with MAVLink 2 signing on the GCS link, and ``hale-autopilot``
on the HIL link (as ``hale-sitl fly`` does), then runs these phases:

1. ``clean before``: nothing but the two processes;
2. ``garbage``: both ports get random, mutated, truncated and oversize
   (65 kB of 0xFE / 0xFD / random, 10 per second) datagrams at ``--rate``
   each;
3. ``foreign``: valid commands from strangers: HIL_ACTUATOR_CONTROLS of
   another system id with +-1e30 on the HIL port; unsigned and wrongly
   signed PARAM_SET SIM_WIND_N = 30 / SIM_SPEEDUP = 100, SET_MESSAGE_INTERVAL,
   MISSION_CLEAR_ALL and datagrams packing thousands of PARAM_REQUEST_LIST on
   the GCS port;
4. ``20 peers``: 20 extra sockets per port sending HEARTBEAT (autopilot type
   on the HIL port) at 50 Hz each;
5. ``flat-out``: garbage as fast as one thread sends, both ports (capped by
   ``--max-flat-out``);
6. ``clean after``;
7. ``autopilot killed``: SIGKILL the autopilot, start it again 2 s later;
   the plant must say "silent" then "back" and go on;
8. end: SIGTERM the plant (its summary holds the drop counters), then a
   second plant in real time is SIGKILLed and its raw truth log read back.

Each phase also gives the CPU seconds the plant and the autopilot spent per
simulated second (``/proc/PID/stat``) and the soak's own CPU seconds: the
plant's share is its own cost of the flood, apart from the machine's load.

The loop rate of a phase is simulated seconds per wall second, read from
the growth of the plant's raw truth log (``truth.f64``, 500 rows = 1 s of
simulation time per chunk; so +- 1 simulated second per phase), so it needs
nothing from the flooded links.  The soak's own senders share the machine:
on 2 cores the rates are those of plant + autopilot + senders.
A "false link loss" is a "silent" report of the plant, or an exit 3, while
the autopilot was alive.  A "crash" is a traceback on a process's stderr or
an unexpected exit status.

Prints one table (and ``--json FILE`` writes the figures).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as M  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
HOST = "127.0.0.1"
PASSPHRASE = "soak-test-passphrase"
OVERSIZE_PER_S = 10


# ------------------------------------------------------------------ payloads
def _packer(sysid: int, key: bytes | None = None):
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        from hale_sitl.mavlink.signing import signing_timestamp

        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.timestamp = signing_timestamp()
    return mav


def _valid_frames(sysid: int) -> list[bytes]:
    mav = _packer(sysid)
    msgs = [
        M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
        M.MAVLink_hil_actuator_controls_message(1, [1e30] * 16, 0, 1),
        M.MAVLink_param_set_message(1, 1, b"SIM_WIND_N", 30.0, M.MAV_PARAM_TYPE_REAL32),
        M.MAVLink_command_long_message(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, -1, 0, 0, 0, 0, 0),
        M.MAVLink_mission_clear_all_message(1, 1, 0),
        M.MAVLink_param_request_list_message(1, 1),
    ]
    return [m.pack(mav) for m in msgs]


def garbage_pool(rng: np.random.Generator, n: int = 400) -> list[bytes]:
    """Random, mutated, truncated, framed-in-garbage and start-byte-salad datagrams."""
    valid = _valid_frames(77)
    pool = []
    for i in range(n):
        kind = i % 5
        if kind == 0:
            pool.append(rng.bytes(int(rng.integers(1, 1500))))
        elif kind == 1:
            f = bytearray(valid[int(rng.integers(len(valid)))])
            for _ in range(int(rng.integers(1, 4))):
                f[int(rng.integers(len(f)))] = int(rng.integers(256))
            pool.append(bytes(f))
        elif kind == 2:
            f = valid[int(rng.integers(len(valid)))]
            pool.append(f[: int(rng.integers(1, len(f)))])
        elif kind == 3:  # garbage around one valid frame
            pool.append(rng.bytes(int(rng.integers(0, 300))) + valid[int(rng.integers(len(valid)))]
                        + rng.bytes(int(rng.integers(0, 300))))
        else:
            salad = rng.choice(np.array([0xFD, 0xFE, 0x00, 0x11], dtype=np.uint8), size=int(rng.integers(10, 4000)))
            pool.append(salad.tobytes())
    return pool


def oversize_pool(rng: np.random.Generator) -> list[bytes]:
    return [b"\xfe" * 65000, b"\xfd" * 65000, rng.bytes(65000)]


def foreign_hil_pool() -> list[bytes]:
    out = []
    for sysid in (42, 77, 200):
        mav = _packer(sysid)
        out.append(M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, 0, 3).pack(mav))
        out.append(M.MAVLink_hil_actuator_controls_message(int(1e6), [1e30, -1e30] * 8, 0, 1).pack(mav))
        out.append(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 115, -1,
                                                  0, 0, 0, 0, 0).pack(mav))
    return out


def foreign_gcs_pool() -> list[bytes]:
    import hashlib

    wrong = hashlib.sha256(b"not-the-passphrase").digest()
    out = []
    for key in (None, wrong):
        mav = _packer(66, key)
        out += [M.MAVLink_param_set_message(1, 1, b"SIM_WIND_N", 30.0, M.MAV_PARAM_TYPE_REAL32).pack(mav),
                M.MAVLink_param_set_message(1, 1, b"SIM_SPEEDUP", 100.0, M.MAV_PARAM_TYPE_REAL32).pack(mav),
                M.MAVLink_command_long_message(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, -1, 0, 0, 0, 0,
                                               2).pack(mav),
                M.MAVLink_mission_clear_all_message(1, 1, 0).pack(mav)]
    mav = _packer(66)
    out.append(b"".join(M.MAVLink_param_request_list_message(1, 1).pack(mav) for _ in range(4000)))
    return out


# ------------------------------------------------------------------ senders
class Sender(threading.Thread):
    """Send datagrams from ``pool`` to a port at ``rate`` per second (inf: as
    fast as it goes) for ``duration_s``, at most ``max_count``; optionally
    OVERSIZE_PER_S oversize ones too.  Several source sockets (peers)."""

    def __init__(self, port: int, pool, rate: float, duration_s: float, max_count: int, *, n_sockets: int = 4,
                 oversize=None, period_s: float | None = None) -> None:
        super().__init__(daemon=True)
        self.addr, self.pool, self.rate, self.duration_s, self.max_count = (HOST, port), pool, rate, duration_s, max_count
        self.socks = []
        for _ in range(n_sockets):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((HOST, 0))
            s.setblocking(False)
            self.socks.append(s)
        self.oversize = oversize or []
        self.period_s = period_s  # each socket sends pool[i] every period (peer flood)
        self.sent = 0
        self.errors = 0
        self.stop_flag = threading.Event()

    def _send(self, sock, data) -> None:
        try:
            sock.sendto(data, self.addr)
            self.sent += 1
        except (BlockingIOError, OSError):
            self.errors += 1

    def run(self) -> None:
        t0 = time.monotonic()
        n_over = 0
        k = 0
        while not self.stop_flag.is_set() and self.sent + self.errors < self.max_count:
            elapsed = time.monotonic() - t0
            if elapsed >= self.duration_s:
                break
            if self.period_s is not None:  # peer flood: every socket, one message per period
                for i, s in enumerate(self.socks):
                    self._send(s, self.pool[i % len(self.pool)])
                time.sleep(self.period_s)
                continue
            target = self.rate * elapsed if np.isfinite(self.rate) else self.sent + self.errors + 256
            while self.sent + self.errors < min(target, self.max_count):
                self._send(self.socks[k % len(self.socks)], self.pool[k % len(self.pool)])
                k += 1
            if self.oversize and n_over < OVERSIZE_PER_S * elapsed:
                self._send(self.socks[0], self.oversize[n_over % len(self.oversize)])
                n_over += 1
            if np.isfinite(self.rate):
                time.sleep(0.002)
        for s in self.socks:
            s.close()


# ------------------------------------------------------------------ processes
class Proc:
    """A child process whose stderr lines are kept with their wall time."""

    def __init__(self, name: str, cmd: list[str], env: dict) -> None:
        self.name = name
        self.p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                  text=True, env=env, cwd=ROOT)
        self.lines: list[tuple[float, str]] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.p.stderr:
            self.lines.append((time.monotonic(), line.rstrip("\n")))

    def text(self) -> str:
        return "\n".join(line for _t, line in self.lines)


def cpu_s(pid: int) -> float:
    """User + system CPU time of a process [s] (``/proc/PID/stat``; NaN where
    there is no ``/proc``)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return float("nan")


def truth_rows(log_dir: Path) -> int:
    raw = log_dir / "truth.f64"
    meta = log_dir / "truth.json"
    if not raw.exists() or not meta.exists():
        return 0
    n_cols = json.loads(meta.read_text())["n_cols"]
    return raw.stat().st_size // (8 * n_cols)


def wait_for(cond, timeout_s: float, step_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step_s)
    return False


def gains_file() -> Path:
    from hale_sitl.analysis.schedule import cached_schedule
    from hale_sitl.model.model import FlexibleAircraft

    fa = FlexibleAircraft.from_file(None, 2, 2)
    return cached_schedule(fa, (40.0, 45.0, 50.0, 55.0, 60.0), 18000.0)


# ------------------------------------------------------------------ the soak
def run(args) -> dict:
    rng = np.random.default_rng(args.seed)
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="hale-soak-"))
    work.mkdir(parents=True, exist_ok=True)
    log = work / "plant"
    ready = work / "ready.json"
    pw = work / "passphrase.txt"
    pw.write_text(PASSPHRASE + "\n")
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    py = sys.executable
    gains = gains_file()
    plant = Proc("plant", [py, "-m", "hale_sitl.cli", "plant", "--hil", f"udpin:{HOST}:0", "--gcs", f"udpin:{HOST}:0",
                           "--lockstep", "--ready-file", str(ready), "--log-dir", str(log), "--stall-timeout", "60",
                           "--signing-passphrase-file", str(pw)], env)
    if not wait_for(ready.exists, 300):
        raise SystemExit(f"soak: the plant never got ready:\n{plant.text()}")
    info = json.loads(ready.read_text())
    hil_port, gcs_port = int(info["hil"].rsplit(":", 1)[1]), int(info["gcs"].rsplit(":", 1)[1])
    ap_cmd = [py, "-m", "autopilot.main", "--hil", f"udpout:{HOST}:{hil_port}", "--gains", str(gains), "--log-dir",
              str(work / "autopilot"), "--airspeed", "50", "--no-gcs"]
    autopilots = [Proc("autopilot", ap_cmd, env)]
    if not wait_for(lambda: truth_rows(log) > 1000 or autopilots[0].p.poll() is not None, 120) \
            or autopilots[0].p.poll() is not None:
        plant.p.kill()
        raise SystemExit(f"soak: the loop never ran:\n{plant.text()}\n{autopilots[0].text()}")

    T, R = args.phase_s, args.rate
    cap = int(R * T * 1.2) + 100
    sent = {"hil": 0, "gcs": 0}
    phases = []
    alive_windows = []  # (start, end) wall times with the autopilot alive

    def phase(name, senders=(), action=None):
        t0, r0 = time.monotonic(), truth_rows(log)
        c0 = cpu_s(plant.p.pid), cpu_s(autopilots[-1].p.pid), time.process_time()
        for s, _port in senders:
            s.start()
        if action is not None:
            action()
        end = t0 + T
        while time.monotonic() < end:
            time.sleep(0.01)
        for s, _port in senders:
            s.stop_flag.set()
            s.join(timeout=5)
            sent[_port] += s.sent
        t1, r1 = time.monotonic(), truth_rows(log)
        c1 = cpu_s(plant.p.pid), cpu_s(autopilots[-1].p.pid), time.process_time()
        rate = (r1 - r0) / 500.0 / (t1 - t0)  # +- one 1 s chunk of simulation time per phase
        sim = (r1 - r0) / 500.0 if r1 - r0 >= 500 else float("nan")  # under one chunk: unknown
        phases.append({"phase": name, "wall_s": round(t1 - t0, 2), "sim_s": round((r1 - r0) / 500.0, 2),
                       "rate": round(rate, 2), "t0": t0, "t1": t1,
                       # CPU seconds per simulated second: what each process spent, apart from contention
                       "plant_cpu": round((c1[0] - c0[0]) / sim, 3),
                       "autopilot_cpu": round((c1[1] - c0[1]) / sim, 3) if action is None else float("nan"),  # restarted
                       "soak_cpu_s": round(c1[2] - c0[2], 2),
                       "hil_sent": sum(s.sent for s, p in senders if p == "hil"),
                       "gcs_sent": sum(s.sent for s, p in senders if p == "gcs")})

    t_alive = time.monotonic()
    g = garbage_pool(rng)
    over = oversize_pool(rng)
    for k in range(args.pairs):  # clean and garbage back to back: a ratio the machine's drifting load spares
        phase(f"pair {k + 1} clean")
        phase(f"pair {k + 1} garbage", [(Sender(hil_port, g, R, T, cap, oversize=over), "hil"),
                                        (Sender(gcs_port, g, R, T, cap, oversize=over), "gcs")])
    phase("clean before")
    phase("garbage", [(Sender(hil_port, g, R, T, cap, oversize=over), "hil"),
                      (Sender(gcs_port, g, R, T, cap, oversize=over), "gcs")])
    fh, fg = foreign_hil_pool(), foreign_gcs_pool()
    phase("foreign", [(Sender(hil_port, fh, min(R, 1000), T, cap), "hil"),
                      (Sender(gcs_port, fg, min(R, 200), T, cap), "gcs")])
    hb_ap = [M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4, 0, 0, 0, 3).pack(_packer(100 + i))
             for i in range(20)]
    hb_gcs = [M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(_packer(150 + i))
              for i in range(20)]
    phase("20 peers", [(Sender(hil_port, hb_ap, 0, T, cap, n_sockets=20, period_s=0.02), "hil"),
                       (Sender(gcs_port, hb_gcs, 0, T, cap, n_sockets=20, period_s=0.02), "gcs")])
    phase("flat-out", [(Sender(hil_port, g, float("inf"), T, args.max_flat_out), "hil"),
                       (Sender(gcs_port, g, float("inf"), T, args.max_flat_out), "gcs")])
    phase("clean after")
    alive_windows.append((t_alive, time.monotonic()))

    def kill_and_restart():
        autopilots[-1].p.send_signal(signal.SIGKILL)
        autopilots[-1].p.wait(timeout=10)
        time.sleep(2.0)
        autopilots.append(Proc("autopilot", ap_cmd, env))

    t_kill = time.monotonic()
    phase("autopilot killed", action=kill_and_restart)
    # wait for the restarted one to take over before the window where losses count again
    wait_for(lambda: any("autopilot back" in ln for t, ln in plant.lines if t > t_kill), 30)
    resumed = [t for t, line in plant.lines if "autopilot back" in line and t > t_kill]
    t_alive2 = time.monotonic()
    phase("clean, new autopilot")
    alive_windows.append((t_alive2, time.monotonic()))

    plant.p.send_signal(signal.SIGTERM)
    code = plant.p.wait(timeout=60)
    for a in autopilots[-1:]:
        a.p.send_signal(signal.SIGTERM)
        try:
            a.p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            a.p.kill()
    try:
        summary = json.loads((log / "plant-summary.json").read_text())
    except (OSError, ValueError):
        summary = {}

    (work / "plant.stderr").write_text(plant.text() + "\n")
    silences = [(t, ln) for t, ln in plant.lines if "autopilot silent" in ln]
    for ph in phases:
        ph["silences"] = sum(1 for t, _ln in silences if ph["t0"] <= t <= ph["t1"])
    false_losses = sum(1 for t, _ln in silences if any(a <= t <= b for a, b in alive_windows)) + (code == 3)
    crashes = sum("Traceback" in p.text() for p in [plant, *autopilots]) + int(code != 0)
    crashes += sum(a.p.returncode not in (0, -signal.SIGKILL) for a in autopilots)  # the killed one: -9
    recovery = resumed[0] - t_kill if resumed else None

    killed = sigkill_plant(work, env)
    ratios = [phases[2 * k + 1]["rate"] / phases[2 * k]["rate"] for k in range(args.pairs) if phases[2 * k]["rate"]]
    return {"work": str(work), "phase_s": T, "rate_per_port": R, "phases": phases, "sent": sent,
            "pair_ratios": [round(r, 3) for r in ratios],
            "plant_exit": code, "crashes": crashes, "false_link_losses": false_losses,
            "silences_reported": len(silences), "autopilot_restart_recovery_s": recovery,
            "summary": summary, "sigkill": killed}


def sigkill_plant(work: Path, env: dict) -> dict:
    """A real-time plant SIGKILLed after 2 chunks: the raw truth log reads back."""
    from hale_sitl.runtime.recorder import read_truth

    log = work / "killed"
    p = Proc("plant", [sys.executable, "-m", "hale_sitl.cli", "plant", "--realtime", "--speed-factor", "4",
                       "--duration", "600", "--log-dir", str(log)], env)
    ok = wait_for(lambda: truth_rows(log) >= 1500, 120)
    p.p.send_signal(signal.SIGKILL)
    p.p.wait(timeout=10)
    d = read_truth(log) if ok else {"t": np.zeros(0)}
    t = d["t"]
    return {"rows_read": int(t.size), "sim_s_read": float(t[-1]) if t.size else 0.0,
            "monotonic": bool(np.all(np.diff(t) > 0)), "npz_written": (log / "truth.npz").exists(),
            "traceback": "Traceback" in p.text()}


def table(res: dict) -> str:
    s = res["summary"]
    out = [f"soak: {res['phase_s']:g} s phases, {res['rate_per_port']:g} garbage datagrams/s per port, "
           f"loopback; logs in {res['work']}", ""]
    out.append(f"{'phase':22s} {'wall s':>7s} {'sim s':>7s} {'rate x':>7s} {'HIL dgrams':>11s} {'GCS dgrams':>11s}"
               f" {'silent':>7s} {'plant cpu':>10s} {'ap cpu':>7s} {'soak cpu':>9s}")
    for ph in res["phases"]:
        out.append(f"{ph['phase']:22s} {ph['wall_s']:7.1f} {ph['sim_s']:7.1f} {ph['rate']:7.2f} "
                   f"{ph['hil_sent']:11d} {ph['gcs_sent']:11d} {ph['silences']:7d} {ph['plant_cpu']:10.3f} "
                   f"{ph['autopilot_cpu']:7.3f} {ph['soak_cpu_s']:9.2f}")
    first = next(i for i, ph in enumerate(res["phases"]) if ph["phase"] == "clean before")
    base = res["phases"][first]["rate"] or float("nan")
    out.append("")
    if res["pair_ratios"]:
        r = res["pair_ratios"]
        out.append(f"garbage / clean rate of each back-to-back pair: {', '.join(f'{x:.0%}' for x in r)}; "
                   f"median {float(np.median(r)):.0%}")
    out.append("rate relative to clean before: " + ", ".join(
        f"{ph['phase']} {ph['rate'] / base:.0%}" for ph in res["phases"][first + 1:]))
    cb = res["phases"][first]["plant_cpu"] or float("nan")
    out.append("plant CPU per simulated second relative to clean before (its own cost, apart from the machine's "
               "load): " + ", ".join(f"{ph['phase']} {ph['plant_cpu'] / cb:.0%}" for ph in res["phases"][first + 1:]
                                     if ph['plant_cpu'] == ph['plant_cpu']))
    out.append(f"datagrams sent: HIL port {res['sent']['hil']}, GCS port {res['sent']['gcs']}")
    out.append(f"crashes: {res['crashes']}; false link losses (a 'silent' report or exit 3 while the autopilot "
               f"was alive): {res['false_link_losses']} (silences reported {res['silences_reported']}, one "
               f"expected for the killed autopilot); "
               f"plant exit {res['plant_exit']}; back after restart in "
               + (f"{res['autopilot_restart_recovery_s']:.1f} s" if res['autopilot_restart_recovery_s'] else "n/a"))
    keys = ["hil_received", "hil_dropped", "hil_foreign_dropped", "hil_scan_limited", "hil_tlog_dropped",
            "gcs_received", "gcs_dropped", "gcs_scan_limited", "gcs_refused_unsigned", "gcs_refused_bad_signature",
            "gcs_refused_replay", "gcs_replies_limited", "gcs_requests_limited", "gcs_tlog_dropped",
            "clamped_nonfinite", "clamped_out_of_range", "lockstep_timeouts", "autopilot_silences"]
    out.append("plant counters: " + ", ".join(f"{k} {s[k]}" for k in keys if k in s))
    k = res["sigkill"]
    out.append(f"SIGKILLed plant: {k['rows_read']} truth rows ({k['sim_s_read']:.1f} s) read back from the raw log, "
               f"monotonic {k['monotonic']}, npz {k['npz_written']}, traceback {k['traceback']}")
    return "\n".join(out)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--phase-s", type=float, default=10.0, help="wall seconds per phase (10)")
    p.add_argument("--rate", type=float, default=5000.0, help="garbage datagrams per second per port (5000)")
    p.add_argument("--max-flat-out", type=int, default=400_000, help="flat-out phase: at most this many per port")
    p.add_argument("--short", action="store_true", help="3 s phases at 2,000 datagrams/s")
    p.add_argument("--pairs", type=int, default=0, metavar="N",
                   help="first N clean / garbage phase pairs back to back; prints each pair's rate ratio and "
                        "the median (the figure a loaded machine spoils least)")
    p.add_argument("--seed", type=int, default=12)
    p.add_argument("--keep", metavar="DIR", help="work folder (default: a new temporary one)")
    p.add_argument("--json", metavar="FILE", help="also write the figures here")
    args = p.parse_args(argv)
    if args.short:
        args.phase_s, args.rate, args.max_flat_out = 3.0, 2000.0, 100_000
    if not (0 < args.phase_s <= 120 and 0 < args.rate <= 50_000 and 0 <= args.pairs <= 20):
        p.error("--phase-s must be in (0, 120], --rate in (0, 50000] and --pairs in 0 .. 20")
    res = run(args)
    print(table(res))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1, default=str))
    return 0 if res["crashes"] == 0 and res["false_link_losses"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
