"""The complex step through the kernel keeps every imaginary part: the dtype of each array the
kernel allocates follows every argument it is computed from (issue 13), also for an aircraft
without bending modes (``modes = [0, 2]``: no q, so no q entry to take the dtype from)."""

import warnings

import numpy as np
import pytest

from hale_sitl.analysis.linear import jacobian_central, linearize_complete
from hale_sitl.analysis.trim import trim_complete
from hale_sitl.environment.atmosphere import environment_vector
from hale_sitl.model import dynamics
from hale_sitl.model.model import FlexibleAircraft


@pytest.fixture(scope="module")
def no_bending():
    return FlexibleAircraft.from_file(None, 0, 2)


def test_linearization_without_bending_modes_drops_no_imaginary_part(no_bending):
    fa = no_bending
    assert fa.tensors.nb2 == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error", np.exceptions.ComplexWarning)
        trim = trim_complete(fa, 50.0, environment_vector(18000.0))
        lin = linearize_complete(fa, trim)
    # the complex-step Jacobian is the central-difference one (a second method)
    mt, u0, x0 = fa.tensors, trim.u0, trim.x0
    A_cd = jacobian_central(lambda x: dynamics.rhs(0.0, x, u0, trim.env, mt), x0, np.ones(x0.size))
    np.testing.assert_allclose(lin.A, A_cd, rtol=1e-4, atol=1e-6 * np.abs(A_cd).max())


@pytest.mark.parametrize("which", ["x", "u", "env"])
def test_each_argument_alone_carries_the_complex_step(which):
    """Only one argument complex (the others real): the rhs is complex and its imaginary part is
    the derivative along that argument (checked against central differences)."""
    fa = FlexibleAircraft.from_file()
    mt = fa.tensors
    trim = trim_complete(fa, 50.0, environment_vector(18000.0))
    x, u, env = trim.x0.copy(), trim.u0.copy(), trim.env.copy()
    rng = np.random.default_rng(3)
    arg = {"x": x, "u": u, "env": env}[which]
    d = rng.normal(size=arg.size) * (np.abs(arg) + 0.1)

    def f(a):
        args = {"x": x, "u": u, "env": env}
        args[which] = a
        return dynamics.rhs(0.0, args["x"], args["u"], args["env"], mt)

    with warnings.catch_warnings():
        warnings.simplefilter("error", np.exceptions.ComplexWarning)
        cs = f(arg + 1e-30j * d).imag / 1e-30
    h = 1e-6
    cd = (f(arg + h * d) - f(arg - h * d)) / (2 * h)
    np.testing.assert_allclose(cs, cd, rtol=1e-4, atol=1e-6 * np.abs(cd).max())
