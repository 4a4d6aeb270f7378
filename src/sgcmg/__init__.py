"""sgcmg: simulate, analyse and design the gimbal servo of large single-gimbal CMGs.

>>> import sgcmg
>>> result = sgcmg.simulate("seed-harmonic", duration=10.0)
>>> result.metrics()["rate_error_rms"]  # rad/s
"""

from .params import ParameterError, Params, load, preset, with_overrides
from .sim.engine import SimulationError, simulate, simulate_batch
from .sim.result import SimulationResult

__version__ = "0.1.0"

__all__ = [
    "Params", "ParameterError", "SimulationError", "SimulationResult",
    "load", "preset", "with_overrides", "simulate", "simulate_batch", "__version__",
]
