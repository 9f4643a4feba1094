"""The lane filter's settings, in a module of their own so that a configuration
(:mod:`hybrid_drive.config`) can hold them without loading filterpy."""

from __future__ import annotations

import math
from dataclasses import dataclass

from hybrid_drive._checks import require_positive

#: Chi-square 1 % quantile for 2 degrees of freedom (per-line gate).
CHI2_GATE_2DOF = 9.21


@dataclass(frozen=True)
class LaneFilterSettings:
    """Settings of :class:`LaneKalmanFilter`; every standard deviation is per control tick.

    Attributes
    ----------
    pixel_sigma_px : float
        Pixel noise of the boundary points the filter assumes [px] (the ``noisy`` model's 3 px).
    q_offset_m, q_heading_rad, q_width_m, q_curvature_per_m : float
        Process noise standard deviations per tick of e_y [m], e_psi [rad], w [m], kappa
        [1/m]: what the model leaves out (steering and yaw rate changing within the tick,
        tyre slip of a dynamic car, curvature changing on clothoids: 1/250 m over 60 m at
        22 m/s is 7e-5 a tick). Tuned on the built-in scenarios with ``noisy`` perception so
        that the normalised errors stay near 1 without being overconfident (docs/lane-filter.md).
    gate : float
        Per-line chi-square gate (2 degrees of freedom) [-].
    initial_width_m : float
        Lane width assumed until measured [m].
    max_offset_std_m, max_heading_std_rad : float
        Health limits on the standard deviations [m], [rad].
    max_rejected_fraction : float
        Health limit on the share of rejected lines over the last ``window_ticks`` ticks.
    window_ticks : int
        Ticks over which rejections are counted.
    stale_s : float
        Longest time without an accepted line before the estimate is stale [s]; lines that
        arrive after that re-initialise the filter (a model gone wrong would otherwise gate
        out every measurement for ever).
    curvature : bool
        Estimate the road curvature; False keeps kappa at 0.
    side_slip : str
        The side-slip model of the prediction: ``"kinematic"`` (from the steering angle) or
        ``"tyre"`` (the steady state of linear tyres, from the yaw rate and the car's
        sideslip gradient); see :mod:`hybrid_drive.estimators.lane_kf`.
    q_slip_rad : float
        Process noise standard deviation per tick of the side-slip correction b [rad]; 0
        turns the state off (b stays 0).
    initial_slip_std_rad : float
        Standard deviation of b at a start [rad].
    relock_ticks : int
        Consecutive ticks whose measurements must agree before a restart (module docstring).
    relock_offset_m, relock_heading_rad : float
        Largest tick-to-tick change of the measurements' own offset [m] and heading [rad] that
        counts as agreeing (true lines move by v dt e_psi, a few cm a tick).
    """

    pixel_sigma_px: float = 3.0
    q_offset_m: float = 5e-4
    q_heading_rad: float = 2e-4
    q_width_m: float = 1e-5
    q_curvature_per_m: float = 8e-5
    gate: float = CHI2_GATE_2DOF
    initial_width_m: float = 3.5
    max_offset_std_m: float = 0.3
    max_heading_std_rad: float = 0.05
    max_rejected_fraction: float = 0.3
    window_ticks: int = 20
    stale_s: float = 0.5
    curvature: bool = True
    side_slip: str = "kinematic"
    q_slip_rad: float = 2e-3
    initial_slip_std_rad: float = 0.01
    relock_ticks: int = 3
    relock_offset_m: float = 0.3
    relock_heading_rad: float = 0.05

    def __post_init__(self) -> None:
        require_positive(self, ("pixel_sigma_px", "q_offset_m", "q_heading_rad", "q_width_m",
                                "q_curvature_per_m", "gate", "initial_width_m",
                                "max_offset_std_m", "max_heading_std_rad", "stale_s",
                                "relock_offset_m", "relock_heading_rad",
                                "initial_slip_std_rad"),
                         "estimator ")
        if not (math.isfinite(self.q_slip_rad) and self.q_slip_rad >= 0):
            raise ValueError(f"estimator q_slip_rad must be >= 0, got {self.q_slip_rad!r}")
        if self.side_slip not in ("kinematic", "tyre"):
            raise ValueError(f"estimator side_slip must be 'kinematic' or 'tyre', "
                             f"got {self.side_slip!r}")
        if not 0 < self.max_rejected_fraction <= 1:
            raise ValueError(f"estimator max_rejected_fraction must be in (0, 1], "
                             f"got {self.max_rejected_fraction!r}")
        for name in ("window_ticks", "relock_ticks"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise ValueError(f"estimator {name} must be an integer >= 1, got {value!r}")
