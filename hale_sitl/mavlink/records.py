"""Frozen SI records (``hale_sitl.sensors.samples``) built without the dataclass ``__init__``.

A frozen dataclass's ``__init__`` sets each field through ``object.__setattr__`` (~0.1 us a
field): the receiving end of the HIL link builds four such records every sensor period (IMU,
truth, elastic sample, GPS fix), 10-17 fields each.  :func:`record_maker` gives a constructor that
fills the instance's ``__dict__`` in one step: the same fields, so an equal record (``==``,
``repr``, pickling and attribute reads are the dataclass's own)."""

from __future__ import annotations

import dataclasses


def record_maker(cls):
    """``make(*values)`` -> a ``cls`` instance with every field given, in ``cls``'s field order,
    as ``cls(*values)`` would build it (``cls``: a dataclass without ``__post_init__`` nor
    ``__slots__``).  All fields are required: defaults are not filled in."""
    if not dataclasses.is_dataclass(cls) or hasattr(cls, "__post_init__") or hasattr(cls, "__slots__"):
        raise TypeError(f"{cls.__name__}: a dataclass without __post_init__ nor __slots__ is needed")
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    if len(names) != len(dataclasses.fields(cls)):
        raise TypeError(f"{cls.__name__} has fields outside __init__")
    args = ", ".join(f"a{i}" for i in range(len(names)))
    body = ", ".join(f"{n!r}: a{i}" for i, n in enumerate(names))
    ns = {"new": object.__new__, "C": cls}
    exec(f"def make({args}):\n    o = new(C)\n    o.__dict__.update({{{body}}})\n    return o\n", ns)  # noqa: S102
    make = ns["make"]
    make.__doc__ = f"{cls.__name__}({', '.join(names)}) without the dataclass __init__."
    return make


__all__ = ["record_maker"]
