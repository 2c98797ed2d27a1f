"""The SI records, moved to :mod:`hale_sitl.records` (the autopilot, flight software, imports them
without the sensors package).  Kept so that code importing them from here goes on working."""

from hale_sitl.records import *  # noqa: F401,F403
