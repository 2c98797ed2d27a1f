"""Test aircraft built from the bundled file with fields changed; a MAVProxy subprocess; free ports."""

from __future__ import annotations

import copy
import os
import queue
import re
import socket
import subprocess
import sys
import threading
import time
import tomllib
from importlib import resources

import pytest

from hale_sitl.model.aircraft import parse_aircraft
from hale_sitl.model.model import FlexibleAircraft


def bundled_dict() -> dict:
    return tomllib.loads(resources.files("hale_sitl.data").joinpath("shampo.toml").read_text())


def uniform_wing_dict(length=16.0, mass=0.75, EI=2e4, GJ=1e4, inertia=0.1, chord=1.0) -> dict:
    """The Patil-Hodges-Cesnik HALE wing as a half-wing of the bundled aircraft."""
    d = copy.deepcopy(bundled_dict())
    n = 5
    y = [length * i / (n - 1) for i in range(n)]
    d["wing"].update(half_length_m=length, dihedral_rotation_deg=0.0, sweep_rotation_deg=0.0,
                     aileron_y_m=[0.6 * length, 0.9 * length], stiffness_damping_s=0.0)
    d["wing"].pop("modal_stiffness", None)
    d["wing"]["stations"] = {
        "y_m": y, "mass_kg_m": [mass] * n, "cg_offset_m": [0.0] * n, "torsional_inertia_kg_m": [inertia] * n,
        "EI_Nm2": [EI] * n, "GJ_Nm2": [GJ] * n, "chord_m": [chord] * n, "ac_offset_m": [0.0] * n,
        "CL0": [0.0] * n, "CLalpha": [6.28] * n, "CD0": [0.01] * n, "CDalpha": [0.0] * n, "Cm_ac": [0.0] * n,
    }
    d["point_mass"] = [pm for pm in d.get("point_mass", []) if pm["on"] == "body"]
    for e in d["engine"]:
        e["position_m"] = [0.0, length * e["pair"] / 5.0, 0.0]
        e["mass_kg"] = 0.0
    half = bundled_dict()["wing"]["half_length_m"]
    for ws in d.get("wing_sensor", []):  # the bundled sensors, at the same fractions of the new span
        ws["y_m"] = ws["y_m"] * length / half
    return d


def build(d: dict, nb=2, nt=2) -> FlexibleAircraft:
    return FlexibleAircraft.build(parse_aircraft(d, "test"), nb, nt)


_SCHEDULES: dict = {}


def bundled_schedule(speeds_m_s, altitude_m: float = 18000.0, aircraft: str | None = None) -> dict:
    """The gain schedule of a bundled aircraft (``aircraft``: None, the default one, or a bundled
    name such as ``"shampo_coupled"``; 2 + 2 modes) at these speeds, designed once per
    test process and shared by the modules that fly it (each caller gets its own copy).  It goes
    through the session's private schedule cache (tests/conftest.py), so `hale-sitl fly` without
    --gains and `replay` in a subprocess find the same design instead of designing again."""
    import json

    from hale_sitl.analysis.schedule import cached_schedule

    import fcntl

    from hale_sitl.analysis.schedule import default_cache_dir

    key = (tuple(float(v) for v in speeds_m_s), float(altitude_m), aircraft)
    if key not in _SCHEDULES:
        # The xdist workers share the session's cache folder (they inherit HALE_SITL_CACHE from the
        # process that loaded tests/conftest.py first): one designs, the other waits and loads the file.
        cache = default_cache_dir()
        cache.mkdir(parents=True, exist_ok=True)
        with open(cache / "tests-design.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            path = cached_schedule(FlexibleAircraft.from_file(aircraft), list(key[0]), key[1], aircraft_path=aircraft)
            _SCHEDULES[key] = path.read_text()
    return json.loads(_SCHEDULES[key])


PHC = dict(length=16.0, chord=1.0, mass=0.75, inertia=0.1, EI=2e4, GJ=1e4, CLalpha=2 * 3.141592653589793,
           altitude_m=20000.0, flutter_speed_m_s=32.21, flutter_frequency_rad_s=22.61)
"""The Patil-Hodges-Cesnik HALE wing (Patil, Hodges & Cesnik, J. Aircraft 38(1), 2001, Table 1; the same
wing in Hodges, Patil & Chae, J. Aircraft 39(2), 2002): half span 16 m, chord 1 m, elastic axis and centre
of mass at mid-chord (the aerodynamic centre at the quarter chord, 0.25 m ahead), 0.75 kg/m, 0.1 kg m,
EI 2e4 N m^2 (flap; chordwise 4e6, not modelled: no in-plane bending here), GJ 1e4 N m^2, c_l_alpha 2 pi,
20 km.  Linear flutter with finite-state unsteady aerodynamics: 32.21 m/s, 22.61 rad/s."""


def phc_wing_dict(aero_model: str = "present") -> dict:
    """The PHC wing on both sides of a light body (restrained analyses clamp it at the root).

    The bundled fuselage (424 kg) would need C_L ~ 3 at 32 m/s and 20 km from this 32 m^2 wing, so the body
    masses are replaced by 10 kg placed to put the centre of mass near the quarter chord: the trim angle of
    attack stays ~2 deg, close to the undeformed, zero-incidence wing of the benchmark.  No drag, no C_L0."""
    d = uniform_wing_dict(length=PHC["length"], mass=PHC["mass"], EI=PHC["EI"], GJ=PHC["GJ"],
                          inertia=PHC["inertia"], chord=PHC["chord"])
    d.pop("wing_sensor", None)
    st = d["wing"]["stations"]
    n = len(st["y_m"])
    st.update(ac_offset_m=[0.25] * n, cg_offset_m=[0.0] * n, CLalpha=[PHC["CLalpha"]] * n, CD0=[0.0] * n,
              CDalpha=[0.0] * n, CL0=[0.0] * n, Cm_ac=[0.0] * n)
    d["point_mass"] = [
        {"name": "ballast", "mass_kg": 8.0, "position_m": [3.0, 0.0, 0.0], "on": "body", "inertia_kg_m2": [1.0, 1.0, 1.0]},
        {"name": "tail group", "mass_kg": 2.0, "position_m": [-8.25, 0.0, -2.7], "on": "body"},
    ]
    d["aero_model"] = aero_model
    return d


# ------------------------------------------------------------------ ground stations
MAVPROXY = os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
"""MAVProxy's script in this environment (the test extra installs it)."""
needs_mavproxy = pytest.mark.skipif(not os.path.exists(MAVPROXY), reason="mavproxy.py not installed")


def free_udp_port() -> int:
    """A UDP port on loopback that was free a moment ago (for a peer that must be told a port before it
    binds it, such as a ground station listening with ``udpin:``)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Mavproxy:
    """MAVProxy as a subprocess (its state in ``state_dir``), commands typed on its stdin (it reads a
    pipe line by line), its output read on a thread so that :meth:`wait_for` can look for a line."""

    def __init__(self, master: str, state_dir, modules: str, cmd: str | None = None):
        args = [sys.executable, MAVPROXY, f"--master={master}", f"--state-basedir={state_dir}",
                f"--default-modules={modules}"] + ([f"--cmd={cmd}"] if cmd else [])
        self.proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1, cwd=state_dir)
        self.lines: queue.Queue = queue.Queue()
        threading.Thread(target=lambda: [self.lines.put(x) for x in self.proc.stdout], daemon=True).start()
        self.seen: list[str] = []

    def send(self, cmd: str) -> None:
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()

    def wait_for(self, pattern: str, timeout_s: float = 10.0, every: str | None = None) -> str:
        """The first line from now on that matches the regular expression ``pattern``; ``every``: a
        command sent again every 0.5 s meanwhile.  AssertionError with the output when none comes."""
        deadline = time.monotonic() + timeout_s
        next_cmd = 0.0
        while time.monotonic() < deadline:
            if every is not None and time.monotonic() >= next_cmd:
                self.send(every)
                next_cmd = time.monotonic() + 0.5
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            self.seen.append(line)
            if re.search(pattern, line):
                return line
        raise AssertionError(f"MAVProxy never printed {pattern!r}; last lines:\n" + "".join(self.seen[-40:]))

    def close(self) -> None:
        """End of input ends MAVProxy (~0.4 s); it ignores SIGTERM and `exit` (SIGKILL after 10 s, as
        end_process did on its own: 10 s of every MAVProxy test)."""
        try:
            self.proc.stdin.close()
            self.proc.wait(timeout=5.0)
        except (OSError, subprocess.TimeoutExpired):
            pass
        end_process(self.proc)


def end_process(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """SIGTERM, and SIGKILL if it has not ended within ``timeout_s``."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout_s)


def wait_until_mavsdk_health(telemetry, timeout_s: float):
    """MAVSDK's health once home and global position are known (or at the deadline)."""
    deadline = time.monotonic() + timeout_s
    health = telemetry.health()
    while not (health.is_home_position_ok and health.is_global_position_ok) and time.monotonic() < deadline:
        time.sleep(0.1)
        health = telemetry.health()
    return health
