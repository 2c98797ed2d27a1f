"""Sensors of the plant (SI records in :mod:`.samples`, models in
:mod:`.models`, NED <-> WGS-84 in :mod:`.geodesy`, tabulated ISA in
:mod:`.airdata`).

Only :mod:`.samples` is imported eagerly: the MAVLink layer needs the records
and nothing of the physics.
"""
