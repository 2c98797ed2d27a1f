"""Flutter search (Fig. 7): sign change at the bracket, and a uniform wing checked by a dense direct scan."""

import copy
import tomllib
from importlib import resources

import numpy as np
import pytest

from hale_sitl.analysis import flutter, linear, trim
from hale_sitl.environment.atmosphere import environment_vector
from hale_sitl.model.aircraft import parse_aircraft
from hale_sitl.model.model import FlexibleAircraft


def uniform_wing(cg_offset_m: float, GJ: float, ac_offset_m: float = 0.1) -> FlexibleAircraft:
    """The bundled aircraft with a uniform wing, its mass axis offset from the elastic axis."""
    data = tomllib.loads(resources.files("hale_sitl.data").joinpath("shampo.toml").read_text())
    d = copy.deepcopy(data)
    st = d["wing"]["stations"]
    n = len(st["y_m"])
    for k, v in dict(mass_kg_m=4.0, cg_offset_m=cg_offset_m, torsional_inertia_kg_m=2.0, EI_Nm2=2.0e6, GJ_Nm2=GJ,
                     chord_m=2.2, ac_offset_m=ac_offset_m, CL0=0.5, CLalpha=5.5, CD0=0.01, CDalpha=0.05,
                     Cm_ac=-0.1).items():
        st[k] = [v] * n
    # a truly uniform wing: no pods or engine masses on it (the bundled ones change with calibration)
    d["point_mass"] = [pm for pm in d["point_mass"] if pm["on"] == "body"]
    for e in d["engine"]:
        e["mass_kg"] = 0.0
    return FlexibleAircraft.build(parse_aircraft(d))


def _max_osc_real(A, omega_min=1.0):
    lam = np.linalg.eigvals(A)
    osc = lam[np.abs(lam.imag) > omega_min]
    return np.max(osc.real) if osc.size else -np.inf


# Candidate uniform wings, mass axis aft of the elastic axis; the first whose restrained flutter speed
# lies in a moderate range is used (the rest of the aircraft comes from the bundled file, which is
# still being calibrated, so the test picks its wing instead of hard-coding one).
CANDIDATES = [(-0.1, 3.0e5), (-0.2, 1.0e6), (-0.1, 1.0e6), (-0.2, 3.0e6), (-0.3, 3.0e6), (-0.05, 3.0e5),
              (0.0, 1.0e7), (0.0, 3.0e7)]


@pytest.fixture(scope="module")
def wing():
    for cg, GJ in CANDIDATES:
        fa = uniform_wing(cg, GJ)
        found = flutter.find_flutter(flutter.FlutterProblem(fa, 0.0, "restrained"), tol=0.1)
        if found.result is not None and 30.0 < found.result.speed_m_s < 200.0:
            return fa, found
    pytest.fail("none of the candidate uniform wings flutters between 30 and 200 m/s at sea level")


def test_restrained_uniform_wing_against_a_dense_direct_scan(wing):
    """Second method: reference trim solver + complex-step A_R, scanned every 0.5 m/s, no bisection."""
    wing, found = wing
    env = environment_vector(0.0)
    V_f = found.result.speed_m_s
    speeds = np.arange(V_f - 15.0, V_f + 5.0, 0.5)
    g = []
    for V in speeds:
        tq = trim.trim_quasi_rigid(wing, float(V), env)
        g.append(_max_osc_real(linear.linearize_restrained(wing, tq).A))
    g = np.array(g)
    k = int(np.argmax(g > 0))
    assert g[0] < 0 and g[k] > 0
    V_dense = np.interp(0.0, [g[k - 1], g[k]], [speeds[k - 1], speeds[k]])
    assert abs(V_dense - V_f) < 0.15, (V_dense, V_f)
    # frequency of the crossing pair
    tq = trim.trim_quasi_rigid(wing, float(speeds[k]), env)
    lam = np.linalg.eigvals(linear.linearize_restrained(wing, tq).A)
    osc = lam[np.abs(lam.imag) > 1.0]
    assert abs(abs(osc[np.argmax(osc.real)].imag) - found.result.frequency_rad_s) < 0.02 * found.result.frequency_rad_s


@pytest.mark.parametrize("model", ["restrained", "complete"])
def test_critical_real_part_changes_sign_within_the_tolerance(model):
    env = environment_vector(0.0)
    for cg, GJ in CANDIDATES:
        fa = uniform_wing(cg, GJ)
        found = flutter.find_flutter(flutter.FlutterProblem(fa, 0.0, model), tol=0.1)
        if found.result is not None:
            break
    r = found.result
    assert r is not None, found.stopped_by
    lo, hi = r.bracket_m_s
    assert 0 < hi - lo <= 0.1
    # re-evaluated with the reference trim and complex-step linearisation
    def crit(V):
        if model == "restrained":
            A = linear.linearize_restrained(fa, trim.trim_quasi_rigid(fa, V, env)).A
        else:
            A = linear.linearize_complete(fa, trim.trim_complete(fa, V, env)).A
        lam = np.linalg.eigvals(A)
        target = complex(*r.eigenvalue_above)
        return lam[np.argmin(np.abs(lam - target))]
    z_lo, z_hi = crit(lo), crit(hi)
    assert z_lo.real <= 1e-6 < z_hi.real
    assert abs(abs(z_hi.imag) - r.frequency_rad_s) < 0.01 * r.frequency_rad_s


def test_no_flutter_is_reported_as_none_with_the_reason():
    """A very stiff wing with its elastic axis ahead of the quarter chord and the centre of mass on it:
    no elastic crossing below Mach 0.9 / the trim limit, reported as such.  (With the quarter chord
    ahead of the elastic axis, quasi-steady strips let a torsion mode drive the bending modes above
    their resonance into negative damping, so even a stiff wing flutters; see docs/model.md.)"""
    fa = uniform_wing(0.0, 3.0e7, ac_offset_m=-0.1)
    found = flutter.find_flutter(flutter.FlutterProblem(fa, 18000.0, "restrained"), coarse_step=20.0)
    assert found.result is None
    assert "Mach" in found.stopped_by or "trim" in found.stopped_by


def test_json_document_shape():
    fa = uniform_wing(-0.2, 1.0e6)
    pts = flutter.flutter_vs_altitude(fa, [0.0, 5000.0], workers=1, progress=None)
    doc = flutter.points_to_json(pts)
    assert [p["altitude_m"] for p in doc["points"]] == [0.0, 5000.0]
    for p in doc["points"]:
        # this wing is one of the CANDIDATES: its restrained model flutters at both altitudes
        assert p["restrained"] is not None, p["restrained_search"]
        assert {"speed_m_s", "frequency_rad_s", "mode", "crossing_slope_per_m", "torsion_share"} <= set(p["restrained"])
        assert p["restrained"]["crossing_slope_per_m"] > 0  # a root crossing into the right half-plane
        if p["complete"] is not None:
            assert {"speed_m_s", "frequency_rad_s", "mode"} <= set(p["complete"])
    import json

    json.loads(json.dumps(doc))  # finite numbers only
    # the forked pool gives the same document as the serial loop, and leaves no worker state behind
    forked = flutter.flutter_vs_altitude(fa, [0.0, 5000.0], workers=2, progress=None)
    assert flutter.points_to_json(forked) == doc and flutter._WORKER == {}


def test_parse_altitudes():
    assert flutter.parse_altitudes("0:28000:1000") == [1000.0 * k for k in range(29)]
    assert flutter.parse_altitudes("0,18000") == [0.0, 18000.0]


class TwoModes:
    """A synthetic flutter problem: a lightly damped mode at 88 rad/s and one at 51.7 rad/s whose damping
    falls steeply and crosses at 60.03 m/s.  Just below the crossing the 88 rad/s mode is the least damped,
    so the bracket ends sit on different modes."""

    from hale_sitl.environment.atmosphere import air_data

    air = air_data(0.0)
    mach_max = 0.9
    V_X = 60.03

    @classmethod
    def A(cls, V):
        sa, wa = -0.01, 88.06
        sb, wb = 2.0 * (V - cls.V_X), 51.73 + 0.1 * (V - cls.V_X)
        A = np.zeros((4, 4))
        A[:2, :2] = [[sa, wa], [-wa, sa]]
        A[2:, 2:] = [[sb, wb], [-wb, sb]]
        R = np.array([[1.0, 0.3, 0.0, 0.2], [0.0, 1.0, 0.1, 0.0], [0.2, 0.0, 1.0, 0.4], [0.0, 0.1, 0.0, 1.0]])
        return R @ A @ np.linalg.inv(R)  # couple the coordinates: eigenvectors are not unit vectors

    def evaluate(self, V, guess=None):
        lam, vec = np.linalg.eig(self.A(V))
        k = int(np.argmax(lam.real))
        en = [flutter.eigen.ModeEnergy(0.0, 1.0, 1.0, "torsion 1") if abs(abs(z.imag) - 51.73) < 5 else
              flutter.eigen.ModeEnergy(0.0, 0.0, 0.0, "bending 2") for z in lam]
        return flutter.Eval(V, True, float(lam[k].real), complex(lam[k].real, abs(lam[k].imag)), float("nan"),
                            (), None, lam=lam, vec=vec, energy=en)

    def energies(self, ev, k):
        return ev.energy[k]


def test_frequency_is_the_crossing_roots_when_the_bracket_ends_sit_on_different_modes():
    found = flutter.find_flutter(TwoModes(), v_start=10.0, coarse_step=5.0, tol=0.1)
    r = found.result
    assert r is not None, found.stopped_by
    # the case is the one of issue 11: the least damped root below the bracket is the other mode
    assert abs(r.critical_below[1] - 88.06) < 0.01
    assert abs(r.eigenvalue_above[1] - 51.73) < 0.05
    # independently: the eigenvalues at the reported speed have a root on the imaginary axis at that frequency
    lam = np.linalg.eigvals(TwoModes.A(r.speed_m_s))
    z = lam[np.argmin(np.abs(lam.real))]
    assert abs(z.real) < 1e-6
    assert abs(abs(z.imag) - r.frequency_rad_s) < 1e-6
    assert abs(r.speed_m_s - TwoModes.V_X) < 1e-6  # the real part is linear in V: interpolation is exact
    assert abs(r.crossing_slope_per_m - 2.0) < 1e-9  # d Re / dV of the crossing root
    assert r.mode.endswith("torsion 1")
    assert r.mac > 0.99


def test_modes_of_an_uncoupled_wing_are_named_by_their_energy():
    """Patil-Hodges-Cesnik wing, elastic, inertia and aerodynamic axes coincident: at low speed and 20 km
    bending and torsion hardly couple.  Its restrained roots near the cantilever's analytic frequencies
    (bending 1.875^2 sqrt(EI / m L^4), torsion pi / 2 sqrt(GJ / I) / L) are named bending and torsion by
    their energy, each with a symmetric and an antisymmetric twin."""
    from hale_sitl.analysis import eigen

    from .helpers import build, uniform_wing_dict

    Lw, m, EI, GJ, I = 16.0, 0.75, 2e4, 1e4, 0.1
    d = uniform_wing_dict(length=Lw, mass=m, EI=EI, GJ=GJ, inertia=I)
    d.pop("wing_sensor", None)  # the bundled aircraft's wing sensors sit beyond this shorter wing
    fa = build(d)
    tq = trim.trim_quasi_rigid(fa, 15.0, environment_vector(20000.0))
    modes = eigen.label_restrained(fa, linear.linearize_restrained(fa, tq).A)
    w_b = 1.875104**2 * np.sqrt(EI / (m * Lw**4))
    w_t = np.pi / 2 * np.sqrt(GJ / I) / Lw
    for w, kind in ((w_b, "bending 1"), (w_t, "torsion 1")):
        near = [md for md in modes if md.eigenvalue.imag > 0 and abs(abs(md.eigenvalue) - w) < 0.02 * w]
        assert len(near) == 2, [(md.eigenvalue, md.label) for md in modes]
        assert {md.label.split(kind)[0].strip() for md in near} == {"symmetric", "antisymmetric"}
        assert all(kind in md.label for md in near)
    # and the complete model names its elastic roots the same way, its rigid roots as the quasi-rigid ones
    tc = trim.trim_complete(fa, 15.0, environment_vector(20000.0), tq)
    labels = [md.label for md in eigen.label_complete(fa, linear.linearize_complete(fa, tc).A, tc.x0)]
    assert any("phugoid" in s for s in labels) and any("torsion 1" in s for s in labels)


def test_warm_trim_on_the_compiled_kernel_is_the_reference_trim():
    """The flutter search's trims (trim.py warm-started from 50 m/s, compiled kernel, central differences)
    against the reference (cold start, numpy kernel, complex-step Jacobians), and Eq. (48) checked on the
    numpy kernel: every momentum rate vanishes."""
    from hale_sitl.model import dynamics

    fa = FlexibleAircraft.from_file()
    env = environment_vector(18000.0)
    k = dynamics.compiled()
    for solve in (trim.trim_complete, trim.trim_quasi_rigid):
        prev = solve(fa, 50.0, env, kernel=k)
        warm = solve(fa, 55.0, env, prev, kernel=k)
        ref = solve(fa, 55.0, env)
        np.testing.assert_allclose(warm.x0, ref.x0, rtol=1e-7, atol=1e-9)
        assert abs(warm.thrust_per_engine_N - ref.thrust_per_engine_N) < 1e-6 * ref.thrust_per_engine_N
        assert abs(warm.elevator_hat - ref.elevator_hat) < 1e-8
    tc = trim.trim_complete(fa, 55.0, env, trim.trim_complete(fa, 50.0, env, kernel=k), kernel=k)
    rates = dynamics.rhs(0.0, tc.x0, tc.u0, env, fa.tensors)[fa.layout.momenta]
    assert np.max(np.abs(rates)) < 1e-6 * fa.tensors.mass_kg * 9.8
    assert tc.x0[fa.layout.q].any()  # a deflected wing: the warm start carried a real deflection


def test_frequency_is_the_crossing_roots_on_an_aircraft_whose_bracket_ends_sit_on_different_modes():
    """The case of issue 11 on a real aircraft: a 5 m/s bracket (tol = coarse step) ending just above the
    restrained flutter speed, at whose lower end the least damped elastic root is another mode (the second
    torsion).  Reference: quasi-rigid trims by the reference solver (numpy kernel, complex-step Newton),
    complex-step A_R, the bracket scanned every 0.5 m/s; the candidate is used only when its lower end
    really sits on another mode by that reference."""
    coupled = FlexibleAircraft.from_file("shampo_coupled")  # the bundled aircraft has no such bracket
    for fa, alt in ((coupled, 18000.0), (coupled, 0.0), (uniform_wing(-0.2, 3.0e6), 18000.0)):
        env = environment_vector(alt)

        def osc_ref(V):
            lam = np.linalg.eigvals(linear.linearize_restrained(fa, trim.trim_quasi_rigid(fa, float(V), env)).A)
            return lam[lam.imag > 1.0]

        fine = flutter.find_flutter(flutter.FlutterProblem(fa, alt, "restrained"), tol=0.1).result
        if fine is None:
            continue
        wide = flutter.find_flutter(flutter.FlutterProblem(fa, alt, "restrained"), v_start=fine.speed_m_s - 4.8,
                                    coarse_step=5.0, tol=5.0)
        r = wide.result
        assert r is not None, wide.stopped_by
        lo, hi = r.bracket_m_s
        speeds = np.linspace(lo, hi, int(round((hi - lo) / 0.5)) + 1)
        g = np.array([np.max(osc_ref(V).real) for V in speeds])
        k = int(np.argmax(g > 0))
        assert g[0] <= 0 < g[k]
        V_ref = float(np.interp(0.0, [g[k - 1], g[k]], [speeds[k - 1], speeds[k]]))
        osc = osc_ref(V_ref)
        z = osc[np.argmin(np.abs(osc.real))]  # the root on the imaginary axis
        below = osc_ref(lo)
        if abs(below[np.argmax(below.real)].imag - z.imag) < 5.0:
            continue  # the least damped root below is the crossing one: not the case sought
        assert abs(r.frequency_rad_s - z.imag) < 0.005 * z.imag, (r.frequency_rad_s, z)
        assert abs(r.speed_m_s - V_ref) < 0.3, (r.speed_m_s, V_ref)
        assert r.crossing_slope_per_m > 0 and "torsion 1" in r.mode
        # the former report, the mean of the critical roots at the two ends, is a frequency no root has here
        assert abs(0.5 * (r.critical_below[1] + r.eigenvalue_above[1]) - z.imag) > 2.0
        return
    pytest.fail("no candidate has a wide flutter bracket whose lower end sits on another mode")
