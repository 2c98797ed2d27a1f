"""Lateral guidance: which heading to fly for a line, a point or a circle.

Pure geometry in the local north-east frame [m]; the controller turns the
desired heading into a bank through its heading-rate reference model.

* Line following (AUTO legs, RTL/GUIDED approach): a vector field, the
  desired heading tends to the leg's bearing minus an intercept angle that
  grows with the cross-track error e: psi_d = chi_leg - chi_inf (2/pi)
  atan(k e) (Nelson et al., "Vector field path following for miniature air
  vehicles", IEEE T-RO 2007).  Far off the leg the aircraft heads in at
  chi_inf; on the leg it flies the leg.
* Loiter: the circle's vector field, psi_d = tangent + atan(k (d - R)), with
  the feed-forward turn rate V / R once near the circle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .geo import bearing_rad, wrap_pi

INTERCEPT_RAD = math.radians(60.0)


@dataclass(frozen=True)
class Lateral:
    """What guidance asks of the lateral controller (SI, local frame).

    heading_rad None means no heading to hold (wings level, the reference
    heading follows the aircraft).
    """

    heading_rad: float | None
    turn_rate_ff_rad_s: float = 0.0
    xtrack_m: float = 0.0
    """Cross-track error, + right of the path [m]."""
    target_bearing_rad: float = 0.0
    distance_m: float = 0.0
    """Distance to the current target point [m]."""


def follow_line(pos_ne, a_ne, b_ne, *, xtrack_gain_per_m: float = 1.0 / 400.0,
                intercept_rad: float = INTERCEPT_RAD) -> tuple[Lateral, float]:
    """Follow the leg a -> b.

    Returns
    -------
    (Lateral, along_m)
        ``along_m`` is the distance travelled along the leg past ``a`` (the
        leg is done when it reaches the leg's length).
    """
    n, e = pos_ne
    chi = bearing_rad(a_ne[0], a_ne[1], b_ne[0], b_ne[1])
    dn, de = n - a_ne[0], e - a_ne[1]
    along = dn * math.cos(chi) + de * math.sin(chi)
    xtrack = -dn * math.sin(chi) + de * math.cos(chi)
    psi_d = chi - intercept_rad * (2.0 / math.pi) * math.atan(xtrack_gain_per_m * xtrack)
    dist = math.hypot(b_ne[0] - n, b_ne[1] - e)
    return Lateral(wrap_pi(psi_d), 0.0, xtrack, bearing_rad(n, e, b_ne[0], b_ne[1]), dist), along


def leg_length(a_ne, b_ne) -> float:
    return math.hypot(b_ne[0] - a_ne[0], b_ne[1] - a_ne[1])


def loiter(pos_ne, centre_ne, radius_m: float, speed_m_s: float, *, clockwise: bool = True,
           gain_per_m: float = 1.0 / 300.0) -> Lateral:
    """Circle ``centre_ne`` at ``radius_m``; clockwise seen from above (right turns) by default."""
    n, e = pos_ne
    d = math.hypot(n - centre_ne[0], e - centre_ne[1])
    sign = 1.0 if clockwise else -1.0
    radial = bearing_rad(centre_ne[0], centre_ne[1], n, e)  # centre -> aircraft
    tangent = radial + sign * math.pi / 2.0
    psi_d = tangent + sign * math.atan(gain_per_m * (d - radius_m))
    near = abs(d - radius_m) < 0.5 * radius_m
    ff = sign * speed_m_s / radius_m if near else 0.0
    return Lateral(wrap_pi(psi_d), ff, sign * (d - radius_m), bearing_rad(n, e, centre_ne[0], centre_ne[1]), d)


def heading_hold(heading_rad: float) -> Lateral:
    # the same heading every step of a heading hold: the same (immutable) record as last time
    held = _held
    if held[0] != heading_rad or held[1] is None:
        held[:] = [heading_rad, Lateral(wrap_pi(heading_rad))]
    return held[1]


_held: list = [None, None]  # (heading_rad, its Lateral) of the last heading_hold


WINGS_LEVEL = Lateral(None)
