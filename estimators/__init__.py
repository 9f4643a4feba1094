"""State estimation between perception and control (imported as ``hybrid_drive.estimators``).

The Kalman lane-state filter (filterpy) that turns the noisy cognitive map into a smooth lane
state with covariance.
"""
