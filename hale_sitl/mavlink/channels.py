"""The one channel map between autopilot outputs and the plant's actuators.

=========  ==========================  ===========  =====================
channel    actuator                    normalised   SERVO_OUTPUT_RAW PWM
=========  ==========================  ===========  =====================
0          thrust, engine pair 1       0 .. 1       servo1: 1000 .. 2000
           (innermost)
1          thrust, engine pair 2       0 .. 1       servo2: 1000 .. 2000
2          thrust, engine pair 3       0 .. 1       servo3: 1000 .. 2000
3          thrust, engine pair 4       0 .. 1       servo4: 1000 .. 2000
           (outermost)
4          aileron                     -1 .. 1      servo5: 1500 +- 500
5          elevator                    -1 .. 1      servo6: 1500 +- 500
6          rudder                      -1 .. 1      servo7: 1500 +- 500
7 .. 15    unused by the plant         -1 .. 1      servo8..16: 1500 +- 500
=========  ==========================  ===========  =====================

``HIL_ACTUATOR_CONTROLS.controls[i]`` is channel ``i``; ``flags`` bit 0 means
lockstep.  Decoded values are clipped to the ranges above and NaN becomes the
neutral value (0), so the plant never sees a command outside its envelope.
A PWM of 0 or 65535 means "channel not driven" and decodes to neutral.
"""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from hale_sitl.records import ActuatorCommand, record_maker

THRUST_PAIR_1 = 0
THRUST_PAIR_2 = 1
THRUST_PAIR_3 = 2
THRUST_PAIR_4 = 3
AILERON = 4
ELEVATOR = 5
RUDDER = 6

CHANNEL_NAMES: tuple[str, ...] = (
    "thrust_pair_1",
    "thrust_pair_2",
    "thrust_pair_3",
    "thrust_pair_4",
    "aileron",
    "elevator",
    "rudder",
)
"""Name of channel ``i`` (index into ``ActuatorCommand.controls``)."""

THRUST_CHANNELS: tuple[int, ...] = (THRUST_PAIR_1, THRUST_PAIR_2, THRUST_PAIR_3, THRUST_PAIR_4)
SURFACE_CHANNELS: tuple[int, ...] = (AILERON, ELEVATOR, RUDDER)
N_CONTROLS = 16
"""Length of ``ActuatorCommand.controls`` (as in HIL_ACTUATOR_CONTROLS)."""

LOCKSTEP_FLAG = 1
"""``HIL_ACTUATOR_CONTROLS.flags`` bit 0: lockstep."""

PWM_MOTOR_MIN_US = 1000
PWM_MOTOR_MAX_US = 2000
PWM_SURFACE_CENTER_US = 1500
PWM_SURFACE_HALF_RANGE_US = 500
_PWM_UNUSED = (0, 65535)

_IS_THRUST = np.zeros(N_CONTROLS, dtype=bool)
_IS_THRUST[list(THRUST_CHANNELS)] = True


def clip_controls(controls) -> np.ndarray:
    """Pad/truncate to 16 channels, replace NaN by 0 and clip to the ranges.

    Parameters
    ----------
    controls : array_like
        Normalised channel values [-] (thrust 0..1, others -1..1).

    Returns
    -------
    numpy.ndarray
        Shape (16,), float.
    """
    out = np.zeros(N_CONTROLS)
    values = np.asarray(controls, dtype=float).ravel()[:N_CONTROLS]
    out[: values.size] = np.nan_to_num(values, nan=0.0, posinf=1.0, neginf=-1.0)
    lower = np.where(_IS_THRUST, 0.0, -1.0)
    return np.clip(out, lower, 1.0)


def pad_controls(controls) -> np.ndarray:
    """Pad/truncate to 16 channels, values untouched (NaN and out-of-range kept).

    Decoded commands keep what the autopilot sent: the plant's actuator model
    is the one place that clamps them and counts every clamped value.
    """
    if type(controls) in _FLAT_TYPES and len(controls) == N_CONTROLS:
        out = np.array(controls, dtype=float)  # every channel given (HIL_ACTUATOR_CONTROLS): nothing to pad
        if out.ndim == 1:
            return out
    out = np.zeros(N_CONTROLS)
    values = np.asarray(controls, dtype=float).ravel()[:N_CONTROLS]
    out[: values.size] = values
    return out


_FLAT_TYPES = (list, tuple, np.ndarray)
_COMMAND = record_maker(ActuatorCommand)  # every period's answer, without the frozen dataclass's __init__


def decode_hil_actuator_controls(msg) -> ActuatorCommand:
    """``HIL_ACTUATOR_CONTROLS`` -> :class:`ActuatorCommand`.

    Parameters
    ----------
    msg : MAVLink_hil_actuator_controls_message
        ``time_usec`` [us], ``controls`` [-], ``flags`` (bit 0 lockstep).
    """
    return _COMMAND(msg.time_usec * 1e-6, pad_controls(msg.controls), bool(msg.flags & LOCKSTEP_FLAG),
                    "HIL_ACTUATOR_CONTROLS")


def controls_from_pwm(pwm_us) -> np.ndarray:
    """Servo PWM [us] (servo1..16) -> normalised controls (16,).

    Motors: 1000 us -> 0, 2000 us -> 1.  Surfaces: 1500 +- 500 us -> -1..1.
    0 and 65535 (not driven) decode to 0.
    """
    pwm = np.zeros(N_CONTROLS)
    raw = np.asarray(pwm_us, dtype=float).ravel()[:N_CONTROLS]
    pwm[: raw.size] = raw
    unused = np.isin(pwm, _PWM_UNUSED)
    motor = (pwm - PWM_MOTOR_MIN_US) / (PWM_MOTOR_MAX_US - PWM_MOTOR_MIN_US)
    surface = (pwm - PWM_SURFACE_CENTER_US) / PWM_SURFACE_HALF_RANGE_US
    values = np.where(_IS_THRUST, motor, surface)
    values[unused] = 0.0
    return values


def pwm_from_controls(controls) -> list[int]:
    """Normalised controls -> servo PWM [us], 16 integers (inverse of
    :func:`controls_from_pwm`, after clipping)."""
    c = clip_controls(controls)
    motor = PWM_MOTOR_MIN_US + c * (PWM_MOTOR_MAX_US - PWM_MOTOR_MIN_US)
    surface = PWM_SURFACE_CENTER_US + c * PWM_SURFACE_HALF_RANGE_US
    return [int(round(v)) for v in np.where(_IS_THRUST, motor, surface)]


def decode_servo_output_raw(msg) -> ActuatorCommand:
    """``SERVO_OUTPUT_RAW`` (PWM [us]) -> :class:`ActuatorCommand`.

    ``time_usec`` of this message is 32 bit [us], so the decoded ``time_s``
    wraps every 4295 s; never lockstep.
    """
    pwm = [getattr(msg, f"servo{i + 1}_raw", 0) for i in range(N_CONTROLS)]
    return _COMMAND(msg.time_usec * 1e-6, controls_from_pwm(pwm), False, "SERVO_OUTPUT_RAW")


def decode_actuators(msg) -> ActuatorCommand | None:
    """Decode either actuator message; None for any other message type."""
    kind = msg.get_type()
    if kind == "HIL_ACTUATOR_CONTROLS":
        return decode_hil_actuator_controls(msg)
    if kind == "SERVO_OUTPUT_RAW":
        return decode_servo_output_raw(msg)
    return None


def encode_servo_output_raw(time_s: float, controls, port: int = 0):
    """Normalised controls -> ``SERVO_OUTPUT_RAW`` (all 16 servos).

    Parameters
    ----------
    time_s : float
        Simulation time [s]; sent as ``time_usec`` modulo 2**32 [us].
    controls : array_like
        Normalised channel values per the channel map.
    port : int
        Servo output port (0 for servos 1..16).
    """
    pwm = pwm_from_controls(controls)
    time_usec = int(round(time_s * 1e6)) % (1 << 32)
    return mavlink.MAVLink_servo_output_raw_message(time_usec, port, *pwm)


def encode_hil_actuator_controls(time_s: float, controls, lockstep: bool = True, mode: int = 0):
    """Normalised controls -> ``HIL_ACTUATOR_CONTROLS`` (what an autopilot
    sends; used by the bundled autopilot and tests)."""
    flags = LOCKSTEP_FLAG if lockstep else 0
    c = [float(v) for v in clip_controls(controls)]
    return mavlink.MAVLink_hil_actuator_controls_message(int(round(time_s * 1e6)), c, mode, flags)
