"""The scenario file (TOML): keys, units, validation.  Reference: docs/scenarios.md.

:func:`load_scenario` reads one file into a frozen :class:`Scenario`.  Every
key is checked (type, range, unknown keys refused) before anything runs; the
first problem raises :class:`ScenarioError` whose message is one line::

    my_gust.toml: gust[0].gradient_m: must be > 0 (got -5)
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from hale_sitl.environment.dryden import SEVERITY_PROBABILITY
from hale_sitl.environment.disturbances import GUST_KINDS
from hale_sitl.model.aircraft import is_bundled_name, modes_problem
from hale_sitl.runtime.actuators import FAULT_KINDS
from hale_sitl.runtime.faults import SENSOR_CHANNELS, SENSOR_FAULT_KINDS

AUTOPILOT_KINDS = ("bundled", "external")
FEEDBACKS = ("estimated", "full", "rigid")
PERTURBABLE = ("u", "v", "w", "p", "q", "r")
ACTUATOR_CHANNELS = {"thrust_pair_1": 0, "thrust_pair_2": 1, "thrust_pair_3": 2, "thrust_pair_4": 3,
                     "aileron": 4, "elevator": 5, "rudder": 6}
CRITERIA = {
    # key: (unit, what is measured)
    "tip_deflection_max_m": ("m", "max |tip deflection| of both wings"),
    "tip_twist_max_deg": ("deg", "max |tip twist| of both wings"),
    "root_bending_moment_max_nm": ("N m", "max |root bending moment| of both wings"),
    "bank_max_deg": ("deg", "max |bank angle|"),
    "pitch_deviation_max_deg": ("deg", "max |pitch - initial trim pitch|"),
    "altitude_deviation_max_m": ("m", "max |altitude - initial altitude|"),
    "airspeed_deviation_max_m_s": ("m/s", "max |true airspeed - trim airspeed|"),
    "recovery_time_max_s": ("s", "time from the end of the last disturbance to the last exit from the recovery band"),
    "waypoint_miss_max_m": ("m", "largest of the closest horizontal approaches to each [[waypoint]] (0 without)"),
}
RECOVERY_BAND_DEFAULTS = {"bank_deg": 2.0, "airspeed_m_s": 1.0, "tip_twist_rate_deg_s": 2.0}


class ScenarioError(ValueError):
    """A scenario file that cannot run; the message is one line: file, key, why."""


class _Table:
    """Typed reads of one TOML table, with errors naming file and key; refuses unknown keys."""

    def __init__(self, data, file: str, prefix: str) -> None:
        if not isinstance(data, dict):
            raise ScenarioError(f"{file}: {prefix or '(top level)'}: must be a table")
        self.data, self.file, self.prefix = data, file, prefix
        self.used: set = set()

    def key(self, k: str) -> str:
        return f"{self.prefix}.{k}" if self.prefix else k

    def fail(self, k: str, why: str):
        raise ScenarioError(f"{self.file}: {self.key(k)}: {why}")

    def has(self, k: str) -> bool:
        return k in self.data

    def raw(self, k: str, default=None):
        self.used.add(k)
        return self.data.get(k, default)

    def number(self, k, default=None, *, lo=None, hi=None, lo_open=False, required=False, finite=True):
        if k not in self.data:
            if required:
                self.fail(k, "missing (required)")
            return default
        v = self.raw(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(k, f"must be a number (got {v!r})")
        v = float(v)
        if finite and not math.isfinite(v):
            self.fail(k, f"must be finite (got {v})")
        if lo is not None and (v <= lo if lo_open else v < lo):
            self.fail(k, f"must be {'>' if lo_open else '>='} {lo:g} (got {v:g})")
        if hi is not None and v > hi:
            self.fail(k, f"must be <= {hi:g} (got {v:g})")
        return v

    def integer(self, k, default=None, *, lo=None, hi=None):
        if k not in self.data:
            return default
        v = self.raw(k)
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(k, f"must be an integer (got {v!r})")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            self.fail(k, f"must be in {lo}..{hi} (got {v})")
        return v

    def string(self, k, default=None, *, choices=None, required=False):
        if k not in self.data:
            if required:
                self.fail(k, "missing (required)")
            return default
        v = self.raw(k)
        if not isinstance(v, str):
            self.fail(k, f"must be a string (got {v!r})")
        if choices is not None and v not in choices:
            self.fail(k, f"{v!r} is not one of {', '.join(choices)}")
        return v

    def boolean(self, k, default=None):
        if k not in self.data:
            return default
        v = self.raw(k)
        if not isinstance(v, bool):
            self.fail(k, f"must be true or false (got {v!r})")
        return v

    def vector(self, k, n, default=None):
        if k not in self.data:
            return default
        v = self.raw(k)
        if not isinstance(v, list) or len(v) != n or any(isinstance(a, bool) or not isinstance(a, (int, float))
                                                         for a in v):
            self.fail(k, f"must be a list of {n} numbers (got {v!r})")
        if not all(math.isfinite(a) for a in v):
            self.fail(k, "must be finite")
        return tuple(float(a) for a in v)

    def table(self, k):
        v = self.raw(k, {})
        return _Table(v, self.file, self.key(k))

    def tables(self, k):
        v = self.raw(k, [])
        if isinstance(v, dict):
            v = [v]
        if not isinstance(v, list):
            self.fail(k, "must be an array of tables ([[...]])")
        return [_Table(item, self.file, f"{self.key(k)}[{i}]") for i, item in enumerate(v)]

    def done(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            self.fail(extra[0], "unknown key (the keys are in docs/scenarios.md)")


# ------------------------------------------------------------------ the dataclasses
@dataclass(frozen=True)
class GustSpec:
    kind: str
    gradient_m: float
    start_s: float
    amplitude_m_s: float | None = None
    """True airspeed [m/s]; None: the CS-25.341 design amplitude."""
    f_g: float = 1.0
    design_speed: str = "VC"
    sign: float = 1.0


@dataclass(frozen=True)
class TurbulenceSpec:
    start_s: float
    severity: str | None = None
    sigma_m_s: float | None = None
    length_m: float | None = None
    end_s: float = math.inf


@dataclass(frozen=True)
class ShearSpec:
    shear_ned_1_s: tuple
    reference_altitude_m: float | None = None


@dataclass(frozen=True)
class ActuatorFaultSpec:
    channel: str
    kind: str
    start_s: float
    end_s: float = math.inf
    value: float | None = None
    factor: float = 1.0


@dataclass(frozen=True)
class SensorFaultSpec:
    sensor: str
    kind: str
    start_s: float
    end_s: float = math.inf
    value: float | None = None
    sigma: float = 0.0


@dataclass(frozen=True)
class LinkSpec:
    loss_fraction: float = 0.0
    latency_s: float = 0.0
    jitter_s: float = 0.0
    start_s: float = 0.0
    outages: tuple = ()

    @property
    def active(self) -> bool:
        return bool(self.loss_fraction or self.latency_s or self.jitter_s or self.outages)


@dataclass(frozen=True)
class SetpointSpec:
    """A command to the bundled autopilot at ``at_s`` over its GCS link: one of
    ``altitude_m`` (MAV_CMD_DO_CHANGE_ALTITUDE, MSL), ``airspeed_m_s``
    (MAV_CMD_DO_CHANGE_SPEED) or ``mode`` (MAV_CMD_DO_SET_MODE)."""

    at_s: float
    altitude_m: float | None = None
    airspeed_m_s: float | None = None
    mode: str | None = None


@dataclass(frozen=True)
class AutopilotSpec:
    kind: str = "bundled"
    feedback: str = "full"
    mode: str = "CRUISE"
    airspeed_m_s: float | None = None
    gains: str | None = None
    command: tuple = ()
    hil: str = "udp"
    """External: the HIL transport the plant serves, ``udp`` (udpin) or ``tcp`` (tcpin, PX4's default)."""
    hil_port: int = 0
    """External: the plant's HIL port on 127.0.0.1 (0: any free port, passed as {port} / {hil_url}; PX4: 4560)."""


@dataclass(frozen=True)
class Criteria:
    bounds: dict = field(default_factory=dict)
    recovery_band: dict = field(default_factory=lambda: dict(RECOVERY_BAND_DEFAULTS))
    expect: str = "pass"


@dataclass(frozen=True)
class Scenario:
    """One parsed scenario file (SI units; see docs/scenarios.md)."""

    path: str
    name: str
    description: str
    seed: int
    duration_s: float
    aircraft_file: str | None
    modes: tuple
    speed_m_s: float
    altitude_m: float
    heading_deg: float
    sensor_noise: bool
    initial: dict
    wind_ned_m_s: tuple
    shear: ShearSpec | None
    gusts: tuple
    turbulence: TurbulenceSpec | None
    actuator_faults: tuple
    sensor_faults: tuple
    link: LinkSpec
    autopilot: AutopilotSpec
    criteria: Criteria
    setpoints: tuple = ()
    waypoints: tuple = ()
    """Mission for the bundled autopilot: (north_m, east_m, altitude_m MSL) from the start point, uploaded
    over its GCS link with the MAVLink mission protocol before the flight (fly it with mode = "AUTO")."""

    @property
    def last_disturbance_s(self) -> float:
        """When the last disturbance is over [s]: a gust has passed the origin
        (start + 2H / V), turbulence or a fault with an end has ended, an outage
        is over; a permanent fault or link degradation counts from its onset; the
        initial deviation from 0.  The recovery time counts from here."""
        t = [0.0]
        t += [g.start_s + 2.0 * g.gradient_m / self.speed_m_s for g in self.gusts]
        for f in self.actuator_faults + self.sensor_faults:
            t.append(f.end_s if math.isfinite(f.end_s) else f.start_s)
        if self.turbulence is not None:
            tu = self.turbulence
            t.append(tu.end_s if math.isfinite(tu.end_s) else tu.start_s)
        if self.link.active:
            t.append(self.link.start_s)
            t += [a + b for a, b in self.link.outages]
        t += [p.at_s for p in self.setpoints]
        return max(t)


def _duration_bound(tb: _Table, k: str, duration: float, required=True, default=0.0):
    v = tb.number(k, default, lo=0.0, required=required)
    if v is not None and v >= duration:
        tb.fail(k, f"{v:g} s is not before the end of the scenario (duration_s = {duration:g})")
    return v


def parse_scenario(data: dict, file: str = "<scenario>") -> Scenario:
    """Validate a parsed TOML document (see :func:`load_scenario`)."""
    top = _Table(data, file, "")
    name = top.string("name", Path(file).stem)
    if not name or any(c in name for c in "/\\") or name.startswith("."):
        top.fail("name", f"{name!r} cannot name a folder")
    description = top.string("description", "")
    seed = top.integer("seed", 0, lo=0, hi=2**63 - 1)
    duration = top.number("duration_s", required=True, lo=0.0, lo_open=True, hi=86400.0)

    ac = top.table("aircraft")
    aircraft_file = ac.string("file")
    if aircraft_file is not None:
        p = Path(aircraft_file)
        if not p.is_absolute():
            p = Path(file).parent / p
        if p.is_file():
            aircraft_file = str(p)
        elif not is_bundled_name(aircraft_file):  # a bundled aircraft by name ("shampo_coupled") stays a name
            ac.fail("file", f"no such file {str(p)!r} (nor a bundled aircraft of that name)")
    modes = ac.raw("modes", [2, 2])
    if not isinstance(modes, list) or len(modes) != 2 or any(type(m) is not int for m in modes):
        ac.fail("modes", f"must be [bending, torsion] per half-wing, two integers (got {modes!r})")
    problem = modes_problem(*modes)
    if problem:
        ac.fail("modes", f"must be [bending, torsion] per half-wing: {problem}")
    ac.done()

    fl = top.table("flight")
    speed = fl.number("speed_m_s", 50.0, lo=0.0, lo_open=True, hi=200.0)
    altitude = fl.number("altitude_m", 18000.0, lo=-4000.0, hi=79000.0)
    heading = fl.number("heading_deg", 0.0, lo=-360.0, hi=360.0)
    noise = fl.boolean("sensor_noise", True)
    fl.done()

    ini = top.table("initial")
    initial = {}
    for k in list(ini.data):
        if k not in PERTURBABLE:
            ini.fail(k, f"unknown key (initial deviations of the trim velocities: {', '.join(PERTURBABLE)})")
        initial[k] = ini.number(k, lo=-100.0, hi=100.0)
    ini.done()

    wi = top.table("wind")
    wind = wi.vector("steady_ned_m_s", 3, (0.0, 0.0, 0.0))
    shear = None
    if wi.has("shear_ned_1_s"):
        shear = ShearSpec(wi.vector("shear_ned_1_s", 3), wi.number("shear_reference_altitude_m", altitude,
                                                                  lo=-4000.0, hi=79000.0))
    wi.done()

    gusts = []
    for g in top.tables("gust"):
        kind = g.string("kind", required=True, choices=GUST_KINDS)
        H = g.number("gradient_m", required=True, lo=0.0, lo_open=True, hi=1000.0)
        start = _duration_bound(g, "start_s", duration)
        amp = g.number("amplitude_m_s", lo=-100.0, hi=100.0)
        design = g.string("design", None, choices=("cs25",))
        if (amp is None) == (design is None):
            g.fail("amplitude_m_s", "give exactly one of amplitude_m_s [m/s true] or design = \"cs25\"")
        f_g = g.number("f_g", 1.0, lo=0.0, lo_open=True, hi=1.0)
        speed_kind = g.string("design_speed", "VC", choices=("VC", "VD"))
        sign = g.number("sign", 1.0)
        if sign not in (1.0, -1.0):
            g.fail("sign", f"must be 1 or -1 (got {sign:g})")
        if design == "cs25" and not 9.0 <= H <= 107.0:
            g.fail("gradient_m", f"CS-25.341(a)(3) design gusts need 9 m <= H <= 107 m (got {H:g})")
        if design is None and (g.has("f_g") or g.has("design_speed")):
            g.fail("f_g" if g.has("f_g") else "design_speed", "only with design = \"cs25\"")
        g.done()
        gusts.append(GustSpec(kind, H, start, amp, f_g, speed_kind, sign))

    turb = None
    tt = top.raw("turbulence")
    if tt is not None:
        tb = top.table("turbulence")
        start = _duration_bound(tb, "start_s", duration, required=False)
        end = tb.number("end_s", math.inf, lo=0.0, finite=False)
        severity = tb.string("severity", None, choices=tuple(SEVERITY_PROBABILITY))
        sigma = tb.number("sigma_m_s", lo=0.0, lo_open=True, hi=50.0)
        length = tb.number("length_m", lo=0.0, lo_open=True, hi=1e5)
        if (severity is None) == (sigma is None):
            tb.fail("severity", "give exactly one of severity (light, moderate, severe) or sigma_m_s")
        if length is not None and sigma is None:
            tb.fail("length_m", "only with sigma_m_s (a severity uses the MIL-F-8785C scale 533.4 m)")
        if severity is not None and not 609.6 <= altitude <= 24384.0:
            tb.fail("severity", f"the high-altitude table covers 609.6 m .. 24384 m (flight.altitude_m = {altitude:g})")
        if not end > start:
            tb.fail("end_s", f"must come after start_s ({start:g} s)")
        tb.done()
        turb = TurbulenceSpec(start, severity, sigma, length, end)

    afaults = []
    for f in top.tables("actuator_fault"):
        ch = f.string("channel", required=True, choices=tuple(ACTUATOR_CHANNELS))
        kind = f.string("kind", required=True, choices=FAULT_KINDS)
        start = _duration_bound(f, "start_s", duration)
        end = f.number("end_s", math.inf, lo=0.0, finite=False)
        if not end > start:
            f.fail("end_s", f"must come after start_s ({start:g} s)")
        lo = 0.0 if ch.startswith("thrust") else -1.0
        value = f.number("value", lo=lo, hi=1.0)
        factor = f.number("factor", 1.0, lo=0.0, hi=1.0)
        if kind == "engine_out" and not ch.startswith("thrust"):
            f.fail("channel", f"engine_out needs a thrust_pair_N channel (got {ch})")
        if kind == "effectiveness" and not f.has("factor"):
            f.fail("factor", "missing (required for kind = \"effectiveness\")")
        if kind not in ("stuck", "floating") and f.has("value"):
            f.fail("value", f"only for stuck or floating (kind = {kind!r})")
        if kind != "effectiveness" and f.has("factor"):
            f.fail("factor", f"only for kind = \"effectiveness\" (kind = {kind!r})")
        f.done()
        afaults.append(ActuatorFaultSpec(ch, kind, start, end, value, factor))

    sfaults = []
    for f in top.tables("sensor_fault"):
        sensor = f.string("sensor", required=True, choices=tuple(SENSOR_CHANNELS))
        kind = f.string("kind", required=True, choices=SENSOR_FAULT_KINDS)
        start = _duration_bound(f, "start_s", duration)
        end = f.number("end_s", math.inf, lo=0.0, finite=False)
        if not end > start:
            f.fail("end_s", f"must come after start_s ({start:g} s)")
        value = f.number("value")
        sigma = f.number("sigma", 0.0, lo=0.0)
        if kind == "bias" and value is None:
            f.fail("value", "missing (required for kind = \"bias\")")
        if kind == "noise" and not sigma > 0:
            f.fail("sigma", "must be > 0 for kind = \"noise\"")
        if kind in ("noise", "dropout") and f.has("value"):
            f.fail("value", f"not used by kind = {kind!r}")
        if kind != "noise" and f.has("sigma"):
            f.fail("sigma", f"only for kind = \"noise\" (kind = {kind!r})")
        f.done()
        sfaults.append(SensorFaultSpec(sensor, kind, start, end, value, sigma))

    li = top.table("link")
    loss = li.number("loss_fraction", 0.0, lo=0.0, hi=0.95)
    latency = li.number("latency_s", 0.0, lo=0.0, hi=10.0)
    jitter = li.number("jitter_s", 0.0, lo=0.0, hi=10.0)
    lstart = li.number("start_s", 0.0, lo=0.0) if li.has("start_s") else 0.0
    if lstart and lstart >= duration:
        li.fail("start_s", f"{lstart:g} s is not before the end of the scenario (duration_s = {duration:g})")
    outages = []
    for o in li.tables("outage"):
        a = _duration_bound(o, "start_s", duration)
        b = o.number("length_s", required=True, lo=1.0)
        o.done()
        outages.append((a, b))
    li.done()
    link = LinkSpec(loss, latency, jitter, lstart, tuple(outages))

    ap = top.table("autopilot")
    kind = ap.string("kind", "bundled", choices=AUTOPILOT_KINDS)
    if kind == "bundled":
        feedback = ap.string("feedback", "full", choices=FEEDBACKS)
        mode = ap.string("mode", "CRUISE")
        try:
            from autopilot.modes import parse_mode

            parse_mode(mode)
        except ValueError as e:
            ap.fail("mode", str(e))
        airspeed = ap.number("airspeed_m_s", None, lo=0.0, lo_open=True, hi=200.0)
        gains = ap.string("gains")
        if gains is not None:
            p = Path(gains) if Path(gains).is_absolute() else Path(file).parent / gains
            if not p.is_file():
                ap.fail("gains", f"no such file {str(p)!r}")
            gains = str(p)
        autopilot = AutopilotSpec("bundled", feedback, mode, airspeed, gains)
    else:
        cmd = ap.raw("command")
        if not isinstance(cmd, list) or not cmd or not all(isinstance(c, str) for c in cmd):
            ap.fail("command", "must be a non-empty list of strings (the program and its arguments; "
                               "{hil_url} and {port} are replaced)")
        hil = ap.string("hil", "udp", choices=("udp", "tcp"))
        hil_port = ap.integer("hil_port", 0, lo=0, hi=65535)
        autopilot = AutopilotSpec("external", command=tuple(cmd), hil=hil, hil_port=hil_port)
    ap.done()

    setpoints = []
    for sp in top.tables("setpoint"):
        at = _duration_bound(sp, "at_s", duration)
        if not at > 0:
            sp.fail("at_s", "must be > 0 (the initial mode and airspeed are [autopilot] mode and airspeed_m_s)")
        alt = sp.number("altitude_m", lo=-4000.0, hi=79000.0)
        spd = sp.number("airspeed_m_s", lo=0.0, lo_open=True, hi=200.0)
        mode = sp.string("mode")
        if mode is not None:
            try:
                from autopilot.modes import parse_mode

                parse_mode(mode)
            except ValueError as e:
                sp.fail("mode", str(e))
        if sum(v is not None for v in (alt, spd, mode)) != 1:
            sp.fail("at_s", "give exactly one of altitude_m, airspeed_m_s, mode")
        sp.done()
        setpoints.append(SetpointSpec(at, alt, spd, mode))
    if setpoints and autopilot.kind != "bundled":
        top.fail("setpoint", "setpoints are sent to the bundled autopilot's GCS link (autopilot.kind = \"bundled\")")
    setpoints.sort(key=lambda p: p.at_s)

    waypoints = []
    for wp in top.tables("waypoint"):
        n = wp.number("north_m", lo=-1e6, hi=1e6)
        e = wp.number("east_m", lo=-1e6, hi=1e6)
        h = wp.number("altitude_m", lo=-4000.0, hi=79000.0)
        if n is None or e is None or h is None:
            wp.fail("north_m", "a waypoint needs north_m, east_m and altitude_m (MSL)")
        wp.done()
        waypoints.append((n, e, h))
    if waypoints and autopilot.kind != "bundled":
        top.fail("waypoint", "a mission is uploaded to the bundled autopilot's GCS link (autopilot.kind = \"bundled\")")

    cr = top.table("criteria")
    bounds = {}
    for k in list(cr.data):
        if k in ("recovery_band", "expect"):
            continue
        if k not in CRITERIA:
            cr.fail(k, f"unknown criterion (known: {', '.join(CRITERIA)})")
        bounds[k] = cr.number(k, lo=0.0, lo_open=True)
    expect = cr.string("expect", "pass", choices=("pass", "fail"))
    band = dict(RECOVERY_BAND_DEFAULTS)
    if cr.has("recovery_band"):
        rb = cr.table("recovery_band")
        for k in RECOVERY_BAND_DEFAULTS:
            band[k] = rb.number(k, band[k], lo=0.0, lo_open=True)
        rb.done()
    cr.done()
    top.done()
    return Scenario(path=file, name=name, description=description, seed=seed, duration_s=duration,
                    aircraft_file=aircraft_file, modes=tuple(modes), speed_m_s=speed, altitude_m=altitude,
                    heading_deg=heading, sensor_noise=noise, initial=initial, wind_ned_m_s=wind, shear=shear,
                    gusts=tuple(gusts), turbulence=turb, actuator_faults=tuple(afaults),
                    sensor_faults=tuple(sfaults), link=link, autopilot=autopilot,
                    criteria=Criteria(bounds, band, expect), setpoints=tuple(setpoints),
                    waypoints=tuple(waypoints))


def load_scenario(path) -> Scenario:
    """Read and validate one scenario file.

    Raises
    ------
    ScenarioError
        One line: ``FILE: KEY: why``.
    """
    path = str(path)
    return parse_scenario(read_toml_file(path, ScenarioError, "scenario"), path)


def read_toml_file(path, error: type[Exception], what: str) -> dict:
    """The TOML document at ``path``; anything wrong raises ``error`` in one line
    (``FILE: no such file`` / ``is a folder`` / ``cannot read`` / ``not valid TOML``)."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise error(f"{path}: no such file") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, not a {what} file") from None
    except OSError as e:
        raise error(f"{path}: cannot read ({e.strerror or e})") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{path}: not valid TOML ({e})") from None


__all__ = ["CRITERIA", "Scenario", "ScenarioError", "load_scenario", "parse_scenario", "read_toml_file"]
