"""Sensor faults: a wrapper applied to the plant's output samples.

:class:`SensorFaults` is a ``Plant.output_filter``: it takes the
:class:`~hale_sitl.runtime.plant.PlantOutput` of a sensor period and returns
one whose *measured* samples are faulted; the plant's state, its truth log
and its checks never see the faults (the sensor models in
:mod:`hale_sitl.sensors` are not touched either).

Fault kinds (each on one :data:`SENSOR_CHANNELS` entry, active for
``start_s <= t < end_s`` of simulation time):

``noise``    adds ``sigma`` x N(0, 1) to every component, from the fault's own
             generator (seeded from the scenario seed and the fault's index);
``bias``     adds ``value`` to every component;
``stuck``    holds ``value`` (every component) or, without one, the reading at
             the onset;
``dropout``  the sensor is dead: it reads 0 (a GPS drop-out sends no fixes).

Channels are the fields of the samples the HIL link carries (``wing``: all
the wing sensors of the aircraft file, the WINGSENS message).  ``nav_*``
channels fault the HIL_STATE_QUATERNION record, which the bundled autopilot's
``full`` and ``rigid`` feedback use as their navigation solution; its
``estimated`` feedback reads the IMU, GPS, air-data and wing channels.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

SENSOR_FAULT_KINDS = ("noise", "bias", "stuck", "dropout")

SENSOR_CHANNELS: dict[str, tuple[str, tuple[str, ...], str]] = {
    # name: (sample of PlantOutput, fields, unit)
    "accel": ("imu", ("accel_b_m_s2",), "m/s^2"),
    "gyro": ("imu", ("gyro_b_rad_s",), "rad/s"),
    "mag": ("imu", ("mag_b_gauss",), "gauss"),
    "baro": ("imu", ("abs_pressure_pa",), "Pa"),
    "diff_pressure": ("imu", ("diff_pressure_pa",), "Pa"),
    "gps": ("gps", ("alt_m", "vel_ned_m_s"), "m, m/s"),
    "tip_accel": ("elastic", ("tip_accel_z_r_m_s2", "tip_accel_z_l_m_s2"), "m/s^2"),
    "root_moment": ("elastic", ("root_bending_moment_r_nm", "root_bending_moment_l_nm"), "N m"),
    "elastic_rates": ("elastic", ("s_r", "s_l", "eta_r", "eta_l"), "m/s, rad/s"),
    "wing": ("", ("wing",), "each channel's unit (aircraft file)"),
    "nav_rates": ("truth", ("omega_b_rad_s",), "rad/s"),
    "nav_airspeed": ("truth", ("airspeed_true_m_s", "airspeed_indicated_m_s"), "m/s"),
    "nav_altitude": ("truth", ("alt_m",), "m"),
    "nav_velocity": ("truth", ("vel_ned_m_s",), "m/s"),
}
"""Sensor channels a fault may name: the sample (attribute of PlantOutput), its fields, their unit."""


@dataclass(frozen=True)
class SensorFault:
    """One sensor fault (see the module docstring)."""

    sensor: str
    kind: str
    start_s: float = 0.0
    end_s: float = math.inf
    value: float | None = None
    """``bias`` offset / ``stuck`` value, in the channel's unit."""
    sigma: float = 0.0
    """``noise`` standard deviation, in the channel's unit."""

    def __post_init__(self):
        if self.sensor not in SENSOR_CHANNELS:
            raise ValueError(f"sensor {self.sensor!r}: expected one of {', '.join(SENSOR_CHANNELS)}")
        if self.kind not in SENSOR_FAULT_KINDS:
            raise ValueError(f"sensor fault kind {self.kind!r}: expected one of {', '.join(SENSOR_FAULT_KINDS)}")
        if self.kind == "bias" and self.value is None:
            raise ValueError("a bias fault needs a value")
        if self.kind == "noise" and not self.sigma > 0:
            raise ValueError("a noise fault needs sigma > 0")
        if not self.end_s > self.start_s:
            raise ValueError(f"sensor fault: end {self.end_s} s must come after start {self.start_s} s")

    def active(self, time_s: float) -> bool:
        return self.start_s <= time_s < self.end_s


class SensorFaults:
    """``Plant.output_filter`` applying :class:`SensorFault` s by simulation time.

    Parameters
    ----------
    faults : sequence of SensorFault
    seed : int
        Scenario seed; fault ``i`` draws its noise from
        ``numpy.random.default_rng([seed, 0x5E45, i])`` (independent of the
        sensor models' own generator), one draw per component per period it
        is active: the same seed gives the same readings.
    """

    def __init__(self, faults, seed: int = 0) -> None:
        self.faults = tuple(faults)
        self._rng = [np.random.default_rng([int(seed), 0x5E45, i]) for i in range(len(self.faults))]
        self._held: dict[int, dict] = {}

    def __call__(self, out):
        t = out.time_s
        changes: dict[str, dict] = {}
        drop_gps = False
        for i, f in enumerate(self.faults):
            if not f.active(t):
                continue
            sample_name, fields, _unit = SENSOR_CHANNELS[f.sensor]
            sample = out if not sample_name else getattr(out, sample_name)
            if sample_name == "" and getattr(out, "wing", None) is None:
                continue  # a plant without wing sensors
            if sample is None:  # no GPS fix this period
                continue
            if f.kind == "dropout" and sample_name == "gps":
                drop_gps = True
                continue
            pending = changes.setdefault(sample_name, {})
            for name in fields:
                current = pending.get(name, getattr(sample, name))
                value = np.array(current, dtype=float, copy=True)
                if f.kind == "noise":
                    value = value + f.sigma * self._rng[i].standard_normal(value.shape)
                elif f.kind == "bias":
                    value = value + f.value
                elif f.kind == "stuck":
                    held = self._held.setdefault(i, {})
                    if name not in held:
                        held[name] = np.full(value.shape, f.value) if f.value is not None else value.copy()
                    value = held[name].copy()
                else:  # dropout
                    value = np.zeros(value.shape)
                pending[name] = float(value) if value.ndim == 0 else value
        if not changes and not drop_gps:
            return out
        top = changes.pop("", {})  # fields of PlantOutput itself (the wing sensors)
        new = {name: dataclasses.replace(getattr(out, name), **fields) for name, fields in changes.items()}
        new.update(top)
        if drop_gps:
            new["gps"] = None
        return dataclasses.replace(out, **new)
