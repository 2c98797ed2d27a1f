"""From a :class:`~hale_sitl.scenario.spec.Scenario` to the models the plant runs:
the wind field (:mod:`hale_sitl.environment`), actuator, sensor and link faults.

Seeds: one ``numpy.random.SeedSequence(scenario.seed)`` is the root; the
turbulence field draws from its child 0, the sensor models from child 1 (the
plant's generator), sensor faults and link faults from their own keyed
generators (:mod:`hale_sitl.runtime.faults`, :mod:`hale_sitl.mavlink.link_faults`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hale_sitl.environment.atmosphere import air_data
from hale_sitl.environment.disturbances import (CompositeWind, LinearWindShear, OneMinusCosineGust, track_axes_ned)
from hale_sitl.environment.dryden import DrydenParameters, DrydenTurbulence
from hale_sitl.runtime.actuators import ActuatorFault
from hale_sitl.runtime.faults import SensorFault

from .spec import ACTUATOR_CHANNELS, Scenario

TURBULENCE_MARGIN_M = 2000.0
TURBULENCE_TAPER_M = 200.0
"""Length [m] over which a turbulent patch fades in and out (4 s at 50 m/s)."""


@dataclass(frozen=True)
class AlongTrackWindow:
    """``field`` inside a patch of air: between ``start_m`` and ``end_m`` along the
    track (in the air mass, moving with ``air_velocity_ned_m_s``), zero outside;
    each point enters the patch at its own time (the tail after the wing).  The
    edges are tapered over ``taper_m`` with a half cosine, weight
    (1 - cos(pi d / taper)) / 2 at a distance d inside the edge, so entering
    or leaving the patch is not a step gust."""

    field: object
    heading_rad: float
    start_m: float
    end_m: float = math.inf
    air_velocity_ned_m_s: tuple = (0.0, 0.0, 0.0)
    taper_m: float = TURBULENCE_TAPER_M

    def weight(self, s_m) -> np.ndarray:
        d = np.minimum(np.asarray(s_m, float) - self.start_m, self.end_m - np.asarray(s_m, float))
        ramp = 0.5 * (1.0 - np.cos(np.pi * np.clip(d, 0.0, self.taper_m) / self.taper_m))
        return np.where(d <= 0.0, 0.0, ramp)

    def wind_at(self, t_s, points_ned_m) -> np.ndarray:
        p = np.asarray(points_ned_m, dtype=float).reshape(-1, 3)
        along = track_axes_ned(self.heading_rad)[0]
        s = (p - np.asarray(self.air_velocity_ned_m_s) * np.asarray(t_s, float).reshape(-1, 1)) @ along
        w = self.field.wind_at(t_s, p)
        return w * self.weight(s)[:, None]


def seed_sequence(scenario: Scenario) -> np.random.SeedSequence:
    return np.random.SeedSequence(scenario.seed)


def sensor_rng(scenario: Scenario) -> np.random.Generator:
    """The plant's (sensor models') generator."""
    return np.random.default_rng(seed_sequence(scenario).spawn(2)[1])


def wind_field(sc: Scenario):
    """The non-uniform wind of a scenario (gusts, shear, turbulence), or None.

    The steady wind is the plant's uniform wind (``PlantConfig.wind_ned_m_s``).
    A gust's ``start_s`` is when its front reaches the body origin (the wing
    root) flying at the trim airspeed along the initial heading; the front
    moves with the steady wind (the air mass), so each aerodynamic point meets
    it (distance from the origin along the track) / airspeed later.
    """
    heading = math.radians(sc.heading_deg)
    along = track_axes_ned(heading)[0]
    w0 = np.asarray(sc.wind_ned_m_s, float)
    V = sc.speed_m_s
    fields = []
    density = air_data(sc.altitude_m).density_kg_m3
    for g in sc.gusts:
        front = along * (V * g.start_s)  # where the origin is at start_s in the air mass
        if g.amplitude_m_s is None:
            gust = OneMinusCosineGust.cs25(g.kind, g.gradient_m, sc.altitude_m, f_g=g.f_g, speed=g.design_speed,
                                           sign=g.sign, heading_rad=heading, front_position_ned_m=tuple(front),
                                           front_velocity_ned_m_s=tuple(w0), density_kg_m3=density)
        else:
            gust = OneMinusCosineGust.of_kind(g.kind, g.gradient_m, g.sign * g.amplitude_m_s, heading_rad=heading,
                                              front_position_ned_m=tuple(front), front_velocity_ned_m_s=tuple(w0))
        fields.append(gust)
    if sc.shear is not None:
        fields.append(LinearWindShear(wind_ref_ned_m_s=(0.0, 0.0, 0.0), shear_ned_1_s=sc.shear.shear_ned_1_s,
                                      reference_altitude_m=sc.shear.reference_altitude_m,
                                      origin_altitude_m=sc.altitude_m))
    if sc.turbulence is not None:
        tu = sc.turbulence
        if tu.severity is not None:
            params = DrydenParameters.high_altitude(sc.altitude_m, tu.severity)
        elif tu.length_m is not None:
            params = DrydenParameters.given(tu.sigma_m_s, tu.length_m)
        else:
            params = DrydenParameters.given(tu.sigma_m_s)
        rng = np.random.default_rng(seed_sequence(sc).spawn(2)[0])
        length = V * sc.duration_s * 1.5 + TURBULENCE_MARGIN_M
        field = DrydenTurbulence.generate(params, rng, length, step_m=1.0, xi_start_m=-200.0, heading_rad=heading,
                                          air_velocity_ned_m_s=tuple(w0))
        end = V * tu.end_s if math.isfinite(tu.end_s) else math.inf
        fields.append(AlongTrackWindow(field, heading, V * tu.start_s, end, tuple(w0)))
    if not fields:
        return None
    return fields[0] if len(fields) == 1 else CompositeWind(tuple(fields))


def actuator_faults(sc: Scenario) -> list[ActuatorFault]:
    return [ActuatorFault(ACTUATOR_CHANNELS[f.channel], f.kind, f.start_s, f.end_s, f.value, f.factor)
            for f in sc.actuator_faults]


def sensor_faults(sc: Scenario) -> list[SensorFault]:
    return [SensorFault(f.sensor, f.kind, f.start_s, f.end_s, f.value, f.sigma) for f in sc.sensor_faults]


def link_faults(sc: Scenario):
    from hale_sitl.mavlink.link_faults import LinkFaults

    li = sc.link
    if not li.active:
        return None
    return LinkFaults(loss_fraction=li.loss_fraction, latency_s=li.latency_s, jitter_s=li.jitter_s,
                      outages=li.outages, start_s=li.start_s, seed=sc.seed)
