"""Actuators between the normalised commands of an autopilot and the inputs
of the equations of motion, Eq. (43).

Command vector (the first seven channels of the MAVLink channel map, in the
order of :data:`hale_sitl.model.layout.INPUT_NAMES`)::

    c = [c_T1, c_T2, c_T3, c_T4, c_a, c_e, c_r]
         0..1 (thrust of each engine pair)  -1..1 (surfaces)

Target inputs: T_j = c_Tj * max_thrust_N of pair j (each engine of the pair),
dhat_a = c_a * wing.aileron_max, dhat_e = c_e * horizontal_tail.control_max,
dhat_r = c_r * vertical_tail.control_max.

Each input follows its target through a first-order lag with a rate limit,
integrated exactly (zero-order hold) over each step h it is advanced by (the
plant advances it once per sensor period)::

    y <- y + clip((1 - exp(-h / tau)) (target - y), -rate h, +rate h)

==========  ==============  ===========================================
input       lag tau [s]     rate limit
==========  ==============  ===========================================
thrust      0.20            1.0 x max_thrust per second (electric
                            motor and propeller spin-up)
surfaces    0.005           10.0 x control_max per second (full
                            travel -max..+max in 0.2 s: a fast
                            electromechanical servo, ~30 Hz bandwidth)
==========  ==============  ===========================================

Why a fast servo: the elastic modes the autopilot must control sit at
50..120 rad/s.  The paper treats the control inputs as ideal; a sampled
(250 Hz) linear analysis of the bundled aircraft with a first-order servo
(docs/autopilot.md, "Servo bandwidth") shows the full-state LQR of Sec. VI
goes unstable at ~87 rad/s once the servo lag reaches 0.05 s, and that the
destabilising effect of rigid-body feedback the paper reports disappears for
lags of 0.02 s and more.  0.005 s keeps the paper's setting meaningful.

Faults (:class:`ActuatorFault`, from a scenario's start time on, by
simulation time): ``stuck`` (the servo holds ``value`` (normalised) or, without
one, where it was at the onset), ``floating`` (the command is lost; the
surface trails to ``value``, default 0, the streamlined position -- no
hinge-moment model -- through its lag), ``effectiveness`` (the servo moves as
commanded, the input the equations see is ``factor`` times it: a damaged or
partly jammed surface), ``engine_out`` (the target thrust of the channel's
engine pair is 0; it spins down through the thrust lag).  The inputs of
Eq. (43) give one thrust to each symmetric engine pair, so an engine out is a
pair out (two of the eight engines, no yawing moment).

Bad commands are never passed on: a NaN/inf channel holds its last valid
value (``nonfinite`` counter), a value outside its range is clipped
(``out_of_range`` counter).  Counters count channel values, not messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hale_sitl.model.layout import AILERON, ELEVATOR, INPUT_NAMES, N_ENGINE_PAIRS, N_INPUTS, RUDDER, THRUST

THRUST_TAU_S = 0.20
SURFACE_TAU_S = 0.005
THRUST_RATE_PER_S = 1.0
"""Thrust rate limit as a fraction of max thrust per second."""
SURFACE_RATE_PER_S = 10.0
"""Surface rate limit as a fraction of control_max per second."""


@dataclass
class ClampCounters:
    """Channel values replaced (NaN/inf) or clipped (outside range)."""

    nonfinite: int = 0
    out_of_range: int = 0
    commands: int = 0


FAULT_KINDS = ("stuck", "floating", "effectiveness", "engine_out")


@dataclass(frozen=True)
class ActuatorFault:
    """One actuator fault, active for ``start_s <= t < end_s`` [s of simulation time].

    Attributes
    ----------
    channel : int
        Input index of Eq. (43) (:data:`hale_sitl.model.layout.INPUT_NAMES`).
    kind : str
        One of :data:`FAULT_KINDS` (``engine_out`` only on a thrust channel).
    start_s, end_s : float
        Active interval [s].
    value : float or None
        ``stuck`` / ``floating`` position as a normalised command (None: stuck
        where it is at the onset; floating at 0).
    factor : float
        ``effectiveness``: input per servo position, 0..1.
    """

    channel: int
    kind: str
    start_s: float = 0.0
    end_s: float = math.inf
    value: float | None = None
    factor: float = 1.0

    def __post_init__(self):
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"actuator fault kind {self.kind!r}: expected one of {', '.join(FAULT_KINDS)}")
        if not 0 <= self.channel < N_INPUTS:
            raise ValueError(f"actuator fault channel {self.channel}: expected 0..{N_INPUTS - 1}")
        if self.kind == "engine_out" and not THRUST.start <= self.channel < THRUST.stop:
            raise ValueError(f"engine_out needs a thrust channel, not {INPUT_NAMES[self.channel]}")
        if not self.end_s > self.start_s:
            raise ValueError(f"actuator fault: end {self.end_s} s must come after start {self.start_s} s")

    def active(self, time_s: float) -> bool:
        return self.start_s <= time_s < self.end_s


class ActuatorModel:
    """Lagged, rate-limited actuators of one aircraft.

    Parameters
    ----------
    aircraft : hale_sitl.model.aircraft.Aircraft
        Engine max thrusts and control-surface limits.
    u0 : array_like
        Initial inputs of Eq. (43) (e.g. a trim): the actuators start there.
    thrust_tau_s, surface_tau_s : float
        Lag time constants [s] (0: no lag).
    thrust_rate, surface_rate : float
        Rate limits as fractions of full scale per second (inf: none).
    """

    def __init__(self, aircraft, u0, *, thrust_tau_s: float = THRUST_TAU_S, surface_tau_s: float = SURFACE_TAU_S,
                 thrust_rate: float = THRUST_RATE_PER_S, surface_rate: float = SURFACE_RATE_PER_S) -> None:
        scale = np.zeros(N_INPUTS)
        by_pair = {e.pair: e.max_thrust_N for e in aircraft.engines}
        for j in range(N_ENGINE_PAIRS):
            scale[THRUST.start + j] = by_pair.get(j + 1, 0.0)
        scale[AILERON] = aircraft.wing.aileron_max
        scale[ELEVATOR] = aircraft.horizontal_tail.control_max
        scale[RUDDER] = aircraft.vertical_tail.control_max
        self.scale = scale
        """Input per unit command: N per engine, or dhat per unit."""
        is_thrust = np.zeros(N_INPUTS, bool)
        is_thrust[THRUST] = True
        self.lower = np.where(is_thrust, 0.0, -1.0)
        self.upper = np.ones(N_INPUTS)
        self._bounds = (self.lower.tolist(), self.upper.tolist())  # set_command's in-range test
        assert N_INPUTS == 7, "set_command's in-range test compares 7 channels one by one"
        self.tau = np.where(is_thrust, thrust_tau_s, surface_tau_s)
        self.rate = np.where(is_thrust, thrust_rate, surface_rate) * scale
        self.u = np.array(u0, dtype=float)
        """Current inputs of Eq. (43) (what the equations see)."""
        self.target = self.u.copy()
        self.command = self.normalise(self.u)
        """Last accepted (clamped) normalised command."""
        self.counters = ClampCounters()
        self._h = None
        self.faults: tuple = ()
        """:class:`ActuatorFault` s applied by :meth:`advance` (set with :meth:`set_faults`)."""
        self._stuck_at: dict = {}

    def set_faults(self, faults) -> None:
        """Actuator faults from now on (a sequence of :class:`ActuatorFault`)."""
        self.faults = tuple(faults)
        self._stuck_at = {}

    def normalise(self, u) -> np.ndarray:
        """Inputs of Eq. (43) -> normalised command (inverse of the scaling)."""
        u = np.asarray(u, float)
        return np.divide(u, self.scale, out=np.zeros(N_INPUTS), where=self.scale != 0)

    def set_command(self, controls) -> np.ndarray:
        """Accept a normalised command (>= 7 channels; extra ones ignored).

        Returns the clamped command now held.
        """
        if type(controls) is np.ndarray and controls.ndim == 1 and controls.size >= N_INPUTS:
            # every period's answer (a decoded HIL_ACTUATOR_CONTROLS): the channels in range, as Python
            # floats, need neither the NaN nor the clip pass (a NaN fails the comparisons: the full path)
            c = controls[:N_INPUTS].astype(float)  # (a copy)
            lo, hi = self._bounds
            values = c.tolist()
            if (lo[0] <= values[0] <= hi[0] and lo[1] <= values[1] <= hi[1] and lo[2] <= values[2] <= hi[2]
                    and lo[3] <= values[3] <= hi[3] and lo[4] <= values[4] <= hi[4] and lo[5] <= values[5] <= hi[5]
                    and lo[6] <= values[6] <= hi[6]):
                self.counters.commands += 1
                self.command = c
                self.target = c * self.scale
                return c
        c = np.asarray(controls, dtype=float).ravel()
        if c.size < N_INPUTS:
            raise ValueError(f"command has {c.size} channels, need {N_INPUTS} ({', '.join(INPUT_NAMES)})")
        c = c[:N_INPUTS].copy()
        bad = ~np.isfinite(c)
        self.counters.commands += 1
        if bad.any():
            self.counters.nonfinite += int(bad.sum())
            c[bad] = self.command[bad]
        out = (c < self.lower) | (c > self.upper)
        if out.any():
            self.counters.out_of_range += int(out.sum())
            c = np.clip(c, self.lower, self.upper)
        self.command = c
        self.target = c * self.scale
        return c

    def lag_factors(self, h_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(k, dmax) of one step ``h_s`` [s]: y <- y + clip(k (target - y), -dmax, dmax) (the
        module docstring; what :meth:`advance` applies without faults)."""
        if h_s != self._h:
            with np.errstate(divide="ignore", over="ignore"):
                self._k = np.where(self.tau > 0, -np.expm1(-h_s / np.maximum(self.tau, 1e-300)), 1.0)
            self._h, self._dmax = h_s, self.rate * h_s
            self._dmin = -self._dmax
        return self._k, self._dmax

    def first_fault_after(self, time_s: float) -> float:
        """Start [s] of the first fault not yet over at ``time_s`` (inf: none): before it,
        :meth:`advance` is the no-fault lag alone."""
        starts = [f.start_s for f in self.faults if f.end_s > time_s]
        return min(starts, default=math.inf)

    def advance(self, h_s: float, time_s: float | None = None) -> np.ndarray:
        """Move the inputs one step ``h_s`` [s] towards the target; returns the
        inputs of Eq. (43) the equations see over the step.  ``time_s``: the
        simulation time at the start of the step [s], for the faults."""
        if h_s != self._h:
            self.lag_factors(h_s)
        active = [f for f in self.faults if time_s is not None and f.active(time_s)] if self.faults else None
        if not active:
            # np.clip's numbers (min(max(x, lo), hi)) without its Python wrapper
            du = np.minimum(np.maximum(self._k * (self.target - self.u), self._dmin), self._dmax)
            self.u = self.u + du
            return self.u
        target = self.target.copy()
        for f in active:
            if f.kind == "floating":
                target[f.channel] = (f.value or 0.0) * self.scale[f.channel]
            elif f.kind == "engine_out":
                target[f.channel] = 0.0
        du = np.clip(self._k * (target - self.u), -self._dmax, self._dmax)
        self.u = self.u + du
        for f in active:
            if f.kind == "stuck":
                key = id(f)
                if key not in self._stuck_at:  # where it is at the onset, or the value given
                    self._stuck_at[key] = (self.u[f.channel] - du[f.channel] if f.value is None
                                           else f.value * self.scale[f.channel])
                self.u[f.channel] = self._stuck_at[key]
        out = self.u.copy()
        for f in active:
            if f.kind == "effectiveness":
                out[f.channel] *= f.factor
        return out
