"""State estimation between perception and control (imported as ``hybrid_drive.estimators``).

The Kalman lane-state filter (filterpy) that turns the noisy cognitive map into a smooth lane
state with covariance: :class:`LaneKalmanFilter`. Importing this package loads filterpy and
scipy.
"""

from .lane_kf import CHI2_GATE_2DOF, LaneEstimate, LaneFilterSettings, LaneKalmanFilter

__all__ = ["CHI2_GATE_2DOF", "LaneEstimate", "LaneFilterSettings", "LaneKalmanFilter"]
