"""The records of Plant.step's compiled path (built without the dataclass __init__) hold exactly
their dataclass's fields, and equal the records the dataclass builds from the same values."""

from __future__ import annotations

import dataclasses

import numpy as np

from hale_sitl.runtime.plant import PlantConfig, make_plant


def _same_record(rec):
    names = [f.name for f in dataclasses.fields(rec)]
    assert list(vars(rec)) == names or sorted(vars(rec)) == sorted(names)
    again = type(rec)(**{n: getattr(rec, n) for n in names})
    for n in names:
        a, b = getattr(rec, n), getattr(again, n)
        assert (np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b), n


def test_the_compiled_step_s_records_are_whole_dataclass_records(fa):
    plant = make_plant(PlantConfig(seed=2), fa=fa)
    assert plant.compiled_period
    for _ in range(3):
        out = plant.step(plant.trim_command)
        for rec in (out.imu, out.truth, out.elastic, plant.aux):
            _same_record(rec)
