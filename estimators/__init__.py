"""State estimation between perception and control (imported as ``hybrid_drive.estimators``).

The Kalman lane-state filter (filterpy) that turns the noisy cognitive map into a smooth lane
state with covariance: :class:`LaneKalmanFilter`. Its settings (:mod:`.settings`) load
without filterpy; the filter itself loads filterpy and scipy on first use.
"""

from .settings import CHI2_GATE_2DOF, LaneFilterSettings

__all__ = ["CHI2_GATE_2DOF", "LaneEstimate", "LaneFilterSettings", "LaneKalmanFilter"]


def __getattr__(name: str):
    if name in ("LaneEstimate", "LaneKalmanFilter"):
        from . import lane_kf

        return getattr(lane_kf, name)
    raise AttributeError(f"module 'hybrid_drive.estimators' has no attribute {name!r}")
