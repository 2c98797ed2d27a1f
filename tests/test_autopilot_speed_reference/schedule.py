"""Run-time reader of a gain schedule (schema ``hale-sitl/gain-schedule/1``).

Flight software: this module imports numpy and the standard library only,
never ``hale_sitl`` (the model and its analyses are for designing the gains
offline; ``hale-sitl design --speeds ... --out gains.json`` writes the file,
see docs/autopilot.md, "Gain schedule").

The control law at measured airspeed V (gain scheduling)::

    op = schedule.at(V, feedback="full")      # or "rigid"
    u  = op.u0 - op.G @ (z - z_ref)           # inputs of Eq. (43)
    c  = clip(u / schedule.input_scale, schedule.lower, schedule.upper)

with z the measured variables (``measured_names``: positions, Euler angles,
elastic coordinates, body velocities and rates, elastic rates) and z_ref the
trim op.z0 with the autopilot's own references for X, Y, Z and psi (along
track X advances with the ground speed).  ``at`` interpolates z0, u0, G and
the trim pitch linearly in speed between neighbouring designs and holds the
end designs outside their range.

Every error while loading is a :class:`ScheduleError` naming the file and
the field, e.g. ``gains.json: designs[2].full.G has shape (7, 27), expected
(7, 28)``.
"""

from __future__ import annotations

import bisect
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SCHEMA = "hale-sitl/gain-schedule/1"
FEEDBACKS = ("full", "rigid")
N_INPUTS = 7


class ScheduleError(ValueError):
    """A gain schedule is malformed or does not fit this aircraft/plant; the message names file and field."""


@dataclass(frozen=True, eq=False)
class OperatingPoint:
    """The scheduled trim and gains at one speed (arrays are read-only)."""

    speed_m_s: float
    """Speed the point was evaluated at (after clamping to the designed range) [m/s]."""
    z0: np.ndarray
    """Trim of the measured variables (nz,), order of ``GainSchedule.measured_names``."""
    u0: np.ndarray
    """Trim inputs of Eq. (43) (7,): thrust per engine [N], dhat_a, dhat_e, dhat_r."""
    G: np.ndarray
    """Gains (7, nz): u = u0 - G (z - z_ref)."""
    pitch_rad: float
    """Trim pitch angle [rad]."""


class _Doc:
    """Typed access to one JSON object that names the file and field in every error."""

    def __init__(self, value, where: str, source: str):
        self.v, self.where, self.source = value, where, source

    def fail(self, msg: str, where: str | None = None):
        raise ScheduleError(f"{self.source}: {self.where if where is None else where} {msg}")

    def _name(self, key) -> str:
        if isinstance(key, int):
            return f"{self.where}[{key}]"
        return f"{self.where}.{key}" if self.where else key

    def get(self, key) -> "_Doc":
        if isinstance(key, int):
            return _Doc(self.v[key], self._name(key), self.source)
        if not isinstance(self.v, dict):
            self.fail("must be an object")
        if key not in self.v:
            self.fail("is missing", self._name(key))
        return _Doc(self.v[key], self._name(key), self.source)

    def object(self, key) -> "_Doc":
        d = self.get(key)
        if not isinstance(d.v, dict):
            d.fail(f"must be an object (got {type(d.v).__name__})")
        return d

    def list(self, key) -> "_Doc":
        d = self.get(key)
        if not isinstance(d.v, list):
            d.fail(f"must be a list (got {type(d.v).__name__})")
        return d

    def string(self, key) -> str:
        d = self.get(key)
        if not isinstance(d.v, str):
            d.fail(f"must be a string (got {d.v!r})")
        return d.v

    def integer(self, key, *, ge: int = 0) -> int:
        d = self.get(key)
        if isinstance(d.v, bool) or not isinstance(d.v, int):
            d.fail(f"must be an integer (got {d.v!r})")
        if d.v < ge:
            d.fail(f"must be >= {ge} (got {d.v})")
        return d.v

    def number(self, key, *, gt: float | None = None, ge: float | None = None) -> float:
        d = self.get(key)
        if isinstance(d.v, bool) or not isinstance(d.v, (int, float)):
            d.fail(f"must be a number (got {d.v!r})")
        x = float(d.v)
        if not math.isfinite(x):
            d.fail(f"is not finite ({x})")
        if gt is not None and not x > gt:
            d.fail(f"must be > {gt} (got {x})")
        if ge is not None and not x >= ge:
            d.fail(f"must be >= {ge} (got {x})")
        return x

    def array(self, key, shape: tuple[int, ...]) -> np.ndarray:
        d = self.get(key)
        try:
            a = np.array(d.v)
        except (TypeError, ValueError):  # ragged
            a = None
        if a is None or a.dtype.kind not in "iuf":
            d.fail(f"must be an array of numbers of shape {shape}")
        a = a.astype(float)
        if a.shape != shape:
            d.fail(f"has shape {a.shape}, expected {shape}")
        bad = np.argwhere(~np.isfinite(a))
        if bad.size:
            idx = "".join(f"[{int(i)}]" for i in bad[0])
            d.fail(f"is not finite ({a[tuple(bad[0])]})", f"{d.where}{idx}")
        a.setflags(write=False)
        return a

    def names(self, key, n: int | None = None) -> tuple[str, ...]:
        d = self.list(key)
        if not all(isinstance(e, str) and e for e in d.v):
            d.fail("must be a list of non-empty strings")
        if n is not None and len(d.v) != n:
            d.fail(f"has {len(d.v)} names, expected {n}")
        if len(set(d.v)) != len(d.v):
            dup = next(e for e in d.v if d.v.count(e) > 1)
            d.fail(f"names {dup!r} twice")
        return tuple(d.v)


def _short(fp: str) -> str:
    return fp[:8] + "..."


class GainSchedule:
    """A gain schedule over airspeed, validated on loading; see the module docstring."""

    measured_names: tuple[str, ...]
    input_names: tuple[str, ...]
    speeds_m_s: np.ndarray
    altitude_m: float
    altitude_band_m: tuple[float, float]
    n_bending: int
    n_torsion: int
    mass_kg: float
    half_span_m: float
    tip_bending_shape: np.ndarray
    tip_torsion_shape: np.ndarray
    input_scale: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    aircraft_name: str
    fingerprint: str
    document: dict
    source: str

    # ------------------------------------------------------------ loading
    @classmethod
    def load(cls, path_or_doc) -> "GainSchedule":
        """Read and validate a schedule from a path (str or Path) or an already parsed dict."""
        if isinstance(path_or_doc, dict):
            doc, source = path_or_doc, "<dict>"
        else:
            source = str(path_or_doc)
            try:
                text = Path(path_or_doc).read_text()
            except OSError as exc:
                raise ScheduleError(f"{source}: cannot read the gain schedule ({exc.strerror})") from exc
            try:
                doc = json.loads(text)
            except ValueError as exc:
                raise ScheduleError(f"{source}: not valid JSON ({exc})") from exc
            if not isinstance(doc, dict):
                raise ScheduleError(f"{source}: must be a JSON object (got {type(doc).__name__})")
        self = cls.__new__(cls)
        self._read(_Doc(doc, "", source))
        return self

    def _read(self, top: _Doc) -> None:
        self.document, self.source = top.v, top.source
        schema = top.get("schema").v
        if schema != SCHEMA:
            raise ScheduleError(f"{self.source}: schema {schema!r} is not {SCHEMA}")
        ac = top.object("aircraft")
        self.aircraft_name = ac.string("name")
        self.fingerprint = ac.string("fingerprint")
        if not re.fullmatch(r"[0-9a-f]{64}", self.fingerprint):
            ac.get("fingerprint").fail("must be 64 lower-case hex digits (sha256)")
        self.mass_kg = ac.number("mass_kg", gt=0.0)
        self.n_bending = ac.integer("n_bending")
        self.n_torsion = ac.integer("n_torsion")
        self.half_span_m = ac.number("half_span_m", gt=0.0)
        self.tip_bending_shape = ac.array("tip_bending_shape", (self.n_bending,))
        self.tip_torsion_shape = ac.array("tip_torsion_shape", (self.n_torsion,))

        self.altitude_m = top.number("altitude_m")
        band = top.array("altitude_band_m", (2,))
        self.altitude_band_m = (float(band[0]), float(band[1]))
        if not band[0] <= self.altitude_m <= band[1]:
            top.get("altitude_band_m").fail(f"{self.altitude_band_m} does not contain altitude_m = {self.altitude_m}")

        nz = 2 * (6 + 2 * self.n_bending + 2 * self.n_torsion)  # [displacements, velocities] of both half-wings
        self.measured_names = top.names("measured_names", nz)
        self.input_names = top.names("input_names", N_INPUTS)
        self._index = {n: i for i, n in enumerate(self.measured_names)}

        act = top.object("actuators")
        self.input_scale = act.array("input_scale", (N_INPUTS,))
        if np.any(self.input_scale <= 0):
            act.get("input_scale").fail(f"must be > 0 (got {self.input_scale.tolist()})")
        self.lower = act.array("lower", (N_INPUTS,))
        self.upper = act.array("upper", (N_INPUTS,))
        if np.any(self.lower >= self.upper):
            act.get("lower").fail(f"must be below upper (got {self.lower.tolist()} vs {self.upper.tolist()})")
        self.actuator_lags_s = (act.number("thrust_tau_s", ge=0.0), act.number("surface_tau_s", ge=0.0))
        self.actuator_rates_per_s = (act.number("thrust_rate_per_s", gt=0.0),
                                     act.number("surface_rate_per_s", gt=0.0))

        designs = top.list("designs")
        if len(designs.v) < 1:
            designs.fail("must hold at least one design")
        speeds, z0, u0, pitch, gains = [], [], [], [], {f: [] for f in FEEDBACKS}
        for i in range(len(designs.v)):
            d = designs.get(i)
            if not isinstance(d.v, dict):
                d.fail("must be an object")
            v = d.number("speed_m_s", gt=0.0)
            if speeds and not v > speeds[-1]:
                raise ScheduleError(f"{self.source}: designs: speeds must increase ({v} after {speeds[-1]}) "
                                    f"at designs[{i}].speed_m_s")
            speeds.append(v)
            d.number("density_kg_m3", gt=0.0)
            d.number("speed_of_sound_m_s", gt=0.0)
            tr = d.object("trim")
            pitch.append(tr.number("pitch_rad"))
            z0.append(tr.array("z0", (nz,)))
            u0.append(tr.array("u0", (N_INPUTS,)))
            for f in FEEDBACKS:
                gains[f].append(d.object(f).array("G", (N_INPUTS, nz)))

        def stack(rows):
            a = np.array(rows, dtype=float)
            a.setflags(write=False)
            return a

        self.speeds_m_s = stack(speeds)
        self._speeds = list(speeds)  # bisect on a list: no numpy call per lookup
        self._pitch = list(pitch)
        self._z0 = stack(z0)
        self._u0 = stack(u0)
        self._G = {f: stack(g) for f, g in gains.items()}
        self._recent: dict = {}  # (speed, feedback) -> OperatingPoint of the last few calls (read-only arrays)
        self.estimator = self._read_estimator(top, designs) if "estimator" in top.v else None
        """The Kalman filter designed beside the LQR (:class:`EstimatorSchedule`), None if absent."""
        # slopes between neighbouring designs, per metre per second (empty for one design)
        dv = np.diff(self.speeds_m_s)
        self._dz0 = np.diff(self._z0, axis=0) / dv[:, None]
        self._du0 = np.diff(self._u0, axis=0) / dv[:, None]
        self._dG = {f: np.diff(g, axis=0) / dv[:, None, None] for f, g in self._G.items()}
        # the points at the design speeds themselves: returned as they are (read-only views)
        self._at_design = {f: [OperatingPoint(speeds[k], self._z0[k], self._u0[k], self._G[f][k], pitch[k])
                               for k in range(len(speeds))] for f in FEEDBACKS}

    def _read_estimator(self, top: _Doc, designs: _Doc) -> "EstimatorSchedule":
        est = top.object("estimator")
        dt = est.number("dt_s", gt=0.0)
        states = est.names("state_names")
        meas = est.names("measurement_names")
        n_model = est.integer("n_model", ge=1)
        wing = est.names("wing_channels")
        N, m = len(states), len(meas)
        if n_model > N or N - n_model != len(wing) or m < len(wing):
            est.fail(f"sizes do not fit: {N} states ({n_model} of the model), {m} measurements, "
                     f"{len(wing)} wing channels")
        shapes = {"A_d": (N, N), "B_d": (N, N_INPUTS), "C": (m, N), "D": (m, N_INPUTS), "Q_d": (N, N),
                  "R": (m, m), "K": (N, m), "P_prior": (N, N), "P_post": (N, N), "y0": (m,)}
        per = {k: [] for k in shapes}
        for i in range(len(designs.v)):
            e = designs.get(i).object("estimator")
            for k, shape in shapes.items():
                per[k].append(e.array(k, shape))
        R = np.array(per["R"])
        if np.any(np.diagonal(R, axis1=1, axis2=2) <= 0):
            est.fail("R must have a positive diagonal at every design", "designs[*].estimator.R")
        return EstimatorSchedule(self.speeds_m_s, dt, states, meas, n_model, wing,
                                 {k: np.array(v, dtype=float) for k, v in per.items()})

    # ------------------------------------------------------------ queries
    def at(self, speed_m_s: float, feedback: str = "full") -> OperatingPoint:
        """Trim and gains at measured airspeed ``speed_m_s`` [m/s], linear in speed, held beyond the ends.

        ``feedback``: "full" (full-state LQR on the complete model) or "rigid" (the quasi-rigid
        design of Table 6, rigid-body feedback only).  Raises :class:`ScheduleError` for an
        unknown feedback or a non-finite speed.
        """
        key = (speed_m_s, feedback)
        hit = self._recent.get(key)
        if hit is not None:  # the controller and the estimator ask for the same speed every step
            return hit
        op = self._at(speed_m_s, feedback)
        if len(self._recent) >= 8:
            self._recent.clear()
        self._recent[key] = op
        return op

    def _at(self, speed_m_s: float, feedback: str) -> OperatingPoint:
        pts = self._at_design.get(feedback)
        if pts is None:
            raise ScheduleError(f"{self.source}: unknown feedback {feedback!r} (expected 'full' or 'rigid')")
        v = float(speed_m_s)
        if not math.isfinite(v):
            raise ScheduleError(f"{self.source}: airspeed is not finite ({v})")
        s = self._speeds
        if v <= s[0]:
            return pts[0]
        if v >= s[-1]:
            return pts[-1]
        k = bisect.bisect_right(s, v) - 1
        h = v - s[k]
        if h == 0.0:
            return pts[k]
        G = self._dG[feedback][k] * h
        G += self._G[feedback][k]
        z0 = self._dz0[k] * h
        z0 += self._z0[k]
        u0 = self._du0[k] * h
        u0 += self._u0[k]
        for a in (G, z0, u0):
            a.setflags(write=False)
        w = h / (s[k + 1] - s[k])
        return OperatingPoint(v, z0, u0, G, self._pitch[k] + w * (self._pitch[k + 1] - self._pitch[k]))

    def index(self, name: str) -> int:
        """Position of a measured variable in z (``measured_names``)."""
        try:
            return self._index[name]
        except KeyError:
            raise ScheduleError(f"{self.source}: no measured variable {name!r} "
                                f"(measured_names: {', '.join(self.measured_names)})") from None

    def check_compatible(self, *, n_bending: int | None = None, n_torsion: int | None = None,
                         altitude_m: float | None = None, fingerprint: str | None = None) -> None:
        """Raise :class:`ScheduleError` saying every way the schedule does not fit; None if it does."""
        problems = []
        nb = self.n_bending if n_bending is None else int(n_bending)
        nt = self.n_torsion if n_torsion is None else int(n_torsion)
        if (nb, nt) != (self.n_bending, self.n_torsion):
            problems.append(f"{self.source} was designed for {self.n_bending} bending + {self.n_torsion} torsion "
                            f"modes per half-wing; the plant sends {nb} + {nt}")
        if altitude_m is not None:
            lo, hi = self.altitude_band_m
            h = float(altitude_m)
            if not lo <= h <= hi:
                problems.append(f"{self.source}: altitude {h:.0f} m is outside the gains' band {lo:.0f}..{hi:.0f} m")
        if fingerprint is not None and fingerprint != self.fingerprint:
            problems.append(f"{self.source} was designed for aircraft {self.aircraft_name} "
                            f"(fingerprint {_short(self.fingerprint)}), not this one ({_short(str(fingerprint))})")
        if problems:
            raise ScheduleError("; ".join(problems))

    def __repr__(self) -> str:
        return (f"GainSchedule({self.source!r}, aircraft {self.aircraft_name!r}, "
                f"{self.n_bending}+{self.n_torsion} modes, {len(self._speeds)} designs "
                f"{self._speeds[0]:g}..{self._speeds[-1]:g} m/s at {self.altitude_m:.0f} m)")


@dataclass(frozen=True, eq=False)
class FilterPoint:
    """The Kalman filter's matrices at one speed (see hale_sitl/analysis/estimator.py)."""

    speed_m_s: float
    A_d: np.ndarray
    B_d: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Q_d: np.ndarray
    R: np.ndarray
    K: np.ndarray
    P_prior: np.ndarray
    P_post: np.ndarray
    y0: np.ndarray


class EstimatorSchedule:
    """The steady-state Kalman filters of a gain schedule, interpolated in airspeed like the gains."""

    def __init__(self, speeds, dt_s, state_names, measurement_names, n_model, wing_channels, arrays) -> None:
        self.speeds_m_s = np.asarray(speeds, float)
        self.dt_s = float(dt_s)
        self.state_names = tuple(state_names)
        self.measurement_names = tuple(measurement_names)
        self.n_model = int(n_model)
        self.wing_channels = tuple(wing_channels)
        self.arrays = arrays
        self._speeds = list(self.speeds_m_s)

    def at(self, speed_m_s: float) -> FilterPoint:
        """Matrices at ``speed_m_s``, linear in speed between designs, held beyond the ends."""
        v = float(speed_m_s)
        s = self._speeds
        if not math.isfinite(v) or v <= s[0]:
            k, w = 0, 0.0
        elif v >= s[-1]:
            k, w = len(s) - 1, 0.0
        else:
            k = bisect.bisect_right(s, v) - 1
            w = (v - s[k]) / (s[k + 1] - s[k])
        a = self.arrays
        if w == 0.0:
            return FilterPoint(s[k], *(a[n][k] for n in _FILTER_FIELDS))
        return FilterPoint(v, *((1.0 - w) * a[n][k] + w * a[n][k + 1] for n in _FILTER_FIELDS))

    def design(self, k: int) -> FilterPoint:
        """The matrices of design ``k`` as stored."""
        return FilterPoint(self._speeds[k], *(self.arrays[n][k] for n in _FILTER_FIELDS))


_FILTER_FIELDS = ("A_d", "B_d", "C", "D", "Q_d", "R", "K", "P_prior", "P_post", "y0")

__all__ = ["FEEDBACKS", "SCHEMA", "EstimatorSchedule", "FilterPoint", "GainSchedule", "OperatingPoint",
           "ScheduleError"]
