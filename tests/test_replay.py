"""Replay (issue 10): every bundled scenario, in a short version, replays in lockstep
with the bundled autopilot and meets its documented expectation; determinism
across two runs and across --jobs 1 / --jobs 2; JUnit XML; exit status; the
pytest plugin's ``replay`` fixture.

Short versions: the same file with ``duration_s`` = 6 s (10 s where the file
expects failure) and every disturbance moved to the first seconds (gusts and
faults at 1 s, turbulence 0.5 .. 5 s, an outage at 3 s for 1.5 s); the
recovery-time bound is dropped except where the file expects failure (a short
flight cannot show a 30 s recovery; a rigid-body design that never recovers
fails it in any window).  The full versions stay in
scenarios/ and run by hand (``hale-sitl replay scenarios/*.toml --jobs 2``).
"""

import json
import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

SHARED = pytest.mark.xdist_group("replay_library")
"""The tests of the bundled library's replay (``library``, ~75 s of flights, a module fixture) run on one
xdist worker (``--dist loadgroup``): split, it would be flown once in each worker.  The others go to either."""

ROOT = Path(__file__).resolve().parents[1]
BUNDLED = sorted((ROOT / "scenarios").glob("*.toml"))
SHORT_S = 6.0
FAIL_S = 10.0
"""A file that expects failure keeps 10 s: the rigid-body design's limit cycle needs that long to show."""


def _value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(a) for a in v) + "]"
    return repr(float(v)) if isinstance(v, float) else repr(v)


def dump_toml(doc: dict) -> str:
    """A small TOML writer for scenario documents (scalars, lists, tables, arrays of tables)."""
    lines, tables = [], []
    for k, v in doc.items():
        if isinstance(v, dict):
            tables.append((k, v, False))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            tables.append((k, v, True))
        else:
            lines.append(f"{k} = {_value(v)}")
    for k, v, many in tables:
        for item in (v if many else [v]):
            sub = []
            body = []
            for kk, vv in item.items():
                if isinstance(vv, dict):
                    sub.append((f"{k}.{kk}", vv, False))
                elif isinstance(vv, list) and vv and isinstance(vv[0], dict):
                    sub.append((f"{k}.{kk}", vv, True))
                else:
                    body.append(f"{kk} = {_value(vv)}")
            lines.append(f"[[{k}]]" if many else f"[{k}]")
            lines += body
            for sk, sv, smany in sub:
                for sitem in (sv if smany else [sv]):
                    lines.append(f"[[{sk}]]" if smany else f"[{sk}]")
                    lines += [f"{a} = {_value(b)}" for a, b in sitem.items()]
    return "\n".join(lines) + "\n"


def short_version(path: Path, out_dir: Path, **changes) -> Path:
    doc = tomllib.loads(path.read_text())
    expect_fail = doc.get("criteria", {}).get("expect", "pass") == "fail"
    doc["duration_s"] = min(doc["duration_s"], FAIL_S if expect_fail else SHORT_S)
    for g in doc.get("gust", []):
        g["start_s"] = 1.0
    for key in ("actuator_fault", "sensor_fault"):
        for f in doc.get(key, []):
            f["start_s"] = 1.0
    if "turbulence" in doc:
        doc["turbulence"].update(start_s=0.5, end_s=5.0)
    link = doc.get("link", {})
    if "start_s" in link:
        link["start_s"] = 1.0
    for o in link.get("outage", []):
        o.update(start_s=3.0, length_s=1.5)
    crit = doc.setdefault("criteria", {})
    if crit.get("expect", "pass") == "pass":
        crit.pop("recovery_time_max_s", None)
        crit.pop("waypoint_miss_max_m", None)  # a mission takes minutes
    for k, v in changes.items():
        doc[k] = v
    p = out_dir / path.name
    p.write_text(dump_toml(doc))
    return p


def _replay(files, out, *extra, timeout=600):
    cmd = [sys.executable, "-m", "hale_sitl.cli", "replay", *map(str, files), "--out", str(out), "--json", *extra]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    return r, json.loads(r.stdout) if r.stdout.strip() else None


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    """The whole bundled library, short versions, --jobs 2, with JUnit."""
    src = tmp_path_factory.mktemp("short")
    files = [short_version(p, src) for p in BUNDLED]
    out = tmp_path_factory.mktemp("library")
    junit = out / "junit.xml"
    r, doc = _replay(files, out, "--jobs", "2", "--junit", str(junit))
    return {"files": files, "out": out, "junit": junit, "result": r, "doc": doc, "src": src}


@SHARED
def test_every_bundled_scenario_meets_its_expectation(library):
    r, doc = library["result"], library["doc"]
    assert doc is not None, r.stderr[-2000:]
    by = {s["scenario"]: s for s in doc["scenarios"]}
    assert set(by) == {p.stem for p in BUNDLED}
    bad = {n: (s["outcome"], s.get("detail"), [c for c in s["criteria"] if not c["passed"]])
           for n, s in by.items() if not s["as_expected"]}
    assert not bad, bad
    assert r.returncode == 0 and doc["as_expected"]
    assert by["sideslip_recovery_rigid"]["passed"] is False  # the paper: rigid-body feedback fails
    assert by["sideslip_recovery_full"]["passed"] is True
    for s in by.values():
        assert s["outcome"] == "completed"
        assert s["sim_time_s"] == pytest.approx(FAIL_S if s["expect"] == "fail" else SHORT_S)
        assert {"hale_sitl", "numpy", "numba", "python"} <= set(s["versions"]) and "seed" in s
        folder = Path(s["log_dir"])
        for f in ("truth.npz", "plant-hil.tlog", "autopilot-hil.tlog", "summary.json", "disturbance.npz",
                  "response.png", "wing.png", "disturbance.png"):
            assert (folder / f).is_file(), f"{s['scenario']}: {f} missing"
        on_disk = json.loads((folder / "summary.json").read_text())
        assert on_disk["truth_sha256"] == s["truth_sha256"]
        for c in s["criteria"]:
            assert c["passed"] == (c["measured"] is not None and c["measured"] <= c["bound"])
    link = by["packet_loss_20"]["link"]
    assert link["down_lost"] > 0.1 * link["down_sent"]  # 20 % of the packets (after 1 s) were lost
    assert by["link_outage"]["link"]["outage_dropped"] > 300  # 1.5 s of both directions


@SHARED
def test_junit_names_every_scenario(library):
    root = ET.parse(library["junit"]).getroot()
    cases = root.findall("testcase")
    assert {c.get("name") for c in cases} == {p.stem for p in BUNDLED}
    assert root.get("failures") == "0" and not root.findall("testcase/failure")


@SHARED
def test_determinism_across_runs_and_jobs_and_exit_status(library, tmp_path):
    """Two scenarios again with --jobs 1 (truth logs identical to the --jobs 2 run, bit
    for bit), with a third whose bound cannot be met: exit status 1, a JUnit failure."""
    src = library["src"]
    again = [src / "gust_lateral_18km_H30.toml", src / "packet_loss_20.toml"]
    impossible = short_version(ROOT / "scenarios" / "gust_lateral_18km_H30.toml", tmp_path,
                               name="impossible", criteria={"bank_max_deg": 1e-6})
    junit = tmp_path / "j.xml"
    r, doc = _replay([*again, impossible], tmp_path / "out", "--jobs", "1", "--junit", str(junit))
    assert r.returncode == 1, r.stderr[-2000:]
    by = {s["scenario"]: s for s in doc["scenarios"]}
    first = {s["scenario"]: s for s in library["doc"]["scenarios"]}
    for name in ("gust_lateral_18km_H30", "packet_loss_20"):
        assert by[name]["truth_sha256"] == first[name]["truth_sha256"], name
    assert by["impossible"]["passed"] is False and not by["impossible"]["as_expected"]
    # the same flight as gust_lateral_18km_H30 (only the bound differs): the same truth
    assert by["impossible"]["truth_sha256"] == first["gust_lateral_18km_H30"]["truth_sha256"]
    failures = ET.parse(junit).getroot().findall("testcase/failure")
    assert len(failures) == 1 and "bank_max_deg" in failures[0].get("message")


def test_pytest_plugin_replay_fixture(tmp_path):
    sc = short_version(ROOT / "scenarios" / "gust_vertical_18km_H50.toml", tmp_path, duration_s=3.0)
    test = tmp_path / "test_user.py"
    test.write_text(f"def test_gust(replay):\n    s = replay({str(sc)!r})\n    assert s.passed, s.failing\n"
                    f"    assert s.measured['tip_deflection_max_m'] > 1.0\n")
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:hale_sitl_replay",
                        "-p", "hale_sitl.scenario.pytest_plugin", str(test)],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "1 passed" in r.stdout
    doc = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert doc["project"]["entry-points"]["pytest11"]["hale_sitl_replay"] == "hale_sitl.scenario.pytest_plugin"


def test_external_autopilot_command_line(tmp_path):
    """An external autopilot: the replay starts the command line and it connects over
    the HIL link as it would to PX4 (here the bundled program, started as a user would)."""
    from hale_sitl.scenario.replay import gains_for
    from hale_sitl.scenario.spec import load_scenario

    gains = gains_for(load_scenario(ROOT / "scenarios" / "gust_vertical_18km_H50.toml"))
    sc = short_version(ROOT / "scenarios" / "gust_vertical_18km_H50.toml", tmp_path, duration_s=3.0, name="external",
                       autopilot={"kind": "external", "hil": "udp",
                                  "command": [sys.executable, "-m", "autopilot.main", "--hil", "{hil_url}",
                                              "--gains", str(gains), "--feedback", "full", "--no-gcs",
                                              "--log-dir", "."]})
    r, doc = _replay([sc], tmp_path / "out")
    assert r.returncode == 0, r.stderr[-2000:]
    s = doc["scenarios"][0]
    assert s["outcome"] == "completed" and s["passed"] and s["autopilot"]["kind"] == "external"
    assert "udpout:127.0.0.1:" in s["autopilot"]["command"]


def test_setpoints_over_the_gcs_link_take_effect_deterministically(tmp_path):
    """An altitude setpoint at 1 s: the bundled autopilot climbs at its climb limit
    (CLMB_MAX 1.5 m/s, docs/autopilot.md); two runs give the same truth log."""
    doc = {"name": "climb", "duration_s": 12.0, "seed": 2,
           "flight": {"speed_m_s": 50.0, "altitude_m": 18000.0},
           "autopilot": {"kind": "bundled", "feedback": "full"},
           "setpoint": [{"at_s": 1.0, "altitude_m": 18100.0}],
           "criteria": {"bank_max_deg": 2.0}}
    p = tmp_path / "climb.toml"
    p.write_text(dump_toml(doc))
    from hale_sitl.scenario.replay import replay_many

    a = replay_many([p], tmp_path / "a")[0]
    b = replay_many([p], tmp_path / "b")[0]
    assert a["outcome"] == "completed" and a["passed"], a.get("detail")
    assert a["truth_sha256"] == b["truth_sha256"]
    from hale_sitl.runtime.recorder import read_truth

    tr = read_truth(Path(a["log_dir"]))
    alt = 18000.0 - tr["x"][:, 2]
    t = tr["t"]
    assert abs(alt[t <= 1.0] - 18000.0).max() < 0.5  # level until the command
    climbed = alt[-1] - alt[t <= 1.0][-1]
    rate = alt[-1] - alt[t >= t[-1] - 1.0][0]  # over the last second [m/s]
    assert climbed > 1.0 and 0.2 < rate < 1.5 * 1.2  # climbing, within the 1.5 m/s limit (+ its small overshoot)


def test_a_mission_is_uploaded_and_flown_in_auto(tmp_path):
    """[[waypoint]]s go up with the mission protocol before the flight; in AUTO the bundled autopilot
    flies to them: the track passes within the waypoint radius (200 m) of a point 2.5 km ahead and
    500 m to the east, which it would miss by 500 m flying straight on."""
    doc = {"name": "mission", "duration_s": 60.0, "seed": 3,
           "flight": {"speed_m_s": 50.0, "altitude_m": 18000.0},
           "autopilot": {"kind": "bundled", "feedback": "full", "mode": "AUTO"},
           "waypoint": [{"north_m": 2500.0, "east_m": 500.0, "altitude_m": 18000.0}],
           "criteria": {"waypoint_miss_max_m": 200.0, "bank_max_deg": 16.0}}
    p = tmp_path / "mission.toml"
    p.write_text(dump_toml(doc))
    from hale_sitl.scenario.replay import replay_many

    s = replay_many([p], tmp_path / "out")[0]
    assert s["outcome"] == "completed", s.get("detail")
    miss = s["measured"]["waypoint_miss_max_m"]
    assert miss < 200.0 and s["passed"], (miss, s)
