"""``hale-autopilot``: the bundled LQR autopilot as a separate program.

It sees the plant only through the HIL link (as PX4 in HIL/SITL mode) and is
the vehicle a ground station talks to on the GCS link (system 1, component
1, fixed wing, ArduPlane's mode numbers)::

    hale-autopilot --gains gains.json [--hil udpout:127.0.0.1:4560]
        [--gcs udpout:127.0.0.1:14550 | --no-gcs] [--feedback estimated|full|rigid]
        [--mode CRUISE] [--disarmed] [--airspeed 50] [--log-dir DIR]
        [--duration S] [--seed N] [--signing-passphrase-file FILE] [--hil-signing-passphrase-file FILE]

Nothing of the plant, the model or the sensor models is imported: what the
autopilot knows of the aircraft is the gain schedule it loads (designed
offline by ``hale-sitl design --speeds ...``).

Exit status 0 (stopped: --duration reached, SIGTERM, SIGINT), 2 (bad
input: gains file, flags), 3 (no plant within --connect-timeout).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as M

from . import modes
from .control import Controller, Limits
from .flight import Events, FlightManager, FlightSettings
from .hil_client import ELASTIC_MSG_ID, HilClient
from .log import AutopilotLog
from .measure import MeasurementBuilder
from .schedule import GainSchedule, ScheduleError

SENSOR_TIMEOUT_S = 0.5
FROZEN_GAP_US = 10_000
"""A HIL_SENSOR this close [us of simulation time] after the last one ends a silence as a
pause of the simulation (a lockstep plant waiting), not a loss of data."""
FEEDBACKS = ("estimated", "full", "rigid")
"""AP_FEEDBACK values 2, 0, 1 (in this order of FEEDBACKS: estimated is 2, added after the two truth-fed ones)."""
AP_FEEDBACK = {"full": 0, "rigid": 1, "estimated": 2}
FEEDBACK_OF = {v: k for k, v in AP_FEEDBACK.items()}
TRUTH_WAIT_S = 1.0
"""After a switch to truth feedback, how long to wait for the plant's truth before going back [s]."""
NAMED_VALUES = ("TIPDEF_R", "TIPDEF_L", "TIPTWST_R", "TIPTWST_L")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hale-autopilot", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--gains", required=True, metavar="FILE", help="gain schedule (hale-sitl design --speeds ...)")
    p.add_argument("--hil", default="udpout:127.0.0.1:4560", metavar="URL",
                   help="the plant's HIL link: udpout:HOST:PORT (plant udpin) or tcp:HOST:PORT (plant tcpin)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--gcs", default="udpout:127.0.0.1:14550", metavar="URL",
                   help="ground-station link (default udpout:127.0.0.1:14550, where QGC/MAVProxy listen)")
    g.add_argument("--no-gcs", action="store_true", help="no ground-station link")
    p.add_argument("--feedback", choices=FEEDBACKS, default="estimated",
                   help="estimated (default): full-state LQR on the state estimated from the sensors alone "
                        "(IMU, GPS, air data, wing sensors), as flight hardware; full: the same LQR on the plant's "
                        "ground truth (HIL_STATE_QUATERNION + ELASTIC); rigid: quasi-rigid design on truth "
                        "(destabilising)")
    p.add_argument("--declination", type=float, default=0.0, metavar="DEG",
                   help="magnetic declination at the flight's location [deg] (WMM; the bundled plant's field "
                        "has 0)")
    p.add_argument("--mode", default="CRUISE", help="initial flight mode (default CRUISE)")
    p.add_argument("--disarmed", action="store_true", help="start disarmed (engines off)")
    p.add_argument("--airspeed", type=float, default=None, help="airspeed target [m/s] (default: first measured)")
    p.add_argument("--log-dir", default=None, metavar="DIR", help="where autopilot.npz and the tlogs go")
    p.add_argument("--duration", type=float, default=math.inf, metavar="S", help="stop after S simulated seconds")
    p.add_argument("--log-decimate", type=int, default=1, metavar="N",
                   help="autopilot log: one row every N sensor periods (1; the LOG_DECIMATE parameter)")
    p.add_argument("--no-hil-tlog", action="store_true",
                   help="do not write autopilot-hil.tlog (every frame of the lockstep link, ~250 MB per "
                        "simulated hour)")
    p.add_argument("--connect-timeout", type=float, default=120.0, metavar="S",
                   help="give up if the plant sends nothing for this long at start [s]")
    p.add_argument("--pace", type=float, default=None, metavar="F",
                   help="lockstep pacing: answer HIL_SENSOR(t) no earlier than wall start + t / F (default: at once)")
    p.add_argument("--state-rate", type=float, default=250.0, metavar="HZ",
                   help="HIL_STATE_QUATERNION and ELASTIC rate asked of the plant [Hz]")
    p.add_argument("--signing-passphrase-file", metavar="FILE",
                   help="MAVLink 2 signing on the GCS link, key of this passphrase (MAVProxy: signing key PASSPHRASE)")
    p.add_argument("--hil-signing-passphrase-file", metavar="FILE",
                   help="sign the HIL link too (the plant's --hil-signing-passphrase-file, same passphrase)")

    def error(message):  # bad flags: one line, exit 2
        print(f"hale-autopilot: error: {message}", file=sys.stderr)
        sys.exit(2)

    p.error = error
    return p


def check_args(args) -> str | None:
    """The first problem with the flags (one line), or None; creates nothing."""
    from hale_sitl.inputs import link_problem, signing_problem, writable_folder_problem

    for opt, value, lo in (("--duration", args.duration, 0.0), ("--connect-timeout", args.connect_timeout, 0.0),
                           ("--state-rate", args.state_rate, 0.0), ("--airspeed", args.airspeed, 0.0),
                           ("--pace", args.pace, 0.0)):
        if value is None:
            continue
        if math.isnan(value) or not value > lo or (opt != "--duration" and not math.isfinite(value)):
            return f"{opt} must be a finite number > {lo:g} (got {value})"
    if not 1 <= args.log_decimate <= 250:
        return f"--log-decimate must be 1 .. 250 sensor periods (got {args.log_decimate})"
    held: list = []
    try:
        for opt, url in (("--hil", args.hil), ("--gcs", None if args.no_gcs else args.gcs)):
            if url is not None:
                problem = link_problem(opt, url, held)  # parsed, host resolved, a listening port tried
                if problem:
                    return problem
    finally:
        for sock in held:
            sock.close()
    if not Path(args.gains).is_file():
        return f"--gains {args.gains}: no such file"
    if args.log_dir is not None:
        problem = writable_folder_problem("--log-dir", args.log_dir)
        if problem:
            return problem
    return signing_problem(args.signing_passphrase_file, args.hil_signing_passphrase_file, args.no_gcs)


class _GcsEvents(Events):
    def __init__(self) -> None:
        self.services = None
        self.log: list[str] = []

    def say(self, text, severity=M.MAV_SEVERITY_INFO):
        print(f"autopilot: {text}", file=sys.stderr, flush=True)
        self.log.append(text)
        if self.services is not None:
            self.services.statustext(text, severity)

    def mission_current(self, seq):
        if self.services is not None:
            self.services.mission_current_changed(seq)

    def item_reached(self, seq):
        if self.services is not None:
            self.services.send_mission_item_reached(seq)


class Autopilot:
    """The autopilot process's state and one loop iteration per HIL_SENSOR."""

    def __init__(self, args, schedule: GainSchedule, log_dir: Path) -> None:
        self.args, self.schedule, self.log_dir = args, schedule, log_dir
        self.epoch_s = time.time()
        self.events = _GcsEvents()
        self.mode0 = modes.parse_mode(args.mode)
        self.feedback = args.feedback
        self.controller = Controller(schedule, "full" if args.feedback == "estimated" else args.feedback)
        self.estimator = None
        if args.feedback == "estimated":
            from .estimator import Estimator

            self.estimator = Estimator(schedule, declination_rad=math.radians(args.declination),
                                       events=self._estimator_event)
        self.wing_layout_checked = False
        self.builder = MeasurementBuilder(schedule)
        self.flight = FlightManager(schedule.index("psi"), mode=self.mode0, armed=not args.disarmed,
                                    airspeed_m_s=args.airspeed or float(np.median(schedule.speeds_m_s)),
                                    settings=FlightSettings(airspeed_min_m_s=float(schedule.speeds_m_s[0]),
                                                            airspeed_max_m_s=float(schedule.speeds_m_s[-1])),
                                    events=self.events)
        from hale_sitl.mavlink.tlog import TlogWriter

        self.tlogs = [] if args.no_hil_tlog else [TlogWriter(log_dir / "autopilot-hil.tlog", epoch_s=self.epoch_s)]
        elastic_rate = args.state_rate if args.feedback == "full" else None
        state_rate = None if args.feedback == "estimated" else args.state_rate  # no ground truth asked
        self.hil = HilClient(args.hil, tlog=self.tlogs[0] if self.tlogs else None, state_rate_hz=state_rate,
                             elastic_rate_hz=elastic_rate)
        if args.hil_signing_passphrase_file:
            from hale_sitl.mavlink.signing import key_from_file

            self.hil.transport.set_signing_key(key_from_file(args.hil_signing_passphrase_file),
                                               unsigned_allowed=frozenset())
        self.services = None
        if not args.no_gcs:
            self.tlogs.append(TlogWriter(log_dir / "autopilot-gcs.tlog", epoch_s=self.epoch_s))
            self.services = self._open_gcs(args.gcs, self.tlogs[1])
            self.events.services = self.services
        self.meas = None
        self.frame_state = None
        self.frame_elastic = None
        self._estimated = None  # (imu, z) of the latest estimate, for snapshot()
        self.imu = None
        self.controls = np.zeros(7)
        self.failsafe = False
        self.started = False
        self.airspeed_set = args.airspeed is not None
        self._log_estimator = self.estimator is not None  # the log's columns are fixed at start
        self.log = AutopilotLog(log_dir, self._columns())
        self.stop_reason = ""
        self._pace_anchor = None  # (wall, sim) the pacing counts from
        self.log_every = args.log_decimate
        self._silent_offset_s = 0.0
        self._silent_since = 0.0
        self._n_steps = 0
        self._last_time_usec = -1  # the last HIL_SENSOR stepped
        self._parent_pid = os.getppid()
        self.duplicate_frames = 0

    # ---------------------------------------------------------- GCS
    def _open_gcs(self, url, tlog):
        from hale_sitl.mavlink.params import Parameter, ParameterStore
        from hale_sitl.mavlink.transport import open_link
        from hale_sitl.mavlink.vehicle import VehicleServices

        c, f = self.controller, self.flight

        def limit(field, scale=1.0):
            return lambda _n, v: setattr(c, "limits", replace(c.limits, **{field: v * scale}))

        def setting(field):
            return lambda _n, v: setattr(f, "settings", replace(f.settings, **{field: v}))

        L, S = c.limits, f.settings
        speeds = self.schedule.speeds_m_s
        params = ParameterStore([
            Parameter("AIRSPEED_CRUISE", f.airspeed_target_m_s, float(speeds[0]), float(speeds[-1]),
                      description="Airspeed target [m/s]", on_change=lambda _n, v: setattr(f, "airspeed_target_m_s", v)),
            Parameter("ROLL_LIMIT_DEG", math.degrees(L.bank_max_rad), 1.0, 30.0,
                      description="Bank limit [deg]", on_change=limit("bank_max_rad", math.pi / 180)),
            Parameter("PTCH_LIM_DEG", math.degrees(L.pitch_offset_max_rad), 0.5, 15.0,
                      description="Pitch limit about trim [deg]", on_change=limit("pitch_offset_max_rad", math.pi / 180)),
            Parameter("CLMB_MAX", L.climb_rate_max_m_s, 0.1, 5.0, description="Climb-rate limit [m/s]",
                      on_change=limit("climb_rate_max_m_s")),
            Parameter("SINK_MAX", L.sink_rate_max_m_s, 0.1, 5.0, description="Sink-rate limit [m/s]",
                      on_change=limit("sink_rate_max_m_s")),
            Parameter("WP_RADIUS", S.waypoint_radius_m, 10.0, 5000.0, description="Waypoint acceptance radius [m]",
                      on_change=setting("waypoint_radius_m")),
            Parameter("WP_LOITER_RAD", S.loiter_radius_m, 200.0, 20000.0, description="Loiter radius [m]",
                      on_change=setting("loiter_radius_m")),
            Parameter("AP_FEEDBACK", AP_FEEDBACK[self.args.feedback], 0, 2, is_int=True,
                      description="LQR feedback: 0 full state from the plant's truth, 1 rigid body only on truth "
                                  "(destabilising), 2 full state estimated from the sensors",
                      on_change=lambda _n, v: self.set_feedback(FEEDBACK_OF[int(v)])),
            Parameter("LOG_DECIMATE", self.args.log_decimate, 1, 250, is_int=True,
                      description="Autopilot log: one row every N sensor periods",
                      on_change=lambda _n, v: setattr(self, "log_every", int(v))),
        ])
        from hale_sitl.mavlink.signing import key_from_file, warn_if_exposed

        key = key_from_file(self.args.signing_passphrase_file) if self.args.signing_passphrase_file else None
        warn_if_exposed("hale-autopilot", "--gcs", url, key)
        link = open_link(url, tlog=tlog, signing_key=key)
        return VehicleServices(link, params, self.snapshot, custom_mode=self.mode0, handler=self.flight,
                               epoch_s=self.epoch_s, vehicle_name=f"hale-autopilot-{self.schedule.aircraft_name}")

    def _estimator_event(self, text: str, critical: bool = False) -> None:
        self.events.say(text, M.MAV_SEVERITY_CRITICAL if critical else M.MAV_SEVERITY_WARNING)

    def set_feedback(self, feedback: str) -> None:
        if feedback == "estimated":
            if self.estimator is None:
                if self.schedule.estimator is None:
                    self.events.say(f"no estimator in {self.schedule.source}: feedback stays {self.feedback}",
                                    M.MAV_SEVERITY_WARNING)
                    return
                from .estimator import Estimator

                self.estimator = Estimator(self.schedule, declination_rad=math.radians(self.args.declination),
                                           events=self._estimator_event)
            self.feedback = feedback
            self.controller.feedback = "full"
            self._warn_feedback()
            return
        from pymavlink.dialects.v20 import common as _M

        self.hil.requests.setdefault(_M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 1e6 / self.args.state_rate)
        if feedback == "full":
            self.hil.requests.setdefault(ELASTIC_MSG_ID, 1e6 / self.args.state_rate)
        self.hil.forget_acks()
        self._truth_asked_at = self.hil.time_s
        self._previous_feedback = self.feedback
        self.feedback = feedback
        self.controller.feedback = feedback
        self._warn_feedback()

    def _warn_feedback(self) -> None:
        fb = self.controller.feedback
        if self.feedback == "estimated":
            self.events.say("Estimated feedback: rigid body + elastic state from the sensors (EKF + modal KF)")
        elif fb == "rigid":
            worst = self.schedule.document.get("designs", [{}])
            lam = [max((e[0] for e in d.get("rigid", {}).get("closed_loop_eigenvalues_on_complete", [[0, 0]])),
                       default=0.0) for d in worst]
            self.events.say("RIGID-BODY FEEDBACK: the quasi-rigid design destabilises the flexible aircraft "
                            f"(linear max Re {max(lam):+.3f} 1/s)", M.MAV_SEVERITY_CRITICAL)
        else:
            self.events.say("Full feedback: rigid body + elastic state")

    def snapshot(self):
        from hale_sitl.mavlink.vehicle import NavOutput, VehicleSnapshot

        state, el = self.frame_state, self.frame_elastic
        if self._estimated is not None:  # built here, at the GCS's rate, not every sensor period
            imu, z = self._estimated
            state, el = self.estimator.state_record(imu), _estimated_tips(self.schedule, z)
        if state is None:
            return None
        named = ()
        if el is not None:
            named = tuple(zip(NAMED_VALUES, (el.tip_deflection_r_m, el.tip_deflection_l_m,
                                             el.tip_twist_r_rad, el.tip_twist_l_rad)))
        nav = None
        out = self.controller.last
        if out is not None and self.meas is not None:
            s = self.flight.nav_summary(self.meas)
            nav = NavOutput(nav_roll_rad=out.nav_roll_rad, nav_pitch_rad=out.nav_pitch_rad,
                            nav_bearing_rad=out.nav_heading_rad, target_bearing_rad=s["target_bearing_rad"],
                            wp_dist_m=s["wp_dist_m"], alt_error_m=s["alt_error_m"],
                            aspd_error_m_s=s["aspd_error_m_s"], xtrack_error_m=s["xtrack_m"])
        fl = self.flight
        seq = fl.mission[fl.mission_index].seq if fl.mission and fl.mission_index < len(fl.mission) else None
        controls = np.zeros(16)
        controls[:7] = self.controls
        return VehicleSnapshot(truth=state, controls=controls, armed=fl.armed, custom_mode=fl.mode,
                               system_status=M.MAV_STATE_CRITICAL if self.failsafe else None,
                               imu=self.imu, nav=nav, mission_seq=seq, named_values=named, prearm_ok=self.started)

    # ---------------------------------------------------------- log
    def _columns(self):
        return (["t", "mode", "armed", "airspeed_m_s", "alt_m", "north_m", "east_m",
                 "nav_roll_rad", "nav_pitch_rad", "nav_heading_rad", "alt_ref_m", "airspeed_ref_m_s",
                 "scheduled_speed_m_s"] + [f"cmd_{i}" for i in range(7)]
                + [f"z_{n}" for n in self.schedule.measured_names]
                + (self.estimator.log_names() if self._log_estimator else []))

    # ---------------------------------------------------------- loop
    def step(self, fr) -> None:
        """Answer one HIL_SENSOR."""
        self.imu = fr.imu
        t = fr.time_usec * 1e-6
        est = self.estimator
        est_m = None
        if est is not None:
            self._check_wing_layout(fr)
            est_m = est.update(t, fr.imu, fr.gps, fr.wing)
        if self.feedback != "estimated" and fr.state is None and est_m is not None:
            # switched to truth feedback: fly on the estimate until the truth arrives, or go back
            if t - getattr(self, "_truth_asked_at", t) > TRUTH_WAIT_S:
                self.events.say(f"no ground truth from the plant (--no-truth?): feedback back to estimated",
                                M.MAV_SEVERITY_WARNING)
                self.set_feedback("estimated")
        use_est = est_m is not None and (self.feedback == "estimated" or fr.state is None)
        if not use_est:
            state = fr.state
        elif self.flight.frame is None or not self.started:
            state = est.state_record(fr.imu)  # home and the first airspeed come from it
        else:
            state = _DEFERRED  # the GCS's record of the estimate is built when a snapshot asks for it
        if state is None:  # before the first HIL_STATE_QUATERNION (or GPS fix): hold the trim
            v = self.args.airspeed or float(np.median(self.schedule.speeds_m_s))
            self.controls = self.controller.trim_controls(v)
            if est is not None:
                est.applied(self.controls * self.controller.scale, v)
            self.hil.send_controls(fr.time_usec, self.controls, armed=self.flight.armed)
            return
        self._estimated = (fr.imu, est_m.z) if use_est else None
        self.frame_state = None if use_est else state
        self.frame_elastic = None if use_est else fr.elastic
        if self.flight.frame is None:
            self.flight.set_home(state.lat_deg, state.lon_deg, state.alt_m)
            if self.services is not None:
                self.services.set_home(state.lat_deg, state.lon_deg, state.alt_m)
            self._check_compatible(state, None if use_est else fr.elastic)
        if not self.started:
            self.started = True
            if not self.airspeed_set:
                self.flight.airspeed_target_m_s = float(state.airspeed_true_m_s)
            joined = f" (joined a flight in progress at t = {t:.3f} s)" if t > 1.0 else ""
            self.events.say(f"Autopilot flying: mode {modes.mode_name(self.flight.mode)}, "
                            f"{'armed' if self.flight.armed else 'disarmed'}{joined}")
            self._warn_feedback()
        m = est_m if use_est else self.builder.build(t, state, fr.elastic, self.flight.frame)
        self.meas = m
        targets = self.flight.targets(m)
        if self.flight.reset_requested:
            self.controller.reset(m)
            self.flight.reset_requested = False
        out = self.controller.update(m, targets, armed=self.flight.armed)
        controls = out.controls
        if self.flight.mode == modes.MANUAL:
            controls = self._manual(m)
        self.controls = controls
        self._pace(t)
        # the answer leaves first: what follows (the estimator's actuator model for the next
        # period, the log) runs while the plant steps
        self.hil.send_controls(fr.time_usec, controls, armed=self.flight.armed)
        if est is not None:  # (and the estimator's sensor checks and wind low-pass, left for after the answer)
            est.applied(controls * self.controller.scale, m.airspeed_m_s)
        self._n_steps += 1
        if self._n_steps % self.log_every:
            return
        row = self.log.slot()  # filled in place: the columns of _columns()
        row[:_N_HEAD] = (t, self.flight.mode, self.flight.armed, m.airspeed_m_s, m.alt_m, m.north_m, m.east_m,
                         out.nav_roll_rad, out.nav_pitch_rad, out.nav_heading_rad, out.altitude_ref_m,
                         out.airspeed_ref_m_s, out.scheduled_speed_m_s)
        n = _N_HEAD + len(controls)
        row[_N_HEAD:n] = controls
        row[n:n + len(m.z)] = m.z
        if self._log_estimator:
            row[n + len(m.z):] = self.estimator.log_values()
        self.log.commit()

    def _pace(self, t: float) -> None:
        """Real-time pacing of a lockstep loop: the plant waits for our answer."""
        F = self.args.pace
        if not F:
            return
        now = time.monotonic()
        if self._pace_anchor is None or now - (self._pace_anchor[0] + (t - self._pace_anchor[1]) / F) > 0.5:
            self._pace_anchor = (now, t)  # start, or re-anchor after a stall (no catch-up burst)
            return
        wait = self._pace_anchor[0] + (t - self._pace_anchor[1]) / F - now
        if wait > 0:
            time.sleep(wait)

    def _manual(self, m) -> np.ndarray:
        """Stick pass-through about the trim commands."""
        c = self.controller.trim_controls(m.airspeed_m_s).copy()
        s = self.flight.sticks
        c[4] = np.clip(c[4] + s["roll"], -1, 1)
        c[5] = np.clip(c[5] + s["pitch"], -1, 1)
        c[6] = np.clip(c[6] + s["yaw"], -1, 1)
        if s["throttle"] is not None:
            c[:4] = s["throttle"]
        if not self.flight.armed:
            c[:4] = 0.0
        return c

    def _check_wing_layout(self, fr) -> None:
        """The plant's wing channels must be the ones the estimator was designed for (once)."""
        if self.wing_layout_checked or fr.wing is None:
            return
        from hale_sitl.mavlink.wingsens import layout_id

        self.wing_layout_checked = True
        want = layout_id(self.schedule.estimator.wing_channels)
        if fr.wing_layout != want or len(fr.wing) != len(self.schedule.estimator.wing_channels):
            raise ScheduleError(f"{self.schedule.source}: the plant's wing sensors ({len(fr.wing)} channels, layout "
                                f"{fr.wing_layout:06x}) are not the ones the estimator was designed for "
                                f"({', '.join(self.schedule.estimator.wing_channels)}, layout {want:06x})")

    def _check_compatible(self, state, elastic_sample) -> None:
        kw = {"altitude_m": state.alt_m}
        if elastic_sample is not None:
            kw.update(n_bending=len(elastic_sample.q_r), n_torsion=len(elastic_sample.xi_r))
        self.schedule.check_compatible(**kw)

    def run(self) -> int:
        t_start = time.monotonic()
        last_gcs = -1.0
        while not self.stop_reason:
            frames = self.hil.poll(0.02, armed=self.flight.armed, critical=self.failsafe)
            for fr in frames:
                if fr.time_usec <= self._last_time_usec:
                    # a lockstep plant re-sends a period it has no answer for: answer it again,
                    # never step twice (the flight must not depend on wall-clock waits)
                    self.duplicate_frames += 1
                    self.hil.send_controls(fr.time_usec, self.controls, armed=self.flight.armed)
                    continue
                if self.failsafe:
                    self.failsafe = False
                    self._silent_offset_s += time.monotonic() - self._silent_since
                    # a lockstep plant waited for us: no simulated time passed, nothing flew on the
                    # trim commands, so the controller goes on as it was
                    frozen = self._last_time_usec >= 0 and fr.time_usec - self._last_time_usec <= FROZEN_GAP_US
                    self.events.say("HIL sensor data back: control resumed"
                                    + (" (the simulation waited)" if frozen else ""))
                    if self.meas is not None and not frozen:
                        self.controller.reset(self.meas)
                self._last_time_usec = fr.time_usec
                self.step(fr)
                if self.hil.time_s >= self.args.duration:
                    self.stop_reason = "duration reached"
                    break
            now = time.monotonic()
            if not frames:
                last = self.hil.last_frame_wall
                if last is None:
                    if now - t_start > self.args.connect_timeout:
                        print(f"autopilot: no HIL_SENSOR from {self.args.hil} within {self.args.connect_timeout} s",
                              file=sys.stderr)
                        return 3
                elif now - last > SENSOR_TIMEOUT_S and not self.failsafe:
                    self.failsafe = True
                    self._silent_since = last
                    self.events.say(f"HIL sensor data lost at t = {self.hil.time_s:.3f} s: holding trim",
                                    M.MAV_SEVERITY_CRITICAL)
                    if self.meas is not None:
                        trim = self.controller.trim_controls(self.meas.airspeed_m_s)
                        # stamped so that no lockstep receiver takes it for the last period's answer
                        self.hil.send_failsafe_controls(self._last_time_usec, trim, armed=self.flight.armed)
                if self.failsafe and os.getppid() != self._parent_pid:
                    # whoever started us (fly, a replay, a campaign worker) is gone and the plant is silent:
                    # nobody will fly this aircraft again, so do not wait for ever
                    print("autopilot: the plant is silent and the process that started us has exited: stopping",
                          file=sys.stderr)
                    self.stop_reason = "orphaned"
                    return 3
                if (self.failsafe or last is None) and now - last_gcs > 1.0:
                    self.hil.heartbeat(armed=self.flight.armed, critical=self.failsafe)  # let the plant find us
            if self.services is not None:
                self.services.custom_mode = self.flight.mode
                self.services.update(self._gcs_time(now), 0.0)
            if now - last_gcs > 1.0:
                last_gcs = now
        return 0

    def _gcs_time(self, now: float) -> float:
        """Clock of the GCS link: simulation time, plus the wall time the plant was silent
        (the autopilot's own clock runs on while the plant is frozen, so heartbeats and
        streams go on and never go backwards)."""
        silent = now - self._silent_since if self.failsafe else 0.0
        return self.hil.time_s + self._silent_offset_s + silent

    def close(self) -> None:
        self.log.close()
        self.hil.close()
        if self.services is not None:
            self.services.transport.close()
        for t in self.tlogs:
            t.close()


_N_HEAD = 13
"""Scalar columns at the head of the log row (t .. scheduled_speed_m_s of _columns())."""
_DEFERRED = object()
"""Stands for the estimate's state record in step(), which builds it only when needed."""


def _estimated_tips(schedule, z):
    """Tip deflection and twist of the estimate (ELASTIC-like record for the GCS's NAMED_VALUE_FLOATs)."""
    from types import SimpleNamespace

    Ub, Pt = schedule.tip_bending_shape, schedule.tip_torsion_shape
    nb, nt = schedule.n_bending, schedule.n_torsion
    ix = schedule.index
    q = lambda side, n: np.array([z[ix(f"{side}{k + 1}")] for k in range(n)])  # noqa: E731
    return SimpleNamespace(tip_deflection_r_m=float(Ub @ q("q_r", nb)), tip_deflection_l_m=float(Ub @ q("q_l", nb)),
                           tip_twist_r_rad=float(Pt @ q("xi_r", nt)), tip_twist_l_rad=float(Pt @ q("xi_l", nt)))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    problem = check_args(args)
    if problem:
        print(f"hale-autopilot: error: {problem}", file=sys.stderr)
        return 2
    try:
        modes.parse_mode(args.mode)
        schedule = GainSchedule.load(args.gains)
    except (ValueError, ScheduleError, OSError) as e:
        print(f"hale-autopilot: error: {e}", file=sys.stderr)
        return 2
    log_dir = Path(args.log_dir or f"logs/autopilot-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}")
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
        ap = Autopilot(args, schedule, log_dir)
    except (ValueError, OSError) as e:
        print(f"hale-autopilot: error: {e}", file=sys.stderr)
        return 2

    def stop(signum, _frame):
        ap.stop_reason = f"signal {signal.Signals(signum).name}"

    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, stop)
    code = 0
    try:
        code = ap.run()
    except ScheduleError as e:
        print(f"hale-autopilot: error: {e}", file=sys.stderr)
        code = 2
    finally:
        ap.close()
    c = ap.hil.counters
    print(json.dumps({"autopilot_exit": code, "stopped_by": ap.stop_reason, "frames": ap.hil.frames,
                      "sim_time_s": ap.hil.time_s, "hil_received": c.received, "hil_dropped": c.dropped,
                      "log_dir": str(log_dir),
                      **(ap.services.link_counters("gcs") if ap.services is not None else {})}), file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
