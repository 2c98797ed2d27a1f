"""Aircraft definition: a TOML file loaded into frozen dataclasses, validated once.

Every error names the file and the field at fault, e.g.
``shampo.toml: wing.stations.EI_Nm2[3] must be > 0 (got -1.0)``.

Frames and conventions (see docs/aircraft_format.md for the whole format):

* body axes xyz: x forward, y right, z down, origin o on the wing root where
  the half-wing axes x_r y_r z_r and x_l y_l z_l start (Fig. 1 of the paper);
* the right half-wing axes come from xyz by ``dihedral_rotation_deg`` about
  x, then ``sweep_rotation_deg`` about z' (Eq. 42); the left half-wing is the
  mirror image, so a right-wing point (x, y, z) in x_r y_r z_r is the point
  (-x, y, z) in x_l y_l z_l;
* wing data are given for the RIGHT half-wing in its own axes, y along the
  elastic axis (0 at the root, ``half_length_m`` at the tip), chordwise
  offsets positive FORWARD of the elastic axis, z positive down.
"""

from __future__ import annotations

import re

import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np


class AircraftError(ValueError):
    """An aircraft file is wrong; the message names the file and field."""


@dataclass(frozen=True)
class WingStations:
    """Spanwise distributions at stations y_m (right half-wing axes)."""

    y_m: np.ndarray
    mass_kg_m: np.ndarray
    """Distributed structural + non-structural mass per unit span [kg/m]."""
    cg_offset_m: np.ndarray
    """Section centre of mass ahead of the elastic axis [m]."""
    torsional_inertia_kg_m: np.ndarray
    """Section mass moment of inertia about the elastic axis per span [kg m^2/m]."""
    EI_Nm2: np.ndarray
    GJ_Nm2: np.ndarray
    chord_m: np.ndarray
    ac_offset_m: np.ndarray
    """Quarter-chord (aerodynamic centre) ahead of the elastic axis [m]."""
    CL0: np.ndarray
    CLalpha: np.ndarray
    """Lift-curve slope [1/rad]."""
    CD0: np.ndarray
    CDalpha: np.ndarray
    Cm_ac: np.ndarray
    """Section moment coefficient about the quarter chord, nose-up positive."""


@dataclass(frozen=True)
class PointMass:
    name: str
    mass_kg: float
    position_m: np.ndarray
    """Right-wing axes if ``on == 'wing'`` (mirrored onto the left wing), body axes if 'body'."""
    on: str
    inertia_kg_m2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Own principal moments (body axes) of a body-fixed mass [kg m^2]."""


@dataclass(frozen=True)
class Engine:
    pair: int
    """1..4, 1 innermost; engines r_j and l_j share the thrust input T_j."""
    position_m: np.ndarray
    """Thrust line point of the right engine, right-wing axes [m]."""
    mass_kg: float
    max_thrust_N: float


@dataclass(frozen=True)
class Surface:
    """A rigid lifting surface (horizontal or vertical stabiliser)."""

    position_m: np.ndarray
    """Quarter-chord point at the surface's mid-span, body axes [m]."""
    span_m: float
    chord_m: float
    CL0: float
    CLalpha: float
    CD0: float
    CDalpha: float
    Cm_ac: float
    control_max: float
    """Largest |dhat| of its control surface (elevator or rudder)."""
    n_strips: int


@dataclass(frozen=True)
class Wing:
    half_length_m: float
    dihedral_rotation_deg: float
    sweep_rotation_deg: float
    stations: WingStations
    aileron_y_m: tuple[float, float]
    aileron_max: float
    n_strips: int
    stiffness_damping_s: float
    """Structural damping D = c K, c [s] (zero in the paper)."""
    modal_bending_N_m: np.ndarray | None = None
    modal_torsion_Nm_rad: np.ndarray | None = None


@dataclass(frozen=True)
class WingSensorSpec:
    """One wing-mounted sensor of the aircraft file's ``[[wing_sensor]]`` table (docs/aircraft_format.md).

    ``kind`` "accel": normal specific force [m/s^2] along the deformed section's local normal (wing z,
    down), at spanwise station ``y_m`` of the elastic axis and ``x_m`` forward of it; "strain": bending
    moment EI w'' [N m] at station ``y_m``.  ``side`` "both" is one sensor per half-wing (channels
    ``NAME_r`` and ``NAME_l``, the left one the mirror image).
    """

    name: str
    kind: str
    side: str
    y_m: float
    x_m: float
    white_sigma: float
    """1-sigma white noise per sample, in the sensor's unit."""
    bias_sigma: float
    """1-sigma of the turn-on bias (drawn once per run)."""
    bandwidth_hz: float
    """First-order low-pass corner of the sensor and its anti-alias filter [Hz]."""

    @property
    def channels(self) -> tuple[tuple[str, str], ...]:
        """(channel name, side 'r' | 'l') of each channel this sensor gives."""
        sides = ("r", "l") if self.side == "both" else (self.side[0],)
        return tuple((f"{self.name}_{s}" if self.side == "both" else self.name, s) for s in sides)


@dataclass(frozen=True)
class Aircraft:
    name: str
    description: str
    wing: Wing
    point_masses: tuple[PointMass, ...]
    engines: tuple[Engine, ...]
    horizontal_tail: Surface
    vertical_tail: Surface
    source: str = ""
    wing_sensors: tuple[WingSensorSpec, ...] = ()
    """Wing-mounted sensors (accelerometers, strain gauges), in channel order."""
    aero_model: str = "present"
    """Strip force axes (docs/model.md): "present", lift and drag perpendicular / parallel to the local
    inflow; "paper", Eqs. (13), (16), (18), (20) as written, the forces rotated by the local angle of
    attack including the torsion twist."""

    @property
    def C_r(self) -> np.ndarray:
        """Direction cosines from body axes to right half-wing axes, Eq. (42)."""
        return wing_rotation(self.wing.dihedral_rotation_deg, self.wing.sweep_rotation_deg)

    @property
    def C_l(self) -> np.ndarray:
        """Direction cosines from body axes to left half-wing axes (mirror of C_r)."""
        return np.diag([-1.0, 1.0, 1.0]) @ self.C_r @ np.diag([1.0, -1.0, 1.0])


def wing_rotation(about_x_deg: float, about_z_deg: float) -> np.ndarray:
    """DCM of a rotation about x, then about the new z' (Eq. 42)."""
    a, b = np.radians(about_x_deg), np.radians(about_z_deg)
    rx = np.array([[1, 0, 0], [0, np.cos(a), np.sin(a)], [0, -np.sin(a), np.cos(a)]])
    rz = np.array([[np.cos(b), np.sin(b), 0], [-np.sin(b), np.cos(b), 0], [0, 0, 1]])
    return rz @ rx


# ---------------------------------------------------------------- loading
class _Reader:
    """Typed access to a TOML table that names the field in every error."""

    def __init__(self, table: dict, where: str, source: str):
        self.t, self.where, self.source = table, where, source

    def _name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key: str, msg: str):
        raise AircraftError(f"{self.source}: {self._name(key)} {msg}")

    def has(self, key: str) -> bool:
        return key in self.t

    def sub(self, key: str) -> "_Reader":
        v = self.t.get(key)
        if not isinstance(v, dict):
            self.fail(key, "is missing (expected a table)" if v is None else "must be a table")
        return _Reader(v, self._name(key), self.source)

    def number(self, key: str, default=None, *, gt=None, ge=None, le=None, lt=None) -> float:
        if key not in self.t:
            if default is None:
                self.fail(key, "is missing")
            return float(default)
        v = self.t[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(key, f"must be a number (got {v!r})")
        v = float(v)
        _check_bounds(self, key, v, gt, ge, le, lt)
        return v

    def integer(self, key: str, default=None, *, ge=None, le=None) -> int:
        if key not in self.t:
            if default is None:
                self.fail(key, "is missing")
            return int(default)
        v = self.t[key]
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(key, f"must be an integer (got {v!r})")
        _check_bounds(self, key, v, None, ge, le, None)
        return v

    def string(self, key: str, default=None, choices=None) -> str:
        v = self.t.get(key, default)
        if v is None:
            self.fail(key, "is missing")
        if not isinstance(v, str):
            self.fail(key, f"must be a string (got {v!r})")
        if choices and v not in choices:
            self.fail(key, f"must be one of {choices} (got {v!r})")
        return v

    def array(self, key: str, length=None, *, gt=None, ge=None, default=None) -> np.ndarray:
        if key not in self.t:
            if default is None:
                self.fail(key, "is missing")
            return np.array(default, dtype=float)
        v = self.t[key]
        if not isinstance(v, list) or not all(isinstance(e, (int, float)) and not isinstance(e, bool) for e in v):
            self.fail(key, "must be an array of numbers")
        a = np.array(v, dtype=float)
        if length is not None and a.size != length:
            self.fail(key, f"must have {length} entries (got {a.size})")
        if not np.all(np.isfinite(a)):
            self.fail(key, "must be finite")
        for i, e in enumerate(a):
            if gt is not None and not e > gt:
                self.fail(f"{key}[{i}]", f"must be > {gt} (got {e})")
            if ge is not None and not e >= ge:
                self.fail(f"{key}[{i}]", f"must be >= {ge} (got {e})")
        return a

    def matrix(self, key: str, n: int) -> np.ndarray:
        v = self.t.get(key)
        try:
            a = np.array(v, dtype=float)
        except (TypeError, ValueError):
            self.fail(key, "must be a square array of numbers")
        if a.shape != (n, n):
            self.fail(key, f"must be {n}x{n} (got shape {a.shape})")
        if not np.allclose(a, a.T):
            self.fail(key, "must be symmetric")
        if np.any(np.linalg.eigvalsh(a) <= 0):
            self.fail(key, "must be positive definite")
        return a

    def tables(self, key: str) -> list["_Reader"]:
        v = self.t.get(key, [])
        if not isinstance(v, list) or not all(isinstance(e, dict) for e in v):
            self.fail(key, "must be an array of tables ([[...]])")
        return [_Reader(e, f"{self._name(key)}[{i}]", self.source) for i, e in enumerate(v)]

    def unknown_keys(self, allowed: set[str]):
        extra = set(self.t) - allowed
        if extra:
            self.fail(sorted(extra)[0], "is not a known field")


def _check_bounds(r: _Reader, key, v, gt, ge, le, lt):
    if not np.isfinite(v):
        r.fail(key, f"must be finite (got {v})")
    if gt is not None and not v > gt:
        r.fail(key, f"must be > {gt} (got {v})")
    if ge is not None and not v >= ge:
        r.fail(key, f"must be >= {ge} (got {v})")
    if le is not None and not v <= le:
        r.fail(key, f"must be <= {le} (got {v})")
    if lt is not None and not v < lt:
        r.fail(key, f"must be < {lt} (got {v})")


_STATION_FIELDS = (
    "y_m mass_kg_m cg_offset_m torsional_inertia_kg_m EI_Nm2 GJ_Nm2 chord_m ac_offset_m "
    "CL0 CLalpha CD0 CDalpha Cm_ac"
).split()


def _read_stations(r: _Reader, half_length: float) -> WingStations:
    r.unknown_keys(set(_STATION_FIELDS))
    y = r.array("y_m")
    n = y.size
    if n < 2:
        r.fail("y_m", "needs at least two stations")
    if y[0] != 0.0 or not np.isclose(y[-1], half_length):
        r.fail("y_m", f"must run from 0 to wing.half_length_m = {half_length} (got {y[0]} .. {y[-1]})")
    if np.any(np.diff(y) <= 0):
        r.fail("y_m", "must be strictly increasing")
    positive = {"mass_kg_m", "EI_Nm2", "GJ_Nm2", "chord_m", "torsional_inertia_kg_m"}
    vals = {}
    for name in _STATION_FIELDS[1:]:
        vals[name] = r.array(name, n, gt=0.0 if name in positive else None)
    st = WingStations(y_m=y, **vals)
    # two-point chordwise mass model needs I_ea >= m e^2 (radius of gyration is real)
    short = st.torsional_inertia_kg_m - st.mass_kg_m * st.cg_offset_m**2
    bad = np.flatnonzero(short < 0)
    if bad.size:
        i = int(bad[0])
        r.fail(f"torsional_inertia_kg_m[{i}]", f"must be >= mass_kg_m * cg_offset_m^2 = "
               f"{st.mass_kg_m[i] * st.cg_offset_m[i] ** 2:.4g} (got {st.torsional_inertia_kg_m[i]})")
    return st


def _read_surface(r: _Reader, control: str) -> Surface:
    r.unknown_keys({"position_m", "span_m", "chord_m", "CL0", "CLalpha", "CD0", "CDalpha", "Cm_ac",
                    f"{control}_max", "n_strips"})
    return Surface(
        position_m=r.array("position_m", 3),
        span_m=r.number("span_m", gt=0),
        chord_m=r.number("chord_m", gt=0),
        CL0=r.number("CL0", 0.0),
        CLalpha=r.number("CLalpha", gt=0),
        CD0=r.number("CD0", 0.0, ge=0),
        CDalpha=r.number("CDalpha", 0.0),
        Cm_ac=r.number("Cm_ac", 0.0),
        control_max=r.number(f"{control}_max", gt=0),
        n_strips=r.integer("n_strips", 6, ge=1, le=100),
    )


def parse_aircraft(data: dict, source: str = "<aircraft>") -> Aircraft:
    """Build and validate an :class:`Aircraft` from a parsed TOML document."""
    top = _Reader(data, "", source)
    top.unknown_keys({"name", "description", "wing", "point_mass", "engine", "horizontal_tail", "vertical_tail",
                      "wing_sensor", "aero_model"})
    w = top.sub("wing")
    w.unknown_keys({"half_length_m", "dihedral_rotation_deg", "sweep_rotation_deg", "stations", "aileron_y_m",
                    "aileron_max", "n_strips", "stiffness_damping_s", "modal_stiffness"})
    half = w.number("half_length_m", gt=0)
    stations = _read_stations(w.sub("stations"), half)
    ail = w.array("aileron_y_m", 2, ge=0.0)
    if not (ail[0] < ail[1] <= half):
        w.fail("aileron_y_m", f"must be [inboard, outboard] within 0..{half} (got {list(ail)})")
    modal_b = modal_t = None
    if w.has("modal_stiffness"):
        ms = w.sub("modal_stiffness")
        ms.unknown_keys({"bending_N_m", "torsion_Nm_rad"})
        nb = len(ms.t.get("bending_N_m", []))
        nt = len(ms.t.get("torsion_Nm_rad", []))
        modal_b = ms.matrix("bending_N_m", nb)
        modal_t = ms.matrix("torsion_Nm_rad", nt)
    wing = Wing(
        half_length_m=half,
        dihedral_rotation_deg=w.number("dihedral_rotation_deg", 0.0, ge=-30, le=30),
        sweep_rotation_deg=w.number("sweep_rotation_deg", 0.0, ge=-45, le=45),
        stations=stations,
        aileron_y_m=(float(ail[0]), float(ail[1])),
        aileron_max=w.number("aileron_max", gt=0),
        n_strips=w.integer("n_strips", 24, ge=2, le=400),
        stiffness_damping_s=w.number("stiffness_damping_s", 0.0, ge=0),
        modal_bending_N_m=modal_b,
        modal_torsion_Nm_rad=modal_t,
    )
    masses = []
    for pm in top.tables("point_mass"):
        pm.unknown_keys({"name", "mass_kg", "position_m", "on", "inertia_kg_m2"})
        on = pm.string("on", choices=("wing", "body"))
        pos = pm.array("position_m", 3)
        if on == "wing" and not (0.0 <= pos[1] <= half):
            pm.fail("position_m", f"y must lie on the half-wing, 0..{half} (got {pos[1]})")
        inertia = pm.array("inertia_kg_m2", 3, ge=0.0, default=[0.0, 0.0, 0.0])
        if on == "wing" and np.any(inertia):
            pm.fail("inertia_kg_m2", "is only supported for body-fixed masses")
        masses.append(PointMass(pm.string("name"), pm.number("mass_kg", gt=0), pos, on, inertia))
    engines = []
    for e in top.tables("engine"):
        e.unknown_keys({"pair", "position_m", "mass_kg", "max_thrust_N"})
        pos = e.array("position_m", 3)
        if not (0.0 <= pos[1] <= half):
            e.fail("position_m", f"y must lie on the half-wing, 0..{half} (got {pos[1]})")
        engines.append(Engine(e.integer("pair", ge=1, le=4), pos, e.number("mass_kg", ge=0),
                              e.number("max_thrust_N", gt=0)))
    sensors, channel_names = [], set()
    for ws in top.tables("wing_sensor"):
        ws.unknown_keys({"name", "kind", "side", "y_m", "x_m", "white_sigma", "bias_sigma", "bandwidth_hz"})
        name = ws.string("name")
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]{0,23}", name):
            ws.fail("name", f"must be a letter then letters, digits or _ (at most 24), got {name!r}")
        kind = ws.string("kind", choices=("accel", "strain"))
        spec = WingSensorSpec(
            name=name, kind=kind, side=ws.string("side", "both", choices=("both", "right", "left")),
            y_m=ws.number("y_m", ge=0.0, le=half),
            x_m=ws.number("x_m", 0.0, ge=-5.0, le=5.0) if kind == "accel" else 0.0,
            white_sigma=ws.number("white_sigma", ge=0.0), bias_sigma=ws.number("bias_sigma", 0.0, ge=0.0),
            bandwidth_hz=ws.number("bandwidth_hz", gt=0.0, le=1e4))
        if kind == "strain" and ws.has("x_m"):
            ws.fail("x_m", "applies to accelerometers only (a strain gauge measures the section's bending moment)")
        for ch, _side in spec.channels:
            if ch in channel_names:
                ws.fail("name", f"gives channel {ch!r} twice")
            channel_names.add(ch)
        sensors.append(spec)
    if sum(len(s.channels) for s in sensors) > 58:
        top.fail("wing_sensor", "gives more than 58 channels (one WINGSENS message carries 58)")
    pairs = sorted(e.pair for e in engines)
    if pairs != [1, 2, 3, 4]:
        top.fail("engine", f"must list exactly one right-wing engine for each pair 1..4 (got pairs {pairs})")
    return Aircraft(
        name=top.string("name"),
        description=top.string("description", ""),
        wing=wing,
        point_masses=tuple(masses),
        engines=tuple(sorted(engines, key=lambda e: e.pair)),
        horizontal_tail=_read_surface(top.sub("horizontal_tail"), "elevator"),
        vertical_tail=_read_surface(top.sub("vertical_tail"), "rudder"),
        source=source,
        wing_sensors=tuple(sensors),
        aero_model=top.string("aero_model", "present", choices=AERO_MODELS),
    )


BUNDLED = "shampo.toml"
AERO_MODELS = ("present", "paper")


BUNDLED_ALTERNATIVES = ("shampo_coupled",)
"""Other aircraft shipped in hale_sitl/data, loaded by name (``--aircraft shampo_coupled``): the
earlier default, whose wing pods and engines sit off the elastic axis (strong rigid-elastic
coupling; it flutters at 60.4 m/s at 18 km, and on it a quasi-rigid LQR destabilises the complete
model, the paper's conclusion 5; docs/calibration_coupled.md, docs/validation_coupled.md)."""


def _bundled_name(path) -> str | None:
    """``"shampo_coupled"`` (a bare name, no such file here) -> the bundled file of that name, if any."""
    p = Path(path)
    if p.exists() or p.parent != Path(".") or p.suffix not in ("", ".toml"):
        return None
    name = p.stem + ".toml"
    return name if resources.files("hale_sitl.data").joinpath(name).is_file() else None


MAX_BENDING_MODES = 8
MAX_TORSION_MODES = 20


def modes_problem(nb: int, nt: int) -> str | None:
    """Why ``nb`` bending and ``nt`` torsion modes per half-wing are not a model, or None: the one rule
    the CLIs' ``--modes`` and a scenario's ``[aircraft] modes`` share.  No bending mode is a model (a
    wing stiff in bending, twisting in its torsion modes); no elastic mode at all is not (the elastic
    equations would be empty: the rigid aircraft is the quasi-rigid model of ``analyze``)."""
    if not (0 <= nb <= MAX_BENDING_MODES and 0 <= nt <= MAX_TORSION_MODES) or nb + nt < 1:
        return (f"0..{MAX_BENDING_MODES} bending and 0..{MAX_TORSION_MODES} torsion modes, at least one "
                f"elastic mode in all (got {nb},{nt})")
    return None


def is_bundled_name(name) -> bool:
    """``"shampo_coupled"``: a bare name of a bundled aircraft (no file of that name here)."""
    return _bundled_name(name) is not None


def aircraft_source_exists(path) -> bool:
    """An aircraft file there, or a bundled aircraft of that name (for the CLIs' up-front checks)."""
    return Path(path).is_file() or _bundled_name(path) is not None


def load_aircraft(path: str | Path | None = None) -> Aircraft:
    """Load an aircraft file; ``None`` loads the bundled SHAMPO-like aircraft, a
    bare name such as ``"shampo_coupled"`` another bundled one (BUNDLED_ALTERNATIVES)."""
    bundled = BUNDLED if path is None else _bundled_name(path)
    if bundled is not None:
        text = resources.files("hale_sitl.data").joinpath(bundled).read_text()
        source = bundled
    else:
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as exc:
            raise AircraftError(f"{p}: cannot read aircraft file ({exc.strerror})") from exc
        source = p.name
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise AircraftError(f"{source}: not valid TOML ({exc})") from exc
    return parse_aircraft(data, source)


# ------------------------------------------------------------ fingerprint
FINGERPRINT_SCHEMA = "hale-sitl/aircraft-fingerprint/1"


def _plain(v):
    """Frozen dataclasses, arrays and tuples as JSON data (floats exactly, -0.0 as 0.0)."""
    import dataclasses

    if dataclasses.is_dataclass(v):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, (list, tuple)):
        return [_plain(e) for e in v]
    if isinstance(v, (bool, str)) or v is None:
        return v
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) + 0.0
    raise TypeError(f"cannot fingerprint a {type(v).__name__}")


def aircraft_data(ac: Aircraft) -> dict:
    """The parsed definition as plain data (every field but ``source``, the file it came from)."""
    d = _plain(ac)
    d.pop("source")
    return d


def aircraft_fingerprint(ac: Aircraft, n_bending: int, n_torsion: int) -> str:
    """sha256 (hex) of the canonical JSON of the definition and the mode counts.

    The same definition gives the same fingerprint whatever file (name) it was
    read from; a change to any field, or to the number of modes, changes it.
    Floats enter with their exact repr, so no rounding hides a change.
    """
    import hashlib
    import json

    doc = {"schema": FINGERPRINT_SCHEMA, "aircraft": aircraft_data(ac),
           "n_bending": int(n_bending), "n_torsion": int(n_torsion)}
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)
    return hashlib.sha256(text.encode()).hexdigest()
