"""Bad input to every subcommand: one line on stderr, exit 2, no traceback,
nothing created on disk, quickly (the checks run before any trim or design).

Each case is run as a user runs it (a subprocess in an empty folder).  "Quickly" is
the child's CPU time, not wall time: at load 4-7 on the two shared cores (the suite on
two xdist workers, other work beside it) the campaign and replay refusals took 7-8 s
of wall time for 1.2-1.4 s of CPU.
"""

import os
import resource
import subprocess
import sys

import pytest

SITL = [sys.executable, "-m", "hale_sitl.cli"]
AUTOPILOT = [sys.executable, "-m", "autopilot.main"]

CASES = [
    (SITL, "analyze --speed nan", "--speed"),
    (SITL, "analyze --speed 400", "Mach 1.36"),
    (SITL, "analyze --modes 0,0", "at least one elastic mode"),
    (SITL, "design --modes 2", "--modes"),
    (SITL, "design --n-bending 9", "--n-bending"),  # the deprecated spelling, checked as --modes
    (SITL, "flutter --modes 9,2", "bending"),
    (SITL, "plant --modes 9,2", "bending"),
    (SITL, "fly --modes 2,21", "torsion"),
    (SITL, "analyze --aircraft missing.toml", "missing.toml"),
    (SITL, "design --speed -5", "--speed"),
    (SITL, "design --speeds 40,400", "Mach"),
    (SITL, "design --out nodir/gains.json", "nodir"),
    (SITL, "design --altitude inf", "--altitude"),
    (SITL, "respond --dt 0", "--dt"),
    (SITL, "respond --duration 1e9 --dt 1e-3", "samples"),
    (SITL, "respond --out-dir /proc/nope", "--out-dir"),
    (SITL, "flutter --altitudes foo", "--altitudes"),
    (SITL, "flutter --altitudes 0:1000:0", "--altitudes"),
    (SITL, "flutter --altitudes 0,900000", "atmosphere"),
    (SITL, "flutter --workers 0", "--workers"),
    (SITL, "flutter --v-start nan", "--v-start"),
    (SITL, "flutter --plot nodir/f.png", "nodir"),
    (SITL, "fly --speed 400", "Mach"),
    (SITL, "fly --log-dir /proc/nope", "--log-dir"),
    (SITL, "fly --perturb zz=1", "--perturb"),
    (SITL, "fly --signing-passphrase-file missing.txt", "missing.txt"),
    (SITL, "fly --speed-factor abc", "--speed-factor"),
    (SITL, "fly --gains g.json", "g.json"),
    (SITL, "fly --altitude 1e9", "--altitude"),
    (SITL, "plant --truth-rate 0", "--truth-rate"),
    (SITL, "fly --truth-rate -1", "--truth-rate"),
    (SITL, "fly --lockstep-timeout 0", "--lockstep-timeout"),
    (SITL, "fly --log-decimate 0", "--log-decimate"),
    (AUTOPILOT, "--gains g.json --log-decimate 251", "--log-decimate"),
    (SITL, "plant --lockstep-timeout -1", "--lockstep-timeout"),
    (SITL, "plant --hil udpin:127.0.0.1:0 --hil-signing-passphrase-file missing.txt", "--hil-signing"),
    (SITL, "plant --signing-passphrase-file missing.txt --gcs udpin:127.0.0.1:0", "missing.txt"),
    (SITL, "campaign missing.toml --out o", "missing.toml"),
    (SITL, "campaign g.json --out o --workers 0", "--workers"),
    (SITL, "campaign g.json --out o --scheduler nonsense", "--scheduler"),
    (SITL, "campaign g.json --out o", "not valid TOML"),
    (SITL, "replay --from-campaign nodir --case 0", "nodir"),
    (SITL, "replay --case 3", "--from-campaign"),
    (AUTOPILOT, "--gains missing.json", "missing.json"),
    (AUTOPILOT, "--gains g.json --duration -1", "--duration"),
    (AUTOPILOT, "--gains g.json --airspeed nan", "--airspeed"),
    (AUTOPILOT, "--gains g.json --hil foo:1:2", "--hil"),
    (AUTOPILOT, "--gains g.json --state-rate abc", "--state-rate"),
    (AUTOPILOT, "--gains g.json --log-dir /proc/nope", "--log-dir"),
    (AUTOPILOT, "--gains g.json --signing-passphrase-file missing.txt", "missing.txt"),
    (AUTOPILOT, "--mode CRUISE", "--gains"),
    (AUTOPILOT, "--gains g.json --gcs udpin:no.such.host.invalid:14550", "resolved"),
]


@pytest.mark.parametrize("prog, argv, word", CASES, ids=[f"{'ap' if c[0] is AUTOPILOT else 'sitl'} {c[1]}"
                                                          for c in CASES])
def test_bad_input_is_one_line_exit_2_and_creates_nothing(tmp_path, prog, argv, word):
    env = dict(os.environ, PYTHONPATH=os.getcwd() + os.pathsep + os.environ.get("PYTHONPATH", ""))
    (tmp_path / "g.json").write_text("{}")  # exists (its content is checked after the flags)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run(prog + argv.split(), cwd=tmp_path, capture_output=True, text=True, timeout=60, env=env)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert word in lines[0], lines[0]
    assert [p.name for p in tmp_path.iterdir()] == ["g.json"], "something was created on disk"
    # 0.2-1.4 s of CPU here (the campaign command imports Dask); the old bound, now in CPU seconds
    assert cpu_s < 5.0, f"{cpu_s:.1f} s of CPU"


def test_autopilot_port_in_use_is_one_line(tmp_path):
    import socket

    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    try:
        (tmp_path / "g.json").write_text("{}")
        r = subprocess.run(AUTOPILOT + ["--gains", "g.json", "--gcs", f"udpin:127.0.0.1:{taken.getsockname()[1]}"],
                           cwd=tmp_path, capture_output=True, text=True, timeout=60,
                           env=dict(os.environ, PYTHONPATH=os.getcwd()))
    finally:
        taken.close()
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "cannot listen" in lines[0], r.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["g.json"]


def test_fly_refuses_a_schedule_without_estimator_before_starting_anything(tmp_path):
    """The default feedback flies on the estimator designed into the gain schedule; an older file
    without one is refused at once (not after the plant's trim and a connect timeout)."""
    import json

    from hale_sitl.analysis.schedule import design_schedule
    from hale_sitl.model.model import FlexibleAircraft

    doc = design_schedule(FlexibleAircraft.from_file(), [50.0], 18000.0, estimator_dt_s=None)
    assert "estimator" not in doc
    (tmp_path / "old.json").write_text(json.dumps(doc))
    r = subprocess.run(SITL + ["fly", "--gains", "old.json", "--duration", "1", "--no-gcs"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=60,
                       env=dict(os.environ, PYTHONPATH=os.getcwd()))
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "no estimator design" in lines[0], r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.json"]
