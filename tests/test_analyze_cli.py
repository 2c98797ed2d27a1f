"""``hale-sitl analyze`` as a user runs it: the JSON contract, the tables, bad input."""

import json
import subprocess
import sys
import tomllib
from importlib import resources

import numpy as np
import pytest


def run(*args):
    return subprocess.run([sys.executable, "-m", "hale_sitl.cli", "analyze", *args], capture_output=True, text=True,
                          timeout=120)


def bundled_mass_kg():
    """Total mass of the bundled aircraft from its file: both half-wings' distributed mass (trapezoid between
    stations), the wing point masses and engines on each half-wing, and the body point masses."""
    d = tomllib.loads(resources.files("hale_sitl.data").joinpath("shampo.toml").read_text())
    st = d["wing"]["stations"]
    m, y = np.asarray(st["mass_kg_m"]), np.asarray(st["y_m"])
    wing = 2 * np.sum(0.5 * (m[1:] + m[:-1]) * np.diff(y))
    on_wing = sum(pm["mass_kg"] for pm in d["point_mass"] if pm["on"] == "wing")
    on_body = sum(pm["mass_kg"] for pm in d["point_mass"] if pm["on"] == "body")
    engines = sum(e["mass_kg"] for e in d["engine"])
    return wing + 2 * (on_wing + engines) + on_body


def test_json_document_follows_the_schema_and_the_physics():
    r = run("--speed", "50", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)  # exactly one JSON document on stdout
    assert doc["speed_m_s"] == 50.0 and doc["altitude_m"] == 18000.0 and doc["aircraft"]
    c, q = doc["trim"]["complete"], doc["trim"]["quasi_rigid"]
    for key in ("pitch_rad", "thrust_per_engine_N", "elevator_hat", "q_r", "q_l", "xi_r", "xi_l", "residual"):
        assert key in c
    assert {"pitch_rad", "thrust_per_engine_N", "elevator_hat", "residual"} <= set(q)
    assert c["q_r"] == c["q_l"] and c["xi_r"] == c["xi_l"]  # symmetric flight, mirror-symmetric coordinates
    # level flight: eight engines' thrust balances the drag, a positive force of the order of L/D
    mass_kg = bundled_mass_kg()
    assert mass_kg == pytest.approx(919.5, rel=1e-3)  # Table 1's mass, which the bundled file is calibrated to
    assert 0 < 8 * c["thrust_per_engine_N"] < mass_kg * 9.80665 / 10
    ev = doc["eigenvalues"]
    assert len(ev["complete"]) == 28 and len(ev["quasi_rigid"]) == 12 and len(ev["restrained"]) == 16
    lam = np.array([complex(*z) for z in ev["complete"]])
    assert np.sum(np.abs(lam) < 1e-9) == 4  # X, Y, Z, psi
    # eigenvalues of a real matrix come in conjugate pairs
    for key in ev:
        z = np.array([complex(*v) for v in ev[key]])
        np.testing.assert_allclose(np.sort_complex(z), np.sort_complex(np.conj(z)), atol=1e-9)


def test_tables_and_mode_count_option():
    r = run("--modes", "3,2")
    assert r.returncode == 0, r.stderr
    assert "Complete model (32 states" in r.stdout and "Quasi-rigid model (12 states" in r.stdout
    assert "phugoid" in r.stdout and "Dutch roll" in r.stdout
    sections = r.stdout.split("\n\n")
    complete = next(s for s in sections if s.startswith("Complete model")).splitlines()[1:]
    restrained = next(s for s in sections if s.startswith("Restrained model")).splitlines()[1:]
    # every root of the complete model is named, rigid ones as the quasi-rigid ones, elastic ones by energy
    assert all(row.split("ζ", 1)[1].split(maxsplit=1)[1:] for row in complete), complete
    names = " ".join(complete)
    assert "short period" in names and "symmetric torsion 1" in names and "antisymmetric torsion 1" in names
    # restrained: the half-wings are uncoupled and alike, so every elastic root has a symmetric and an
    # antisymmetric twin with the same eigenvalue
    def shape(row):
        label = row.split("ζ", 1)[1].split(maxsplit=1)[1]
        side, rest = label.split(" ", 1)
        return side, row.split("ω")[1].split("rad/s")[0].strip() + " " + rest.split("[")[0].strip()
    rows = [shape(row) for row in restrained]
    sym = sorted(x for side, x in rows if side == "symmetric")
    anti = sorted(x for side, x in rows if side == "antisymmetric")
    assert sym == anti and len(sym) == len(rows) // 2 and len(rows) >= 10  # 3 + 2 shapes, most oscillatory


def test_bad_aircraft_file_is_a_clear_error(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('name = "x"\n[wing]\nhalf_length_m = -3\n')
    r = run("--aircraft", str(f))
    assert r.returncode == 2
    assert "bad.toml" in r.stderr and "wing.half_length_m must be > 0" in r.stderr
    assert "Traceback" not in r.stderr
