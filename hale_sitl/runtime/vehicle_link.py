"""The plant as the vehicle on a ground-station link: its parameters and its telemetry.

Wiring below the CLI (``hale-sitl plant`` and the tests use it alike): the
plant's and the loop's settable parameters (SIM_WIND_N/E/D, SIM_NOISE,
SIM_SPEEDUP) become a MAVLink parameter store, and the plant's output the
snapshot the vehicle services stream.
"""

from __future__ import annotations

import numpy as np


def build_parameter_store(*spec_lists):
    """ParameterStore from plant/loop ``parameter_specs()`` (``apply`` wired to ``on_change``)."""
    from hale_sitl.mavlink.params import Parameter, ParameterStore

    store = ParameterStore()
    for specs in spec_lists:
        for s in specs:
            apply = s["apply"]
            store.add(Parameter(s["name"], s["default"], s["min"], s["max"], s["is_int"], s["description"],
                                on_change=lambda _name, value, apply=apply: apply(value)))
    return store


def attach_gcs(loop, url: str, tlog=None, signing_key: bytes | None = None):
    """Make the plant of ``loop`` the vehicle on a GCS link: opens ``url``,
    registers the plant's and the loop's parameters (SIM_WIND_N/E/D,
    SIM_NOISE, SIM_SPEEDUP) and sets ``loop.gcs``.  Returns the
    :class:`~hale_sitl.mavlink.vehicle.VehicleServices`."""
    from hale_sitl.mavlink.transport import open_link
    from hale_sitl.mavlink.vehicle import VehicleServices, VehicleSnapshot

    plant = loop.plant
    link = open_link(url, tlog=tlog, signing_key=signing_key)
    params = build_parameter_store(plant.parameter_specs(), loop.parameter_specs())
    gcs = VehicleServices(link, params, lambda: VehicleSnapshot(
        truth=plant.output.truth, controls=_controls16(plant.output.controls)))
    loop.gcs = gcs
    return gcs


def _controls16(controls7) -> np.ndarray:
    """The 7 normalised commands in the 16 channels of HIL_ACTUATOR_CONTROLS / SERVO_OUTPUT_RAW."""
    out = np.zeros(16)
    out[: len(controls7)] = controls7
    return out


__all__ = ["attach_gcs", "build_parameter_store"]
