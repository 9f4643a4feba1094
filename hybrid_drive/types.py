"""Shared types and conventions: state layout, the cognitive map, controller inputs and outputs.

Conventions (docs/design.md): SI units, angles in radians, axes as ISO 8855 (x forward, y left,
z up). A positive lateral offset is to the left, a positive steering angle turns left, a positive
heading error means the car points to the left of the lane direction.

Lanes are numbered from the right road edge: lane 0 is the rightmost lane, lane ``n - 1`` the
leftmost. Lane boundaries are numbered the same way: boundary ``k`` lies between lanes ``k - 1``
and ``k``; boundary 0 is the right road edge.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

# --- vehicle state layout -----------------------------------------------------------------------
#: Index of the x position of the centre of gravity in the world frame [m].
X = 0
#: Index of the y position of the centre of gravity in the world frame [m].
Y = 1
#: Index of the yaw angle, counter-clockwise from the world x axis [rad].
YAW = 2
#: Index of the longitudinal speed [m/s].
SPEED = 3
#: Index of the road-wheel steering angle actually at the wheels [rad].
STEER = 4
#: Index of the lateral velocity of the centre of gravity in the body frame [m/s].
LAT_VEL = 5
#: Index of the yaw rate [rad/s].
YAW_RATE = 6
#: Number of entries in a vehicle state vector.
STATE_SIZE = 7
#: Names of the state entries, in layout order.
STATE_NAMES = ("x", "y", "yaw", "speed", "steer", "lat_vel", "yaw_rate")
#: Units of the state entries, in layout order.
STATE_UNITS = ("m", "m", "rad", "m/s", "rad", "m/s", "rad/s")
#: Spacing of the navigation map's curvature preview (:attr:`ControlObservation.curvature_ahead`)
#: along the road [m].
CURVATURE_PREVIEW_STEP_M = 5.0
#: Reach of that preview [m]: beyond the far point of every driver (2.1 s at 130 km/h).
CURVATURE_PREVIEW_M = 80.0


class NavCommand(enum.IntEnum):
    """Navigation guidance G_navi of the paper's Algorithm 1 (sec. III-A)."""

    STAY = 0
    LEFT = 1
    RIGHT = 2


class Intention(enum.IntEnum):
    """Driving intention D_i of the paper's Algorithm 1 (sec. III-A).

    The numeric values are what the log and the cognitive map store.
    """

    STAY = 0
    CHANGE_LEFT = 1
    CHANGE_RIGHT = 2
    BRAKE_STAY = 3


@dataclass(frozen=True, slots=True)
class LaneView:
    """The geometric part of the cognitive map (paper sec. III-A), before D_i and D_o.

    Attributes
    ----------
    d_m_left, d_m_right, d_l_left, d_l_right, d_r_left, d_r_right : float
        Signed lateral distances from the centre of gravity to the boundaries (see
        :class:`CognitiveMap`) [m]; NaN where there is no lane or no reading.
    heading : float
        V_a: heading of the vehicle relative to the lane, positive left [rad]; NaN if no line.
    o_c, o_l, o_r : float
        Free distance from the front bumper in the ego, left and right lane [m]; ``inf`` if
        clear, 0 if the lane does not exist or an obstacle is beside the car, NaN if unknown.
    """

    d_m_left: float
    d_m_right: float
    d_l_left: float
    d_l_right: float
    d_r_left: float
    d_r_right: float
    heading: float
    o_c: float
    o_l: float
    o_r: float


@dataclass(frozen=True, slots=True)
class CognitiveMap(LaneView):
    """The cognitive map C^t of one control tick (paper sec. III-B, eq. for C^t).

    Lateral distances are *signed* lateral positions of lane boundaries relative to the vehicle's
    centre, measured along the road normal, positive to the left. With signed distances the
    paper's Algorithm 2 formulas give the target lane centre directly; a boundary that a camera
    does not see (no such lane) is NaN. The first fields are those of :class:`LaneView`, the
    basic cognitive map of eq. 2-6; the rest are what the navigation, the car and Algorithms 1-2
    add.

    Attributes
    ----------
    d_m_left, d_m_right : float
        Left and right boundary of the ego lane, middle camera [m].
    d_l_left, d_l_right : float
        Left and right boundary of the lane to the left, left camera [m].
    d_r_left, d_r_right : float
        Left and right boundary of the lane to the right, right camera [m].
    heading : float
        V_a: the angle of the vehicle relative to the lane direction [rad].
    o_c, o_l, o_r : float
        O_C_line, O_L_line, O_R_line: free distance ahead in the ego, left and right lane [m];
        ``inf`` when the lane is clear, 0 when the lane does not exist or is blocked beside the
        vehicle.
    curvature : float
        Curvature of the lane at the vehicle, positive turning left [1/m].
    intention : Intention
        D_i from Algorithm 1 (sec. III-A), held through a lane change by Algorithm 2.
    speed : float
        Vehicle speed, part of V_states [m/s].
    yaw_rate : float
        Yaw rate, part of V_states [rad/s].
    steer : float
        Current road-wheel steering angle, part of V_states [rad].
    d_o : float
        D_o from Algorithm 2 (sec. III-B): signed lateral position of the target lane centre
        relative to the vehicle [m]; the lateral error to the target is ``-d_o``.
    """

    curvature: float
    intention: Intention = Intention.STAY
    speed: float = 0.0
    yaw_rate: float = 0.0
    steer: float = 0.0
    d_o: float = 0.0


@dataclass(frozen=True, slots=True)
class LaneState:
    """Estimated lane-relative state handed to the controllers.

    Attributes
    ----------
    offset : float
        Lateral offset of the vehicle from the ego-lane centre, positive left [m].
    heading : float
        Heading of the vehicle relative to the lane [rad].
    lane_width : float
        Width of the ego lane [m].
    curvature : float
        Lane curvature at the vehicle, positive turning left [1/m].
    covariance : numpy.ndarray
        4x4 covariance of (offset, heading, lane_width, curvature) in the units above; zeros for
        perfect (truth) perception.
    healthy : bool
        False when the estimate should not be trusted (stale, diverged).
    """

    offset: float
    heading: float
    lane_width: float
    curvature: float
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((4, 4)))
    healthy: bool = True


@dataclass(frozen=True, slots=True)
class ControlObservation:
    """Everything a steering controller may read in one tick; never the simulator's truth.

    Attributes
    ----------
    t : float
        Time of the tick [s].
    cmap : CognitiveMap
        The cognitive map, including D_i and D_o.
    lane : LaneState
        Estimated lane state with covariance.
    speed : float
        Vehicle speed [m/s].
    steer : float
        Current road-wheel steering angle [rad].
    dt : float
        Control period [s].
    perception_age_s : float
        Age of the oldest camera reading the map rests on [s]: 0 when every camera delivered
        a new reading this tick; grows while a camera is held, frozen or late.
    curvature_ahead : tuple of float
        The navigation map's road curvature at :data:`CURVATURE_PREVIEW_STEP_M`,
        2 :data:`CURVATURE_PREVIEW_STEP_M`, ... ahead of the car along the road [1/m]: map
        knowledge like the curvature at the car (an electronic horizon). Empty when the map
        gives none; the road ahead is then read with the curvature at the car.
    """

    t: float
    cmap: CognitiveMap
    lane: LaneState
    speed: float
    steer: float
    dt: float
    perception_age_s: float = 0.0
    curvature_ahead: tuple = ()


@dataclass(slots=True)
class SteeringCommand:
    """A controller's output for one tick.

    Attributes
    ----------
    steer : float
        Commanded road-wheel steering angle [rad].
    source : str
        Name of the controller whose command this is (the arbiter names the active one).
    diagnostics : dict
        Free-form scalar diagnostics (solve time [s], status, reason ...), logged per tick.
    max_speed : float
        Cap on the speed command [m/s] (the arbiter's minimal-risk manoeuvre brakes to a stop
        with 0); infinite: no cap.
    """

    steer: float
    source: str = ""
    diagnostics: dict = field(default_factory=dict)
    max_speed: float = math.inf
