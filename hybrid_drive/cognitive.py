"""The paper's two algorithms: driving intention D_i and target lateral offset D_o.

* :func:`driving_intention` is Algorithm 1 of sec. III-A ("Generating Driving Intentions with
  Basic Cognitive Map in Real Traffic"), line by line.
* :class:`LaneChangePlanner` is the planning part of Algorithm 2 of sec. III-B ("Planning and
  Control Processes by Cognitive Map and LSTM"): it turns D_i and the lateral distances of the
  three cameras into D_o and detects when a lane change is complete.
* :func:`speed_command` is the separate velocity command of sec. III-B ("determined by traffic
  knowledge and traffic rules").

Reading of the paper's Algorithm 2 (it is ambiguous; these are our choices):

* All lateral distances are signed positions (ISO 8855, left positive) of the boundaries relative
  to the vehicle. Then the paper's formulas hold literally: in lane keeping
  ``D_o = (D_m_left + D_m_right) / 2`` is the ego-lane centre; for a change to the right
  ``d = D_r_right - D_r_left`` (minus the right lane's width) and ``D_o = D_r_right - d / 2`` is
  the right lane's centre. D_o is thus the signed lateral position of the target lane centre
  relative to the vehicle, and ``-D_o`` the lateral error to the target.
* "D_m_right == D_r_right" (the middle camera already sees the target lane) is tested as: the
  middle camera's lane centre lies within half a lane width of the tracked target centre.
* "the car is on the boundary of lane" is tested as: a boundary of the middle camera's lane is
  closer to the vehicle centre than ``straddle_margin`` (half the vehicle width: a wheel is still
  on the marking). The paper's test "(D_m_right - D_m_left) >> d" has no threshold; ours does.
* Once begun, a lane change is carried through (the paper's inner "while changing lanes" loop
  does not re-evaluate Algorithm 1); D_i is held at the change intention until it is complete.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ._checks import require_positive
from .types import Intention, NavCommand


@dataclass(frozen=True)
class CognitiveSettings:
    """Settings of the intention and planning algorithms and of the speed command.

    Attributes
    ----------
    safety_headway_s : float
        The paper's "safety distance" as a time headway at the current speed [s]; the paper gives
        no value. 4 s leaves a human-paced lane change (4-6 s) room to clear a stopped car.
    min_safety_distance_m : float
        Lower bound of the safety distance at low speed [m].
    comfortable_decel_mps2 : float
        Deceleration used by the speed command to stop behind an obstacle [m/s^2].
    standstill_gap_m : float
        Gap kept to a stopped obstacle ahead [m].
    brake_speed_fraction : float
        Fraction of the desired speed kept under "brake and stay in lane" with no obstacle ahead
        (a navigation change that is blocked) [-].
    straddle_margin_m : float
        Distance from the vehicle centre to a boundary under which the car counts as "on the
        boundary of lane" in Algorithm 2 [m]; half the vehicle width by default.
    """

    safety_headway_s: float = 4.0
    min_safety_distance_m: float = 20.0
    comfortable_decel_mps2: float = 3.0
    standstill_gap_m: float = 5.0
    brake_speed_fraction: float = 0.5
    straddle_margin_m: float = 0.9

    def __post_init__(self) -> None:
        require_positive(self, ("safety_headway_s", "min_safety_distance_m",
                                "comfortable_decel_mps2", "straddle_margin_m"))
        if not (math.isfinite(self.standstill_gap_m) and self.standstill_gap_m >= 0):
            raise ValueError(f"standstill_gap_m must be >= 0, got {self.standstill_gap_m!r}")
        if not 0 < self.brake_speed_fraction <= 1:
            raise ValueError(
                f"brake_speed_fraction must be in (0, 1], got {self.brake_speed_fraction!r}")

    def safety_distance(self, speed: float) -> float:
        """The safety distance of Algorithm 1 at ``speed`` [m/s], in metres."""
        return max(self.min_safety_distance_m, self.safety_headway_s * speed)


def driving_intention(g_navi: NavCommand, o_c: float, o_l: float, o_r: float,
                      safety_distance: float) -> Intention:
    """Algorithm 1 of the paper (sec. III-A): the driving intention D_i.

    Parameters
    ----------
    g_navi : NavCommand
        Guidance from the navigation, G_navi.
    o_c, o_l, o_r : float
        Free distance ahead in the current, left and right lane, O_C_line, O_L_line, O_R_line [m].
    safety_distance : float
        The safety distance [m].

    Returns
    -------
    Intention
        D_i. Branches are taken in the paper's order, so ``o_c == safety_distance`` with
        ``g_navi == STAY`` returns STAY (the first branch wins).
    """
    if g_navi == NavCommand.STAY and o_c >= safety_distance:
        return Intention.STAY
    if g_navi == NavCommand.STAY and o_c <= safety_distance:
        if o_l >= safety_distance:
            return Intention.CHANGE_LEFT
        if o_r >= safety_distance:
            return Intention.CHANGE_RIGHT
        return Intention.BRAKE_STAY
    if g_navi == NavCommand.LEFT and o_l >= safety_distance:
        return Intention.CHANGE_LEFT
    if g_navi == NavCommand.RIGHT and o_r >= safety_distance:
        return Intention.CHANGE_RIGHT
    return Intention.BRAKE_STAY


@dataclass(frozen=True, slots=True)
class PlanStep:
    """Output of one :meth:`LaneChangePlanner.step`.

    Attributes
    ----------
    d_o : float
        Target lateral offset D_o: signed position of the target lane centre [m].
    intention : Intention
        D_i in force after this tick (held at the change intention during a change).
    completed : Intention | None
        The change intention that completed at this tick, else None.
    """

    d_o: float
    intention: Intention
    completed: Intention | None = None


class LaneChangePlanner:
    """Algorithm 2 of the paper (sec. III-B): D_o in lane keeping and lane changes.

    Parameters
    ----------
    straddle_margin : float
        Distance from the vehicle centre to a boundary under which the car is "on the boundary of
        lane" [m].

    Notes
    -----
    The planner is stateful: a lane change, once begun, runs until the car has crossed into the
    target lane and no longer straddles the boundary. Call :meth:`reset` between runs.
    """

    def __init__(self, straddle_margin: float = 0.9) -> None:
        if not (math.isfinite(straddle_margin) and straddle_margin > 0):
            raise ValueError(f"straddle_margin must be positive, got {straddle_margin!r}")
        self.straddle_margin = straddle_margin
        self.reset()

    def reset(self) -> None:
        """Forget any lane change in progress."""
        self.changing: Intention | None = None
        self._target = 0.0
        self._width = 0.0

    def step(self, intention: Intention, d_m_left: float, d_m_right: float, d_l_left: float,
             d_l_right: float, d_r_left: float, d_r_right: float) -> PlanStep:
        """Advance one tick.

        Parameters
        ----------
        intention : Intention
            D_i from Algorithm 1 for this tick (ignored while a change is in progress).
        d_m_left, d_m_right, d_l_left, d_l_right, d_r_left, d_r_right : float
            Signed lateral distances of the boundaries seen by the three cameras [m].

        Returns
        -------
        PlanStep
        """
        ego_centre = 0.5 * (d_m_left + d_m_right)
        if not math.isfinite(ego_centre):
            # no reading of the ego lane: keep what is planned, decide nothing new
            if self.changing is None:
                return PlanStep(math.nan, Intention.STAY if intention in (
                    Intention.CHANGE_LEFT, Intention.CHANGE_RIGHT) else intention)
            return PlanStep(self._target, self.changing)
        if self.changing is None:
            if intention == Intention.CHANGE_RIGHT and math.isfinite(d_r_right - d_r_left):
                d = d_r_right - d_r_left
                self._start(Intention.CHANGE_RIGHT, d_r_right - d / 2, abs(d))
            elif intention == Intention.CHANGE_LEFT and math.isfinite(d_l_left - d_l_right):
                d = d_l_left - d_l_right
                self._start(Intention.CHANGE_LEFT, d_l_left - d / 2, abs(d))
            else:
                # Stay in line (and brake and stay in line): D_o = (D_m_left + D_m_right) / 2.
                held = Intention.STAY if intention in (Intention.CHANGE_LEFT,
                                                       Intention.CHANGE_RIGHT) else intention
                return PlanStep(ego_centre, held)
        if abs(ego_centre - self._target) >= self._width / 2:
            # "the car still in current lane": track the target lane through the side camera.
            if self.changing == Intention.CHANGE_RIGHT and math.isfinite(d_r_right - d_r_left):
                self._target = 0.5 * (d_r_left + d_r_right)
            elif self.changing == Intention.CHANGE_LEFT and math.isfinite(d_l_left - d_l_right):
                self._target = 0.5 * (d_l_left + d_l_right)
            return PlanStep(self._target, self.changing)
        # The middle camera sees the target lane: on the boundary, or the change is complete.
        self._target = ego_centre
        if min(abs(d_m_left), abs(d_m_right)) < self.straddle_margin:
            return PlanStep(ego_centre, self.changing)
        done = self.changing
        self.changing = None
        return PlanStep(ego_centre, Intention.STAY, completed=done)

    def _start(self, intention: Intention, target: float, width: float) -> None:
        self.changing = intention
        self._target = target
        self._width = width


def speed_command(o_c: float, intention: Intention, desired_speed: float,
                  settings: CognitiveSettings) -> float:
    """The velocity command by traffic knowledge (sec. III-B), separate from steering.

    Keeps the desired speed, but never more than the speed from which the car can stop with
    ``comfortable_decel_mps2`` a ``standstill_gap_m`` short of the obstacle ahead (treated as
    stopped: the cognitive map has no obstacle speed). Under "brake and stay in lane" with a clear
    lane ahead (a blocked navigation change) the speed drops to ``brake_speed_fraction`` of the
    desired speed so that a gap can open.

    Parameters
    ----------
    o_c : float
        Free distance ahead in the ego lane [m].
    intention : Intention
        D_i in force.
    desired_speed : float
        The scenario's desired speed [m/s].
    settings : CognitiveSettings

    Returns
    -------
    float
        Speed command [m/s], >= 0.
    """
    gap = max(0.0, o_c - settings.standstill_gap_m)
    v = min(desired_speed, math.sqrt(2.0 * settings.comfortable_decel_mps2 * gap))
    if intention == Intention.BRAKE_STAY and not math.isfinite(o_c):
        v = min(v, settings.brake_speed_fraction * desired_speed)
    return v
