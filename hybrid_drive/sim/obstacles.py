"""Stopped or slow vehicles that appear ahead of the car at random moments (paper sec. V-B)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .._checks import require_positive


@dataclass(frozen=True)
class ObstacleSpec:
    """An obstacle of a scenario.

    At a reveal time drawn uniformly from ``reveal_time_s`` the obstacle appears in ``lane``,
    ``distance_m`` ahead of the car's centre, and from then on drives along its lane at
    ``speed_mps`` (0: stopped). The paper puts obstacles at 50, 80, 100 and 200 m that "occur at
    random moments" (sec. V-B, figure of simulated trajectories).

    Attributes
    ----------
    lane : int
        Lane index (0 = rightmost).
    distance_m : float
        Distance ahead of the car at the reveal, centre to centre [m]; must exceed the sum of
        both half-lengths (an obstacle may not appear on or behind the car).
    reveal_time_s : tuple of float
        (earliest, latest) reveal time [s]; equal values give a fixed time.
    speed_mps : float
        Speed along the lane after the reveal [m/s], >= 0.
    length_m, width_m : float
        Footprint [m].
    """

    lane: int
    distance_m: float
    reveal_time_s: tuple[float, float] = (0.0, 0.0)
    speed_mps: float = 0.0
    length_m: float = 4.5
    width_m: float = 1.8

    def __post_init__(self) -> None:
        if not isinstance(self.lane, int) or self.lane < 0:
            raise ValueError(f"obstacle lane must be a lane index >= 0, got {self.lane!r}")
        require_positive(self, ("distance_m", "length_m", "width_m"), "obstacle ")
        if not (math.isfinite(self.speed_mps) and self.speed_mps >= 0):
            raise ValueError(f"obstacle speed_mps must be >= 0, got {self.speed_mps!r}")
        lo, hi = self.reveal_time_s
        if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
            raise ValueError(f"obstacle reveal_time_s must be (earliest, latest) with "
                             f"0 <= earliest <= latest, got {self.reveal_time_s!r}")


@dataclass(slots=True)
class Obstacle:
    """An obstacle during a run.

    Attributes
    ----------
    spec : ObstacleSpec
    reveal_time : float
        Drawn reveal time [s].
    s : float
        Arc length of its centre once revealed [m] (NaN before).
    revealed : bool
    """

    spec: ObstacleSpec
    reveal_time: float
    s: float = math.nan
    revealed: bool = False

    def update(self, t: float, dt: float, ego_s: float) -> None:
        """Reveal at ``reveal_time`` ``distance_m`` ahead of ``ego_s``; afterwards move ``dt``."""
        if self.revealed:
            self.s += self.spec.speed_mps * dt
        elif t >= self.reveal_time:
            self.revealed = True
            self.s = ego_s + self.spec.distance_m
