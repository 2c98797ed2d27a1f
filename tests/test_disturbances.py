"""Wind disturbances (steady, shear, 1-cosine gust, Dryden turbulence) against independent references.

References: the gust shape and CS-25.341(a) amplitude written out by hand; the
penetration delay from kinematics; the Dryden spectra and autocorrelations of
MIL-F-8785C written out here (not imported), and sampling theory for the
statistical tolerances.
"""

import math

import numpy as np
import pytest
from scipy import integrate, signal

from hale_sitl.environment.atmosphere import environment_vector
from hale_sitl.environment.disturbances import (
    CompositeWind, LinearWindShear, OneMinusCosineGust, PowerLawWindShear, SteadyWind, WindField,
    cs25_design_gust_velocity_eas, cs25_flight_profile_alleviation_factor, cs25_reference_gust_velocity_eas,
    eas_to_tas, uniform_wind_ned)
from hale_sitl.environment.dryden import (
    DrydenParameters, DrydenTurbulence, covariance_factor, exact_discretisation, forming_filters,
    high_altitude_sigma_m_s, simulate_filter, stationary_covariance)

FT = 0.3048
V_AIR = 50.0  # [m/s] the paper's middle trim speed


# ----------------------------------------------------------------------------- 1-cosine gust
def test_one_minus_cosine_shape_and_peak_at_H_written_out():
    H, U = 30.0, 5.0
    g = OneMinusCosineGust.of_kind("vertical", H, U)  # heading north, front through the origin at t = 0
    s = np.array([-1.0, 0.0, 7.5, 15.0, 30.0, 45.0, 60.0, 61.0])
    expected = np.array([0.0, 0.0,
                         2.5 * (1 - math.cos(math.pi / 4)),  # s = H/4
                         2.5,  # s = H/2: U/2 (1 - cos(pi/2))
                         5.0,  # s = H: the peak U
                         2.5,  # s = 3H/2
                         0.0,  # s = 2H
                         0.0])
    pts = np.column_stack([s, np.zeros_like(s), np.zeros_like(s)])  # along north: s = N
    w = g.wind_at(0.0, pts)
    np.testing.assert_allclose(w[:, 2], -expected, atol=1e-12)  # updraft: NED down component negative
    np.testing.assert_allclose(w[:, :2], 0.0, atol=0.0)
    fine = np.linspace(-10.0, 70.0, 8001)
    prof = g.profile_m_s(fine)
    assert fine[np.argmax(prof)] == pytest.approx(H, abs=0.01)
    assert prof.max() == pytest.approx(U, rel=1e-12)


@pytest.mark.parametrize("kind, heading_deg, direction", [
    ("vertical", 90.0, (0.0, 0.0, -1.0)),
    ("lateral", 90.0, (-1.0, 0.0, 0.0)),  # flying east, the right is south
    ("head_on", 90.0, (0.0, -1.0, 0.0)),  # flying east, a head-on gust blows west
    ("lateral", 0.0, (0.0, 1.0, 0.0)),
])
def test_gust_directions(kind, heading_deg, direction):
    g = OneMinusCosineGust.of_kind(kind, 20.0, 4.0, heading_rad=math.radians(heading_deg))
    along = np.array([math.cos(math.radians(heading_deg)), math.sin(math.radians(heading_deg)), 0.0])
    w = g.wind_at(0.0, (20.0 * along)[None, :])  # at s = H
    np.testing.assert_allclose(w[0], 4.0 * np.array(direction), atol=1e-12)


def test_cs25_design_gust_amplitude_by_hand():
    # CS-25.341(a)(5)(i): between 4572 m (13.41 m/s EAS) and 18288 m (6.36 m/s EAS), linear
    h, H = 18000.0, 50.0
    u_ref = 13.41 + (6.36 - 13.41) * (18000.0 - 4572.0) / (18288.0 - 4572.0)  # 6.508 m/s
    assert u_ref == pytest.approx(6.50803, abs=1e-5)
    assert cs25_reference_gust_velocity_eas(h) == pytest.approx(u_ref, rel=1e-12)
    assert cs25_reference_gust_velocity_eas(h, "VD") == pytest.approx(0.5 * u_ref, rel=1e-12)
    assert cs25_reference_gust_velocity_eas(0.0) == 17.07
    assert cs25_reference_gust_velocity_eas(4572.0) == pytest.approx(13.41)
    # (a)(4): U_ds = U_ref F_g (H/107)^(1/6); (50/107)^(1/6) = exp(ln(0.467290)/6) = 0.880906
    u_ds = u_ref * 1.0 * 0.880906
    assert cs25_design_gust_velocity_eas(H, u_ref, 1.0) == pytest.approx(u_ds, rel=1e-5)
    assert u_ds == pytest.approx(5.7330, abs=1e-3)
    # in true airspeed at 18 km (paper: rho = 0.12165 kg/m^3): sqrt(1.225 / 0.12165) = 3.17327
    g = OneMinusCosineGust.cs25("vertical", H, h)
    assert g.amplitude_m_s == pytest.approx(u_ds * 3.17327, rel=2e-4)
    assert eas_to_tas(10.0, 1.225) == pytest.approx(10.0)
    with pytest.raises(ValueError, match="9 m .. 107 m"):
        cs25_design_gust_velocity_eas(150.0, u_ref)


def test_cs25_flight_profile_alleviation_factor_by_hand():
    # solar aircraft: no fuel, MLW = MZFW = MTOW -> R1 = R2 = 1; Z_mo = 20 km
    f_gz = 1.0 - 20000.0 / 76200.0  # 0.737533
    f_gm = math.sqrt(1.0 * math.tan(math.pi / 4.0))  # 1
    f_g0 = 0.5 * (f_gz + f_gm)  # 0.868766
    assert f_g0 == pytest.approx(0.868766, abs=1e-6)
    assert cs25_flight_profile_alleviation_factor(0.0, 20000.0, 1.0, 1.0) == pytest.approx(f_g0)
    assert cs25_flight_profile_alleviation_factor(10000.0, 20000.0, 1.0, 1.0) == pytest.approx(0.934383, abs=1e-6)
    assert cs25_flight_profile_alleviation_factor(20000.0, 20000.0, 1.0, 1.0) == pytest.approx(1.0)


@pytest.mark.parametrize("mean_wind_ned", [(0.0, 0.0, 0.0), (-8.0, 5.0, 0.0)])
def test_gust_penetration_tail_8m_aft_sees_it_8m_over_V_later(mean_wind_ned):
    """Nose and tail 8 m apart: the same gust history, delayed by 8 m / V (V the airspeed),
    also when the gust is frozen in an air mass moving with the mean wind."""
    psi = math.radians(30.0)
    along = np.array([math.cos(psi), math.sin(psi), 0.0])
    w0 = np.array(mean_wind_ned)
    g = OneMinusCosineGust.of_kind("vertical", 25.0, 3.0, heading_rad=psi, front_position_ned_m=40.0 * along,
                                   front_velocity_ned_m_s=w0)
    ground_velocity = V_AIR * along + w0

    def nose(t):
        return t[:, None] * ground_velocity[None, :]

    def tail(t):
        return nose(t) - 8.0 * along

    def tip(t):  # right wing tip: across the track, same penetration as the nose's plane
        return nose(t) + 36.65 * np.array([-math.sin(psi), math.cos(psi), 0.0])

    t = np.linspace(0.0, 3.0, 601)
    delay = 8.0 / V_AIR
    np.testing.assert_allclose(g.wind_at(t, tail(t)), g.wind_at(t - delay, nose(t - delay)), atol=1e-12)
    np.testing.assert_allclose(g.wind_at(t, tip(t)), g.wind_at(t, nose(t)), atol=1e-12)
    # not trivially equal: at the same time nose and tail differ, and the gust is met at all
    assert np.abs(g.wind_at(t, tail(t)) - g.wind_at(t, nose(t))).max() > 0.5
    assert np.abs(g.wind_at(t, nose(t))[:, 2]).max() == pytest.approx(3.0, rel=1e-3)
    # the gust front reaches the nose (s = 0) after 40 m / V
    s_nose = g.penetration_m(t, nose(t))
    np.testing.assert_allclose(s_nose, V_AIR * t - 40.0, atol=1e-9)


# ----------------------------------------------------------------------------- steady wind and shear
def test_linear_shear_at_two_altitudes_by_hand():
    # origin at 18 km MSL; 2 m/s east at 18 km, +0.01 (m/s)/m eastward per metre of climb, -0.002 north
    sh = LinearWindShear((0.0, 2.0, 0.0), (-0.002, 0.01, 0.0), reference_altitude_m=18000.0,
                         origin_altitude_m=18000.0)
    pts = np.array([[0.0, 0.0, -500.0],  # 18 500 m: dh = +500
                    [100.0, 0.0, 300.0]])  # 17 700 m: dh = -300
    np.testing.assert_allclose(sh.wind_at(0.0, pts), [[-1.0, 7.0, 0.0], [0.6, -1.0, 0.0]], atol=1e-12)


def test_power_law_shear_at_two_altitudes_by_hand():
    # 10 m/s from the west (blowing east) at 10 m; 1/7 law; NED origin at 1000 m MSL, ground at 0
    sh = PowerLawWindShear((0.0, 10.0, 0.0), reference_height_m=10.0, exponent=1.0 / 7.0, origin_altitude_m=1000.0)
    pts = np.array([[0.0, 0.0, 900.0],  # 100 m above ground: 10 * 10^(1/7) = 13.895
                    [0.0, 0.0, 0.0],  # 1000 m: 10 * 100^(1/7) = 19.307
                    [0.0, 0.0, 1001.0]])  # below ground: zero
    w = sh.wind_at(0.0, pts)
    np.testing.assert_allclose(w[:, 1], [13.895, 19.307, 0.0], atol=1e-3)
    np.testing.assert_allclose(w[:, [0, 2]], 0.0)


def test_composite_and_uniform_wind_feed_the_env_array():
    steady = SteadyWind((1.0, -2.0, 0.5))
    gust = OneMinusCosineGust.of_kind("vertical", 10.0, 4.0)
    both = CompositeWind((steady, gust))
    assert isinstance(both, WindField) and isinstance(gust, WindField)
    w = uniform_wind_ned(both, 0.0, (10.0, 0.0, 0.0))  # at s = H
    np.testing.assert_allclose(w, [1.0, -2.0, 0.5 - 4.0])
    env = environment_vector(18000.0, wind_ned_m_s=w)
    np.testing.assert_allclose(env[3:6], w)


# ----------------------------------------------------------------------------- Dryden turbulence
def test_high_altitude_sigma_from_the_exceedance_table_at_18km():
    alt_ft = 18000.0 / FT  # 59 055.1 ft: between the 55 000 ft and 65 000 ft columns
    frac = (alt_ft - 55000.0) / 10000.0
    assert high_altitude_sigma_m_s(18000.0, "light") == 0.0  # 1e-2: zero above 45 000 ft
    assert high_altitude_sigma_m_s(18000.0, "moderate") == pytest.approx((2.7 + (0.0 - 2.7) * frac) * FT)
    assert high_altitude_sigma_m_s(18000.0, "severe") == pytest.approx((12.1 + (7.9 - 12.1) * frac) * FT)
    assert high_altitude_sigma_m_s(18000.0, "severe") == pytest.approx(3.169, abs=1e-3)
    p = DrydenParameters.high_altitude(18000.0, "severe")
    assert p.length_u_m == p.length_v_m == p.length_w_m == pytest.approx(1750 * FT)
    with pytest.raises(ValueError, match="high-altitude"):
        high_altitude_sigma_m_s(300.0)


def _dryden_autocovariance(component, sigma, L, xi):
    """MIL-F-8785C: f(xi) = exp(-xi/L) (u), g(xi) = (1 - xi/(2L)) exp(-xi/L) (v, w)."""
    r = np.exp(-xi / L)
    return sigma ** 2 * (r if component == "u" else (1.0 - xi / (2.0 * L)) * r)


@pytest.mark.parametrize("component", ["u", "v", "w"])
def test_exact_discretisation_reproduces_the_dryden_autocovariance(component):
    """Sampled exactly, the filter's lag covariance C Ad^k P C^T is the analytic Dryden R(k h)."""
    params = DrydenParameters(3.0, 2.0, 1.5, 500.0, 400.0, 300.0)
    sigma, L = {"u": (3.0, 500.0), "v": (2.0, 400.0), "w": (1.5, 300.0)}[component]
    A, B, C = forming_filters(params)[component]
    h = 7.0
    Ad, Qd = exact_discretisation(A, B, h)
    P = stationary_covariance(A, B)
    np.testing.assert_allclose(Ad @ P @ Ad.T + Qd, P, rtol=1e-10, atol=1e-12 * np.abs(P).max())  # stationary
    for k in (0, 1, 10, 100, 400):
        cov = (C @ np.linalg.matrix_power(Ad, k) @ P @ C.T)[0, 0]
        assert cov == pytest.approx(_dryden_autocovariance(component, sigma, L, k * h), rel=1e-9, abs=1e-12)
    if component == "u":  # AR(1) by hand: a = exp(-h/L), innovation variance sigma^2 (1 - a^2)
        a = math.exp(-h / L)
        assert Ad[0, 0] == pytest.approx(a, rel=1e-12)
        assert (C @ Qd @ C.T)[0, 0] == pytest.approx(sigma ** 2 * (1 - a * a), rel=1e-10)


def test_filter_output_equals_the_explicit_state_recursion():
    """lfilter through the transfer functions = x_{k+1} = Ad x_k + Lq e_k run step by step."""
    params = DrydenParameters.given(2.0, 300.0)
    A, B, C = forming_filters(params)["w"]
    h, n = 3.0, 3000
    y = simulate_filter(A, B, C, h, n, np.random.default_rng(7))
    rng = np.random.default_rng(7)
    Ad, Qd = exact_discretisation(A, B, h)
    x = covariance_factor(stationary_covariance(A, B)) @ rng.standard_normal(2)
    e = rng.standard_normal((2, n))
    Lq = covariance_factor(Qd)
    ref = np.empty(n)
    for k in range(n):
        ref[k] = (C @ x)[0]
        x = Ad @ x + Lq @ e[:, k]
    np.testing.assert_allclose(y, ref, rtol=1e-8, atol=1e-9 * np.abs(ref).max())


# one long seeded flight through severe turbulence at 18 km, shared by the statistical tests
STEP_M = 2.0
N_SAMPLES = 2 ** 21  # 4194 km of track, 23.3 h at 50 m/s


SHARED = pytest.mark.xdist_group("dryden_long_field")
"""The tests of the long turbulence record (``long_field``, a module fixture) run on one xdist worker."""


@pytest.fixture(scope="module")
def long_field():
    params = DrydenParameters.high_altitude(18000.0, "severe", span_m=73.3)
    field = DrydenTurbulence.generate(params, np.random.default_rng(20261214), (N_SAMPLES - 1) * STEP_M,
                                      step_m=STEP_M, xi_start_m=0.0)
    # sample through the public interface: one point flying north at V, at the sample instants
    t = np.arange(N_SAMPLES) * STEP_M / V_AIR
    nose = np.column_stack([V_AIR * t, np.zeros_like(t), np.zeros_like(t)])
    eta = 10.0
    right = nose + [0.0, eta, 0.0]
    left = nose - [0.0, eta, 0.0]
    w_c = field.wind_at(t, nose)
    p_g = (field.wind_at(t, right)[:, 2] - field.wind_at(t, left)[:, 2]) / (2 * eta)
    series = {"u": w_c[:, 0], "v": w_c[:, 1], "w": w_c[:, 2], "p": p_g}
    return params, series


def _analytic_psd_per_hz(component, params, f_hz):
    """One-sided temporal PSD per Hz at airspeed V: S(f) = 2 pi Phi(Omega = 2 pi f / V) / V (MIL-F-8785C)."""
    Om = 2 * np.pi * f_hz / V_AIR
    s, L, b = params.sigma_w_m_s, params.length_w_m, params.span_m
    if component == "u":
        phi = params.sigma_u_m_s ** 2 * 2 * params.length_u_m / np.pi / (1 + (params.length_u_m * Om) ** 2)
    elif component in ("v", "w"):
        phi = s ** 2 * L / np.pi * (1 + 3 * (L * Om) ** 2) / (1 + (L * Om) ** 2) ** 2
    else:
        phi = s ** 2 / L * 0.8 * (np.pi * L / (4 * b)) ** (1 / 3) / (1 + (4 * b * Om / np.pi) ** 2)
    return 2 * np.pi * phi / V_AIR


@SHARED
@pytest.mark.parametrize("component", ["u", "v", "w", "p"])
def test_dryden_welch_psd_matches_the_analytic_spectrum(long_field, component):
    """Welch (Hann, 2^13-sample segments, 511 averages) band-averaged over 8 log bands from
    0.01 Hz (below the 0.015 Hz corner of u) to 2 Hz (Nyquist 12.5 Hz: aliasing < 1 %).
    Each band pools >= 3 bins x 511 segments: relative standard error <= ~3 %, so 10 % is
    > 3 sigma and a wrong gain (sqrt(pi)), scale length or filter shape fails."""
    params, series = long_field
    fs = V_AIR / STEP_M
    f, pxx = signal.welch(series[component], fs=fs, nperseg=2 ** 13)
    edges = np.logspace(np.log10(0.01), np.log10(2.0), 9)
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (f >= lo) & (f < hi)
        assert sel.sum() >= 3
        ratio = pxx[sel].mean() / _analytic_psd_per_hz(component, params, f[sel]).mean()
        assert ratio == pytest.approx(1.0, abs=0.10), f"{component}: band {lo:.3f}-{hi:.3f} Hz ratio {ratio:.3f}"


@SHARED
@pytest.mark.parametrize("component", ["u", "v", "w", "p"])
def test_dryden_sample_variance_matches_sigma_squared(long_field, component):
    """Var(s^2) ~ (2/X) sigma^4 int rho^2 dxi over a record of length X: int rho^2 = L (u),
    5/8 L (v, w; rho = (1 - xi/2L) e^(-xi/L)), 4b/pi (p, first order). Tolerance 4 standard errors."""
    params, series = long_field
    X = N_SAMPLES * STEP_M
    L, b = params.length_w_m, params.span_m
    if component == "p":
        # sigma_p^2 by numerical quadrature of the MIL spectrum (not the code's closed form)
        var, _ = integrate.quad(lambda Om: params.sigma_w_m_s ** 2 / L * 0.8 * (np.pi * L / (4 * b)) ** (1 / 3)
                                / (1 + (4 * b * Om / np.pi) ** 2), 0, np.inf)
        corr_len = 4 * b / np.pi
    else:
        var = params.sigma_u_m_s ** 2
        corr_len = params.length_u_m if component == "u" else 0.625 * L
    rel_se = math.sqrt(2.0 * corr_len / X)
    assert np.var(series[component]) == pytest.approx(var, rel=4 * rel_se)
    assert 4 * rel_se < 0.08  # the test is sharp enough to see a wrong gain


def test_roll_gust_is_the_spanwise_gradient_and_independent_of_w():
    params = DrydenParameters.high_altitude(18000.0, "severe")
    field = DrydenTurbulence.generate(params, np.random.default_rng(3), 200_000.0)
    xi = np.linspace(0.0, 150_000.0, 20001)
    pts = np.column_stack([xi, np.zeros_like(xi), np.zeros_like(xi)])
    g = field.gusts_track(0.0, pts)
    tip = field.wind_at(0.0, pts + [0.0, 36.65, 0.0])[:, 2]
    np.testing.assert_allclose(tip, g[:, 2] + 36.65 * g[:, 3], atol=1e-12)
    assert abs(np.corrcoef(g[:, 2], g[:, 3])[0, 1]) < 0.1  # separate noise sources (MIL-F-8785C)
    assert np.std(36.65 * g[:, 3]) > 0.1 * np.std(g[:, 2])  # the tips do see a difference


def test_turbulence_penetration_tail_sees_it_8m_over_V_later():
    w0 = np.array([-10.0, 3.0, 0.0])
    psi = math.radians(-45.0)
    along = np.array([math.cos(psi), math.sin(psi), 0.0])
    params = DrydenParameters.high_altitude(18000.0, "severe")
    field = DrydenTurbulence.generate(params, np.random.default_rng(11), 5000.0, step_m=0.5, heading_rad=psi,
                                      air_velocity_ned_m_s=w0)
    t = np.linspace(1.0, 60.0, 1001)
    nose = t[:, None] * (V_AIR * along + w0)[None, :]
    tail_now = nose - 8.0 * along
    d = 8.0 / V_AIR
    nose_before = (t - d)[:, None] * (V_AIR * along + w0)[None, :]
    np.testing.assert_allclose(field.wind_at(t, tail_now), field.wind_at(t - d, nose_before), atol=1e-10)
    assert np.abs(field.wind_at(t, tail_now) - field.wind_at(t, nose)).max() > 1e-3
    with pytest.raises(ValueError, match="outside the generated turbulence"):
        field.wind_at(0.0, [[1e6, 0.0, 0.0]])


def test_same_seed_same_numbers_different_seed_different():
    params = DrydenParameters.high_altitude(18000.0, "moderate")
    a = DrydenTurbulence.generate(params, np.random.default_rng(42), 20_000.0)
    b = DrydenTurbulence.generate(params, np.random.default_rng(42), 20_000.0)
    c = DrydenTurbulence.generate(params, np.random.default_rng(43), 20_000.0)
    pts = np.array([[0.0, 0.0, 0.0], [-8.0, 0.0, 0.0], [0.0, 36.0, 0.0]])
    for name in ("u_m_s", "v_m_s", "w_m_s", "p_rad_s"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
        assert not np.allclose(getattr(a, name), getattr(c, name))
    assert np.array_equal(a.wind_at(12.3, pts), b.wind_at(12.3, pts))
    assert not np.allclose(a.wind_at(12.3, pts), c.wind_at(12.3, pts))
