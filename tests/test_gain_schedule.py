"""Gain schedule: gains on the measured variables z, the document, the run-time loader, the CLI and the cache.

References are independent of the code under test: scipy's Riccati solver
called here on the linear models rebuilt here (python-control, used by the
design, calls the same solver when slycot is absent, so this checks weights,
maps and assembly rather than a second algorithm), the identity G_z T = G, linear
interpolation of data that are linear in speed, the trim of Eq. (48), the
aircraft file's own limits and the unit-tip mode normalisation.
"""

import copy
import json
import math
import subprocess
import sys
from importlib import resources

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import linear_sum_assignment

from autopilot.schedule import GainSchedule, OperatingPoint, ScheduleError
from hale_sitl import cli, cli_analyses
from hale_sitl.analysis import linear, lqr, schedule, trim
from hale_sitl.environment.atmosphere import environment_vector
from hale_sitl.model.aircraft import AircraftError, aircraft_fingerprint, load_aircraft, parse_aircraft
from hale_sitl.model.layout import QUASI_RIGID_STATE_NAMES
from hale_sitl.model.model import FlexibleAircraft
from tests.helpers import bundled_dict

SPEEDS = (45.0, 50.0)
ALT = 18000.0


@pytest.fixture(scope="module")
def saved(fa, tmp_path_factory):
    """The schedule designed once for the module, and the file it was saved to."""
    doc = schedule.design_schedule(fa, list(SPEEDS), ALT)
    path = tmp_path_factory.mktemp("sched") / "gains.json"
    path.write_text(json.dumps(doc))
    return doc, path


@pytest.fixture(scope="module")
def independent(fa, trim50):
    """Linear models at 50 m/s built outside the schedule code (tests/conftest.py: trim, then linearise),
    and both LQR gains from scipy's Riccati solver."""
    assert ALT == 18000.0  # the altitude of trim50
    tc, lc, lq = trim50.tc, trim50.lc, trim50.lq
    T, G_full, G_O, G_rb = _riccati_gains(fa, tc, lc, lq)
    return lc, lq, T, G_full, G_O, G_rb, lqr.table6(fa, lc, lq)


def _riccati_gains(fa, tc, lc, lq):
    """The physical map T and the LQR gains from scipy's Riccati solver on the given linear models:
    complete, quasi-rigid, and the quasi-rigid gains acting on the complete model (Table 6)."""
    R = lqr.bryson(lc.input_names, inputs=True)
    T = lqr.physical_map(fa, tc.x0)
    Qx = T.T @ lqr.bryson(lqr.physical_names(fa)) @ T
    K = scipy.linalg.solve_continuous_are(lc.A, lc.B, 0.5 * (Qx + Qx.T), R)
    G_full = np.linalg.solve(R, lc.B.T @ K)
    Ko = scipy.linalg.solve_continuous_are(lq.A, lq.B, lqr.bryson(QUASI_RIGID_STATE_NAMES), R)
    G_O = np.linalg.solve(R, lq.B.T @ Ko)
    return T, G_full, G_O, G_O @ lqr.rigid_body_map(fa, tc.x0)


def _same_spectrum(a, b, rtol=1e-6):
    a, b = np.asarray(a, complex), np.asarray(b, complex)
    assert a.shape == b.shape
    cost = np.abs(a[:, None] - b[None, :])
    i, j = linear_sum_assignment(cost)
    err = cost[i, j] / (1.0 + np.abs(a[i]))
    assert np.max(err) < rtol, (np.max(err), a[i][np.argmax(err)])


def _design(doc, speed):
    return next(d for d in doc["designs"] if d["speed_m_s"] == speed)


# ------------------------------------------------------------ (a), (b): the gains on z
def test_full_gains_on_z_give_the_closed_loop_of_the_full_design(saved, independent):
    doc, _ = saved
    lc, _, T, G_full, _, _, _ = independent
    G_z = np.array(_design(doc, 50.0)["full"]["G"])
    A, B = lc.A, lc.B
    lam = scipy.linalg.eigvals(A - B @ G_z @ T)
    _same_spectrum(lam, scipy.linalg.eigvals(A - B @ G_full))
    assert np.all(lam.real < 0)  # full feedback stabilises every mode (Table 6)


def test_rigid_gains_on_z_give_table6_rigid_body_feedback(saved, independent):
    doc, _ = saved
    lc, lq, T, _, G_O, G_rb, t6 = independent
    G_z = np.array(_design(doc, 50.0)["rigid"]["G"])
    A, B = lc.A, lc.B
    lam = scipy.linalg.eigvals(A - B @ G_z @ T)
    _same_spectrum(lam, scipy.linalg.eigvals(A - B @ G_rb))
    # the same closed-loop matrix as lqr.table6's rigid-body feedback, to round-off
    assert np.max(np.abs(B @ (G_z @ T) - B @ t6.G_rigid_on_complete)) < 1e-12 * np.max(np.abs(B @ G_rb))
    # the quasi-rigid design is stable on its own model (whether it destabilises the complete one is the
    # aircraft's: the next test, on the aircraft where it does)
    assert np.all(scipy.linalg.eigvals(lq.A - lq.B @ G_O).real < 0)


def test_the_quasi_rigid_design_destabilises_the_coupled_aircraft(fa_coupled):
    """The paper's conclusion 5 on ``shampo_coupled`` (its pods off the elastic axis couple a ~67 rad/s
    wing mode to the rigid body): the quasi-rigid LQR, stable on its own model, destabilises the complete
    model; the complete model's LQR stabilises it. Riccati solutions from scipy here, on linear models
    rebuilt here. (On the bundled aircraft, pods balanced, the quasi-rigid gains leave the complete model
    stable: docs/validation.md; a prediction, not tested as a number.)"""
    fa = fa_coupled
    env = environment_vector(ALT)
    tq = trim.trim_quasi_rigid(fa, 50.0, env)
    tc = trim.trim_complete(fa, 50.0, env, guess=tq)
    lc, lq = linear.linearize_complete(fa, tc), linear.linearize_quasi_rigid(fa, tq)
    _, G_full, G_O, G_rb = _riccati_gains(fa, tc, lc, lq)
    assert np.all(scipy.linalg.eigvals(lq.A - lq.B @ G_O).real < 0)
    assert np.max(scipy.linalg.eigvals(lc.A - lc.B @ G_rb).real) > 0.01
    assert np.max(scipy.linalg.eigvals(lc.A - lc.B @ G_full).real) < 0


def test_gains_on_z_times_T_are_the_gains_on_x(saved, independent, fa):
    doc, _ = saved
    _, _, T, G_full, G_O, G_rb, t6 = independent
    d = _design(doc, 50.0)
    G_z, G_zr = np.array(d["full"]["G"]), np.array(d["rigid"]["G"])
    assert np.max(np.abs(G_z @ T - G_full)) < 1e-6 * np.max(np.abs(G_full))  # Riccati solved here
    assert np.max(np.abs(G_zr @ T - G_rb)) < 1e-9 * np.max(np.abs(G_rb))
    assert np.max(np.abs(G_zr @ T - t6.G_rigid_on_complete)) < 1e-12 * np.max(np.abs(G_rb))  # the same map
    assert np.max(np.abs(G_z @ T - t6.full.G)) < 1e-12 * np.max(np.abs(G_full))  # T^-1 T = I to round-off
    names = doc["measured_names"]
    assert tuple(names) == lqr.physical_names(fa)
    rigid = [names.index(n) for n in QUASI_RIGID_STATE_NAMES]
    elastic = [k for k in range(len(names)) if k not in rigid]
    assert np.max(np.abs(G_zr[:, rigid] - G_O)) < 1e-6 * np.max(np.abs(G_O))
    assert np.all(G_zr[:, elastic] == 0.0)
    assert np.max(np.abs(G_z[:, elastic])) > 0  # full feedback does use the wing


def test_trim_in_the_document_is_steady_level_flight(saved, fa):
    doc, _ = saved
    names = doc["measured_names"]
    for d in doc["designs"]:
        tr = d["trim"]
        z0, th, V = np.array(tr["z0"]), tr["pitch_rad"], d["speed_m_s"]
        assert z0.shape == (len(names),)
        # Eq. (48): v0 = V_X [cos theta0, 0, sin theta0], omega0 = 0, s0 = eta0 = 0
        vel = {n: z0[k] for k, n in enumerate(names)}
        assert vel["u"] == pytest.approx(V * math.cos(th), rel=1e-9)
        assert vel["w"] == pytest.approx(V * math.sin(th), rel=1e-9, abs=1e-9)
        assert vel["theta"] == th
        for n in ("v", "p", "q", "r", "phi", "psi", "s_r1", "s_l2", "eta_r1", "eta_l2"):
            assert abs(vel[n]) < 1e-9, n
        # symmetric static deflection under the trim loads (to round-off: the Newton iterates of the right
        # and left coordinates may differ in the last bit, data-dependently)
        assert vel["q_r1"] == pytest.approx(vel["q_l1"], rel=1e-12) and vel["q_r1"] != 0.0
        u0 = np.array(tr["u0"])
        assert np.all(u0[:4] == tr["thrust_per_engine_N"]) and u0[5] == tr["elevator_hat"]
        assert np.array_equal(z0[: len(names) // 2], np.array(tr["x0"])[: len(names) // 2])
        assert d["density_kg_m3"] == pytest.approx(0.1216, rel=1e-3)  # ISA at 18 km


def test_document_aircraft_and_actuators_come_from_the_aircraft_file(saved):
    doc, _ = saved
    ac = load_aircraft()
    a = doc["aircraft"]
    assert a["name"] == ac.name and a["n_bending"] == 2 and a["n_torsion"] == 2
    assert a["fingerprint"] == aircraft_fingerprint(ac, 2, 2)
    assert a["half_span_m"] == ac.wing.half_length_m
    np.testing.assert_allclose(a["tip_bending_shape"], [1.0, 1.0], atol=1e-12)  # unit-tip normalisation
    np.testing.assert_allclose(a["tip_torsion_shape"], [1.0, -1.0], atol=1e-12)  # sin((2j-1) pi / 2)
    act = doc["actuators"]
    thrust = [e.max_thrust_N for e in sorted(ac.engines, key=lambda e: e.pair)]
    assert act["input_scale"] == thrust + [ac.wing.aileron_max, ac.horizontal_tail.control_max,
                                           ac.vertical_tail.control_max]
    assert act["lower"] == [0, 0, 0, 0, -1, -1, -1] and act["upper"] == [1] * 7
    assert doc["altitude_band_m"] == [ALT - 2000.0, ALT + 2000.0]
    assert [d["speed_m_s"] for d in doc["designs"]] == list(SPEEDS)
    assert doc["input_names"] == ["T1", "T2", "T3", "T4", "dhat_a", "dhat_e", "dhat_r"]
    assert doc["weights"]["max_input"] == lqr.MAX_INPUT
    json.dumps(doc, allow_nan=False)  # plain JSON


# ------------------------------------------------------------ (c): interpolation
def test_at_design_speeds_returns_the_design_and_clamps_outside(saved):
    doc, path = saved
    gs = GainSchedule.load(path)
    for fb in ("full", "rigid"):
        for k, d in enumerate(doc["designs"]):
            op = gs.at(d["speed_m_s"], fb)
            assert isinstance(op, OperatingPoint) and op.speed_m_s == d["speed_m_s"]
            assert np.array_equal(op.G, np.array(d[fb]["G"]))
            assert np.array_equal(op.z0, np.array(d["trim"]["z0"]))
            assert np.array_equal(op.u0, np.array(d["trim"]["u0"]))
            assert op.pitch_rad == d["trim"]["pitch_rad"]
        lo, hi = gs.at(10.0, fb), gs.at(1e3, fb)
        assert np.array_equal(lo.G, np.array(doc["designs"][0][fb]["G"]))
        assert np.array_equal(hi.G, np.array(doc["designs"][-1][fb]["G"]))
        assert np.array_equal(hi.z0, np.array(doc["designs"][-1]["trim"]["z0"]))
        mid = gs.at(0.5 * (SPEEDS[0] + SPEEDS[1]), fb)
        a, b = doc["designs"]
        for got, key in ((mid.G, (fb, "G")), (mid.z0, ("trim", "z0")), (mid.u0, ("trim", "u0"))):
            mean = 0.5 * (np.array(a[key[0]][key[1]]) + np.array(b[key[0]][key[1]]))
            assert np.max(np.abs(got - mean)) <= 1e-14 * np.max(np.abs(mean))
        assert mid.pitch_rad == pytest.approx(0.5 * (a["trim"]["pitch_rad"] + b["trim"]["pitch_rad"]), rel=1e-14)
    assert not gs.at(47.0).G.flags.writeable  # the schedule's own arrays cannot be changed through a result


def test_interpolation_reproduces_data_linear_in_speed(saved):
    """Three unevenly spaced designs whose z0, u0, G, pitch are affine in V: at() must give the line."""
    doc = copy.deepcopy(saved[0])
    rng = np.random.default_rng(7)
    nz = len(doc["measured_names"])
    a_G, b_G = rng.standard_normal((7, nz)), rng.standard_normal((7, nz))
    a_z, b_z = rng.standard_normal(nz), rng.standard_normal(nz)
    speeds = [40.0, 47.0, 61.0]
    designs = []
    for v in speeds:
        d = copy.deepcopy(doc["designs"][0])
        d["speed_m_s"] = v
        d["full"]["G"] = (a_G + b_G * v).tolist()
        d["rigid"]["G"] = (2 * a_G - b_G * v).tolist()
        d["trim"]["z0"] = (a_z + b_z * v).tolist()
        d["trim"]["u0"] = (np.arange(7) + 0.5 * v).tolist()
        d["trim"]["pitch_rad"] = 0.01 - 0.001 * v
        designs.append(d)
    doc["designs"] = designs
    gs = GainSchedule.load(doc)
    for v in (40.0, 41.3, 46.99, 47.0, 52.5, 60.9):
        op = gs.at(v)
        np.testing.assert_allclose(op.G, a_G + b_G * v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(gs.at(v, "rigid").G, 2 * a_G - b_G * v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(op.z0, a_z + b_z * v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(op.u0, np.arange(7) + 0.5 * v, rtol=0, atol=1e-12)
        assert op.pitch_rad == pytest.approx(0.01 - 0.001 * v, abs=1e-15)
    np.testing.assert_allclose(gs.at(70.0).G, a_G + b_G * 61.0, atol=1e-12)
    with pytest.raises(ScheduleError, match="unknown feedback 'quasi'"):
        gs.at(50.0, "quasi")
    with pytest.raises(ScheduleError, match="not finite"):
        gs.at(float("nan"))


# ------------------------------------------------------------ (d): validation names file and field
def _set(doc, path, value):
    *head, last = path
    for k in head:
        doc = doc[k]
    doc[last] = value


def _drop(doc, path):
    *head, last = path
    for k in head:
        doc = doc[k]
    del doc[last]


def _mutations():
    def wrong_schema(d):
        d["schema"] = "x"

    def short_G(d):
        d["designs"][1]["full"]["G"] = [row[:-1] for row in d["designs"][1]["full"]["G"]]

    def nan_gain(d):
        d["designs"][0]["rigid"]["G"][3][5] = float("nan")

    def decreasing(d):
        d["designs"].reverse()

    def equal_speeds(d):
        d["designs"][1]["speed_m_s"] = d["designs"][0]["speed_m_s"]

    def no_designs(d):
        d["designs"] = []

    def bad_names(d):
        d["measured_names"] = d["measured_names"][:-1]

    def dup_names(d):
        d["input_names"][1] = "T1"

    def string_in_z0(d):
        d["designs"][0]["trim"]["z0"][2] = "0.0"

    def bad_fingerprint(d):
        d["aircraft"]["fingerprint"] = "abc"

    def band(d):
        d["altitude_band_m"] = [0.0, 1000.0]

    def scale(d):
        d["actuators"]["input_scale"][4] = 0.0

    s0, s1 = SPEEDS
    return [
        (wrong_schema, "gains.json: schema 'x' is not hale-sitl/gain-schedule/1"),
        (short_G, "gains.json: designs[1].full.G has shape (7, 27), expected (7, 28)"),
        (nan_gain, "gains.json: designs[0].rigid.G[3][5] is not finite"),
        (decreasing, f"gains.json: designs: speeds must increase ({s0} after {s1})"),
        (equal_speeds, f"gains.json: designs: speeds must increase ({s0} after {s0})"),
        (no_designs, "gains.json: designs must hold at least one design"),
        (bad_names, "gains.json: measured_names has 27 names, expected 28"),
        (dup_names, "gains.json: input_names names 'T1' twice"),
        (string_in_z0, "gains.json: designs[0].trim.z0 must be an array of numbers"),
        (bad_fingerprint, "gains.json: aircraft.fingerprint must be 64 lower-case hex digits"),
        (band, "gains.json: altitude_band_m (0.0, 1000.0) does not contain altitude_m"),
        (scale, "gains.json: actuators.input_scale must be > 0"),
    ] + [
        (lambda d, p=p: _drop(d, p), "gains.json: " + ".".join(
            f"[{k}]" if isinstance(k, int) else k for k in p).replace(".[", "[") + " is missing")
        for p in (("schema",), ("aircraft", "n_bending"), ("designs", 1, "trim", "u0"), ("designs", 0, "rigid"),
                  ("actuators", "upper"), ("altitude_m",), ("designs", 1, "full", "G"))
    ]


@pytest.mark.parametrize("mutate, message", _mutations())
def test_every_validation_error_names_the_file_and_the_field(saved, tmp_path, mutate, message):
    doc = copy.deepcopy(saved[0])
    mutate(doc)
    f = tmp_path / "gains.json"
    f.write_text(json.dumps(doc))  # NaN is written as JSON's non-standard NaN, as a careless writer would
    with pytest.raises(ScheduleError) as e:
        GainSchedule.load(f)
    assert str(e.value).replace(str(tmp_path) + "/", "").startswith(message), str(e.value)


def test_unreadable_and_non_json_files(tmp_path):
    with pytest.raises(ScheduleError, match="nope.json: cannot read"):
        GainSchedule.load(tmp_path / "nope.json")
    f = tmp_path / "gains.json"
    f.write_text('{"schema": ')
    with pytest.raises(ScheduleError, match="gains.json: not valid JSON"):
        GainSchedule.load(f)
    f.write_text("[1, 2]")
    with pytest.raises(ScheduleError, match="gains.json: must be a JSON object"):
        GainSchedule.load(f)


def test_loaded_attributes(saved):
    doc, path = saved
    gs = GainSchedule.load(str(path))
    assert gs.source == str(path) and gs.document == doc
    assert gs.measured_names == tuple(doc["measured_names"]) and gs.input_names[5] == "dhat_e"
    assert gs.index("w") == doc["measured_names"].index("w") and gs.index("eta_l2") == 27
    with pytest.raises(ScheduleError, match="no measured variable 'p_u'"):
        gs.index("p_u")
    assert np.array_equal(gs.speeds_m_s, SPEEDS) and gs.altitude_band_m == (16000.0, 20000.0)
    assert (gs.n_bending, gs.n_torsion, gs.aircraft_name) == (2, 2, "SHAMPO-like")
    assert gs.input_scale.shape == gs.lower.shape == gs.upper.shape == (7,)
    assert GainSchedule.load(doc).source == "<dict>"


# ------------------------------------------------------------ (e): compatibility
def test_check_compatible_says_what_differs(saved):
    doc, path = saved
    gs = GainSchedule.load(path)
    fp = doc["aircraft"]["fingerprint"]
    assert gs.check_compatible(n_bending=2, n_torsion=2, altitude_m=17000.0, fingerprint=fp) is None
    with pytest.raises(ScheduleError) as e:
        gs.check_compatible(n_bending=3, n_torsion=2)
    assert str(e.value) == (f"{path} was designed for 2 bending + 2 torsion modes per half-wing; "
                            "the plant sends 3 + 2")
    with pytest.raises(ScheduleError, match=r"altitude 12000 m is outside the gains' band 16000\.\.20000 m"):
        gs.check_compatible(altitude_m=12000.0)
    other = aircraft_fingerprint(load_aircraft(), 3, 2)
    with pytest.raises(ScheduleError) as e:
        gs.check_compatible(fingerprint=other)
    assert str(e.value) == (f"{path} was designed for aircraft SHAMPO-like (fingerprint {fp[:8]}...), "
                            f"not this one ({other[:8]}...)")
    with pytest.raises(ScheduleError) as e:  # every difference at once
        gs.check_compatible(n_torsion=1, altitude_m=25000.0, fingerprint=other)
    assert str(e.value).count(str(path)) == 3


def test_fingerprint_changes_with_every_field_and_only_then(tmp_path):
    base = bundled_dict()
    fp0 = aircraft_fingerprint(parse_aircraft(base, "a.toml"), 2, 2)
    assert aircraft_fingerprint(parse_aircraft(copy.deepcopy(base), "other_name.toml"), 2, 2) == fp0
    assert aircraft_fingerprint(parse_aircraft(base, "a.toml"), 2, 3) != fp0
    assert aircraft_fingerprint(parse_aircraft(base, "a.toml"), 3, 2) != fp0

    def leaves(node, path=()):
        if isinstance(node, dict):
            for k, v in node.items():
                yield from leaves(v, path + (k,))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                yield from leaves(v, path + (i,))
        else:
            yield path, node

    checked = 0
    for path, value in leaves(base):
        d = copy.deepcopy(base)
        if isinstance(value, bool):
            continue
        new = (value + "x" if isinstance(value, str) else value + 1 if isinstance(value, int)
               else value + max(abs(value), 1.0) * 1e-9)
        _set(d, path, new)
        try:
            ac = parse_aircraft(d, "a.toml")
        except AircraftError:
            continue  # the change is not a valid aircraft
        assert aircraft_fingerprint(ac, 2, 2) != fp0, path
        checked += 1
    assert checked > 100  # every station value, mass, engine and surface field


# ------------------------------------------------------------ (f): flight software imports
def test_autopilot_schedule_imports_nothing_from_hale_sitl():
    code = "import autopilot.schedule, sys; print([m for m in sys.modules if m.startswith('hale_sitl')])"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


# ------------------------------------------------------------ (g): CLI and cache
def test_cli_design_speeds_writes_a_loadable_schedule(tmp_path):
    out = tmp_path / "gains.json"
    # on shampo_coupled, where the quasi-rigid design destabilises the complete model (the last check)
    r = subprocess.run([sys.executable, "-m", "hale_sitl.cli", "design", "--speeds", "50,45", "--out", str(out),
                        "--modes", "2,2", "--aircraft", "shampo_coupled"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    gs = GainSchedule.load(out)
    assert list(gs.speeds_m_s) == [45.0, 50.0] and gs.altitude_m == ALT
    rows = [line.split() for line in r.stdout.splitlines() if line.strip()[:4] in ("45.0", "50.0")]
    assert len(rows) == 2
    for row, d in zip(rows, gs.document["designs"]):  # the table shows the document's numbers
        assert float(row[1]) == pytest.approx(math.degrees(d["trim"]["pitch_rad"]), abs=1e-3)
        assert float(row[-1]) == pytest.approx(max(z[0] for z in d["rigid"]["closed_loop_eigenvalues_on_complete"]),
                                               abs=1e-4)
        assert float(row[-1]) > 0 > float(row[-2])  # rigid-body feedback unstable, full feedback stable


def test_cli_mode_options():
    ap = cli.build_parser()
    for cmd in ("design", "respond", "flutter"):
        assert cli_analyses._mode_counts(ap.parse_args([cmd, "--modes", "3,1"])) == (3, 1)
        assert cli_analyses._mode_counts(ap.parse_args([cmd])) == (2, 2)
    assert cli_analyses._mode_counts(ap.parse_args(["design", "--n-bending", "4"])) == (4, 2)  # deprecated alias
    with pytest.raises(SystemExit):
        ap.parse_args(["design", "--modes", "3"])
    assert cli.main(["design", "--speeds", "45", "--model", "complete"]) == 2


def test_cached_schedule_designs_once_and_keys_on_what_it_depends_on(saved, fa, tmp_path, monkeypatch):
    doc = saved[0]
    calls = []

    def fake_design(fa_, speeds, altitude_m, **kw):
        calls.append((list(speeds), altitude_m, kw))
        if len(calls) > 1:
            raise AssertionError("designed twice")
        return doc

    monkeypatch.setattr(schedule, "design_schedule", fake_design)
    p1 = schedule.cached_schedule(fa, [50.0, 45.0], ALT, cache_dir=tmp_path)
    assert calls == [([45.0, 50.0], ALT, {"aircraft_fingerprint": doc["aircraft"]["fingerprint"]})]
    assert p1.parent == tmp_path and GainSchedule.load(p1).document == doc
    assert list(tmp_path.iterdir()) == [p1]  # written atomically: no temporary left
    p2 = schedule.cached_schedule(fa, [45.0, 50.0, 50.0], ALT, cache_dir=tmp_path, aircraft_path=None)
    assert p2 == p1 and len(calls) == 1
    # the default cache directory comes from $HALE_SITL_CACHE
    monkeypatch.setenv("HALE_SITL_CACHE", str(tmp_path))
    assert schedule.cached_schedule(fa, SPEEDS, ALT) == p1 and len(calls) == 1
    # what the key depends on
    fa3 = FlexibleAircraft.from_file(None, 3, 2)
    keys = {schedule.schedule_key(fa, SPEEDS, ALT), schedule.schedule_key(fa, (45.0, 55.0), ALT),
            schedule.schedule_key(fa, SPEEDS, 17000.0), schedule.schedule_key(fa3, SPEEDS, ALT)}
    assert len(keys) == 4
    # a damaged cache file is designed again, not trusted
    p1.write_text("{}")
    with pytest.raises(AssertionError, match="designed twice"):
        schedule.cached_schedule(fa, SPEEDS, ALT, cache_dir=tmp_path)
    # an aircraft file that does not match the model is refused
    text = resources.files("hale_sitl.data").joinpath("shampo.toml").read_text()
    bad = tmp_path / "other.toml"
    bad.write_text(text.replace('name = "SHAMPO-like"', 'name = "changed"', 1))
    assert bad.read_text() != text
    with pytest.raises(ValueError, match="other.toml"):
        schedule.cached_schedule(fa, SPEEDS, ALT, cache_dir=tmp_path, aircraft_path=bad)
