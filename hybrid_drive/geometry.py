"""The paper's flat-ground geometry (sec. III-A, eq. 2-6): pixel points to the basic cognitive map.

Each camera's perception output is the paper's vector X = [p_lt, p_lb, p_rt, p_rb, p_o]
(eq. 1): the x of the intersections of the lane's left and right boundary lines with the top
(row 0) and bottom (row ``height - 1``) image rows, and the row of the obstacle's contact point
(a point on the lane's centre line at the rear of the nearest obstacle in that lane). "No
obstacle" is ``p_o`` = the horizon row, where eq. 6 gives an infinite distance, with the flag
``obstacle`` False.

From two pixel points of a boundary line eq. 2-3 give two flat-ground points (X, Z) in the
camera's ground frame (X right, Z forward, origin below the optical centre; the paper writes the
principal point's row as u_0 and its column as v_0); eq. 4 the distance D from the camera to the
line, eq. 5 the angle V_a between the camera axis and the line, eq. 6 the obstacle distance O.
Then each camera's extrinsics move these into the vehicle frame (documented choices):

- D is signed (left positive; eq. 4 is its absolute value) and re-referenced from the camera's
  foot point to the centre of gravity: D_cg = D + x_m sin(theta) + y_m cos(theta);
- the heading of the vehicle relative to the lane is theta = V_a - yaw of the camera; the map's
  V_a is the mean over the middle camera's boundary lines (over the other cameras' lines when
  the middle camera sees none);
- O (a depth along the camera axis) becomes the gap along the lane from the car's front bumper
  to the obstacle: the ground point at depth O on the lane's centre line, put into the vehicle
  frame and projected onto the lane direction, minus the bumper distance; never below 0;
- a camera with pitch is levelled first (the homography K R K^-1), since eq. 2 holds for pitch 0.

Points of a line above the horizon map, by eq. 2, to ground points behind the camera on the same
ground line (the ground-to-image map is a homography), so the top-row intersection of an extended
line is as good a point as any for eq. 4-5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import VIEWS, Camera, CameraRig
from .types import LaneView

#: Index of each entry of the paper's vector X.
P_LT, P_LB, P_RT, P_RB, P_O = range(5)
LABEL_NAMES = ("p_lt", "p_lb", "p_rt", "p_rb", "p_o")


@dataclass(frozen=True)
class Percept:
    """One tick of perception output for the three views.

    Attributes
    ----------
    x : numpy.ndarray
        (3, 5) the paper's X per view in :data:`~hybrid_drive.camera.VIEWS` order [px]; NaN where
        a value is missing (camera dropout).
    lane : numpy.ndarray
        (3,) bool: the view's lane exists (False: no such lane, its X is meaningless).
    obstacle : numpy.ndarray
        (3,) bool: an obstacle is in the view's lane.
    age_s : float
        Time between the capture of the images and this tick [s] (0: captured this tick; a
        late delivery, as under an injected latency fault, is older).
    """

    x: np.ndarray
    lane: np.ndarray
    obstacle: np.ndarray
    age_s: float = 0.0


def level(camera: Camera, x: float, y: float) -> tuple[float, float]:
    """Pixel (x, y) of ``camera`` as seen by the same camera with pitch 0 [px]."""
    if camera.extrinsics.pitch_rad == 0.0:
        return x, y
    m = camera.levelling
    w = m[2, 0] * x + m[2, 1] * y + m[2, 2]
    return ((m[0, 0] * x + m[0, 1] * y + m[0, 2]) / w, (m[1, 0] * x + m[1, 1] * y + m[1, 2]) / w)


def ground_point(camera: Camera, x: float, y: float) -> tuple[float, float]:
    """Eq. 2-3: pixel (x, y) to the flat-ground point (X, Z) in the camera's ground frame [m].

    X is to the right of the optical axis, Z along it. A pitched camera is levelled first.
    Points above the horizon give Z < 0 (on the ground line's far side, behind the camera);
    a point on the horizon gives infinities.
    """
    k, h = camera.intrinsics, camera.extrinsics.height_m
    x, y = level(camera, x, y)
    u0, v0 = k.cy, k.cx  # the paper's names: u_0 pairs with the row, v_0 with the column
    if y == u0:
        return math.copysign(math.inf, x - v0) if x != v0 else 0.0, math.inf
    return (x - v0) * h / (y - u0), k.f * h / (y - u0)


def line_distance_angle(xm: float, zm: float, xb: float, zb: float) -> tuple[float, float]:
    """Eq. 4 (signed) and eq. 5 for the ground line through (X_m, Z_m) and (X_b, Z_b).

    Returns
    -------
    d : float
        Signed distance from the origin to the line, positive when the line is to the left [m];
        its absolute value is eq. 4.
    angle : float
        Eq. 5, arctan((X_b - X_m) / (Z_b - Z_m)) with the points ordered along +Z: the line's
        angle to the right of the Z axis [rad].
    """
    if zb < zm:
        xm, zm, xb, zb = xb, zb, xm, zm
    length = math.hypot(xb - xm, zb - zm)
    d = (xb * zm - xm * zb) / length if length > 0 else math.nan
    return d, math.atan2(xb - xm, zb - zm)


def obstacle_depth(camera: Camera, row: float) -> float:
    """Eq. 6: O = f H / (o_y - u_0) [m] (levelled row); ``inf`` at or above the horizon."""
    k = camera.intrinsics
    _, row = level(camera, k.cx, row)
    if not row > k.cy:
        return math.nan if math.isnan(row) else math.inf
    return k.f * camera.extrinsics.height_m / (row - k.cy)


def boundary_line(camera: Camera, top_x: float, bottom_x: float):
    """Eq. 2-5 for one boundary line given by its x at the top and bottom rows, in the vehicle
    frame.

    Returns
    -------
    d : float
        Signed lateral distance from the centre of gravity to the line, left positive [m].
    heading : float
        Heading of the vehicle relative to the line, positive left [rad].
    points : tuple of float
        The two ground points (X_m, Z_m, X_b, Z_b) in the camera's ground frame [m].
    """
    e = camera.extrinsics
    xm, zm = ground_point(camera, top_x, 0.0)
    xb, zb = ground_point(camera, bottom_x, camera.intrinsics.height - 1.0)
    d_cam, angle = line_distance_angle(xm, zm, xb, zb)
    heading = angle - e.yaw_rad
    return (d_cam + e.x_m * math.sin(heading) + e.y_m * math.cos(heading), heading,
            (xm, zm, xb, zb))


@dataclass(frozen=True, slots=True)
class ViewGeometry:
    """The physical quantities of one view, in the vehicle frame.

    Attributes
    ----------
    d_left, d_right : float
        Signed lateral distance from the centre of gravity to the lane's left and right
        boundary [m].
    heading_left, heading_right : float
        Heading of the vehicle relative to each boundary line, positive left [rad].
    obstacle_gap : float
        Free distance from the front bumper to the obstacle along the lane [m] (``inf``: none).
    """

    d_left: float
    d_right: float
    heading_left: float
    heading_right: float
    obstacle_gap: float


def view_geometry(camera: Camera, x: np.ndarray, has_obstacle: bool,
                  front_m: float) -> ViewGeometry:
    """Eq. 2-6 for one camera's X, then into the vehicle frame (see the module docstring).

    Parameters
    ----------
    camera : Camera
    x : numpy.ndarray
        The view's (5,) vector [p_lt, p_lb, p_rt, p_rb, p_o] [px]; NaN entries give NaN results.
    has_obstacle : bool
        The obstacle flag; False gives an infinite gap.
    front_m : float
        Distance from the centre of gravity to the front bumper [m].
    """
    e = camera.extrinsics
    lines = []
    for top_x, bottom_x in ((x[P_LT], x[P_LB]), (x[P_RT], x[P_RB])):
        if not (math.isfinite(top_x) and math.isfinite(bottom_x)):
            lines.append((math.nan, math.nan, None))
            continue
        lines.append(boundary_line(camera, top_x, bottom_x))

    gap = math.inf
    if has_obstacle:
        depth = obstacle_depth(camera, x[P_O])
        if math.isnan(depth):
            gap = math.nan
        elif math.isfinite(depth):
            # lateral position of the lane centre at that depth, from the two boundary lines
            lateral = [xm + (depth - zm) / (zb - zm) * (xb - xm)
                       for _, _, pts in lines if pts is not None
                       for xm, zm, xb, zb in (pts,) if zb != zm]
            lat = sum(lateral) / len(lateral) if lateral else 0.0
            c, s = math.cos(e.yaw_rad), math.sin(e.yaw_rad)
            px = e.x_m + depth * c + lat * s
            py = e.y_m + depth * s - lat * c
            theta = _mean_finite([h for _, h, _ in lines])
            theta = 0.0 if math.isnan(theta) else theta
            gap = max(0.0, px * math.cos(theta) - py * math.sin(theta) - front_m)
    (d_left, h_left, _), (d_right, h_right, _) = lines
    return ViewGeometry(d_left, d_right, h_left, h_right, gap)


def basic_cognitive_map(percept: Percept, rig: CameraRig, front_m: float) -> LaneView:
    """The basic cognitive map of the three views (sec. III-A, by eq. 2-6).

    Parameters
    ----------
    percept : Percept
    rig : CameraRig
    front_m : float
        Distance from the centre of gravity to the front bumper [m].

    Returns
    -------
    LaneView
        Distances of a view whose lane does not exist are NaN and its obstacle gap is 0.
    """
    views = []
    for i, camera in enumerate(rig.cameras):
        if percept.lane[i]:
            views.append(view_geometry(camera, percept.x[i], bool(percept.obstacle[i]), front_m))
        else:
            views.append(ViewGeometry(math.nan, math.nan, math.nan, math.nan, 0.0))
    left, middle, right = views
    heading = _mean_finite([middle.heading_left, middle.heading_right])
    if math.isnan(heading):
        heading = _mean_finite([left.heading_left, left.heading_right, right.heading_left,
                                right.heading_right])
    return LaneView(middle.d_left, middle.d_right, left.d_left, left.d_right, right.d_left,
                    right.d_right, heading, middle.obstacle_gap, left.obstacle_gap,
                    right.obstacle_gap)


def _mean_finite(values: list[float]) -> float:
    good = [v for v in values if math.isfinite(v)]
    return sum(good) / len(good) if good else math.nan


__all__ = ["LABEL_NAMES", "LaneView", "P_LB", "P_LT", "P_O", "P_RB", "P_RT", "Percept", "VIEWS",
           "ViewGeometry", "basic_cognitive_map", "boundary_line", "ground_point", "level",
           "line_distance_angle", "obstacle_depth", "view_geometry"]
