"""Runtime: the plant (complete model + actuators + sensors), the lockstep /
real-time / batch run loops and the truth recorder.  See docs/runtime.md.

Nothing here imports :mod:`hale_sitl.mavlink`; the loop takes the HIL link
and the GCS services as objects built by the caller (``hale_sitl.cli_plant``).
"""

from .actuators import ActuatorModel, ClampCounters
from .loop import LinkLostError, LoopStats, RunLoop, stop_on_signals
from .plant import DivergenceError, Plant, PlantConfig, PlantOutput, make_plant
from .recorder import TruthRecorder, read_truth

__all__ = [
    "ActuatorModel", "ClampCounters", "DivergenceError", "LinkLostError", "LoopStats", "Plant", "PlantConfig",
    "PlantOutput", "RunLoop", "TruthRecorder", "make_plant", "read_truth", "stop_on_signals",
]
