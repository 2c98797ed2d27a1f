"""The autopilot's control law: gain-scheduled LQR inner loop, outer loops
through reference models.

Inner loop (Eq. 38 about the scheduled trim), at the sensor rate::

    u = u0(V) + u_ff - G(V) e,        e = z - z_ref

z are the measured variables of the gain schedule (position, Euler angles,
elastic coordinates, body velocities and rates, elastic rates), V the
measured airspeed (the schedule interpolates trim and gains on it), G the
full-state or rigid-body gains.  The LQR itself regulates deviations from a
steady flight; the outer loops make the steady flight the one commanded by
moving z_ref smoothly (reference models) instead of feeding large errors
to the LQR:

* heading: psi_ref turns at the rate psi_dot = g tan(phi_ref) / V, with
  phi_ref moving toward the bank that the desired heading calls for, within
  the bank limit and a roll-rate limit; the coordinated-turn body rates
  (p, q, r)_ref = psi_dot (-sin theta, sin phi cos theta, cos phi cos theta)
  are fed forward;
* altitude: h_ref approaches the target at a climb rate limited to the
  aircraft's (and a vertical-acceleration limit); the flight-path angle
  gamma = h_dot_ref / V is added to the pitch reference and W sin(gamma) to
  the thrust;
* airspeed: V_ref approaches the target at a limited acceleration, with
  m dV/dt fed forward in thrust;
* integral action removes steady errors: altitude error -> pitch
  reference, airspeed error -> thrust.  Both integrators stop while the
  actuator they act through is saturated in their direction (no wind-up)
  and are bounded.

Position along and across the track are not LQR errors here (guidance owns
them): the along-track X has no meaning once the aircraft turns, and the
cross-track Y is the guidance law's job.  The closed loop without those two
columns is stable wherever the full design is (checked in tests).

Normalised commands c = u / input_scale are clipped to the servo range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .geo import STANDARD_GRAVITY_M_S2, wrap_pi
from .guidance import Lateral, WINGS_LEVEL

G0_M_S2 = STANDARD_GRAVITY_M_S2
N_ENGINES = 8  # four pairs; thrust inputs of Eq. (43) are per engine
THRUST = slice(0, 4)
AILERON, ELEVATOR, RUDDER = 4, 5, 6


def _clamp(x, lo, hi) -> float:
    """float(numpy.clip(x, lo, hi)) of scalars, without numpy's per-call overhead (a dozen per step)."""
    x = float(x)
    return lo if x < lo else hi if x > hi else x


@dataclass(frozen=True)
class Limits:
    """Flight-envelope limits of the outer loops (SI)."""

    bank_max_rad: float = math.radians(12.0)
    roll_rate_max_rad_s: float = math.radians(3.0)
    pitch_offset_max_rad: float = math.radians(6.0)
    """Largest pitch reference away from the trim pitch."""
    climb_rate_max_m_s: float = 1.5
    sink_rate_max_m_s: float = 1.5
    vertical_accel_max_m_s2: float = 0.05
    accel_max_m_s2: float = 0.15
    """Airspeed change rate of the reference."""
    heading_gain_per_s: float = 0.05
    altitude_gain_per_s: float = 0.04
    z_error_max_m: float = 10.0
    psi_error_max_rad: float = 0.1
    u_error_max_m_s: float = 2.0
    speed_integral_gain: float = 0.5
    """Thrust per engine per (m/s s) of airspeed error [N / m]."""
    speed_integral_max_n: float = 40.0
    altitude_integral_gain: float = 1.0e-4
    """Pitch reference per (m s) of altitude error [rad / (m s)]."""
    altitude_integral_max_rad: float = math.radians(2.0)


@dataclass(frozen=True)
class Measurement:
    """What the controller needs of the aircraft's state at one instant (SI)."""

    time_s: float
    z: np.ndarray
    """Measured variables in the gain schedule's order."""
    airspeed_m_s: float
    alt_m: float
    north_m: float
    east_m: float


def measurement(time_s: float, z: np.ndarray, airspeed_m_s: float, alt_m: float, north_m: float,
                east_m: float) -> Measurement:
    """``Measurement(...)`` built without the frozen dataclass's ``__init__`` (an
    ``object.__setattr__`` a field, every sensor period): the same record (``==``, ``repr``)."""
    m = _new(Measurement)
    m.__dict__.update(time_s=time_s, z=z, airspeed_m_s=airspeed_m_s, alt_m=alt_m, north_m=north_m, east_m=east_m)
    return m


_new = object.__new__


@dataclass(frozen=True)
class Targets:
    """What the flight mode asks for."""

    lateral: Lateral = WINGS_LEVEL
    altitude_m: float | None = None
    """None: no altitude hold (the reference follows the aircraft)."""
    airspeed_m_s: float = 50.0
    roll_stick: float = 0.0
    """-1..1: bank reference as a fraction of the limit when no heading is held."""
    pitch_stick: float = 0.0
    """-1..1: pitch offset as a fraction of the limit when no altitude is held."""


def targets(lateral: Lateral, altitude_m: float | None, airspeed_m_s: float, roll_stick: float,
            pitch_stick: float) -> Targets:
    """``Targets(...)`` of every field, without the frozen dataclass's ``__init__`` (see :func:`measurement`)."""
    t = _new(Targets)
    t.__dict__.update(lateral=lateral, altitude_m=altitude_m, airspeed_m_s=airspeed_m_s, roll_stick=roll_stick,
                      pitch_stick=pitch_stick)
    return t


@dataclass
class ControlOutput:
    controls: np.ndarray
    """Normalised commands (7) per the channel map."""
    inputs: np.ndarray
    """Inputs of Eq. (43) before normalisation (N per engine, dhat)."""
    saturated: np.ndarray
    nav_roll_rad: float = 0.0
    nav_pitch_rad: float = 0.0
    nav_heading_rad: float = 0.0
    altitude_ref_m: float = 0.0
    airspeed_ref_m_s: float = 0.0
    scheduled_speed_m_s: float = 0.0


@dataclass
class _References:
    psi: float = 0.0
    phi: float = 0.0
    h: float = 0.0
    h_dot: float = 0.0
    V: float = 50.0
    V_dot: float = 0.0
    int_h: float = 0.0
    int_V: float = 0.0
    initialised: bool = False
    last_time_s: float | None = None
    extra: dict = field(default_factory=dict)


class Controller:
    """Gain-scheduled LQR with reference-model outer loops.

    Parameters
    ----------
    schedule : autopilot.schedule.GainSchedule
    feedback : str
        "full" (rigid body and elastic state, the paper's stabilising design)
        or "rigid" (the quasi-rigid design: zero gains on the elastic state).
    limits : Limits
    """

    def __init__(self, schedule, feedback: str = "full", limits: Limits = Limits()) -> None:
        if feedback not in ("full", "rigid"):
            raise ValueError(f"feedback {feedback!r}: expected 'full' or 'rigid'")
        self.schedule, self.feedback, self.limits = schedule, feedback, limits
        ix = schedule.index
        self.i_X, self.i_Y, self.i_Z = ix("X"), ix("Y"), ix("Z")
        self.i_phi, self.i_theta, self.i_psi = ix("phi"), ix("theta"), ix("psi")
        self.i_u, self.i_v, self.i_w = ix("u"), ix("v"), ix("w")
        self.i_p, self.i_q, self.i_r = ix("p"), ix("q"), ix("r")
        self.scale = np.asarray(schedule.input_scale, float)
        self.lower = np.asarray(schedule.lower, float)
        self.upper = np.asarray(schedule.upper, float)
        self._lower, self._upper = self.lower.tolist(), self.upper.tolist()  # the clip's bounds as floats
        self.weight_n = float(schedule.mass_kg) * G0_M_S2
        self._override = np.array([self.i_X, self.i_Y, self.i_Z, self.i_phi, self.i_theta, self.i_psi,
                                   self.i_u, self.i_w, self.i_p, self.i_q, self.i_r])
        """Entries of e set by the outer loops, in the order update() writes them."""
        if len(set(self._override.tolist())) != len(self._override):
            raise ValueError("measured variables X, Y, Z, phi, theta, psi, u, w, p, q, r must be distinct")
        self.ref = _References()
        self.last: ControlOutput | None = None

    def reset(self, m: Measurement) -> None:
        """Re-anchor every reference on the current state (bumpless mode change)."""
        z = m.z
        self.ref = _References(psi=float(z[self.i_psi]), phi=float(z[self.i_phi]), h=m.alt_m, V=m.airspeed_m_s,
                               int_h=self.ref.int_h, int_V=self.ref.int_V, initialised=True,
                               last_time_s=m.time_s)

    def trim_controls(self, airspeed_m_s: float) -> np.ndarray:
        """Normalised commands of the scheduled trim (what to hold in a failsafe)."""
        op = self.schedule.at(airspeed_m_s, self.feedback)
        return np.clip(op.u0 / self.scale, self.lower, self.upper)

    # ------------------------------------------------------------------
    def _advance_references(self, m: Measurement, t: Targets, dt: float, psi_meas: float) -> None:
        L, r = self.limits, self.ref
        V = max(m.airspeed_m_s, 1.0)
        # airspeed reference: limited acceleration toward the target
        dv = t.airspeed_m_s - r.V
        r.V_dot = _clamp(dv / max(dt, 1e-9), -L.accel_max_m_s2, L.accel_max_m_s2) if dt > 0 else 0.0
        r.V += r.V_dot * dt
        # heading: bank reference toward what the desired heading asks, then psi_ref turns
        lateral = t.lateral
        if lateral.heading_rad is None:
            r.psi = psi_meas
            phi_target = _clamp(t.roll_stick, -1.0, 1.0) * L.bank_max_rad
        else:
            err = wrap_pi(lateral.heading_rad - r.psi)
            rate = lateral.turn_rate_ff_rad_s + L.heading_gain_per_s * err
            phi_target = math.atan(V * rate / G0_M_S2)
        phi_target = _clamp(phi_target, -L.bank_max_rad, L.bank_max_rad)
        step = L.roll_rate_max_rad_s * dt
        r.phi += _clamp(phi_target - r.phi, -step, step)
        psi_dot = G0_M_S2 * math.tan(r.phi) / V
        if lateral.heading_rad is not None:
            r.psi = wrap_pi(r.psi + psi_dot * dt)
            # never let the reference run away from the aircraft (e.g. after a saturation)
            lag = wrap_pi(r.psi - psi_meas)
            if abs(lag) > 3.0 * L.psi_error_max_rad:
                r.psi = wrap_pi(psi_meas + math.copysign(3.0 * L.psi_error_max_rad, lag))
        r.extra["psi_dot"] = psi_dot
        # altitude: limited climb rate and vertical acceleration
        if t.altitude_m is None:
            r.h, r.h_dot = m.alt_m, 0.0
        else:
            want = _clamp(L.altitude_gain_per_s * (t.altitude_m - r.h), -L.sink_rate_max_m_s,
                                 L.climb_rate_max_m_s)
            a = L.vertical_accel_max_m_s2 * dt
            r.h_dot += _clamp(want - r.h_dot, -a, a)
            r.h += r.h_dot * dt
            if abs(r.h - m.alt_m) > 5.0 * L.z_error_max_m:  # re-anchor after a large upset
                r.h = m.alt_m + math.copysign(5.0 * L.z_error_max_m, r.h - m.alt_m)

    def update(self, m: Measurement, targets: Targets, *, armed: bool = True) -> ControlOutput:
        """One control step at the measurement's time."""
        L, r = self.limits, self.ref
        if not r.initialised:
            self.reset(m)
        dt = 0.0 if r.last_time_s is None else max(0.0, min(m.time_s - r.last_time_s, 0.1))
        r.last_time_s = m.time_s
        z = m.z
        zl = z.tolist()  # Python floats: the scalar arithmetic below without numpy scalars (same values)
        theta_meas, phi_meas, psi_meas = zl[self.i_theta], zl[self.i_phi], zl[self.i_psi]
        self._advance_references(m, targets, dt, psi_meas)
        sigma = m.airspeed_m_s
        op = self.schedule.at(sigma, self.feedback)
        op_ref = self.schedule.at(r.V, self.feedback)
        V = max(sigma, 1.0)
        gamma = r.h_dot / V
        psi_dot = r.extra.get("psi_dot", 0.0)

        e = z - op.z0
        theta0 = float(op.z0[self.i_theta])
        if targets.altitude_m is None:
            pitch_offset = _clamp(targets.pitch_stick, -1, 1) * L.pitch_offset_max_rad
        else:
            pitch_offset = gamma + r.int_h
        pitch_offset = _clamp(pitch_offset, -L.pitch_offset_max_rad, L.pitch_offset_max_rad)
        theta_ref = theta0 + pitch_offset
        z0_ref = op_ref.z0
        sth, cth = math.sin(theta_meas), math.cos(theta_meas)
        sph, cph = math.sin(phi_meas), math.cos(phi_meas)
        # the errors the LQR sees in place of z - z0 (one write into e, in the order of _override)
        e[self._override] = (
            0.0, 0.0,  # X, Y: guidance's
            _clamp(r.h - m.alt_m, -L.z_error_max_m, L.z_error_max_m),  # Z is down
            phi_meas - r.phi,
            theta_meas - theta_ref,
            _clamp(wrap_pi(psi_meas - r.psi), -L.psi_error_max_rad, L.psi_error_max_rad),
            # body velocities of the commanded steady flight (trim at V_ref)
            _clamp(zl[self.i_u] - float(z0_ref[self.i_u]), -L.u_error_max_m_s, L.u_error_max_m_s),
            zl[self.i_w] - float(z0_ref[self.i_w]),
            zl[self.i_p] + psi_dot * sth,
            zl[self.i_q] - psi_dot * sph * cth,
            zl[self.i_r] - psi_dot * cph * cth,
        )

        u = op.u0 - op.G @ e
        thrust_ff = (self.weight_n * math.sin(gamma) + self.weight_n / G0_M_S2 * r.V_dot) / N_ENGINES
        u[THRUST] += thrust_ff + r.int_V
        if not armed:
            u[THRUST] = 0.0
        c = (u / self.scale).tolist()
        lower, upper = self._lower, self._upper
        sat_hi, sat_lo, sat, clipped = [], [], [], []
        for ci, lo, hi in zip(c, lower, upper):
            at_hi, at_lo = ci >= hi, ci <= lo
            sat_hi.append(at_hi)
            sat_lo.append(at_lo)
            sat.append(at_hi or at_lo)
            # numpy's clip, element by element: max(x, lo) = x if x > lo or x is NaN, then min(., hi) likewise
            ci = ci if (ci > lo or ci != ci) else lo
            clipped.append(ci if (ci < hi or ci != ci) else hi)
        controls = np.array(clipped)

        # integrators, frozen while their actuator is saturated their way
        if dt > 0:
            ev = r.V - sigma
            thrust_sat = any(sat_hi[THRUST]) if ev > 0 else any(sat_lo[THRUST])
            if armed and not thrust_sat:
                r.int_V = _clamp(r.int_V + L.speed_integral_gain * ev * dt,
                                        -L.speed_integral_max_n, L.speed_integral_max_n)
            if targets.altitude_m is not None:
                eh = r.h - m.alt_m
                # a pitch-up request (e_theta < 0) moves the elevator by -G[e, theta] e_theta,
                # i.e. in the direction of sign(G[e, theta])
                pitch_up_sign = math.copysign(1.0, float(op.G[ELEVATOR, self.i_theta]))
                elev_sat = (sat_hi[ELEVATOR] and pitch_up_sign * eh > 0) or (sat_lo[ELEVATOR] and pitch_up_sign * eh < 0)
                if not elev_sat:
                    r.int_h = _clamp(r.int_h + L.altitude_integral_gain * eh * dt,
                                            -L.altitude_integral_max_rad, L.altitude_integral_max_rad)
        out = ControlOutput(controls=controls, inputs=u, saturated=np.array(sat), nav_roll_rad=r.phi,
                            nav_pitch_rad=theta_ref, nav_heading_rad=r.psi, altitude_ref_m=r.h,
                            airspeed_ref_m_s=r.V, scheduled_speed_m_s=op.speed_m_s)
        self.last = out
        return out
