"""Scenario files (issue 10): every bundled file parses; a wrong key or value fails
with one line naming file, key and why, before anything runs (docs/scenarios.md)."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hale_sitl.scenario.build import wind_field
from hale_sitl.scenario.spec import CRITERIA, ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[1]
BUNDLED = sorted((ROOT / "scenarios").glob("*.toml"))
DOC = (ROOT / "docs" / "scenarios.md").read_text()

GOOD = '''
name = "t"
duration_s = 10.0
seed = 3
[flight]
speed_m_s = 50.0
altitude_m = 18000.0
[[gust]]
kind = "vertical"
gradient_m = 50.0
design = "cs25"
start_s = 2.0
[criteria]
bank_max_deg = 5.0
'''


def test_bundled_library_parses_and_is_documented():
    assert len(BUNDLED) >= 12
    names = set()
    for path in BUNDLED:
        sc = load_scenario(path)
        assert sc.name == path.stem and sc.name not in names
        names.add(sc.name)
        assert sc.description and sc.criteria.bounds
        assert f"`{path.name}`" in DOC, f"{path.name} is not documented in docs/scenarios.md"
    by = {load_scenario(p).name: load_scenario(p) for p in BUNDLED}
    assert by["sideslip_recovery_rigid"].criteria.expect == "fail"
    assert by["sideslip_recovery_full"].initial == {"v": 20.0}  # the paper's v(0) = 20 m/s


def test_every_key_of_the_reference_is_explained():
    for key in CRITERIA:
        assert f"`{key}`" in DOC


def test_defaults_and_cs25_amplitude(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text(GOOD)
    sc = load_scenario(p)
    assert sc.seed == 3 and sc.autopilot.kind == "bundled" and sc.autopilot.feedback == "full"
    assert sc.criteria.expect == "pass" and sc.sensor_noise
    # CS-25.341(a): U_ds = U_ref (H/107)^(1/6), U_ref(18 km) = 6.508 m/s EAS (linear 13.41 .. 6.36 m/s
    # between 15 000 ft and 60 000 ft), TAS = EAS sqrt(1.225 / 0.12165)
    u_ref = 13.41 + (6.36 - 13.41) * (18000.0 - 4572.0) / (18288.0 - 4572.0)
    u_tas = u_ref * (50.0 / 107.0) ** (1 / 6) * math.sqrt(1.225 / 0.121647)
    field = wind_field(sc)
    assert field.amplitude_m_s == pytest.approx(u_tas, rel=2e-3)
    assert field.front_position_ned_m[0] == pytest.approx(50.0 * 2.0)  # the origin meets it at start_s


BAD = [
    ("duration_s = 10.0\nbogus = 1\n", "bogus: unknown key"),
    ("duration_s = -1.0\n", "duration_s: must be > 0"),
    ("seed = 1\n", "duration_s: missing (required)"),
    ("duration_s = 10.0\n[flight]\nspeed_m_s = \"fast\"\n", "flight.speed_m_s: must be a number"),
    ("duration_s = 10.0\n[flight]\naltitude_m = 90000.0\n", "flight.altitude_m: must be <= 79000"),
    ("duration_s = 10.0\n[initial]\nx = 3.0\n", "initial.x: unknown key"),
    ("duration_s = 10.0\n[[gust]]\nkind = \"sideways\"\ngradient_m = 50.0\nstart_s = 1.0\namplitude_m_s = 3.0\n",
     "gust[0].kind: 'sideways' is not one of"),
    ("duration_s = 10.0\n[[gust]]\nkind = \"vertical\"\ngradient_m = -5.0\nstart_s = 1.0\namplitude_m_s = 3.0\n",
     "gust[0].gradient_m: must be > 0"),
    ("duration_s = 10.0\n[[gust]]\nkind = \"vertical\"\ngradient_m = 50.0\nstart_s = 20.0\namplitude_m_s = 3.0\n",
     "gust[0].start_s: 20 s is not before the end"),
    ("duration_s = 10.0\n[[gust]]\nkind = \"vertical\"\ngradient_m = 200.0\nstart_s = 1.0\ndesign = \"cs25\"\n",
     "gust[0].gradient_m: CS-25.341(a)(3)"),
    ("duration_s = 10.0\n[[gust]]\nkind = \"vertical\"\ngradient_m = 50.0\nstart_s = 1.0\n",
     "gust[0].amplitude_m_s: give exactly one"),
    ("duration_s = 10.0\n[turbulence]\nseverity = \"extreme\"\n", "turbulence.severity: 'extreme' is not one of"),
    ("duration_s = 10.0\n[[actuator_fault]]\nchannel = \"aileron\"\nkind = \"engine_out\"\nstart_s = 1.0\n",
     "actuator_fault[0].channel: engine_out needs a thrust_pair_N channel"),
    ("duration_s = 10.0\n[[sensor_fault]]\nsensor = \"gyro\"\nkind = \"bias\"\nstart_s = 1.0\n",
     "sensor_fault[0].value: missing"),
    ("duration_s = 10.0\n[link]\nloss_fraction = 1.5\n", "link.loss_fraction: must be <= 0.95"),
    ("duration_s = 10.0\n[[link.outage]]\nstart_s = 1.0\nlength_s = 0.2\n", "link.outage[0].length_s: must be >= 1"),
    ("duration_s = 10.0\n[autopilot]\nfeedback = \"half\"\n", "autopilot.feedback: 'half' is not one of"),
    ("duration_s = 10.0\n[autopilot]\nmode = \"WARP\"\n", "autopilot.mode:"),
    ("duration_s = 10.0\n[autopilot]\nkind = \"external\"\n", "autopilot.command: must be a non-empty list"),
    ("duration_s = 10.0\n[criteria]\nbank_max = 5.0\n", "criteria.bank_max: unknown criterion"),
    ("duration_s = 10.0\n[criteria]\nexpect = \"maybe\"\n", "criteria.expect: 'maybe' is not one of"),
    ("duration_s = 10.0\n[criteria.recovery_band]\nroll_deg = 1.0\n", "criteria.recovery_band.roll_deg: unknown key"),
    ("duration_s = 10.0\n[aircraft]\nfile = \"nowhere.toml\"\n", "aircraft.file: no such file"),
    ("duration_s = 10.0\n[aircraft]\nmodes = [0, 0]\n", "aircraft.modes: must be [bending, torsion] per half-wing: "
     "0..8 bending and 0..20 torsion modes, at least one elastic mode"),
    ("duration_s = 10.0\n[aircraft]\nmodes = [2, true]\n", "aircraft.modes: must be [bending, torsion] per half-wing, two "),
    ("duration_s = [1\n", "not valid TOML"),
    ("duration_s = 10.0\n[[setpoint]]\nat_s = 2.0\naltitude_m = 18100.0\nmode = \"LOITER\"\n",
     "setpoint[0].at_s: give exactly one of altitude_m, airspeed_m_s, mode"),
    ("duration_s = 10.0\n[[setpoint]]\nat_s = 2.0\nmode = \"WARP\"\n", "setpoint[0].mode: unknown flight mode"),
]


def test_the_mode_counts_follow_one_rule_in_files_and_on_the_command_line(tmp_path):
    """A wing stiff in bending (0 bending modes, torsion only) is a model in a scenario file and on
    every CLI alike (it trims, linearises and flies: tests/test_complex_step_dtype.py); no elastic
    mode at all is refused by both with the same words."""
    import argparse

    from hale_sitl.cli_common import parse_modes

    p = tmp_path / "torsion_only.toml"
    p.write_text("duration_s = 10.0\n[aircraft]\nmodes = [0, 2]\n")
    assert load_scenario(p).modes == (0, 2)
    assert parse_modes("0,2") == (0, 2)
    with pytest.raises(argparse.ArgumentTypeError, match="at least one elastic mode"):
        parse_modes("0,0")


@pytest.mark.parametrize("text, message", BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_bad_file_fails_with_one_line_naming_file_and_key(tmp_path, text, message):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(p)
    line = str(err.value)
    assert "\n" not in line
    assert line.startswith(f"{p}: ")
    assert message in line


def test_cli_refuses_a_bad_file_before_anything_runs(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text(GOOD)
    bad = tmp_path / "bad.toml"
    bad.write_text("duration_s = 10.0\n[[gust]]\nkind = \"vertical\"\ngradient_m = 0.0\nstart_s = 1.0\n"
                   "amplitude_m_s = 1.0\n")
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "hale_sitl.cli", "replay", str(good), str(bad), "--out", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{bad}: gust[0].gradient_m: must be > 0" in lines[0]
    assert not out.exists()  # nothing ran, nothing was written


def test_turbulent_patch_fades_in_and_out_without_a_step():
    from hale_sitl.scenario.build import AlongTrackWindow

    w = AlongTrackWindow(None, 0.0, 100.0, 1000.0, taper_m=200.0)
    s = np.linspace(0.0, 1100.0, 110001)
    g = w.weight(s)
    assert g.min() == 0.0 and g.max() == 1.0
    assert np.max(np.abs(np.diff(g))) < 1e-3  # continuous: no step gust at the edges
    assert np.all(g[(s >= 300.0) & (s <= 800.0)] == 1.0) and np.all(g[(s <= 100.0) | (s >= 1000.0)] == 0.0)
