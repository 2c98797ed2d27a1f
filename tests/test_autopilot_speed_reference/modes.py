"""Flight modes with ArduPlane's custom-mode numbers.

Ground stations (pymavlink, MAVProxy, QGroundControl) name the modes of a
fixed-wing vehicle whose HEARTBEAT says MAV_AUTOPILOT_GENERIC with
ArduPlane's table, so using its numbers makes the bundled autopilot's modes
show and switch by name there without any configuration.
"""

from __future__ import annotations

MANUAL = 0
STABILIZE = 2
FBWA = 5
CRUISE = 7
AUTO = 10
RTL = 11
LOITER = 12
GUIDED = 15

MODE_NAMES: dict[int, str] = {
    MANUAL: "MANUAL", STABILIZE: "STABILIZE", FBWA: "FBWA", CRUISE: "CRUISE",
    AUTO: "AUTO", RTL: "RTL", LOITER: "LOITER", GUIDED: "GUIDED",
}
MODE_NUMBERS: dict[str, int] = {v: k for k, v in MODE_NAMES.items()}


def parse_mode(text: str | int) -> int:
    """Mode name (any case) or number -> custom-mode number.

    Raises
    ------
    ValueError
        For a mode this autopilot does not have.
    """
    if isinstance(text, int) or str(text).isdigit():
        n = int(text)
        if n in MODE_NAMES:
            return n
    else:
        n = MODE_NUMBERS.get(str(text).upper())
        if n is not None:
            return n
    raise ValueError(f"unknown flight mode {text!r}: expected one of {', '.join(MODE_NUMBERS)}")


def mode_name(number: int) -> str:
    return MODE_NAMES.get(number, f"MODE{number}")
