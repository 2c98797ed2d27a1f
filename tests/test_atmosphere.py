"""The closed-form ICAO standard atmosphere (hale_sitl.environment.atmosphere.isa) against
independent references: the ``ambiance`` package (a second implementation), the hydrostatic
equation with gravity falling off as (r / (r + h))^2 (a conservation law the closed form must
satisfy), published sea-level values, and the continuity of the layers (the tabulated base
pressures agree with integrating up from sea level)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from ambiance import Atmosphere

from hale_sitl.environment import atmosphere as atm
from hale_sitl.environment.atmosphere import IsaTable, air_data, isa


def test_isa_matches_ambiance_over_the_whole_range():
    h = np.linspace(-5000.0, 80000.0, 170_001)  # 0.5 m spacing, every layer and boundary
    h = np.concatenate([h, [0.0, 11019.0, 20063.0, 32162.0, 47350.0, 51412.0, 71802.0]])
    T, p, rho, a, mu = isa(h)
    ref = Atmosphere(h)
    for ours, theirs in ((T, ref.temperature), (p, ref.pressure), (rho, ref.density),
                         (a, ref.speed_of_sound), (mu, ref.dynamic_viscosity)):
        np.testing.assert_allclose(ours, theirs, rtol=1e-12, atol=0)


@pytest.mark.parametrize("h", [0.0, 1234.5, 11000.0, 18000.0, 18003.3, 25000.0, 30000.0, 32017.0, 79999.0])
def test_air_data_scalar_matches_ambiance(h):
    ours, ref = air_data(h), Atmosphere(h)
    assert ours.density_kg_m3 == pytest.approx(ref.density[0], rel=1e-12)
    assert ours.pressure_pa == pytest.approx(ref.pressure[0], rel=1e-12)
    assert ours.temperature_k == pytest.approx(ref.temperature[0], rel=1e-12)
    assert ours.speed_of_sound_m_s == pytest.approx(ref.speed_of_sound[0], rel=1e-12)
    T, p, rho, a, mu = isa(h)
    assert np.shape(T) == () and float(p) == ours.pressure_pa  # a scalar in, 0-d arrays out


def test_sea_level_published_values():
    T, p, rho, a, mu = (float(v) for v in isa(0.0))
    assert T == 288.15 and p == 101325.0
    assert rho == pytest.approx(1.225, rel=1e-5)  # ICAO: 1.2250 kg/m^3
    assert a == pytest.approx(340.294, rel=1e-6)  # ICAO: 340.294 m/s
    assert mu == pytest.approx(1.7894e-5, rel=1e-4)  # ICAO: 1.7894e-5 Pa s


def test_hydrostatic_equation_holds():
    """dp/dh = -rho g(h), g(h) = g0 (r / (r + h))^2: central differences of the closed form
    inside every layer (not across a boundary, where dT/dh jumps)."""
    r = atm.EARTH_RADIUS_M
    for H_lo, H_hi in zip(atm.LAYER_H_B_M, atm.LAYER_H_B_M[1:] + (80000.0,)):
        # the layer in geometric altitude, less a margin
        h_lo, h_hi = r * H_lo / (r - H_lo) + 50.0, r * H_hi / (r - H_hi) - 50.0
        h = np.linspace(h_lo, h_hi, 25)
        d = 1.0
        dpdh = (isa(h + d)[1] - isa(h - d)[1]) / (2 * d)
        rho = isa(h)[2]
        g = atm.G0_M_S2 * (r / (r + h)) ** 2
        np.testing.assert_allclose(dpdh, -rho * g, rtol=1e-6)


def test_layers_are_continuous_and_the_base_pressures_follow_from_sea_level():
    """The tabulated base pressures (5-6 digits in Doc 7488) equal the closed form integrated up
    from the sea-level layer to their published rounding, and T and p are continuous."""
    r = atm.EARTH_RADIUS_M
    p_up = atm.LAYER_P_B_PA[1]
    for k in range(1, len(atm.LAYER_H_B_M) - 1):
        H0, H1 = atm.LAYER_H_B_M[k], atm.LAYER_H_B_M[k + 1]
        T0, beta = atm.LAYER_T_B_K[k], atm.LAYER_BETA_K_M[k]
        if beta == 0.0:
            p_up = p_up * np.exp(-atm.G0_M_S2 * (H1 - H0) / (atm.R_AIR_J_KG_K * T0))
        else:
            p_up = p_up * (1 + beta * (H1 - H0) / T0) ** (-atm.G0_M_S2 / (beta * atm.R_AIR_J_KG_K))
        assert p_up == pytest.approx(atm.LAYER_P_B_PA[k + 1], rel=2e-5)
        assert T0 + beta * (H1 - H0) == pytest.approx(atm.LAYER_T_B_K[k + 1], abs=1e-9)
        h1 = r * H1 / (r - H1)  # the boundary, geometric
        below, above = isa(np.array([h1 - 1e-6])), isa(np.array([h1 + 1e-6]))
        for lo, hi in zip(below[:3], above[:3]):
            assert float(lo[0]) == pytest.approx(float(hi[0]), rel=2e-5)


def test_isa_table_interpolates_the_closed_form():
    table = IsaTable()
    for h in (-1000.0, 0.0, 11000.0, 18003.3, 20000.0, 32017.0, 50000.0):
        ours, exact = table(h), air_data(h)
        assert ours.density_kg_m3 == pytest.approx(exact.density_kg_m3, rel=1e-6)
        assert ours.pressure_pa == pytest.approx(exact.pressure_pa, rel=1e-6)


def test_importing_the_atmosphere_imports_no_scipy():
    """The closed form is why ``analyze`` no longer pays ~0.5 s for ambiance's scipy.optimize."""
    code = ("import sys, hale_sitl.environment.atmosphere as a; a.air_data(18000.0); a.isa_table(); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'ambiance')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
