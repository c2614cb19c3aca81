"""lockup-twin's core: the data model, the closed-form theory, the simulator and
the recording format. Imports neither `rig` nor `analysis`."""

from sim.errors import ConfigError, LockupError, RecordingError, SimulationError
from sim.model import Case, Friction, Injection, Numerics, Pipe, Rod
from sim.presets import DEFAULT, PRESETS, preset

__version__ = "0.1.0"

__all__ = [
    "DEFAULT",
    "PRESETS",
    "Case",
    "ConfigError",
    "Friction",
    "Injection",
    "LockupError",
    "Numerics",
    "Pipe",
    "RecordingError",
    "Rod",
    "SimulationError",
    "__version__",
    "preset",
]
