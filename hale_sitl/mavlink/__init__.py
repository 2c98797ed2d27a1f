"""MAVLink layer: transports, codec (the only place wire units appear), the
HIL link of the plant and the shared vehicle services of the GCS link.

Physics never imports this package; this package imports only
:mod:`hale_sitl.records`, pymavlink and numpy.  See docs/mavlink.md.
"""

from .channels import CHANNEL_NAMES, decode_actuators
from .framing import LinkCounters
from .hil import HilCounters, HilLink
from .params import Parameter, ParameterStore
from .tlog import TlogWriter
from .transport import DEFAULT_URL, Transport, open_link
from .vehicle import VehicleServices, VehicleSnapshot

__all__ = [
    "CHANNEL_NAMES", "DEFAULT_URL", "HilCounters", "HilLink", "LinkCounters", "Parameter",
    "ParameterStore", "TlogWriter", "Transport", "VehicleServices", "VehicleSnapshot",
    "decode_actuators", "open_link",
]
