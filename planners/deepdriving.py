"""The DeepDriving rule (Chen et al., DeepDriving, ICCV 2015): the paper's comparison method.

DeepDriving's TORCS driver (``torcs_run_2lane.cpp``) steers with

    steer = (angle - centre_line / road_width) / 0.541052 / k

(``steer`` normalised by TORCS's steering lock of 0.541052 rad, ``angle`` the track's heading
relative to the car, ``centre_line`` the car's offset from the lane centre it follows,
``road_width`` = 8.0 for its two 4 m lanes) with a gain k that switches with the situation:
1.5 in the lane, 0.4 near a marking, 0.3 between lanes, 6 at the start of a lane change, 20
while crossing. In road-wheel angle (times the lock) and our conventions this is

    delta = (-e_psi - e_y / W) / k,   W = 2 x lane width

with e_psi the heading relative to the lane (positive left, so ``angle`` = -e_psi), e_y = -D_o
the offset from the target lane centre, and W scaled so that W / lane width = 8 / 4 as in
TORCS. The situations from our cognitive map (documented choice; the paper's thresholds are in
its code, not its text): *between lanes* when a boundary of the ego lane is within half the
car's width of its centre (the car straddles it), *near a marking* when one is within half
the width plus 0.3 m; during a change (D_i a lane change) *start* until the car straddles the
boundary, *crossing* while it does. No curvature feed-forward: the rule has none.
"""

from __future__ import annotations

import math

from hybrid_drive.types import ControlObservation, Intention, SteeringCommand

from .lateral import clip_command

#: DeepDriving's gains k per situation.
GAINS = {"in_lane": 1.5, "near_marking": 0.4, "between_lanes": 0.3, "change_start": 6.0,
         "crossing": 20.0}
#: DeepDriving's road width for its lane width (TORCS units: 8.0 for 4 m lanes).
ROAD_WIDTH_PER_LANE_WIDTH = 8.0 / 4.0
NEAR_MARKING_MARGIN_M = 0.3
SITUATIONS = tuple(GAINS)


class DeepDrivingRule:
    """The DeepDriving steering rule (``deepdriving``).

    Parameters
    ----------
    vehicle : VehicleParams
    control_dt_s : float
    """

    name = "deepdriving"

    def __init__(self, vehicle, control_dt_s: float) -> None:
        self.vehicle = vehicle
        self.dt = control_dt_s
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Nothing to remember but the last command (for the rate limit)."""
        self._last_u: float | None = None

    def situation(self, obs: ControlObservation) -> str:
        """Which of :data:`SITUATIONS` the car is in."""
        cmap = obs.cmap
        half = 0.5 * self.vehicle.width_m
        nearest = min(abs(cmap.d_m_left), abs(cmap.d_m_right))
        if cmap.intention in (Intention.CHANGE_LEFT, Intention.CHANGE_RIGHT):
            return "crossing" if nearest < half else "change_start"
        if nearest < half:
            return "between_lanes"
        if nearest < half + NEAR_MARKING_MARGIN_M:
            return "near_marking"
        return "in_lane"

    def step(self, obs: ControlObservation) -> SteeringCommand:
        """The rule's command, limited to the steering angle and rate of the car."""
        vp = self.vehicle
        if self._last_u is None:
            self._last_u = obs.steer
        e_y, e_psi = -obs.cmap.d_o, obs.lane.heading
        if not (math.isfinite(e_y) and math.isfinite(e_psi)):
            return SteeringCommand(self._last_u, self.name, {"status": 1})
        situation = self.situation(obs)
        width = ROAD_WIDTH_PER_LANE_WIDTH * obs.lane.lane_width
        u = (-e_psi - e_y / width) / GAINS[situation]
        u = clip_command(u, self._last_u, vp, self.dt)
        self._last_u = u
        return SteeringCommand(u, self.name, {"status": 0, "situation": SITUATIONS.index(
            situation), "gain_k": GAINS[situation]})
