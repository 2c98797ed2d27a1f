"""Flight modes, commands and missions: what the pilot or the ground station
asks, turned into :class:`~autopilot.control.Targets` every step.

Mode behaviour (ArduPlane's numbers and, where it makes sense for a HALE,
its behaviour):

=========  ==================================================================
MANUAL     stick pass-through (RC_CHANNELS_OVERRIDE / MANUAL_CONTROL) about
           the trim commands; no stabilisation at all
STABILIZE  wings level (roll stick: bank), pitch at trim (pitch stick:
FBWA       offset), airspeed held; no altitude or heading hold
CRUISE     hold the heading, altitude and airspeed at entry (altitude and
           airspeed changed by DO_CHANGE_ALTITUDE / DO_CHANGE_SPEED)
AUTO       fly the mission's NAV_WAYPOINT legs (vector-field line following,
           MISSION_CURRENT / MISSION_ITEM_REACHED); NAV_LOITER_UNLIM loiters,
           NAV_RETURN_TO_LAUNCH returns; at the end: RTL, as ArduPlane
RTL        fly to home at the current target altitude, then loiter there
LOITER     circle the point where the mode was entered
GUIDED     fly to the guided target (DO_REPOSITION, MISSION_ITEM current=2)
           and loiter around it; without a target, loiter where entered
=========  ==================================================================

A mission's item 0 is skipped when it is ArduPilot's home placeholder (a
NAV_WAYPOINT within 100 m of home, or at 0, 0), so missions made for
ArduPlane fly the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as M

from . import guidance, modes
from .control import Measurement, Targets, targets
from .geo import LocalFrame

FORCE_DISARM_MAGIC = 21196
HOME_PLACEHOLDER_M = 100.0
RELATIVE_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
ABSOLUTE_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT)


@dataclass(frozen=True)
class FlightSettings:
    loiter_radius_m: float = 1500.0
    """A HALE turns gently: 1.5 km at 50 m/s is a 10 deg bank."""
    waypoint_radius_m: float = 200.0
    airspeed_min_m_s: float = 40.0
    airspeed_max_m_s: float = 60.0


class Events:
    """What the flight manager tells the outside (the GCS link wires these)."""

    def say(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        pass

    def mission_current(self, seq: int) -> None:
        pass

    def item_reached(self, seq: int) -> None:
        pass


@dataclass
class Waypoint:
    seq: int
    command: int
    north_m: float
    east_m: float
    alt_m: float
    param1: float = 0.0
    param2: float = 0.0


class FlightManager:
    """Modes, arming, targets and missions of the bundled autopilot."""

    def __init__(self, psi_index: int, *, mode: int = modes.CRUISE, armed: bool = True, airspeed_m_s: float = 50.0,
                 settings: FlightSettings = FlightSettings(), events: Events | None = None) -> None:
        self.psi_index = int(psi_index)
        """Position of the heading psi in the measured variables z."""
        self.mode = mode
        self.armed = armed
        self.settings = settings
        self.events = events or Events()
        self.frame: LocalFrame | None = None
        self.home: tuple[float, float, float] | None = None
        self.meas: Measurement | None = None
        self.airspeed_target_m_s = float(airspeed_m_s)
        self.altitude_target_m: float | None = None
        self.heading_hold_rad: float | None = None
        self.loiter_centre: tuple[float, float] | None = None
        self.guided_target: tuple[float, float, float] | None = None  # n, e, alt
        self.mission: list[Waypoint] = []
        self.mission_index = 0
        self.leg_start: tuple[float, float] | None = None
        self.sticks = {"roll": 0.0, "pitch": 0.0, "yaw": 0.0, "throttle": None}
        """Pilot inputs (-1..1; throttle 0..1 or None until given) from RC override / MANUAL_CONTROL."""
        self.lateral = guidance.WINGS_LEVEL
        self._pending_entry = True
        self.mode_changes = 0
        self.reset_requested = False
        """Set when a mode change needs the controller's references re-anchored."""
        self._mission_before_home: list | None = None

    # ------------------------------------------------------------ helpers
    def set_home(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        self.home = (lat_deg, lon_deg, alt_m)
        self.frame = LocalFrame(lat_deg, lon_deg, alt_m)
        if self._mission_before_home is not None:  # uploaded before the vehicle knew where it was
            items, self._mission_before_home = self._mission_before_home, None
            self.mission_changed(M.MAV_MISSION_TYPE_MISSION, items)

    def _pos(self):
        m = self.meas
        return (m.north_m, m.east_m) if m is not None else (0.0, 0.0)

    def _to_ne(self, lat_deg, lon_deg):
        n, e, _ = self.frame.to_ned(lat_deg, lon_deg, self.frame.alt_m)
        return n, e

    def _alt_from_frame(self, z: float, frame: int | None) -> float:
        """Altitude MSL [m] of a command's z in its frame (relative frames add home)."""
        if frame in RELATIVE_FRAMES and self.home is not None:
            return self.home[2] + float(z)
        return float(z)

    # ------------------------------------------------------------ modes
    def set_mode(self, base_mode: int, custom_mode: int) -> bool:
        """SET_MODE / DO_SET_MODE: custom modes of :mod:`autopilot.modes` only."""
        if not base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and base_mode != 0:
            return False
        return self.change_mode(int(custom_mode))

    def change_mode(self, mode: int, reason: str = "") -> bool:
        if mode not in modes.MODE_NAMES:
            self.events.say(f"Mode {mode} not available", M.MAV_SEVERITY_WARNING)
            return False
        if mode == modes.AUTO and not self.mission:
            self.events.say("AUTO: no mission", M.MAV_SEVERITY_WARNING)
            return False
        self.mode = mode
        self.mode_changes += 1
        self._pending_entry = True
        self.reset_requested = True
        self.events.say(f"Mode {modes.mode_name(mode)}" + (f" ({reason})" if reason else ""))
        if self.meas is not None:
            self._enter(self.meas)
        return True

    def _enter(self, m: Measurement) -> None:
        """Capture what the new mode holds."""
        self._pending_entry = False
        psi = float(m.z[self.psi_index])
        if self.mode in (modes.CRUISE,):
            self.heading_hold_rad = psi
        if self.altitude_target_m is None or self.mode in (modes.CRUISE, modes.LOITER):
            self.altitude_target_m = m.alt_m
        if self.mode == modes.LOITER or (self.mode == modes.GUIDED and self.guided_target is None):
            self.loiter_centre = self._loiter_centre_ahead(m)
        if self.mode == modes.AUTO:
            self.leg_start = (m.north_m, m.east_m)
            self._announce_current()
        if self.mode == modes.RTL:
            self.leg_start = (m.north_m, m.east_m)
        if self.mode == modes.GUIDED and self.guided_target is not None:
            self.leg_start = (m.north_m, m.east_m)

    def _loiter_centre_ahead(self, m: Measurement) -> tuple[float, float]:
        """Centre of a circle through the current position, to the right (clockwise loiter)."""
        psi = float(m.z[self.psi_index])
        R = self.settings.loiter_radius_m
        return m.north_m + R * math.cos(psi + math.pi / 2), m.east_m + R * math.sin(psi + math.pi / 2)

    # ------------------------------------------------------------ every step
    def targets(self, m: Measurement) -> Targets:
        """The targets of the current mode at this measurement (home must be set)."""
        self.meas = m
        if self._pending_entry:
            self._enter(m)
        pos = (m.north_m, m.east_m)
        V = self.airspeed_target_m_s
        mode = self.mode
        lat = guidance.WINGS_LEVEL
        alt = self.altitude_target_m
        if mode in (modes.STABILIZE, modes.FBWA, modes.MANUAL):
            alt = None
        elif mode == modes.CRUISE:
            lat = guidance.heading_hold(self.heading_hold_rad)
        elif mode == modes.LOITER:
            lat = guidance.loiter(pos, self.loiter_centre, self.settings.loiter_radius_m, m.airspeed_m_s)
        elif mode == modes.GUIDED:
            lat, alt = self._fly_to_then_loiter(pos, m, self.guided_target, alt)
        elif mode == modes.RTL:
            lat, alt = self._fly_to_then_loiter(pos, m, (0.0, 0.0, alt if alt is not None else m.alt_m), alt)
        elif mode == modes.AUTO:
            lat, alt = self._auto(pos, m)
        self.lateral = lat
        return targets(lat, alt, V, self.sticks["roll"], self.sticks["pitch"])

    def _fly_to_then_loiter(self, pos, m, target, alt):
        if target is None:
            return guidance.loiter(pos, self.loiter_centre, self.settings.loiter_radius_m, m.airspeed_m_s), alt
        tn, te, talt = target
        R = self.settings.loiter_radius_m
        d = math.hypot(tn - pos[0], te - pos[1])
        if d > 1.5 * R:
            lat, _ = guidance.follow_line(pos, self.leg_start or pos, (tn, te))
        else:
            lat = guidance.loiter(pos, (tn, te), R, m.airspeed_m_s)
            lat = guidance.Lateral(lat.heading_rad, lat.turn_rate_ff_rad_s, lat.xtrack_m,
                                   lat.target_bearing_rad, d)
        return lat, talt

    # ------------------------------------------------------------ AUTO
    def _announce_current(self) -> None:
        if self.mission and self.mission_index < len(self.mission):
            self.events.mission_current(self.mission[self.mission_index].seq)

    def _auto(self, pos, m):
        if self.mission_index >= len(self.mission):
            self.change_mode(modes.RTL, "mission complete")
            return self._fly_to_then_loiter(pos, m, (0.0, 0.0, self.altitude_target_m or m.alt_m), None)
        wp = self.mission[self.mission_index]
        if wp.command == M.MAV_CMD_NAV_LOITER_UNLIM:
            self.altitude_target_m = wp.alt_m
            return guidance.loiter(pos, (wp.north_m, wp.east_m), self.settings.loiter_radius_m,
                                   m.airspeed_m_s), wp.alt_m
        if wp.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.events.item_reached(wp.seq)
            self.change_mode(modes.RTL, "mission")
            return guidance.WINGS_LEVEL, self.altitude_target_m
        start = self.leg_start or pos
        lat, along = guidance.follow_line(pos, start, (wp.north_m, wp.east_m))
        self.altitude_target_m = wp.alt_m
        if lat.distance_m < self.settings.waypoint_radius_m or along >= guidance.leg_length(start, (wp.north_m, wp.east_m)):
            self.events.item_reached(wp.seq)
            self.events.say(f"Reached waypoint #{wp.seq} dist {lat.distance_m:.0f}m")
            self.leg_start = (wp.north_m, wp.east_m)
            self.mission_index += 1
            self._skip_non_nav()
            self._announce_current()
        return lat, wp.alt_m

    def _skip_non_nav(self) -> None:
        """Apply DO_ items inline until the next NAV_ item."""
        while self.mission_index < len(self.mission):
            wp = self.mission[self.mission_index]
            if wp.command == M.MAV_CMD_DO_CHANGE_SPEED:
                if wp.param2 > 0:
                    self.airspeed_target_m_s = self._clip_speed(wp.param2)
                self.mission_index += 1
                continue
            break

    def mission_changed(self, mission_type: int, items: list) -> None:
        if mission_type != M.MAV_MISSION_TYPE_MISSION:
            return
        self.mission = []
        if self.frame is None:  # no home yet: the items wait for it (a GCS may upload before the first fix)
            self._mission_before_home = list(items)
            self.events.say(f"Mission: {len(items)} items received, waiting for home")
            return
        for it in items:
            if it.command not in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_UNLIM,
                                  M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_DO_CHANGE_SPEED):
                self.events.say(f"Mission item {it.seq}: command {it.command} ignored", M.MAV_SEVERITY_WARNING)
                continue
            lat, lon = it.x * 1e-7, it.y * 1e-7
            n, e = self._to_ne(lat, lon) if it.command != M.MAV_CMD_DO_CHANGE_SPEED else (0.0, 0.0)
            if it.seq == 0 and it.command == M.MAV_CMD_NAV_WAYPOINT and (
                    math.hypot(n, e) < HOME_PLACEHOLDER_M or (it.x == 0 and it.y == 0)):
                continue  # ArduPilot's home placeholder
            alt = self._alt_from_frame(it.z, it.frame)
            self.mission.append(Waypoint(it.seq, it.command, n, e, alt, it.param1, it.param2))
        self.mission_index = 0
        self.events.say(f"Mission: {len(self.mission)} items")
        if self.mode == modes.AUTO:
            self.leg_start = self._pos()
            self._announce_current()

    def set_current(self, seq: int) -> bool:
        for i, wp in enumerate(self.mission):
            if wp.seq == seq:
                self.mission_index = i
                self.leg_start = self._pos()
                self._announce_current()
                return True
        return False

    # ------------------------------------------------------------ commands
    def _clip_speed(self, v: float) -> float:
        s = self.settings
        return float(min(max(v, s.airspeed_min_m_s), s.airspeed_max_m_s))

    def command(self, command: int, params: tuple, msg) -> int | None:
        """COMMAND_LONG / COMMAND_INT of the flight software; None: not ours."""
        p = params
        frame = getattr(msg, "frame", None) if msg is not None and msg.get_type() == "COMMAND_INT" else None
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(p[0] >= 0.5, int(round(p[1])) == FORCE_DISARM_MAGIC if math.isfinite(p[1]) else False)
        if command == M.MAV_CMD_DO_CHANGE_SPEED:
            v = p[1]
            if not math.isfinite(v):
                return M.MAV_RESULT_DENIED
            if v <= 0:
                return M.MAV_RESULT_ACCEPTED  # -1/0: no change
            s = self.settings
            if not s.airspeed_min_m_s <= v <= s.airspeed_max_m_s:
                self.events.say(f"Speed {v:.1f} m/s outside {s.airspeed_min_m_s:.0f}..{s.airspeed_max_m_s:.0f}",
                                M.MAV_SEVERITY_WARNING)
                return M.MAV_RESULT_DENIED
            self.airspeed_target_m_s = float(v)
            self.events.say(f"Airspeed target {v:.1f} m/s")
            return M.MAV_RESULT_ACCEPTED
        if command == M.MAV_CMD_DO_CHANGE_ALTITUDE:
            if not math.isfinite(p[0]):
                return M.MAV_RESULT_DENIED
            fr = int(p[1]) if math.isfinite(p[1]) else M.MAV_FRAME_GLOBAL
            return self._change_altitude(self._alt_from_frame(p[0], fr))
        if command == M.MAV_CMD_DO_REPOSITION:
            lat, lon, z = p[4], p[5], p[6]
            if msg is not None and msg.get_type() == "COMMAND_LONG":
                frame = M.MAV_FRAME_GLOBAL
            if not (math.isfinite(lat) and math.isfinite(lon)) or (lat == 0 and lon == 0):
                return M.MAV_RESULT_DENIED
            alt = self._alt_from_frame(z, frame) if math.isfinite(z) else self.altitude_target_m
            if math.isfinite(p[0]) and p[0] > 0:
                self.airspeed_target_m_s = self._clip_speed(p[0])
            return self._guided_to(lat, lon, alt)
        if command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return M.MAV_RESULT_ACCEPTED if self.change_mode(modes.RTL, "command") else M.MAV_RESULT_FAILED
        if command == M.MAV_CMD_NAV_LOITER_UNLIM:
            return M.MAV_RESULT_ACCEPTED if self.change_mode(modes.LOITER, "command") else M.MAV_RESULT_FAILED
        if command == M.MAV_CMD_MISSION_START:
            if not self.mission:
                self.events.say("MISSION_START: no mission", M.MAV_SEVERITY_WARNING)
                return M.MAV_RESULT_FAILED
            first = int(p[0]) if math.isfinite(p[0]) and p[0] > 0 else None
            if first is not None:
                self.set_current(first)
            else:
                self.mission_index = 0
            return M.MAV_RESULT_ACCEPTED if self.change_mode(modes.AUTO, "mission start") else M.MAV_RESULT_FAILED
        return None

    def _arm(self, arm: bool, force: bool) -> int:
        if arm:
            if not self.armed:
                self.armed = True
                self.events.say("Throttle armed")
            return M.MAV_RESULT_ACCEPTED
        if self.armed and not force:
            self.events.say("Disarm refused: in flight (force with param2 = 21196)", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_FAILED
        self.armed = False
        self.events.say("Throttle disarmed: engines off, surfaces still stabilised", M.MAV_SEVERITY_WARNING)
        return M.MAV_RESULT_ACCEPTED

    def _change_altitude(self, alt_m: float) -> int:
        if not math.isfinite(alt_m):
            return M.MAV_RESULT_DENIED
        self.altitude_target_m = float(alt_m)
        if self.guided_target is not None:
            n, e, _ = self.guided_target
            self.guided_target = (n, e, float(alt_m))
        self.events.say(f"Altitude target {alt_m:.0f} m")
        return M.MAV_RESULT_ACCEPTED

    def _guided_to(self, lat_deg: float, lon_deg: float, alt_m: float | None) -> int:
        if self.frame is None:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        n, e = self._to_ne(lat_deg, lon_deg)
        alt = float(alt_m) if alt_m is not None else (self.meas.alt_m if self.meas else self.frame.alt_m)
        self.guided_target = (n, e, alt)
        self.altitude_target_m = alt
        self.leg_start = self._pos()
        self.events.say(f"Guided target {lat_deg:.6f} {lon_deg:.6f} {alt:.0f} m")
        if self.mode != modes.GUIDED:
            self.change_mode(modes.GUIDED, "guided target")
        return M.MAV_RESULT_ACCEPTED

    def guided_item(self, item, current: int) -> int:
        """MISSION_ITEM(_INT) with current = 2 (guided target) or 3 (change altitude), as MAVProxy sends."""
        alt = self._alt_from_frame(item.z, item.frame)
        if current == 3:
            return M.MAV_MISSION_ACCEPTED if self._change_altitude(alt) == M.MAV_RESULT_ACCEPTED else M.MAV_MISSION_ERROR
        if current == 2:
            if item.x == 0 and item.y == 0:
                return M.MAV_MISSION_INVALID_PARAM5_X
            ok = self._guided_to(item.x * 1e-7, item.y * 1e-7, alt)
            return M.MAV_MISSION_ACCEPTED if ok == M.MAV_RESULT_ACCEPTED else M.MAV_MISSION_ERROR
        return M.MAV_MISSION_UNSUPPORTED

    def manual(self, msg) -> None:
        """RC_CHANNELS_OVERRIDE (channels 1-4: roll, pitch, throttle, yaw as ArduPlane's RCMAP) or MANUAL_CONTROL."""
        kind = msg.get_type()
        if kind == "MANUAL_CONTROL":
            self.sticks.update(pitch=_clip1(msg.x / 1000.0), roll=_clip1(msg.y / 1000.0), yaw=_clip1(msg.r / 1000.0),
                               throttle=min(max(msg.z / 1000.0, 0.0), 1.0))
        elif kind == "RC_CHANNELS_OVERRIDE":
            def ch(v, centre=1500.0):
                return None if v in (0, 65535, 65534) else (v - centre) / 500.0
            r, pt, th, y = ch(msg.chan1_raw), ch(msg.chan2_raw), ch(msg.chan3_raw, 1000.0), ch(msg.chan4_raw)
            if r is not None:
                self.sticks["roll"] = _clip1(r)
            if pt is not None:
                self.sticks["pitch"] = _clip1(pt)
            if y is not None:
                self.sticks["yaw"] = _clip1(y)
            if th is not None:
                self.sticks["throttle"] = min(max(th / 2.0, 0.0), 1.0)

    # ------------------------------------------------------------ telemetry
    def nav_summary(self, m: Measurement) -> dict:
        lat = self.lateral
        return {"target_bearing_rad": lat.target_bearing_rad, "wp_dist_m": lat.distance_m,
                "xtrack_m": lat.xtrack_m,
                "alt_error_m": (self.altitude_target_m - m.alt_m) if self.altitude_target_m is not None else 0.0,
                "aspd_error_m_s": self.airspeed_target_m_s - m.airspeed_m_s}


def _clip1(v: float) -> float:
    return float(min(max(v, -1.0), 1.0))

