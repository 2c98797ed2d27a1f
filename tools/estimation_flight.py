"""Fly the bundled autopilot on its estimator in one process and compare the estimate with the truth.

The autopilot's own classes (autopilot.estimator.Estimator, autopilot.control.Controller) are fed
the plant's sensor samples directly -- the same records the MAVLink codec decodes into, without the
float32 rounding of the wire -- and their commands drive the plant, one sensor period at a time, in
lockstep.  The truth-fed MeasurementBuilder gives the true z to compare with.  This is the long
estimation soak of issue 8 (the MAVLink path is tested with ``hale-sitl fly --feedback estimated``):

    python tools/estimation_flight.py [--duration 600] [--wind-east 10] [--seed 1] [--gains FILE]

prints the RMS estimation errors (after a settling time) the closing note quotes, with the
flight plan: heading changes of +-60 deg (turns at the bank limit) and a 150 m climb.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from autopilot.control import Controller, Targets  # noqa: E402
from autopilot.estimator import Estimator  # noqa: E402
from autopilot.guidance import Lateral  # noqa: E402
from autopilot.measure import MeasurementBuilder  # noqa: E402
from autopilot.schedule import GainSchedule  # noqa: E402


def default_plan(duration_s: float, altitude_m: float = 18000.0):
    """(t_start, heading_deg or None, altitude_m) legs: straight, turns of +-60 deg, a climb."""
    legs = [(0.0, None, altitude_m)]
    if duration_s >= 60:
        legs += [(0.15 * duration_s, 60.0, altitude_m), (0.35 * duration_s, 60.0, altitude_m + 150.0),
                 (0.55 * duration_s, -30.0, altitude_m + 150.0), (0.75 * duration_s, 0.0, altitude_m + 150.0)]
    return legs


def fly(duration_s: float, *, gains, wind_ned_m_s=(0.0, 0.0, 0.0), perturb=None, seed: int = 1, plan=None,
        sensor_fault=None, gps_outage=None, noise: bool = True, settle_s: float = 20.0, on_event=None) -> dict:
    """One flight; returns the time series and the error figures.

    ``sensor_fault``: (t_s, channel name, "stuck") -- the channel holds its reading from t_s on.
    ``gps_outage``: (t_start_s, t_end_s) -- no GPS fix in between.
    """
    from hale_sitl.runtime.plant import PlantConfig, make_plant
    from hale_sitl.sensors.models import SensorConfig

    schedule = gains if isinstance(gains, GainSchedule) else GainSchedule.load(gains)
    events = []

    def event(text, critical=False):
        events.append((plant.time_s, text, critical))
        if on_event:
            on_event(plant.time_s, text, critical)

    plant = make_plant(PlantConfig(wind_ned_m_s=tuple(wind_ned_m_s), perturb_velocity=perturb or {}, seed=seed,
                                   sensors=SensorConfig(noise=noise)))
    est = Estimator(schedule, events=event)
    ctl = Controller(schedule, "full")
    truth = MeasurementBuilder(schedule)
    plan = default_plan(duration_s) if plan is None else plan
    wing_names = plant.sensors.wing_set.names
    stuck_i = wing_names.index(sensor_fault[1]) if sensor_fault else None
    stuck_value = None
    out = plant.output
    n = int(round(duration_s * plant.config.sensor_rate_hz))
    rows = []
    psi0 = None
    t0 = time.perf_counter()
    for _ in range(n):
        t = out.time_s
        gps = out.gps
        if gps_outage and gps_outage[0] <= t < gps_outage[1]:
            gps = None
        wing = out.wing
        if sensor_fault and t >= sensor_fault[0]:
            wing = wing.copy()
            stuck_value = wing[stuck_i] if stuck_value is None else stuck_value
            wing[stuck_i] = stuck_value
        m = est.update(t, out.imu, gps, wing)
        if m is None:
            controls = ctl.trim_controls(50.0)
            est.applied(controls * ctl.scale, 50.0)
        else:
            if psi0 is None:
                psi0 = float(m.z[schedule.index("psi")])
            leg = [lg for lg in plan if lg[0] <= t][-1]
            heading = None if leg[1] is None else psi0 + math.radians(leg[1])
            targets = Targets(lateral=Lateral(heading_rad=heading), altitude_m=leg[2], airspeed_m_s=50.0)
            co = ctl.update(m, targets)
            controls = co.controls
            est.applied(controls * ctl.scale, m.airspeed_m_s)
            mt = truth.build(t, out.truth, out.elastic, est.frame)
            wind_true = np.asarray(wind_ned_m_s, float)
            rows.append(np.concatenate([[t, m.airspeed_m_s, out.truth.airspeed_true_m_s, m.alt_m, out.truth.alt_m],
                                        m.z, mt.z, est.wind_ned_m_s, wind_true,
                                        [out.elastic.tip_deflection_r_m, out.elastic.tip_deflection_l_m,
                                         out.elastic.tip_twist_r_rad, out.elastic.tip_twist_l_rad]]))
        out = plant.step(controls)
    wall = time.perf_counter() - t0
    R = np.array(rows)
    nz = len(schedule.measured_names)
    res = {"t": R[:, 0], "names": schedule.measured_names, "z_est": R[:, 5:5 + nz], "z_true": R[:, 5 + nz:5 + 2 * nz],
           "airspeed_est": R[:, 1], "airspeed_true": R[:, 2], "alt_est": R[:, 3], "alt_true": R[:, 4],
           "wind_est": R[:, 5 + 2 * nz:8 + 2 * nz], "wind_true": R[:, 8 + 2 * nz:11 + 2 * nz],
           "tips_true": R[:, 11 + 2 * nz:], "events": events, "wall_s": wall, "schedule": schedule,
           "excluded": dict(est.kf.failed)}
    res["figures"] = figures(res, settle_s)
    return res


def tips(schedule, z):
    """Tip deflection r/l [m] and twist r/l [rad] of z rows (n, nz)."""
    ix = schedule.index
    Ub, Pt = schedule.tip_bending_shape, schedule.tip_torsion_shape
    g = lambda pre, n: z[:, [ix(f"{pre}{k + 1}") for k in range(n)]]  # noqa: E731
    nb, nt = schedule.n_bending, schedule.n_torsion
    return np.column_stack([g("q_r", nb) @ Ub, g("q_l", nb) @ Ub, g("xi_r", nt) @ Pt, g("xi_l", nt) @ Pt])


def _dcm_ned_to_body(phi, theta, psi):
    """C_bn of 3-2-1 Euler angles (Eq. 29's attitude)."""
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    return np.array([[ct * cp, ct * sp, -st],
                     [sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct],
                     [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct]])


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def figures(res: dict, settle_s: float) -> dict:
    """RMS errors after ``settle_s``: attitude [deg], airspeed [m/s], wind [m/s], tips [m, deg]."""
    late = res["t"] >= settle_s
    s = res["schedule"]
    ix = s.index
    ze, zt = res["z_est"][late], res["z_true"][late]
    rms = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    att = {k: math.degrees(rms(_wrap(ze[:, ix(k)] - zt[:, ix(k)]))) for k in ("phi", "theta", "psi")}
    te, tt = tips(s, ze), tips(s, zt)
    # the estimate's u, v, w are air-relative; the truth record's are inertial: take the wind off
    uvw = [ix("u"), ix("v"), ix("w")]
    air_true = np.array([_dcm_ned_to_body(*row[[ix("phi"), ix("theta"), ix("psi")]]) @ (
        _dcm_ned_to_body(*row[[ix("phi"), ix("theta"), ix("psi")]]).T @ row[uvw] - w)
        for row, w in zip(zt, res["wind_true"][late])])
    dv_air = ze[:, uvw] - air_true
    dw = res["wind_est"][late] - res["wind_true"][late]
    return {
        "roll_deg": att["phi"], "pitch_deg": att["theta"], "heading_deg": att["psi"],
        "airspeed_m_s": rms(res["airspeed_est"][late] - res["airspeed_true"][late]),
        "wind_horizontal_m_s": rms(np.hypot(dw[:, 0], dw[:, 1])),
        "tip_deflection_m": rms(te[:, :2] - tt[:, :2]),
        "tip_twist_deg": math.degrees(rms(te[:, 2:] - tt[:, 2:])),
        "altitude_m": rms(res["alt_est"][late] - res["alt_true"][late]),
        "air_velocity_u_v_w_m_s": [rms(dv_air[:, k]) for k in range(3)],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--wind-east", type=float, default=10.0, help="steady crosswind from the west [m/s]")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--gains", default=None, help="gain schedule (default: the cached bundled one)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    gains = args.gains
    if gains is None:
        from hale_sitl.analysis.schedule import cached_schedule
        from hale_sitl.model.model import FlexibleAircraft

        gains = cached_schedule(FlexibleAircraft.from_file(), [40, 45, 50, 55, 60], 18000.0)
    res = fly(args.duration, gains=gains, wind_ned_m_s=(0.0, args.wind_east, 0.0), seed=args.seed,
              on_event=None if args.json else (lambda t, text, c: print(f"  t = {t:7.2f} s  {text}")))
    f = res["figures"]
    if args.json:
        print(json.dumps(f))
        return 0
    print(f"{args.duration:.0f} s simulated in {res['wall_s']:.1f} s wall "
          f"({args.duration / res['wall_s']:.1f}x real time), crosswind {args.wind_east} m/s, seed {args.seed}")
    for k, v in f.items():
        print(f"  {k:24s} " + (" ".join(f"{x:.4g}" for x in v) if isinstance(v, list) else f"{v:.4g}"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
