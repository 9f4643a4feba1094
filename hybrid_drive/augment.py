"""Viewpoint transformation (paper sec. V-A-1): the view of another camera pose, from a flat road.

The paper synthesises the images of a car in an "error state" (off the lane centre, yawed) from
the nearest of its three cameras: with the pitch about 0 and every road point on a horizontal
plane, a pixel's depth follows from the camera height (Z = Y f / y, X = Z x / f), and the point
moves into the simulated camera by a rotation R and translation T. For points of the ground
plane that composition is one homography,

    H = K_t [r1 r2 t]_t ([r1 r2 t]_s)^-1 K_s^-1,

with [r1 r2 t] the first two columns of the rotation and the translation of the vehicle-to-camera
transform, so the image is warped with ``cv2.warpPerspective`` and the labels (lines and the
obstacle's contact point, all on the ground) are mapped exactly with the same H. Whatever stands
above the road (vehicles, buildings, sky) is smeared: the paper's assumption, kept.
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np

from .camera import Camera, CameraRig
from .geometry import P_LB, P_LT, P_O, P_RB, P_RT


def ground_homography(camera: Camera) -> np.ndarray:
    """3x3 map from vehicle-frame ground points (x, y, 1) [m] to homogeneous pixels."""
    origin = camera.vehicle_to_camera(np.zeros(3))
    ex = camera.vehicle_to_camera(np.array([1.0, 0.0, 0.0])) - origin
    ey = camera.vehicle_to_camera(np.array([0.0, 1.0, 0.0])) - origin
    return camera.intrinsics.matrix @ np.column_stack([ex, ey, origin])


def viewpoint_homography(source: Camera, target: Camera) -> np.ndarray:
    """Homography from ``source`` pixels to ``target`` pixels for points on the flat ground."""
    h = ground_homography(target) @ np.linalg.inv(ground_homography(source))
    return h / h[2, 2]


def displaced_camera(camera: Camera, lateral_m: float, yaw_rad: float) -> Camera:
    """``camera`` as mounted on a car moved ``lateral_m`` to the left and yawed ``yaw_rad``.

    The car turns about its centre of gravity, then shifts sideways (vehicle frame of the
    original pose).
    """
    e = camera.extrinsics
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    moved = replace(e, x_m=c * e.x_m - s * e.y_m, y_m=s * e.x_m + c * e.y_m + lateral_m,
                    yaw_rad=e.yaw_rad + yaw_rad)
    return Camera(camera.intrinsics, moved)


def nearest_camera(rig: CameraRig, target: Camera) -> int:
    """Index (in view order) of the rig camera closest in pose to ``target`` (1 m ~ 0.1 rad)."""
    t = target.extrinsics
    cost = [abs(c.extrinsics.y_m - t.y_m) + 10.0 * abs(c.extrinsics.yaw_rad - t.yaw_rad)
            for c in rig.cameras]
    return int(np.argmin(cost))


def _line_points(x: np.ndarray, height: int, left: bool) -> np.ndarray:
    top, bottom = (x[P_LT], x[P_LB]) if left else (x[P_RT], x[P_RB])
    return np.array([[top, 0.0], [bottom, height - 1.0]])


def _apply(h: np.ndarray, pts: np.ndarray) -> np.ndarray:
    q = np.column_stack([pts, np.ones(len(pts))]) @ h.T
    return q[:, :2] / q[:, 2:3]


def _row_crossing(p: np.ndarray, row: float) -> float:
    (x0, y0), (x1, y1) = p
    return float(x0 + (x1 - x0) * (row - y0) / (y1 - y0))


def transform_labels(x: np.ndarray, has_obstacle: bool, source: Camera,
                     target: Camera) -> np.ndarray:
    """The paper's X of one view, seen from ``target`` instead of ``source``.

    Boundary lines are mapped through the ground homography and re-intersected with the top and
    bottom rows; the obstacle's contact point (on the lane's centre line at row p_o) is mapped
    and its row taken; "no obstacle" becomes the target's horizon row.
    """
    h = viewpoint_homography(source, target)
    height = target.intrinsics.height
    out = np.full(5, np.nan)
    left = _apply(h, _line_points(x, source.intrinsics.height, True))
    right = _apply(h, _line_points(x, source.intrinsics.height, False))
    bottom = height - 1.0
    out[P_LT], out[P_LB] = _row_crossing(left, 0.0), _row_crossing(left, bottom)
    out[P_RT], out[P_RB] = _row_crossing(right, 0.0), _row_crossing(right, bottom)
    if has_obstacle:
        src_left = _line_points(x, source.intrinsics.height, True)
        src_right = _line_points(x, source.intrinsics.height, False)
        row = x[P_O]
        centre = 0.5 * (_row_crossing(src_left, row) + _row_crossing(src_right, row))
        out[P_O] = min(float(_apply(h, np.array([[centre, row]]))[0, 1]), bottom)
    else:
        out[P_O] = target.horizon_row
    return out


def viewpoint_transform(image: np.ndarray, x: np.ndarray, has_obstacle: bool, source: Camera,
                        target: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Synthesise ``target``'s view from ``source``'s image, with its labels.

    Parameters
    ----------
    image : numpy.ndarray
        (height, width, 3) uint8 image of ``source``.
    x : numpy.ndarray
        (5,) labels of that image [px].
    has_obstacle : bool
    source, target : Camera

    Returns
    -------
    image : numpy.ndarray
        The synthesised (height, width, 3) view; pixels with no source are black.
    x : numpy.ndarray
        (5,) labels of the synthesised view [px].
    valid : numpy.ndarray
        (height, width) bool: pixels that came from inside the source image.
    """
    h = viewpoint_homography(source, target)
    size = (target.intrinsics.width, target.intrinsics.height)
    warped = cv2.warpPerspective(image, h, size, flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    ones = np.full(image.shape[:2], 255, dtype=np.uint8)
    valid = cv2.warpPerspective(ones, h, size, flags=cv2.INTER_NEAREST,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0
    return warped, transform_labels(x, has_obstacle, source, target), valid
