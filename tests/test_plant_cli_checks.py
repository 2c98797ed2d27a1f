"""``hale-sitl plant`` refuses bad input in one line, exit 2, before any work.

Each case: exit status 2, exactly one line on stderr (no Traceback, no
"trimming" line), no log folder created, and cheaper than a run that trims
(the refusal comes before the plant is built).  "Cheaper" is measured in the
child's CPU time, not wall time: on the shared 2-core machine (and with the
suite on two xdist workers) wall time doubles with the load while CPU time does
not, and the wall-time version failed at load ~3 (2.65 s against 1.35 s).  The
margin stays: here a refusal costs 0.2-0.75 s of CPU, a trimmed run ~2 s (and
~16 s when it compiles), so building the plant before refusing would fail it.
"""

import math
import resource
import socket
import subprocess
import sys

import pytest


def _children_cpu_s():
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run(args, cwd=None, timeout=60):
    """(completed process, CPU seconds the child used: user + system)."""
    before = _children_cpu_s()
    r = subprocess.run([sys.executable, "-m", "hale_sitl.cli", "plant", *args], capture_output=True, text=True,
                       timeout=timeout, cwd=cwd)
    return r, _children_cpu_s() - before


def fast(args, cpu_s, trimmed_run_s):
    """Whether a refusal cost well under a trimmed run's CPU time (once re-measured, should a
    child of an earlier test have been reaped inside the interval and counted)."""
    bound = 0.9 * trimmed_run_s
    return cpu_s < bound or run(args)[1] < bound


@pytest.fixture(scope="module")
def trimmed_run_s(tmp_path_factory):
    """CPU time of the shortest run that trims (the yardstick for "fast")."""
    log = tmp_path_factory.mktemp("ok") / "log"
    r, cpu_s = run(["--batch", "--duration", "0.004", "--log-dir", str(log)])
    assert r.returncode == 0, r.stderr
    assert log.is_dir()
    return cpu_s


def free_port(kind=socket.SOCK_DGRAM):
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def isa_speed_of_sound_m_s(alt_m):
    """1976 standard atmosphere, written out: lapse -6.5 K/km to 11 km, then 216.65 K to 20 km."""
    t = 288.15 - 0.0065 * min(alt_m, 11000.0)
    return math.sqrt(1.4 * 287.05287 * t)


CASES = {
    "url-kind": (["--hil", "udp:127.0.0.1:4560"], "--hil: connection string 'udp:127.0.0.1:4560': expected udpin"),
    "url-port": (["--hil", "udpin:127.0.0.1:x"], "port 'x' is not an integer"),
    "url-range": (["--gcs", "udpin:127.0.0.1:70000"], "port 70000 out of range"),
    "url-parts": (["--gcs", "udpin:127.0.0.1"], "expected udpin:HOST:PORT"),
    "udpout-port-0": (["--gcs", "udpout:127.0.0.1:0"], "udpout needs the remote's port"),
    "altitude-high": (["--altitude", "90000"], "--altitude 90000 m is outside the standard atmosphere (-4 km .. 79 km)"),
    "altitude-low": (["--altitude", "-5000"], "outside the standard atmosphere"),
    "altitude-nan": (["--altitude", "nan"], "--altitude must be finite (got nan)"),
    "heading-inf": (["--heading", "inf"], "--heading must be finite (got inf)"),
    "duration-0": (["--duration", "0"], "--duration must be > 0 s"),
    "duration-neg": (["--duration", "-1"], "--duration must be > 0 s"),
    "duration-nan": (["--duration", "nan"], "--duration must be > 0 s"),
    "speed-0": (["--speed", "0"], "--speed must be a positive airspeed"),
    "speed-neg": (["--speed", "-5"], "--speed must be a positive airspeed"),
    "speed-nan": (["--speed", "nan"], "--speed must be finite"),
    "speed-mach": (["--speed", "400"], "--speed 400 is Mach 1.36 at 18000 m: beyond the model's Mach 0.9"),
    "speed-mach-sea-level": (["--speed", "310", "--altitude", "0"], "--speed 310 is Mach 0.91 at 0 m"),
    "speed-factor": (["--speed-factor", "0"], "--speed-factor must be > 0"),
    "lat": (["--lat", "91"], "--lat must be -90 .. 90 deg"),
    "lon": (["--lon", "-181"], "--lon must be -180 .. 180 deg"),
    "seed": (["--seed", "-1"], "--seed must be >= 0"),
    "sysid-0": (["--hil-sysid", "0"], "--hil-sysid must be a MAVLink system id 1..255"),
    "sysid-256": (["--hil-sysid", "256"], "--hil-sysid must be a MAVLink system id 1..255"),
    "argparse-float": (["--altitude", "abc"], "argument --altitude: invalid float value: 'abc'"),
    "argparse-modes": (["--modes", "1"], "argument --modes: --modes takes two integers"),
    "elastic-rate": (["--elastic-rate", "-1"], "--elastic-rate must be a finite rate >= 0 Hz"),
    "stall-timeout": (["--stall-timeout", "0"], "--stall-timeout must be > 0 s"),
    "perturb": (["--perturb", "x=1"], "--perturb: unknown velocity 'x'"),
    "aircraft": (["--aircraft", "/nonexistent/plane.toml"], "--aircraft /nonexistent/plane.toml: no such file"),
    "lockstep-without-hil": (["--lockstep"], "--lockstep needs --hil URL"),
    "batch-with-hil": (["--batch", "--duration", "1", "--hil", "udpin:127.0.0.1:0"], "--batch runs without network"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_is_one_line_exit_2_before_any_work(tmp_path, trimmed_run_s, name):
    args, needle = CASES[name]
    log = tmp_path / "new" / "log"
    r, cpu_s = run([*args, "--log-dir", str(log)])
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and lines[0].startswith("hale-sitl plant: ") and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert not (tmp_path / "new").exists()
    assert fast([*args, "--log-dir", str(log)], cpu_s, trimmed_run_s), (cpu_s, trimmed_run_s)


def test_the_mach_limit_is_the_standard_atmosphere_s():
    """The figures of the messages above, from the ISA written out here."""
    assert f"{400 / isa_speed_of_sound_m_s(18000.0):.2f}" == "1.36"
    assert f"{310 / isa_speed_of_sound_m_s(0.0):.2f}" == "0.91"


def test_a_speed_just_below_mach_0_9_is_not_refused_by_the_check():
    from hale_sitl.cli import build_parser
    from hale_sitl.cli_plant import check_options

    def options(speed):  # every other option at the parser's own default
        args = build_parser().parse_args(["plant"])
        args.speed = speed
        return args

    a = isa_speed_of_sound_m_s(18000.0)
    assert check_options(options(0.89 * a)) is None
    assert "Mach 0.91" in check_options(options(0.91 * a))


@pytest.mark.parametrize("kind", ["udpin", "tcpin"])
def test_a_port_in_use_is_refused(tmp_path, trimmed_run_s, kind):
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM if kind == "udpin" else socket.SOCK_STREAM)
    taken.bind(("127.0.0.1", 0))
    if kind == "tcpin":
        taken.listen(1)
    port = taken.getsockname()[1]
    args = ["--hil", f"{kind}:127.0.0.1:{port}", "--log-dir", str(tmp_path / "log")]
    try:
        r, cpu_s = run(args)
        assert fast(args, cpu_s, trimmed_run_s)
    finally:
        taken.close()
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0].startswith(f"hale-sitl plant: --hil {kind}:127.0.0.1:{port}: cannot listen on 127.0.0.1:{port}")
    assert not (tmp_path / "log").exists()


def test_hil_and_gcs_on_one_udp_port_are_refused(tmp_path):
    port = free_port()
    r, _ = run(["--hil", f"udpin:127.0.0.1:{port}", "--gcs", f"udpin:127.0.0.1:{port}", "--log-dir",
                str(tmp_path / "log")])
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("hale-sitl plant: --gcs udpin:"), r.stderr
    assert not (tmp_path / "log").exists()


def test_log_folders_that_cannot_be_written_are_refused(tmp_path, trimmed_run_s):
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    cases = [
        (str(a_file), f"--log-dir {a_file}: exists and is not a folder"),
        (str(a_file / "logs"), f"--log-dir {a_file / 'logs'}: {a_file} is not a folder"),
        ("/proc/hale-sitl-test/logs", "--log-dir /proc/hale-sitl-test/logs: cannot create it: /proc is not writable"),
    ]
    for log_dir, message in cases:
        args = ["--batch", "--duration", "1", "--log-dir", log_dir]
        r, cpu_s = run(args)
        assert r.returncode == 2 and r.stderr.strip().splitlines() == [f"hale-sitl plant: {message}"], r.stderr
        assert fast(args, cpu_s, trimmed_run_s)
    assert a_file.read_text() == "x"
    # the ready file's folder too
    r, _ = run(["--batch", "--duration", "1", "--log-dir", str(tmp_path / "log"), "--ready-file",
                str(tmp_path / "missing" / "ready.json")])
    assert r.returncode == 2 and "--ready-file" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "log").exists()


def test_the_default_log_folder_is_not_created_on_bad_input(tmp_path):
    r, _ = run(["--altitude", "1e6"], cwd=tmp_path)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []
