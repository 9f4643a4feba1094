"""Truth perception: the cognitive map's lateral distances, heading and obstacle distances.

What the three cameras would report if perception were perfect (the "truth" perception mode).
The middle camera sees the ego lane (the lane that contains the car's centre), the left and right
cameras the lanes beside it. Distances follow the paper's eq. 4 (perpendicular distance from the
car to a boundary line, signed here: left positive) and eq. 6 (obstacle distance along the lane).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .obstacles import Obstacle
from .road import Road

NAN = math.nan
INF = math.inf


@dataclass(frozen=True, slots=True)
class LaneView:
    """The geometric part of the cognitive map (paper sec. III-A), before D_i and D_o.

    Attributes
    ----------
    ego_lane : int
        Lane index of the car's centre, clipped to the road.
    d_m_left, d_m_right, d_l_left, d_l_right, d_r_left, d_r_right : float
        Signed lateral distances to the boundaries, as in
        :class:`~hybrid_drive.types.CognitiveMap` [m]; NaN where there is no lane.
    o_c, o_l, o_r : float
        Free distance ahead in the ego, left and right lane [m]; ``inf`` if clear, 0 if the lane
        does not exist or an obstacle is beside the car.
    """

    ego_lane: int
    d_m_left: float
    d_m_right: float
    d_l_left: float
    d_l_right: float
    d_r_left: float
    d_r_right: float
    o_c: float
    o_l: float
    o_r: float


def free_distance(lane: int, s: float, front: float, rear: float, lanes: int,
                  obstacles: list[Obstacle]) -> float:
    """Gap from the car's front to the nearest revealed obstacle in ``lane`` [m].

    Parameters
    ----------
    lane : int
        Lane to look into.
    s : float
        Arc length of the car's centre [m].
    front, rear : float
        Distance from the car's centre to its front and rear bumper [m].
    lanes : int
        Number of lanes of the road (a lane outside ``[0, lanes)`` gives 0).
    obstacles : list of Obstacle

    Returns
    -------
    float
        ``inf`` when nothing is ahead; 0 when an obstacle overlaps the car lengthwise.
    """
    if lane < 0 or lane >= lanes:
        return 0.0
    best = INF
    for ob in obstacles:
        if not ob.revealed or ob.spec.lane != lane:
            continue
        half = 0.5 * ob.spec.length_m
        if ob.s + half < s - rear:
            continue  # fully behind the car: the cameras look forward
        best = min(best, max(0.0, ob.s - half - (s + front)))
    return best


def lane_view(road: Road, s: float, d: float, front: float, rear: float,
              obstacles: list[Obstacle]) -> LaneView:
    """The truth :class:`LaneView` for a car at Frenet (s, d).

    Parameters
    ----------
    road : Road
    s, d : float
        Frenet coordinates of the car's centre [m].
    front, rear : float
        Distance from the centre to the front and rear bumper [m].
    obstacles : list of Obstacle
    """
    w, lanes = road.lane_width, road.lanes
    k = min(max(int(math.floor(d / w)), 0), lanes - 1)
    right = k * w - d
    left = right + w
    has_left, has_right = k + 1 < lanes, k > 0
    return LaneView(
        ego_lane=k, d_m_left=left, d_m_right=right,
        d_l_left=left + w if has_left else NAN, d_l_right=left if has_left else NAN,
        d_r_left=right if has_right else NAN, d_r_right=right - w if has_right else NAN,
        o_c=free_distance(k, s, front, rear, lanes, obstacles),
        o_l=free_distance(k + 1, s, front, rear, lanes, obstacles),
        o_r=free_distance(k - 1, s, front, rear, lanes, obstacles))
