"""The estimator of issue 8: wing sensors, the Kalman filter's design, and flying on sensors alone.

Independent checks: the wing accelerometers against the second time derivative of their point's
inertial position along the plant's own trajectory; the numpy Riccati solver of the autopilot
against scipy; the designed steady-state covariance against a Monte Carlo of the filter's own
linear model; flights of the autopilot's estimator against the plant's ground truth.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from autopilot.modal_kf import filter_riccati
from autopilot.schedule import GainSchedule
from hale_sitl.analysis import estimator, schedule
from hale_sitl.mavlink import wingsens
from hale_sitl.runtime.plant import PlantConfig, make_plant
from hale_sitl.sensors.models import SensorConfig

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def design50(fa):
    from hale_sitl.environment.atmosphere import environment_vector

    d = schedule.design_at(fa, 50.0, environment_vector(18000.0))
    return estimator.design_estimator(fa, d, 1.0 / 250.0)


@pytest.fixture(scope="module")
def gains():
    # designed by this session's code (not a schedule cached in ~/.cache by an earlier version), once
    # per session for every module that flies it
    from .helpers import bundled_schedule

    return GainSchedule.load(bundled_schedule([40, 45, 50, 55, 60], 18000.0))


def _flight_tool():
    spec = importlib.util.spec_from_file_location("estimation_flight", ROOT / "tools" / "estimation_flight.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ------------------------------------------------------------------ wing sensors
def test_wing_accelerometers_read_the_second_derivative_of_their_point(fa):
    """Along the plant's trajectory (noise off), each accelerometer reads (a - g) . n of its point,
    with a the central second difference of the point's inertial position."""
    from hale_sitl.model.dynamics import euler_dcm

    plant = make_plant(PlantConfig(perturb_velocity={"v": 3.0, "w": 1.0, "p": 0.02}, sensors=SensorConfig(noise=False)),
                       fa=fa)
    ws = plant.sensors.wing_set
    L = fa.layout
    acc = np.flatnonzero(ws.accel)

    def point_ned(x):
        """Inertial position of every accelerometer point and its sensing axis, NED."""
        q, xi = x[ws._iq], x[ws._ixi]
        z = (ws.U * q).sum(1) + (ws.c_tw * xi).sum(1)
        r_b = ws._r0 + ws._ez * z[:, None]
        C_bn = euler_dcm(*x[L.theta])  # NED -> body
        t = (ws.twist * xi).sum(1)
        slope = (ws.U1 * q).sum(1)
        ca = 1 / np.sqrt(1 + slope ** 2)
        n_b = np.einsum("nij,nj->ni", ws.Ct, np.column_stack([np.sin(t) * ca, -slope * ca, np.cos(t) * ca]))
        return x[L.R] + r_b @ C_bn, n_b @ C_bn

    xs, readings = [], []
    for _ in range(400):
        out = plant.step()
        xs.append(plant.x.copy())
        k = plant.sensors.kinematics(out.time_s, plant.x, *plant.kernel.motion(out.time_s, plant.x, plant.actuators.u,
                                                                               plant.env, fa.tensors)[1:], plant.g,
                                     plant.wind_ned)
        readings.append(ws.true_readings(k, plant.x))
    dt = plant.dt
    P = np.array([point_ned(x)[0] for x in xs])
    N_ = np.array([point_ned(x)[1] for x in xs])
    a = (P[2:] - 2 * P[1:-1] + P[:-2]) / dt ** 2
    f = a - np.array([0.0, 0.0, plant.g])
    fd = np.einsum("kni,kni->kn", f, N_[1:-1])[:, acc]
    an = np.array(readings)[1:-1][:, acc]
    swing = an.max(0) - an.min(0)
    assert np.all(swing > 0.5)  # the wing moves: the check is not of a constant
    err = np.abs(fd - an).max(0)
    assert np.all(err < 0.03 * swing + 0.02), (err, swing)


def test_compiled_wing_sensor_kernel_equals_the_numpy_equations(fa):
    plant = make_plant(PlantConfig(perturb_velocity={"v": 5.0, "p": 0.05, "w": 1.0}, sensors=SensorConfig(noise=False)),
                       fa=fa)
    ws = plant.sensors.wing_set
    for _ in range(30):
        plant.step()
        _xd, V, Vd = plant.kernel.motion(plant.time_s, plant.x, plant.actuators.u, plant.env, fa.tensors)
        k = plant.sensors.kinematics(plant.time_s, plant.x, V, Vd, plant.g, plant.wind_ned)
        a, b = ws.true_readings(k, plant.x), ws.true_readings_numpy(k, plant.x)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-9)


def test_strain_gauge_is_the_root_bending_moment_of_the_elastic_message(fa):
    """The root strain gauge reads the ELASTIC message's root bending moment EI(0) U''(0) q through the
    sensor's first-order low-pass (its bandwidth in the aircraft file), sampled as the plant runs it:
    lp_k = lp_k-1 + (1 - exp(-2 pi f dt)) (M_k - lp_k-1).  The recurrence is applied here to the
    unfiltered moments; while the wing is still moving (0.2 s after a 2 m/s vertical gust) the lag
    tau dM/dt of the filter is a fraction of a per cent of M."""
    plant = make_plant(PlantConfig(perturb_velocity={"w": 2.0}, sensors=SensorConfig(noise=False)), fa=fa)
    ws = plant.sensors.wing_set
    names = ws.names
    dt = 1.0 / plant.config.sensor_rate_hz
    out = plant.output
    lp = {side: getattr(out.elastic, f"root_bending_moment_{side}_nm") for side in "rl"}
    for _ in range(50):
        out = plant.step()
        for side in "rl":
            a = -math.expm1(-2.0 * math.pi * ws.bandwidth_hz[names.index(f"strain_root_{side}")] * dt)
            lp[side] += a * (getattr(out.elastic, f"root_bending_moment_{side}_nm") - lp[side])
    for side in "rl":
        m = getattr(out.elastic, f"root_bending_moment_{side}_nm")
        assert out.wing[names.index(f"strain_root_{side}")] == pytest.approx(lp[side], rel=1e-9)
        assert lp[side] == pytest.approx(m, rel=0.02)  # the lag: under 2 % here


def test_wingsens_message_round_trip_and_bad_counts():
    names = ("a_r", "a_l", "s_r")
    lay = wingsens.layout_id(names)
    assert lay != wingsens.layout_id(("a_l", "a_r", "s_r")) and 0 <= lay < 2 ** 24
    msg = wingsens.encode_wingsens(1.25, [-9.81, 1.5, -24000.0], lay)
    t, lay2, v = wingsens.decode_wingsens(msg)
    assert t == pytest.approx(1.25) and lay2 == lay and v == pytest.approx([-9.81, 1.5, -24000.0], rel=1e-6)
    msg.data[0] = 500.0
    with pytest.raises(ValueError):
        wingsens.decode_wingsens(msg)


def test_aircraft_file_wing_sensor_errors_name_the_field():
    from hale_sitl.model.aircraft import AircraftError, parse_aircraft
    from tests.helpers import bundled_dict

    d = bundled_dict()
    d["wing_sensor"][0]["y_m"] = 99.0
    with pytest.raises(AircraftError, match=r"wing_sensor\[0\]\.y_m"):
        parse_aircraft(d, "t.toml")
    d = bundled_dict()
    d["wing_sensor"][4]["x_m"] = 0.1  # the strain gauge
    with pytest.raises(AircraftError, match="x_m"):
        parse_aircraft(d, "t.toml")


# ------------------------------------------------------------------ the filter's design
def test_autopilot_riccati_doubling_matches_scipy(design50):
    e = design50
    P_np = filter_riccati(e.A_d, e.C, e.Q_d, e.R)
    P_sp = scipy.linalg.solve_discrete_are(e.A_d.T, e.C.T, e.Q_d, e.R)
    scale = np.sqrt(np.outer(np.diag(P_sp), np.diag(P_sp))) + 1e-30
    assert np.max(np.abs(P_np - P_sp) / scale) < 1e-6
    # and with a sensor left out (what the autopilot does when one fails)
    keep = np.ones(e.C.shape[0], bool)
    keep[12] = False
    P1 = filter_riccati(e.A_d, e.C[keep], e.Q_d, e.R[np.ix_(keep, keep)])
    P2 = scipy.linalg.solve_discrete_are(e.A_d.T, e.C[keep].T, e.Q_d, e.R[np.ix_(keep, keep)])
    assert np.max(np.abs(P1 - P2) / (np.sqrt(np.outer(np.diag(P2), np.diag(P2))) + 1e-30)) < 1e-6


def test_steady_state_covariance_matches_a_monte_carlo_of_its_own_model(design50):
    e = design50
    M = 4000
    C = estimator.monte_carlo_covariance(e, 500, M, np.random.default_rng(11))
    ratio = np.diag(C) / np.diag(e.P_prior)
    z = (ratio - 1) / math.sqrt(2 / M)  # sampling error of a variance from M samples
    assert np.all(np.abs(z) < 5), dict(zip(e.state_names, np.round(ratio, 3)))
    # the check can fail: a filter gain that is 30 % off moves the covariance well outside
    bad = estimator.EstimatorDesign(**{**e.__dict__, "K": 0.7 * e.K})
    Cb = estimator.monte_carlo_covariance(bad, 500, M, np.random.default_rng(11))
    assert np.max(np.abs((np.diag(Cb) / np.diag(e.P_prior) - 1) / math.sqrt(2 / M))) > 5


def test_observability_report_sees_every_mode(design50):
    rep = estimator.observability(design50)
    elastic = [m for m in rep if m["dominant"].startswith(("q_", "xi_", "s_", "eta_"))]
    assert elastic and all(m["snr"] > 3 for m in rep)
    sig = estimator.estimation_sigmas(design50)
    assert sig["q_r1"] < 0.01 and sig["xi_r1"] < math.radians(0.1)


# ------------------------------------------------------------------ flying on the estimate
def test_estimated_flight_with_crosswind_turns_and_climb(gains):
    """The short version of the 10-minute soak (tools/estimation_flight.py): 120 s, 10 m/s crosswind,
    a turn and a climb, sensor noise on."""
    tool = _flight_tool()
    res = tool.fly(120.0, gains=gains, wind_ned_m_s=(0.0, 10.0, 0.0), seed=2, settle_s=20.0,
                   plan=[(0.0, None, 18000.0), (30.0, 60.0, 18000.0), (60.0, 60.0, 18100.0)])
    f = res["figures"]
    print("\nestimation errors (RMS after 20 s):", {k: np.round(v, 4) for k, v in f.items()})
    assert f["roll_deg"] < 0.5 and f["pitch_deg"] < 0.5 and f["heading_deg"] < 1.0
    assert f["airspeed_m_s"] < 0.5
    assert f["wind_horizontal_m_s"] < 1.0
    assert f["tip_deflection_m"] < 0.05
    assert f["tip_twist_deg"] < 0.2
    assert not res["excluded"], res["events"]  # no sensor wrongly thrown out
    # it flew the plan: the heading turned and the altitude rose
    ix = res["schedule"].index
    zt = res["z_true"]
    assert abs(math.degrees(tool._wrap(zt[-1, ix("psi")] - zt[0, ix("psi")])) - 60.0) < 10.0
    assert res["alt_true"][-1] - res["alt_true"][0] > 50.0


def test_stuck_wing_accelerometer_and_gps_loss_are_detected_and_the_flight_goes_on(gains):
    tool = _flight_tool()
    res = tool.fly(75.0, gains=gains, seed=3, sensor_fault=(15.0, "acc_tip_le_r", "stuck"), gps_outage=(25.0, 55.0),
                   plan=[(0.0, None, 18000.0), (30.0, 30.0, 18000.0)], settle_s=10.0)
    texts = [(round(t, 2), x) for t, x, _c in res["events"]]
    stuck = [t for t, x in texts if "acc_tip_le_r" in x and "stuck" in x]
    assert stuck and 15.0 < stuck[0] < 15.5, texts
    lost = [t for t, x in texts if x.startswith("GPS lost")]
    back = [t for t, x in texts if x.startswith("GPS regained")]
    assert lost and 25.0 < lost[0] < 27.0 and back and 55.0 <= back[0] < 56.0, texts
    t = res["t"]
    s = res["schedule"]
    te, tt = tool.tips(s, res["z_est"]), tool.tips(s, res["z_true"])
    after = t > 16.0
    assert np.sqrt(np.mean((te[after, :2] - tt[after, :2]) ** 2)) < 0.05  # the wing still estimated
    ix = s.index
    dpos = np.hypot(res["z_est"][:, ix("X")] - res["z_true"][:, ix("X")],
                    res["z_est"][:, ix("Y")] - res["z_true"][:, ix("Y")])
    assert dpos[(t > 25) & (t < 55)].max() < 60.0  # dead reckoning on airspeed and wind
    assert dpos[t > 65].max() < 5.0  # back on GPS
    att = np.degrees(np.abs(res["z_est"][:, ix("phi")] - res["z_true"][:, ix("phi")]))
    assert att[t > 10].max() < 1.0
