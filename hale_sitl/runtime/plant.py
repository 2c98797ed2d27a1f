"""The plant: the complete model of the paper integrated at a fixed step,
with actuators and sensors.  No MAVLink and no clock in here.

Order of one :meth:`Plant.step` (one sensor period, ``substeps`` physics
steps of ``h``; JSBSim's run order, each stage handing the next a record):

1. actuators: the command is clamped and held (:mod:`.actuators`) and the
   actuators advance by one sensor period; their output is held over the
   sub-steps;
2. integration: ``substeps`` classical RK4 steps of Eq. (2) in the
   environment of the period's start, in one compiled call (with V = M(q)^-1 p
   of every state when a truth log is kept: one row per physics step);
3. checks of the new state alone (finite, tips, pitch, altitude);
4. environment at the new state (:func:`hale_sitl.environment.atmosphere.environment_vector`:
   ISA density and speed of sound at the new altitude, the wind: uniform, or
   with :meth:`Plant.set_disturbance` the wind at every aerodynamic point at
   its own position) -- once per sensor period, held over the next period;
5. the auxiliary stage (:class:`Auxiliary`, one compiled call with one
   factorization of M(q)): V, x_dot and V_dot of the new state, the NED ->
   body matrix and the one air-relative velocity; then the checks that need
   them (airspeed, Mach) (:class:`DivergenceError`);
6. sensors read the :class:`Auxiliary` record (nothing else is shared).

:meth:`Plant.run` without a controller does the same stages for up to a second of periods in
one compiled call (:mod:`hale_sitl.runtime.period`), with the same numbers: the same truth log
bit for bit and the same sensor streams (tests/test_compiled_period.py against one
:meth:`Plant.step` per period, tests/test_speed_bit_identity.py against main's code).
:meth:`Plant.step` itself (the lockstep and real-time path) does stages 2-6 in one call of the
same one-period kernel (``period.step_period``) when there is no disturbance, and builds its
:class:`PlantOutput` from the kernel's sensor row and auxiliary record with the per-period path's
own expressions where numpy's small products sum differently: the same outputs and truth log
bit for bit (``compiled_period=False``: the per-period path, one compiled call per stage).

Physics rate.  The fastest modes of the linearised complete model at the
default trim are the second bending/torsion pairs: 129 rad/s (damping ratio
8e-4) with the draft aircraft data, 114 rad/s (2.7e-3) with the calibrated
data.  RK4 adds numerical damping: the decay rate ln|R(lambda h)|/h of the
RK4 amplification factor R exceeds Re(lambda) by 0.15 % (calibrated) .. 1 %
(draft) at h = 2 ms, but by 5 % .. 31 % at h = 4 ms.  The design rule is
"numerical damping below 2 % of the physical damping of every mode"
(checked in tests/test_runtime_plant.py), so the default physics rate is
500 Hz: two RK4 steps per 250 Hz sensor period (|lambda h| ~ 0.25, far
inside RK4's stability limit 2.8).

Divergence bounds (checked every sensor period):

* non-finite state;
* |tip deflection| > 0.4 half-span (linear beam modes meaningless), |tip
  twist| > 30 deg;
* |pitch| > 85 deg (the 3-2-1 Euler angles of Eq. (29) are singular at 90);
* true airspeed < 0.5 x the stall speed sqrt(2 m g / (rho S C_Lmax)) with
  C_Lmax = 1.4 and S the wing area, at the current density;
* Mach >= 0.9;
* altitude outside the standard atmosphere (-4 km .. 79 km).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hale_sitl.analysis.response import initial_state
from hale_sitl.analysis.trim import trim_complete
from hale_sitl.model import dynamics
from hale_sitl.model.layout import INPUT_NAMES
from hale_sitl.model.model import FlexibleAircraft
from hale_sitl.environment.atmosphere import STANDARD_GRAVITY, Air, IsaTable, environment_vector, isa_table
from hale_sitl.sensors.geodesy import GeodeticOrigin
from hale_sitl.sensors.airdata import RHO0_KG_M3
from hale_sitl.sensors.models import SensorConfig, SensorSuite, quaternion_from_euler
from hale_sitl.records import ElasticSample, GpsSample, ImuSample, StateTruth, record_maker

from . import period as _period
from .actuators import ActuatorModel
from .recorder import N_DERIVED, TruthRecorder

CL_MAX_STALL = 1.4
STALL_FRACTION = 0.5
MACH_LIMIT = 0.9
TIP_DEFLECTION_FRACTION = 0.4
TIP_TWIST_LIMIT_RAD = math.radians(30.0)
PITCH_LIMIT_RAD = math.radians(85.0)
PERTURBABLE = ("u", "v", "w", "p", "q", "r")
"""Velocities of Eq. (6) that ``PlantConfig.perturb_velocity`` may change."""
COMPILED_CHUNK = 250
"""Periods per compiled call of :meth:`Plant.run` (one second at 250 Hz)."""
TIP_NAMES = ("tip_deflection_r_m", "tip_deflection_l_m", "tip_twist_r_rad", "tip_twist_l_rad")


class DivergenceError(RuntimeError):
    """The simulated aircraft left the model's domain; the run stops.

    Attributes
    ----------
    time_s : float
        Simulation time of the check that failed [s].
    quantity : str
        What was out of bounds.
    """

    def __init__(self, time_s: float, quantity: str, detail: str) -> None:
        super().__init__(f"divergence at t = {time_s:.3f} s: {quantity} {detail}")
        self.time_s, self.quantity = time_s, quantity


@dataclass(frozen=True)
class PlantConfig:
    """Initial condition, rates and sensors of a plant.

    Attributes
    ----------
    speed_m_s : float
        Trim airspeed [m/s].
    altitude_m : float
        Initial altitude MSL [m] (the NED origin is at this altitude, Z = 0).
    heading_deg : float
        Initial heading psi [deg] (0 north, 90 east).
    lat_deg, lon_deg : float
        WGS-84 position of the NED origin [deg].
    sensor_rate_hz : float
        Rate of :meth:`Plant.step` and of the IMU/air data [Hz].
    substeps : int
        RK4 steps per sensor period (physics rate = sensor_rate * substeps).
    gps_rate_hz : float
        GPS fixes [Hz]; the sensor rate must be an integer multiple.
    wind_ned_m_s : tuple
        Uniform wind [m/s] (the trim is computed in still air).
    sensors : SensorConfig
    seed : int
        Seed of the sensors' generator (when no generator is passed).
    perturb_velocity : dict
        Initial perturbation: name (``u v w`` [m/s], ``p q r`` [rad/s]) ->
        deviation added to the trim velocities V of Eq. (6) at t = 0; the
        displacements stay at trim and the momenta are p = M(q0) (V0 + dV)
        (:func:`hale_sitl.analysis.response.initial_state`).  Empty: the trim.
    """

    speed_m_s: float = 50.0
    altitude_m: float = 18000.0
    heading_deg: float = 0.0
    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    sensor_rate_hz: float = 250.0
    substeps: int = 2
    gps_rate_hz: float = 10.0
    wind_ned_m_s: tuple = (0.0, 0.0, 0.0)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    seed: int = 0
    perturb_velocity: dict = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "perturb_velocity", dict(self.perturb_velocity))  # our own copy
        for name, value in self.perturb_velocity.items():
            if name not in PERTURBABLE:
                raise ValueError(f"perturb_velocity: unknown velocity {name!r} (expected one of {', '.join(PERTURBABLE)})")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"perturb_velocity[{name!r}] = {value!r}: expected a finite number")
        if self.substeps < 1 or int(self.substeps) != self.substeps:
            raise ValueError(f"substeps must be a positive integer (got {self.substeps})")
        ratio = self.sensor_rate_hz / self.gps_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise ValueError(f"sensor_rate_hz {self.sensor_rate_hz} must be an integer multiple of gps_rate_hz {self.gps_rate_hz}")

    @property
    def physics_rate_hz(self) -> float:
        return self.sensor_rate_hz * self.substeps


@dataclass(frozen=True)
class PlantOutput:
    """What the plant hands out at the end of a sensor period (SI)."""

    time_s: float
    step: int
    """Sensor periods done."""
    imu: ImuSample
    gps: GpsSample | None
    """A fix every 1 / gps_rate_hz, None between fixes."""
    truth: StateTruth
    elastic: ElasticSample
    controls: np.ndarray
    """Normalised command held by the actuators (7)."""
    wing: np.ndarray | None = None
    """Wing sensor readings, in the aircraft file's channel order (``sensors.wing_set.names``)."""

    @classmethod
    def _lazy(cls, fields: dict, truth, elastic) -> "PlantOutput":
        """An output whose ``truth`` and ``elastic`` are built by ``truth()`` / ``elastic()`` the
        first time they are read, then kept (:meth:`Plant.step`'s compiled path: the same records,
        none of their cost in a period that sends neither, e.g. ``--no-truth``)."""
        out = object.__new__(cls)
        d = out.__dict__  # (what object.__setattr__ of each field sets, in one call)
        d.update(fields)
        d["_build"] = {"truth": truth, "elastic": elastic}
        return out

    def __getattr__(self, name):  # only for an attribute not set: a lazy record's first read
        build = self.__dict__.get("_build")
        if build is None or name not in build:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        value = build[name]()
        object.__setattr__(self, name, value)
        return value

    def __reduce__(self):  # pickled / copied with every record built
        import dataclasses

        return type(self), tuple(getattr(self, f.name) for f in dataclasses.fields(self))


@dataclass(frozen=True)
class Auxiliary:
    """The derived quantities of one state that every consumer reads (checks, sensors), computed
    once per sensor period (stage 5 of :meth:`Plant.step`)."""

    time_s: float
    x: np.ndarray
    """State of Eq. (29)."""
    V: np.ndarray
    """Velocities of Eq. (6), V = M(q)^-1 p."""
    x_dot: np.ndarray
    V_dot: np.ndarray
    C_ned_to_b: np.ndarray
    """NED -> body (vector_b = C vector_ned)."""
    air_b_m_s: np.ndarray
    """Velocity of the body origin relative to the air, body axes [m/s]."""
    wind_ned_m_s: np.ndarray
    """Wind at the body origin [m/s, NED]."""
    air: Air
    tips: dict
    """Tip deflections and twists (``fa.tip_values`` names)."""


_REFUSED = (np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError)
"""What the compiled kernels raise for a state they refuse (the per-period path decides then)."""
# the records Plant.step's compiled path builds every period (~40 fields), without the dataclasses' __init__
_AUXILIARY, _IMU = record_maker(Auxiliary), record_maker(ImuSample)
_TRUTH, _ELASTIC = record_maker(StateTruth), record_maker(ElasticSample)


@dataclass
class PlantCounters:
    steps: int = 0
    physics_steps: int = 0
    rhs_calls: int = 0


class Plant:
    """The simulated aircraft (batch API: :meth:`step`).

    Parameters
    ----------
    fa : FlexibleAircraft, optional
        Default: the bundled aircraft with 2 + 2 modes per half-wing.
    config : PlantConfig
    rng : numpy.random.Generator, optional
        Default ``numpy.random.default_rng(config.seed)``.
    recorder : TruthRecorder, optional
        Receives one row per physics step (and the initial state).
    compiled : bool
        Use the numba kernel (default) or plain numpy.
    compiled_period : bool, optional
        :meth:`run` without a controller does its periods in compiled calls
        (:mod:`hale_sitl.runtime.period`; the same numbers); False: one
        :meth:`step` per period (the reference path).  Default: ``compiled``.
    """

    def __init__(self, fa: FlexibleAircraft | None = None, config: PlantConfig = PlantConfig(), *,
                 rng: np.random.Generator | None = None, recorder: TruthRecorder | None = None,
                 compiled: bool = True, isa: IsaTable | None = None, compiled_period: bool | None = None) -> None:
        self.fa = fa if fa is not None else FlexibleAircraft.from_file()
        self.config = config
        self.layout = self.fa.layout
        self.kernel = dynamics.compiled() if compiled else dynamics
        self.isa = isa or isa_table()
        self.origin = GeodeticOrigin(config.lat_deg, config.lon_deg, config.altitude_m)
        self.wind_ned = np.array(config.wind_ned_m_s, dtype=float)
        self.disturbance = None  # a WindField (hale_sitl.environment) added to wind_ned at every aerodynamic point
        self.output_filter = None  # PlantOutput -> PlantOutput (sensor faults, hale_sitl.runtime.faults)
        self._wind_origin = self.wind_ned
        self.g = STANDARD_GRAVITY
        self.air = self.isa(config.altitude_m)
        self.env = self._env()
        self.trim = trim_complete(self.fa, config.speed_m_s, environment_vector(air=self.air, g_m_s2=self.g))
        if config.perturb_velocity:  # Eq. (6): V0 + dV at the trim displacements, p = M(q0) V
            x = initial_state(self.fa, self.trim, {k: float(v) for k, v in config.perturb_velocity.items()})
        else:
            x = self.trim.x0.copy()
        x[self.layout.index("psi")] = math.radians(config.heading_deg)  # heading-invariant dynamics
        self.x = x
        self.actuators = ActuatorModel(self.fa.aircraft, self.trim.u0)
        self.sensors = SensorSuite(self.fa, self.origin, rng if rng is not None else np.random.default_rng(config.seed),
                                   config.sensors, self.isa, period_s=1.0 / config.sensor_rate_hz)
        self.recorder = recorder
        self.defer_truth = False
        """:meth:`step` keeps its truth rows for :meth:`commit_truth` (the run loop's lockstep
        pipeline: the rows are written while the autopilot computes); the same log."""
        self._truth_pending = None
        self.compiled_period = compiled if compiled_period is None else bool(compiled_period)
        self._period_constants = None  # built on the first compiled run
        self._noise_list = None  # step()'s compiled path: the noise sources, their bias, sigma, the kernel's holder
        self._holder = self._step_kernel = None
        self._aux = self._aux_parts = None  # see the aux property
        self._aux_env = None  # the env and inputs of self.aux's x_dot (step()'s compiled path)
        self._aux_u, self._aux_xb = np.zeros(0), b""
        self.counters = PlantCounters()
        self._diverged_in_kernel = ""
        self.dt = 1.0 / config.sensor_rate_hz
        self.h = self.dt / config.substeps
        self.gps_every = int(round(config.sensor_rate_hz / config.gps_rate_hz))
        self.time_s = 0.0
        self.step_index = 0
        mt = self.fa.tensors
        wing = self.fa.aircraft.wing
        st = wing.stations
        self._wing_area_m2 = 2.0 * float(np.trapezoid(st.chord_m, st.y_m))
        self._weight_n = mt.mass_kg * self.g
        self._sl_theta, self._sl_v = self.layout.theta, self.layout.V_v
        self._i_Z, self._i_pitch = self.layout.index("Z"), self.layout.index("theta")
        self._tip_deflection_limit_m = TIP_DEFLECTION_FRACTION * wing.half_length_m
        # the tip values are linear in x: their map, taken from fa.tip_values itself
        eye = np.eye(self.layout.n_state)
        self._tip_map = np.array([[self.fa.tip_values(eye[i])[name] for name in TIP_NAMES]
                                  for i in range(self.layout.n_state)])
        if recorder is not None:
            d, _V = self._derived(self.x[None, :])
            recorder.append(0.0, self.x, self.actuators.u, self.actuators.command, d[0])
        self.aux = self._check()
        self.output = self._measure(self.aux)
        # compile (or load from numba's cache) what step() calls now, before any autopilot
        # connects: a first compile takes tens of seconds, longer than PX4 waits for sensors.
        # The one-period kernel compiles the per-period path's integrator with it (rk4_steps and
        # velocities, the functions _integrate calls): loaded from that compile's cache here
        if self.compiled_period:
            self._warm_step_kernel()
        self._integrate(0.0, self.x, self.actuators.u, 1, True, warm=True)

    @property
    def aux(self) -> Auxiliary:
        """The :class:`Auxiliary` record of the current state (stage 5).  :meth:`step`'s compiled
        path builds it the first time it is read, after the period's messages have left (the next
        step needs only its x, V and x_dot): the same record."""
        a = self._aux
        if a is None:
            t, x, V, xdot, Vd, C, air_b, wind, air = self._aux_parts
            a = self._aux = _AUXILIARY(time_s=t, x=x, V=V, x_dot=xdot, V_dot=Vd, C_ned_to_b=C, air_b_m_s=air_b,
                                       wind_ned_m_s=wind, air=air,
                                       tips=dict(zip(TIP_NAMES, (x @ self._tip_map).tolist())))
        return a

    @aux.setter
    def aux(self, value: Auxiliary) -> None:
        self._aux, self._aux_parts, self._aux_state = value, None, (value.x, value.V, value.x_dot)

    # ---------------------------------------------------------- settings
    @property
    def trim_command(self) -> np.ndarray:
        """Normalised command that holds the trim (7)."""
        return self.actuators.normalise(self.trim.u0)

    def set_wind(self, wind_ned_m_s) -> None:
        """Uniform wind [m/s] NED from now on."""
        self.wind_ned = np.array(wind_ned_m_s, dtype=float).reshape(3)
        self.env = self._env()

    def set_disturbance(self, wind_field) -> None:
        """Non-uniform wind from now on: ``wind_field.wind_at(t, points)``
        (:mod:`hale_sitl.environment.disturbances`) at every aerodynamic point,
        added to the uniform :attr:`wind_ned` (SIM_WIND_N/E/D); evaluated once
        per sensor period (zero-order hold) at each point's own position and
        time.  None: uniform wind only."""
        self.disturbance = wind_field
        self.env = self._env()

    def set_noise(self, enabled: bool) -> None:
        self.sensors.set_noise(enabled)

    def parameter_specs(self) -> list[dict]:
        """The plant's settable parameters, for a MAVLink parameter store.

        Each dict has ``name, default, min, max, is_int, description, apply``
        where ``apply(value)`` makes the change take effect.
        """
        def wind(i):
            def apply(value):
                w = self.wind_ned.copy()
                w[i] = value
                self.set_wind(w)
            return apply

        specs = [dict(name=f"SIM_WIND_{a}", default=float(self.wind_ned[i]), min=-60.0, max=60.0, is_int=False,
                      description=f"Uniform wind, {a} component NED [m/s]", apply=wind(i))
                 for i, a in enumerate("NED")]
        specs.append(dict(name="SIM_NOISE", default=1 if self.sensors.noise_enabled else 0, min=0, max=1, is_int=True,
                          description="Sensor noise and bias on (1) or off (0)", apply=lambda v: self.set_noise(bool(v))))
        return specs

    # ---------------------------------------------------------- stepping
    def _env(self, still: bool = False) -> np.ndarray:
        """The environment of the current state (:func:`environment_vector`): ISA at its altitude
        (``self.air``), the uniform wind, and with a disturbance the wind at every aerodynamic
        point; sets ``self._wind_origin``, the wind at the body origin.  ``still``: no wind at all
        (nothing set)."""
        if still:
            return environment_vector(air=self.air, g_m_s2=self.g)
        w = self.wind_ned
        if self.disturbance is None:
            self._wind_origin = w
            return environment_vector(air=self.air, wind_ned_m_s=w, g_m_s2=self.g)
        # per-point wind: each aerodynamic point at its own position, one time for all (simulation time)
        points = dynamics.aero_points_ned(self.x, self.fa.tensors)
        R = self.x[self.layout.R]
        winds = self.disturbance.wind_at(self.time_s, np.vstack((R[None, :], points))) + w
        self._wind_origin = winds[0]
        return environment_vector(air=self.air, wind_ned_m_s=winds[0], g_m_s2=self.g, point_wind_ned_m_s=winds[1:])

    def altitude_m(self, x=None) -> float:
        x = self.x if x is None else x
        return self.origin.alt_m - float(x[self.layout.index("Z")])

    def step(self, command=None) -> PlantOutput:
        """Advance one sensor period under a normalised command.

        Parameters
        ----------
        command : array_like, optional
            >= 7 normalised channels (thrust pairs 0..1, aileron, elevator,
            rudder -1..1); None holds the previous command.

        Raises
        ------
        DivergenceError
            When a bound of the module docstring is crossed.
        """
        if self._truth_pending is not None:
            self.commit_truth()  # the previous period's rows first: the log's order never changes
        act = self.actuators
        # 1. actuators: advance once per sensor period (zero-order hold over the sub-steps)
        if command is not None:
            act.set_command(command)
        x, t = self.x, self.time_s
        n = self.config.substeps
        u = act.advance(self.dt, t)
        if self.compiled_period and self.disturbance is None and self._step_compiled(x, u):
            return self.output  # stages 2-6 in one compiled call (the same numbers)
        # 2. integration: the sub-steps in one compiled call (and V of every state for the truth log)
        rec, mt = self.recorder, self.fa.tensors
        traj, V_rows = self._integrate(t, x, u, n, rec is not None)
        self.counters.rhs_calls += 4 * n
        self.counters.physics_steps += n
        if rec is not None:
            self._record_truth(self.step_index * n + 1, traj, V_rows, u, act.command)
        self.x, self.time_s = traj[-1], (self.step_index * n + n) * self.h
        self.step_index += 1
        self.counters.steps += 1
        # 3. checks of the state; 4. environment at it; 5. auxiliary stage and its checks
        self.aux = self._check()
        # 6. sensors
        self.output = self._measure(self.aux)
        if self.output_filter is not None:
            self.output = self.output_filter(self.output)
        return self.output

    def _record_truth(self, j0: int, traj: np.ndarray, V_rows, u: np.ndarray, command: np.ndarray) -> None:
        """The period's truth rows: physics steps ``j0 .. j0 + n - 1`` (times ``j h``: no accumulated
        round-off), their states ``traj`` and velocities ``V_rows`` (None: solved row by row), the
        inputs ``u`` and the command held.  With :attr:`defer_truth` kept for :meth:`commit_truth`
        (the same rows, computed and written later)."""
        if self.defer_truth:
            self._truth_pending = (j0, traj.copy(), None if V_rows is None else V_rows.copy(), u.copy(),
                                  np.array(command, dtype=float, copy=True))
            return
        self._write_truth(j0, traj, V_rows, u, command)

    def _write_truth(self, j0: int, traj: np.ndarray, V_rows, u: np.ndarray, command: np.ndarray) -> None:
        d, _V = self._derived(traj, V_rows)
        rec, h = self.recorder, self.h
        for i in range(traj.shape[0]):
            rec.append((j0 + i) * h, traj[i], u, command, d[i])

    def commit_truth(self) -> None:
        """Write the truth rows :attr:`defer_truth` held back (none: nothing happens).  The next
        :meth:`step` or :meth:`run` and :meth:`close` call it first, so the log is the same row
        for row whether or when it is called; a lockstep loop calls it while the autopilot
        computes, after the period's sensor datagram has left."""
        pending, self._truth_pending = self._truth_pending, None
        if pending is not None and self.recorder is not None:
            self._write_truth(*pending)

    def _integrate(self, t: float, x: np.ndarray, u: np.ndarray, n: int, with_velocities: bool, warm: bool = False):
        """The period's ``n`` RK4 sub-steps: (trajectory (n, n_state), V of every row or None), the
        numbers of ``rk4_trajectory_velocities`` (``rk4_steps`` from V = M^-1 p of ``x``, which gives
        V of every row but the last; the last one's solve here), from the functions the one-period
        kernel compiles anyway (nothing more to compile for this path).  A solve the compiled kernel
        refuses (non-finite or singular M): in the steps, a NaN trajectory (caught by the checks);
        in the last row's V, None (V row by row in :meth:`_derived`, NaN where refused).  ``warm``:
        the compile only (nothing of the plant changes)."""
        k, mt, env = self.kernel, self.fa.tensors, self.env
        fallback = (np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError)
        traj, V_rows = np.empty((n, x.size)), np.empty((n, self.layout.n_velocity))
        try:
            k.rk4_steps(t, x, k.velocities(x, mt), u, env, mt, self.h, n, traj, V_rows, traj[0], False)
        except fallback as e:
            if not warm:
                self._diverged_in_kernel = f"{type(e).__name__}: {e}"
            return np.full((n, x.size), np.nan), None
        if not with_velocities:
            return traj, None
        try:
            V_rows[n - 1] = k.velocities(traj[n - 1], mt)
        except fallback:
            return traj, None
        return traj, V_rows

    def run(self, duration_s: float, controller=None, sample_log: list | None = None) -> PlantOutput:
        """Batch: step for ``duration_s`` [s]; ``controller(output) -> command``
        (default: hold the current command).

        Without a controller (and with :attr:`compiled_period`) the periods run in compiled
        calls of up to :data:`COMPILED_CHUNK` periods (:func:`hale_sitl.runtime.period.run_periods`:
        actuators, integration, checks, environment, auxiliary stage and every sensor, its noise
        from the same streams), the last one through :meth:`step` (its :class:`PlantOutput` is
        :attr:`output`); the same truth log, sensor streams and output as one :meth:`step` per
        period.  Periods with a disturbance, an output filter or an actuator fault active run
        through :meth:`step`.  ``sample_log``: a list that receives the compiled periods' sensor
        rows (arrays (periods, columns), columns :meth:`sample_names`).  On a
        :class:`DivergenceError` the state, time, counters and truth log are those of the
        per-period path; :attr:`output` is the last one :meth:`step` made.
        """
        if self._truth_pending is not None:
            self.commit_truth()
        n = int(round(duration_s / self.dt))
        if controller is not None or not self.compiled_period:
            for _ in range(n):
                self.step(None if controller is None else controller(self.output))
            return self.output
        done = 0
        while done < n:
            m = self._compiled_periods_free(min(n - 1 - done, COMPILED_CHUNK))
            if m > 0:
                k = self._run_compiled(m, sample_log)
                done += abs(k)
                if k == m or k < 0:
                    continue
            self.step(None)  # the last period, one at a bound, or one the kernel does not do
            done += 1
        return self.output

    # ---------------------------------------------------------- compiled periods
    def _constants(self):
        """The :class:`~hale_sitl.runtime.period.PeriodConstants` of this plant (built once)."""
        if self._period_constants is None:
            from . import period

            self._period_constants = period.period_constants(self, dict(
                twist=TIP_TWIST_LIMIT_RAD, pitch=PITCH_LIMIT_RAD, cl_max=CL_MAX_STALL, stall=STALL_FRACTION,
                mach=MACH_LIMIT))
        return self._period_constants

    def _step_constants(self, kern) -> list:
        """The noise sources of :meth:`_step_compiled`, their bias and sigma (the live arrays) and the
        kernel's holder of the run's constants (:func:`hale_sitl.runtime.period.make_holder`)."""
        noises = self._noise_list = self._noises()
        self._noise_bias = tuple(np.ascontiguousarray(z.bias, dtype=float) for z in noises)
        self._noise_sigma = tuple(np.ascontiguousarray(z.white_sigma, dtype=float) for z in noises)
        self._holder = kern.make_holder(self.fa.tensors, self._constants(), self._noise_bias, self._noise_sigma)
        self._step_kernel = kern
        L = self.layout
        self._step_slices = (L.V_v, L.V_omega, L.V_s_r, L.V_s_l, L.V_eta_r, L.V_eta_l, L.R, L.theta, L.q_r, L.q_l,
                             L.xi_r, L.xi_l, L.n_velocity)
        self._step_rows, self._step_on = np.zeros(len(noises), np.int64), np.zeros(len(noises), np.int64)
        return noises

    def _warm_step_kernel(self) -> None:
        """Compile (or load from numba's cache) the one-period kernel of :meth:`_step_compiled` with
        its arguments' types, on throw-away buffers and with the noise off (no draw is read): nothing
        of the plant changes."""
        from . import period

        x, u, mt, L, n = self.x, self.actuators.u, self.fa.tensors, self.layout, self.config.substeps
        noises = self._noises()
        k = len(noises)
        wing = self.sensors.wing_sensors
        filtered = np.array(wing.filtered, dtype=float) if wing.filtered is not None else np.zeros(0)
        nx, nV = x.size, L.n_velocity
        try:
            self._warm_call(period, x, u, mt, noises, k, filtered, n, nx, nV)
        except (np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError):
            pass  # compiled all the same; step() falls back where the kernel refuses a state

    def _warm_call(self, period, x, u, mt, noises, k, filtered, n, nx, nV) -> None:
        kern = period.compiled()
        if self._noise_list is None:
            self._step_constants(kern)
        kern.step_period(
            self._holder, self.step_index, x, self.aux.V, self.aux.x_dot, u.copy(), False, u, self.env,
            np.asarray(self.wind_ned, dtype=float), tuple(z._block for z in noises), np.zeros(k, np.int64),
            np.zeros(k, np.int64), filtered, np.empty((n, nx)), np.empty((n, nV)), np.empty(6), np.empty(nx),
            np.empty(nV), np.empty(nV), np.empty((3, 3)), np.empty(3), np.empty(3),
            np.empty(period.S_WING + filtered.size))

    def _step_compiled(self, x: np.ndarray, u: np.ndarray) -> bool:
        """Stages 2-6 of :meth:`step` (after the actuators gave ``u``) in one compiled call
        (:func:`hale_sitl.runtime.period._period`, the one-period kernel of :meth:`run`): the same
        truth rows, state, environment and auxiliary record, and the same :class:`PlantOutput`
        bit for bit (the readings the kernel sums differently from numpy's small products -- the
        magnetometer, the GPS velocity, the pitot, the ELASTIC gauges -- and the records' other
        numbers are taken here from the kernel's auxiliary record by the per-period path's own
        expressions).  Returns False, having changed nothing, when the period is not done there
        (a screen at a bound, a refused state): :meth:`step` then runs its per-period path."""
        period = _period
        if self._noise_list is None:
            self._step_constants(period.compiled())
        kern, mt, noises = self._step_kernel, self.fa.tensors, self._noise_list
        n, s = self.config.substeps, self.sensors
        (sl_v, sl_w, sl_s_r, sl_s_l, sl_eta_r, sl_eta_l, sl_R, sl_theta, sl_q_r, sl_q_l, sl_xi_r, sl_xi_l,
         nV) = self._step_slices
        aux_x, aux_V, aux_xdot = self._aux_state
        # the auxiliary record is this state's: not after run()'s compiled periods, nor after x was changed in place
        fresh = aux_x is x and x.tobytes() == self._aux_xb
        fallback = _REFUSED
        if fresh:
            V_c, xdot_c, u_prev = aux_V, aux_xdot, self._aux_u
        else:
            try:
                V_c = self.kernel.velocities(x, mt)
            except fallback:
                return False
            xdot_c, u_prev = V_c, u  # unused (prev_valid False)
        prev_valid = fresh and self.env is self._aux_env and u_prev.shape == u.shape
        gps_due = (self.step_index + 1) % self.gps_every == 0
        rows, on = self._step_rows, self._step_on  # read by the kernel during the call only
        used = []
        for i, z in enumerate(noises):  # each sensor's next white draw, as its own _draw() would give it
            on[i] = 0
            if z.enabled:
                on[i] = 1
                if gps_due or (i != period.I_GPS_POS and i != period.I_GPS_VEL):
                    if z._next >= z._block.shape[0]:
                        z._draw()  # the next block (the stream where _draw leaves it)
                        z._next -= 1
                    rows[i] = z._next
                    used.append(z)
        draws = tuple(z._block for z in noises)
        wing = s.wing_sensors
        filtered = wing.filtered if wing.filtered is not None and wing.filtered.size else np.zeros(0)
        nx = x.size
        traj, V_rows, env_n = np.empty((n, nx)), np.empty((n, nV)), np.empty(6)
        xdot, V, Vd, C, air_b, f_imu = (np.empty(nx), np.empty(nV), np.empty(nV), np.empty((3, 3)), np.empty(3),
                                        np.empty(3))
        row = np.empty(period.S_WING + filtered.size)
        try:
            status = kern.step_period(self._holder, self.step_index, x, V_c, xdot_c, u_prev, prev_valid, u, self.env,
                                      np.asarray(self.wind_ned, dtype=float), draws, rows, on, filtered, traj, V_rows,
                                      env_n, xdot, V, Vd, C, air_b, f_imu, row)
        except fallback:
            return False
        if status != period.STATUS_DONE:
            return False
        for z in used:
            z._next += 1
        # commit: the truth rows, the state, counters (as the per-period path)
        act, rec, ns = self.actuators, self.recorder, n
        self.counters.rhs_calls += 4 * ns + 1
        self.counters.physics_steps += ns
        if rec is not None:
            V_rows[ns - 1] = V
            self._record_truth(self.step_index * ns + 1, traj, V_rows, u, act.command)
        x = traj[-1]
        self.x, self.time_s = x, (self.step_index * ns + ns) * self.h
        self.step_index += 1
        self.counters.steps += 1
        t = self.time_s
        alt = self.origin.alt_m - float(x[self._i_Z])
        air = self.air = self.isa(alt)
        self.env = self._aux_env = env_n
        self._aux_u, self._aux_xb = u.copy(), x.tobytes()
        self._wind_origin = self.wind_ned
        # the auxiliary record when first read (the aux property); the next step reads these three
        self._aux, self._aux_parts = None, (t, x, V, xdot, Vd, C, air_b, self._wind_origin, air)
        self._aux_state = (x, V, xdot)
        # the PlantOutput of _measure, from the kernel's row and auxiliary record
        v, w = V[sl_v], V[sl_w]
        a = air_b
        tas = math.sqrt(a.dot(a))  # = numpy.linalg.norm(a), to the bit
        q_dyn = 0.5 * air.density_kg_m3 * tas * tas
        bias, sigma = self._noise_bias, self._noise_sigma

        def draw(i):  # the period's draw of noise source i, None when it is off
            z = noises[i]
            return z._block[rows[i]] if z.enabled else None

        def noisy(i, true, d=None):  # Noise.apply with the draw d (default: the period's, rows[i])
            d = draw(i) if d is None else d
            if d is None:
                return np.array(true, dtype=float, copy=True)
            return np.asarray(true, float) + bias[i] + d * sigma[i]

        dz = noises[period.I_DIFF]
        diff = (q_dyn + dz._bias0 + dz._block_scalars[rows[period.I_DIFF]] * dz._sigma0 if dz.enabled
                else float(q_dyn))
        p_abs = float(row[period.S_BARO])
        mag = C @ s.m_ned
        if noises[period.I_MAG].enabled:  # noisy(I_MAG, mag): (true + bias) + draw * sigma
            mag = mag + bias[period.I_MAG] + noises[period.I_MAG]._block[rows[period.I_MAG]] * sigma[period.I_MAG]
        imu = _IMU(time_s=t, accel_b_m_s2=row[period.S_ACCEL:period.S_ACCEL + 3],
                                      gyro_b_rad_s=row[period.S_GYRO:period.S_GYRO + 3],
                                      mag_b_gauss=mag, abs_pressure_pa=p_abs,
                                      diff_pressure_pa=diff, pressure_alt_m=s.isa.pressure_altitude(p_abs),
                                      temperature_c=float(row[period.S_TEMP]))
        vel_ned = C.T @ v
        gps = None
        if self.step_index % self.gps_every == 0:
            gp = row[period.S_GPS_POS:period.S_GPS_POS + 3]
            lat, lon, galt = self.origin.to_geodetic(gp[0], gp[1], gp[2])
            white = s.config.figures.gps_pos_white_m
            gps = GpsSample(time_s=t, lat_deg=lat, lon_deg=lon, alt_m=galt, vel_ned_m_s=noisy(period.I_GPS_VEL, vel_ned),
                            eph_m=float(np.hypot(*white[:2])) if s.noise_enabled else 0.1,
                            epv_m=float(white[2]) * 2 if s.noise_enabled else 0.1)
        # the truth and elastic records: built when first read (a --no-truth plant never sends
        # them), from copies of what they need, so a later step changes nothing of them
        g_n, tip_map = self.g, self._tip_map
        x_r, V_r, Vd_r, C_r, f_r = x.copy(), V.copy(), Vd.copy(), C.copy(), f_imu.copy()
        wing_draw = draw(period.I_WING)
        wing_draw = None if wing_draw is None else wing_draw.copy()  # the next period overwrites the block
        origin = self.origin

        def truth_record():
            R, eul = x_r[sl_R], x_r[sl_theta]  # (float64 views of this record's own copy)
            lat, lon, talt = origin.to_geodetic(*R)
            return _TRUTH(
                time_s=t, lat_deg=lat, lon_deg=lon, alt_m=talt, vel_ned_m_s=vel_ned,
                quat_wxyz=quaternion_from_euler(*eul), omega_b_rad_s=np.array(V_r[sl_w], copy=True), accel_b_m_s2=f_r,
                airspeed_true_m_s=tas, airspeed_indicated_m_s=tas * math.sqrt(air.density_kg_m3 / RHO0_KG_M3),
                euler_rad=np.array(eul, copy=True))

        def elastic_record():
            v_r, w_r = V_r[sl_v], V_r[sl_w]
            g_b = C_r @ np.array([0.0, 0.0, g_n])
            motion = [Vd_r[sl_v].tolist(), w_r.tolist(), v_r.tolist(), Vd_r[sl_w].tolist(), g_b.tolist()]
            xc, Vc = x_r, V_r  # (this record's own copies: its arrays are views of them)
            q_r, q_l = xc[sl_q_r], xc[sl_q_l]
            true = np.array([s._tip_specific_force_z(None, "r", q_r, Vc[sl_s_r], Vd_r[sl_s_r], motion),
                             s._tip_specific_force_z(None, "l", q_l, Vc[sl_s_l], Vd_r[sl_s_l], motion),
                             s.EI_root * float(s.U2_root @ q_r), s.EI_root * float(s.U2_root @ q_l)])
            meas = noisy(period.I_WING, true, wing_draw).tolist()
            aux_tips = dict(zip(TIP_NAMES, (x_r @ tip_map).tolist()))  # the auxiliary record's tips (x's copy)
            return _ELASTIC(
                time_s=t, q_r=q_r, q_l=q_l, xi_r=xc[sl_xi_r], xi_l=xc[sl_xi_l], s_r=Vc[sl_s_r], s_l=Vc[sl_s_l],
                eta_r=Vc[sl_eta_r], eta_l=Vc[sl_eta_l], **aux_tips, tip_accel_z_r_m_s2=meas[0],
                tip_accel_z_l_m_s2=meas[1], root_bending_moment_r_nm=meas[2], root_bending_moment_l_nm=meas[3])

        fields = dict(time_s=t, step=self.step_index, imu=imu, gps=gps, controls=act.command.copy(),
                      wing=row[period.S_WING:])
        if self.output_filter is None:
            self.output = PlantOutput._lazy(fields, truth_record, elastic_record)
        else:  # a filter reads (and may replace) every record
            self.output = PlantOutput(truth=truth_record(), elastic=elastic_record(), **fields)
        if self.output_filter is not None:
            self.output = self.output_filter(self.output)
        return True

    def _compiled_periods_free(self, m: int) -> int:
        """How many of the next ``m`` periods the compiled kernel may do: none with a
        disturbance or an output filter, none past the start of an actuator fault."""
        if m <= 0 or self.disturbance is not None or self.output_filter is not None:
            return 0
        act = self.actuators
        if act.faults:
            first = act.first_fault_after(self.time_s)
            if math.isfinite(first):
                n = self.config.substeps
                starts = np.arange(self.step_index, self.step_index + m) * n * self.h  # = (k n) h of step()
                m = int(np.searchsorted(starts, first, side="left"))
        return m

    def _noises(self) -> list:
        s = self.sensors
        return [s.accel, s.gyro, s.mag, s.baro, s.temp, s.diff, s.gps_pos, s.gps_vel, s.wing, s.wing_sensors.noise]

    def _run_compiled(self, m: int, sample_log: list | None) -> int:
        """Up to ``m`` periods in one compiled call; returns the periods done (``-m``: the kernel
        refused a state and the ``m`` periods were done by :meth:`step` instead)."""
        from . import period

        pc, kern = self._constants(), period.compiled()
        act, s, rec, n = self.actuators, self.sensors, self.recorder, self.config.substeps
        k0 = self.step_index
        gps_counts = sum(1 for k in range(k0 + 1, k0 + m + 1) if k % self.gps_every == 0)
        noises = self._noises()
        snaps = [z.snapshot() for z in noises]
        counts = [m] * len(noises)
        counts[period.I_GPS_POS] = counts[period.I_GPS_VEL] = gps_counts
        draws = tuple(z.take(c if z.enabled else 0) for z, c in zip(noises, counts))
        bias = tuple(np.ascontiguousarray(z.bias, dtype=float) for z in noises)
        sigma = tuple(np.ascontiguousarray(z.white_sigma, dtype=float) for z in noises)
        on = np.array([1 if z.enabled else 0 for z in noises], dtype=np.int64)
        wing = s.wing_sensors
        filtered = np.zeros(0) if wing.filtered is None else np.array(wing.filtered, dtype=float)
        k_lag, dmax = act.lag_factors(self.dt)
        ns, nV = self.layout.n_state, self.layout.n_velocity
        traj = np.empty((m * n, ns))
        V_rows = np.empty((m * n if rec is not None else 0, nV))
        u_rows = np.empty((m, act.u.size))
        samples = np.empty((m, period.S_WING + filtered.size))
        try:
            done, _status, _env = kern.run_periods(
                m, k0, self.x, act.u, act.target, k_lag, dmax, np.asarray(self.wind_ned, dtype=float), self.env,
                self.fa.tensors, pc, draws, bias, sigma, on, filtered, True, rec is not None, traj, V_rows, u_rows,
                samples)
        except (np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError):
            for z, snap in zip(noises, snaps):
                z.restore(snap)
            for _ in range(m):
                self.step(None)
            return -m
        if done < m:  # leave the streams where the periods done leave them
            gps_done = sum(1 for k in range(k0 + 1, k0 + done + 1) if k % self.gps_every == 0)
            for i, (z, snap) in enumerate(zip(noises, snaps)):
                z.restore(snap)
                if z.enabled:
                    z.take(gps_done if i in (period.I_GPS_POS, period.I_GPS_VEL) else done)
        if done == 0:
            return 0
        rows = done * n
        if rec is not None:
            d = np.empty((rows, N_DERIVED))
            d[:, :6] = V_rows[:rows, :6]
            d[:, 6:] = traj[:rows] @ self._tip_map
            j0 = k0 * n + 1  # the physics steps' times (k0 n + 1 + i) h, as step() writes them
            rec.append_rows(np.arange(j0, j0 + rows) * self.h, traj[:rows], np.repeat(u_rows[:done], n, axis=0),
                            act.command, d)
        self.x = traj[rows - 1].copy()
        act.u = u_rows[done - 1].copy()
        if filtered.size:
            wing.filtered = filtered
        self.step_index = k0 + done
        self.time_s = ((self.step_index - 1) * n + n) * self.h
        self.counters.steps += done
        self.counters.physics_steps += rows
        self.counters.rhs_calls += done * (4 * n + 1)
        alt = self.origin.alt_m - float(self.x[self._i_Z])
        self.air = self.isa(alt)
        self.env = self._env()
        if sample_log is not None:
            sample_log.append(samples[:done].copy())
        return done

    def sample_names(self) -> tuple:
        """Columns of the compiled periods' sensor rows (``run(sample_log=...)``)."""
        from .period import SAMPLE_NAMES

        return SAMPLE_NAMES + tuple(f"wing_{name}" for name in self.sensors.wing_set.names)

    def _derived(self, rows: np.ndarray, V_rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The truth log's derived columns of the states ``rows`` (n, n_state):
        (n, 10) = v_body (3), omega_body (3), tip deflection r/l, tip twist
        r/l (:data:`hale_sitl.runtime.recorder.DERIVED`), and the full V of
        the last row.  V = M(q)^-1 p, Eq. (10): ``V_rows`` (n, nV) if already
        known, else by the compiled kernel, one call per row (NaN when the
        solve refuses a non-finite state); the tip values are linear in x."""
        out = np.empty((rows.shape[0], N_DERIVED))
        if V_rows is not None:
            out[:, :6] = V_rows[:, :6]
            V = V_rows[-1]
        else:
            velocities, mt = self.kernel.velocities, self.fa.tensors
            V = None
            for i, row in enumerate(rows):
                try:
                    V = velocities(row, mt)
                except (np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError):
                    V = np.full(self.layout.n_velocity, np.nan)
                out[i, :6] = V[:6]
        out[:, 6:] = rows @ self._tip_map
        return out, V

    # ---------------------------------------------------------- checks
    def _check(self) -> Auxiliary:
        """Stages 3-5 on the current state: the checks of the state alone, its environment
        (``self.air``, ``self.env``), its :class:`Auxiliary` record and the checks that need it.
        Raises :class:`DivergenceError`."""
        alt, tips = self._check_state()
        self.air = self.isa(alt)
        self.env = self._env()
        aux = self._auxiliary(tips)
        self._check_air(aux)
        return aux

    def _check_state(self) -> tuple[float, list]:
        """Raise :class:`DivergenceError` if the state alone is out of bounds (non-finite, tips,
        pitch, altitude); return its altitude [m] and tip values (in :data:`TIP_NAMES` order)."""
        x, t, L = self.x, self.time_s, self.layout
        if not np.isfinite(x).all():
            if self._diverged_in_kernel:
                raise DivergenceError(t, "state", f"is not finite (kernel: {self._diverged_in_kernel})")
            bad = [L.state_names[i] for i in np.flatnonzero(~np.isfinite(x))]
            raise DivergenceError(t, "state", f"is not finite ({', '.join(bad[:6])})")
        tips = (x @ self._tip_map).tolist()
        d_r, d_l, tw_r, tw_l = tips
        lim = self._tip_deflection_limit_m
        for side, d, tw in (("r", d_r, tw_r), ("l", d_l, tw_l)):
            if abs(d) > lim:
                raise DivergenceError(t, f"tip deflection ({side})", f"{d:.2f} m beyond +-{lim:.2f} m")
            if abs(tw) > TIP_TWIST_LIMIT_RAD:
                raise DivergenceError(t, f"tip twist ({side})", f"{math.degrees(tw):.1f} deg beyond +-30 deg")
        theta = float(x[self._i_pitch])
        if abs(theta) > PITCH_LIMIT_RAD:
            raise DivergenceError(t, "pitch", f"{math.degrees(theta):.1f} deg beyond +-85 deg (Euler singularity)")
        alt = self.origin.alt_m - float(x[self._i_Z])
        if not self.isa.h[0] <= alt <= self.isa.h[-1]:
            raise DivergenceError(t, "altitude", f"{alt:.0f} m outside the standard atmosphere")
        return alt, tips

    def _auxiliary(self, tips: list) -> Auxiliary:
        """Stage 5: the derived quantities of the current state in its environment, one compiled
        call (``kernel.auxiliary``: one factorization of M(q) for V and V_dot, the NED -> body
        matrix and the air-relative velocity with the wind at the body origin of ``self.env``)."""
        x = self.x
        try:
            xdot, V, V_dot, C, air_b = self.kernel.auxiliary(self.time_s, x, self.actuators.u, self.env, self.fa.tensors)
        except (np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError) as e:
            raise DivergenceError(self.time_s, "state", f"has a singular mass matrix ({type(e).__name__}: {e})")
        self.counters.rhs_calls += 1
        # x_dot's state and inputs (step()'s compiled path)
        self._aux_env, self._aux_u, self._aux_xb = self.env, self.actuators.u.copy(), x.tobytes()
        return Auxiliary(self.time_s, x, V, xdot, V_dot, C, air_b, self._wind_origin, self.air, dict(zip(TIP_NAMES, tips)))

    def _check_air(self, aux: Auxiliary) -> None:
        """Raise :class:`DivergenceError` below the stall fraction or beyond the Mach limit."""
        t, air = self.time_s, aux.air
        a = aux.air_b_m_s
        tas = math.sqrt(a.dot(a))  # = numpy.linalg.norm(a), to the bit
        v_stall = math.sqrt(2.0 * self._weight_n / (air.density_kg_m3 * self._wing_area_m2 * CL_MAX_STALL))
        if not tas >= STALL_FRACTION * v_stall:
            raise DivergenceError(t, "airspeed", f"{tas:.1f} m/s below {STALL_FRACTION} x stall speed {v_stall:.1f} m/s")
        mach = tas / air.speed_of_sound_m_s
        if mach >= MACH_LIMIT:
            raise DivergenceError(t, "Mach number", f"{mach:.2f} >= {MACH_LIMIT}")

    # ---------------------------------------------------------- sensors
    def _measure(self, aux: Auxiliary) -> PlantOutput:
        """Stage 6: every sensor reads the auxiliary record of the state."""
        s, x, t = self.sensors, aux.x, aux.time_s
        kin = s.kinematics(t, x, aux.V, aux.V_dot, self.g, aux.wind_ned_m_s, C_ned_to_b=aux.C_ned_to_b,
                           air_b=aux.air_b_m_s)
        gps = s.gps(kin) if self.step_index % self.gps_every == 0 else None
        return PlantOutput(time_s=t, step=self.step_index, imu=s.imu(kin, aux.air), gps=gps,
                           truth=s.truth(kin, aux.air), elastic=s.elastic(kin, x, aux.tips),
                           controls=self.actuators.command.copy(), wing=s.wing_sensors.read(kin, x))

    def close(self) -> None:
        """Close the truth recorder (merge to truth.npz), its deferred rows written first."""
        if self.recorder is not None:
            self.commit_truth()
            self.recorder.close()


def make_plant(config: PlantConfig = PlantConfig(), *, aircraft_path=None, log_dir=None, rng=None,
               n_bending: int = 2, n_torsion: int = 2, fa: FlexibleAircraft | None = None) -> Plant:
    """Build a plant (and its truth recorder in ``log_dir`` if given)."""
    fa = fa if fa is not None else FlexibleAircraft.from_file(aircraft_path, n_bending, n_torsion)
    rec = TruthRecorder(log_dir, fa.layout.state_names, INPUT_NAMES) if log_dir is not None else None
    return Plant(fa, config, rng=rng, recorder=rec)


__all__ = ["DivergenceError", "Plant", "PlantConfig", "PlantOutput", "make_plant"]
