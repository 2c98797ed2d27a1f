"""Sensors of the plant: the models (IMU, magnetometer, air data, GPS) in
:mod:`.models`, the wing's accelerometers and strain gauges named by the
aircraft file in :mod:`.wing`, NED <-> WGS-84 in :mod:`.geodesy`, tabulated
ISA in :mod:`.airdata`.  The SI records they fill are :mod:`hale_sitl.records`
(outside this package, so the MAVLink layer and the bundled autopilot import
them without importing anything of the sensors).
"""
