"""hybrid_drive: the CMA model of Chen et al. as a classical-control hybrid.

``import hybrid_drive`` is light: it loads numpy and the core types only; torch and casadi load
where they are used.
"""

from .types import (CognitiveMap, ControlObservation, Intention, LaneState, NavCommand,
                    SteeringCommand)

__all__ = ["CognitiveMap", "ControlObservation", "Intention", "LaneState", "NavCommand",
           "SteeringCommand", "__version__"]
__version__ = "0.1.0"
