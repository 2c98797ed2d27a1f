"""What the plant hands to the outside world each sensor period, in SI units.

These frozen records are the only thing the MAVLink layer sees of the
physics, and the bundled autopilot's view of what it receives (a module of
its own, outside ``hale_sitl.sensors``: flight software imports no sensor
model): the codec converts them to wire units (degE7, mm, cdeg, hPa, ...)
and nothing else does.  Frames: ``_b`` body (x forward, y right, z down),
``_ned`` local north-east-down.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from hale_sitl import STANDARD_GRAVITY


def _vec(*values: float) -> np.ndarray:
    return np.array(values, dtype=float)


@dataclass(frozen=True)
class ImuSample:
    """One reading of the fuselage IMU, magnetometer and air-data sensors."""

    time_s: float
    accel_b_m_s2: np.ndarray = field(default_factory=lambda: _vec(0.0, 0.0, -STANDARD_GRAVITY))
    """Specific force at the IMU [m/s^2] (level and at rest: (0, 0, -g))."""
    gyro_b_rad_s: np.ndarray = field(default_factory=lambda: _vec(0.0, 0.0, 0.0))
    mag_b_gauss: np.ndarray = field(default_factory=lambda: _vec(0.21, 0.0, 0.42))
    abs_pressure_pa: float = 101325.0
    diff_pressure_pa: float = 0.0
    """Pitot minus static pressure [Pa]."""
    pressure_alt_m: float = 0.0
    temperature_c: float = 15.0


@dataclass(frozen=True)
class GpsSample:
    """One GPS fix (WGS-84)."""

    time_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    """Altitude above mean sea level [m]."""
    vel_ned_m_s: np.ndarray = field(default_factory=lambda: _vec(0.0, 0.0, 0.0))
    eph_m: float = 1.0
    epv_m: float = 1.5
    fix_type: int = 3
    satellites: int = 12


@dataclass(frozen=True)
class StateTruth:
    """Ground truth of the rigid-body motion of the body axes xyz."""

    time_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel_ned_m_s: np.ndarray
    quat_wxyz: np.ndarray
    """Attitude quaternion, body relative to NED, scalar first."""
    omega_b_rad_s: np.ndarray
    accel_b_m_s2: np.ndarray
    """Specific force at the IMU [m/s^2]."""
    airspeed_true_m_s: float
    airspeed_indicated_m_s: float
    euler_rad: np.ndarray = field(default_factory=lambda: _vec(0.0, 0.0, 0.0))
    """Roll, pitch, yaw (3-2-1) [rad]."""


@dataclass(frozen=True)
class ElasticSample:
    """The wing's elastic state and wing-mounted sensors.

    Modal coordinates follow Eq. (29): bending ``q`` [m] and torsion ``xi``
    [rad] of the right and left half-wings, with their rates ``s`` [m/s] and
    ``eta`` [rad/s].  Tip deflection is positive down (z_i), tip twist
    positive nose-up on both wings.
    """

    time_s: float
    q_r: np.ndarray
    q_l: np.ndarray
    xi_r: np.ndarray
    xi_l: np.ndarray
    s_r: np.ndarray
    s_l: np.ndarray
    eta_r: np.ndarray
    eta_l: np.ndarray
    tip_deflection_r_m: float
    tip_deflection_l_m: float
    tip_twist_r_rad: float
    tip_twist_l_rad: float
    tip_accel_z_r_m_s2: float = 0.0
    tip_accel_z_l_m_s2: float = 0.0
    root_bending_moment_r_nm: float = 0.0
    root_bending_moment_l_nm: float = 0.0


@dataclass(frozen=True)
class ActuatorCommand:
    """Normalised actuator command as received from an autopilot.

    ``controls`` holds up to 16 channels in [-1, 1] (thrust channels in
    [0, 1]); the channel map lives in :mod:`hale_sitl.mavlink.channels`.
    """

    time_s: float
    controls: np.ndarray
    lockstep: bool = False
    source: str = "HIL_ACTUATOR_CONTROLS"


def record_maker(cls):
    """``make(...)`` -> a ``cls`` instance with every field given (positionally in ``cls``'s field
    order, or by name), as ``cls(...)`` would build it, without the dataclass ``__init__``: a frozen
    dataclass's ``__init__`` sets each field through ``object.__setattr__`` (~0.1 us a field), and
    both ends of the HIL link build several 10-17 field records every sensor period.  The maker fills
    the instance's ``__dict__`` in one step, so the record is equal (``==``, ``repr``, pickling and
    attribute reads are the dataclass's own).  ``cls``: a dataclass without ``__post_init__`` nor
    ``__slots__``; every field is required (defaults are not filled in)."""
    if not dataclasses.is_dataclass(cls) or hasattr(cls, "__post_init__") or hasattr(cls, "__slots__"):
        raise TypeError(f"{cls.__name__}: a dataclass without __post_init__ nor __slots__ is needed")
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    if len(names) != len(dataclasses.fields(cls)):
        raise TypeError(f"{cls.__name__} has fields outside __init__")
    body = ", ".join(f"{n!r}: {n}" for n in names)
    ns = {"_new_": object.__new__, "_cls_": cls}
    exec(f"def make({', '.join(names)}):\n    o = _new_(_cls_)\n    o.__dict__.update({{{body}}})\n"
         "    return o\n", ns)  # noqa: S102
    make = ns["make"]
    make.__doc__ = f"{cls.__name__}({', '.join(names)}) without the dataclass __init__."
    return make
