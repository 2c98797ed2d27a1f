"""Issue 11's requirements on the bundled aircraft (hale_sitl/data/shampo.toml, the recalibration with
the wing pods balanced; the earlier default ``shampo_coupled`` fluttered at 60.3 m/s at 18 km and does
not meet them: docs/validation_coupled.md): a flight envelope that is the paper's.

* every elastic root of the complete model stable at 40, 50, 60 m/s at 18 km (Table 3);
* the flutter speed at 18 km above 60 m/s by the stated margin, 10 % (V_MARGIN of tools/calibrate_shampo.py);
* the complete model's torsion roots within 5 % of the restrained ones at 50 m/s (the pairs the paper has:
  51.58 / 52.92 against 51.73, 89.58 / 90.25 against 88.06 rad/s).

Second methods: the reference trims (numpy kernel, complex-step Newton) and complex-step A, A_R here; the
flutter search uses the compiled kernel and central differences.
"""

import numpy as np
import pytest

from hale_sitl.analysis import flutter, linear, trim
from hale_sitl.environment.atmosphere import environment_vector
from hale_sitl.model.model import FlexibleAircraft

ALT = 18000.0
MARGIN = 1.10
BUNDLED = None  # the bundled aircraft
OMEGA_ELASTIC = 5.0  # rad/s: the complete model's rigid-body roots are slower (Table 3: short period 3.9)


@pytest.fixture(scope="module")
def roots():
    fa = FlexibleAircraft.from_file(BUNDLED)
    env = environment_vector(ALT)
    out = {}
    for V in (40.0, 50.0, 60.0):
        tq = trim.trim_quasi_rigid(fa, V, env)
        tc = trim.trim_complete(fa, V, env, tq)
        out[V] = (np.linalg.eigvals(linear.linearize_complete(fa, tc).A),
                  np.linalg.eigvals(linear.linearize_restrained(fa, tq).A))
    return out


@pytest.mark.parametrize("V", [40.0, 50.0, 60.0])
def test_every_elastic_root_of_the_complete_model_is_stable(roots, V):
    lc, lr = roots[V]
    elastic = lc[np.abs(lc.imag) > OMEGA_ELASTIC]
    assert elastic.size >= 8  # 2 + 2 modes on each half-wing
    assert np.max(elastic.real) < 0.0, elastic[np.argmax(elastic.real)]
    assert np.max(lr.real) < 0.0  # and the restrained model's (Table 5)


def test_complete_torsion_roots_within_5_percent_of_the_restrained(roots):
    lc, lr = roots[50.0]
    lr = np.unique(np.round(lr[lr.imag > OMEGA_ELASTIC], 6))
    torsion = sorted(lr, key=abs)[-2:]  # first and second torsion (above the second bending)
    lc = lc[lc.imag > OMEGA_ELASTIC]
    for zr in torsion:
        near = sorted(lc, key=lambda c: abs(abs(c) - abs(zr)))[:2]  # its symmetric and antisymmetric twins
        for c in near:
            assert abs(abs(c) / abs(zr) - 1.0) < 0.05, (zr, near)


def test_flutter_speed_at_18_km_clears_60_m_s_by_the_margin():
    found = flutter.find_flutter(flutter.FlutterProblem(FlexibleAircraft.from_file(BUNDLED), ALT, "complete"))
    if found.result is None:  # no crossing below the search's end (Mach 0.9, or no level trim)
        assert found.searched_to_m_s > MARGIN * 60.0, found.stopped_by
    else:
        assert found.result.speed_m_s > MARGIN * 60.0, found.result
