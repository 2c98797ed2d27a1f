"""Typed parameter store for the MAVLink parameter protocol.

A set that is out of range (or not a number, or not an integer for an
integer parameter) is rejected and the unchanged value is reported, as
ArduPilot and PX4 do.  An accepted set calls the parameter's ``on_change``
so it really takes effect.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

MAX_NAME_LEN = 16


@dataclass
class Parameter:
    """One parameter.

    Attributes
    ----------
    name : str
        At most 16 ASCII characters (MAVLink ``param_id``).
    default, min, max : float
        Default value and inclusive bounds, in the parameter's unit.
    is_int : bool
        Integer parameter (sent as MAV_PARAM_TYPE_INT32, i.e. the value
        converted to float, PX4/ArduPilot style), else REAL32.
    description : str
        Meaning and unit.
    on_change : callable, optional
        ``on_change(name, value)`` after an accepted change.
    """

    name: str
    default: float
    min: float = -math.inf
    max: float = math.inf
    is_int: bool = False
    description: str = ""
    on_change: Callable[[str, float], None] | None = None
    value: float = math.nan

    def __post_init__(self) -> None:
        if not self.name or len(self.name) > MAX_NAME_LEN or not self.name.isascii():
            raise ValueError(f"parameter name {self.name!r}: must be 1..16 ASCII characters")
        if not self.min <= self.default <= self.max:
            raise ValueError(f"parameter {self.name}: default {self.default} outside [{self.min}, {self.max}]")
        if self.is_int and self.default != int(self.default):
            raise ValueError(f"parameter {self.name}: integer parameter with default {self.default}")
        if math.isnan(self.value):
            self.value = int(self.default) if self.is_int else float(self.default)

    @property
    def mav_type(self) -> int:
        return mavlink.MAV_PARAM_TYPE_INT32 if self.is_int else mavlink.MAV_PARAM_TYPE_REAL32


class ParameterStore:
    """Ordered set of parameters (the index is the insertion order)."""

    def __init__(self, params: list[Parameter] | None = None) -> None:
        self._params: dict[str, Parameter] = {}
        for p in params or []:
            self.add(p)

    def add(self, param: Parameter) -> Parameter:
        """Add a parameter; names must be unique."""
        if param.name in self._params:
            raise ValueError(f"parameter {param.name} defined twice")
        self._params[param.name] = param
        return param

    def __len__(self) -> int:
        return len(self._params)

    def __contains__(self, name: str) -> bool:
        return name in self._params

    def __getitem__(self, name: str) -> float:
        return self._params[name].value

    def names(self) -> list[str]:
        return list(self._params)

    def get(self, name: str) -> Parameter | None:
        return self._params.get(name)

    def by_index(self, index: int) -> Parameter | None:
        if 0 <= index < len(self._params):
            return list(self._params.values())[index]
        return None

    def index_of(self, name: str) -> int:
        return list(self._params).index(name)

    def set(self, name: str, value: float) -> bool:
        """Try to set a parameter; True if accepted (and on_change called).

        Rejected: unknown name, NaN/inf, outside [min, max], non-integral
        value for an integer parameter.
        """
        p = self._params.get(name)
        if p is None or not math.isfinite(value):
            return False
        # the wire carries float32: compare in float32 so that e.g. 0.3 is
        # not rejected against max=0.3, then clip into the exact bounds
        if not np.float32(p.min) <= np.float32(value) <= np.float32(p.max):
            return False
        value = min(max(value, p.min), p.max)
        if p.is_int:
            if abs(value - round(value)) > 1e-6:
                return False
            value = int(round(value))
        else:
            value = float(value)
        changed = value != p.value
        p.value = value
        if changed and p.on_change is not None:
            p.on_change(name, value)
        return True
