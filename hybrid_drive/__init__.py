"""hybrid_drive: the CMA model of Chen et al. as a classical-control hybrid.

``import hybrid_drive`` is light: it loads numpy and the core types only; torch and casadi load
where they are used. ``hybrid_drive.Pipeline`` (the car-side entry point,
:mod:`hybrid_drive.pipeline`) is imported on first use.
"""

from .types import (CognitiveMap, ControlObservation, Intention, LaneState, NavCommand,
                    SteeringCommand)

__all__ = ["CognitiveMap", "ControlObservation", "Intention", "LaneState", "NavCommand",
           "Pipeline", "SteeringCommand", "TickOutput", "__version__"]
__version__ = "0.1.0"


def __getattr__(name: str):
    if name in ("Pipeline", "TickOutput"):
        from . import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'hybrid_drive' has no attribute {name!r}")
