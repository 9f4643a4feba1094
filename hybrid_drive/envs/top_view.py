"""A top-down picture of a scene around the car (the environment's ``rgb_array`` frame).

The road is drawn in the car's frame: up the image is the car's forward direction, the car a
quarter of the way from the bottom; lane lines are the road's boundaries between lanes,
obstacles and the car their footprints (OpenCV, RGB uint8).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..sim.contact import rectangle_corners
from ..sim.scene import Scene
from ..vehicle_params import VehicleParams

_ROAD, _LINE, _EDGE = (90, 90, 90), (235, 235, 235), (250, 250, 250)
_GRASS, _EGO, _OBSTACLE = (70, 125, 85), (40, 120, 230), (200, 60, 50)


def top_view(scene: Scene, vehicle: VehicleParams, size: tuple[int, int] = (240, 320),
             px_per_m: float = 4.0) -> np.ndarray:
    """The scene seen from above, (height, width, 3) RGB uint8.

    Parameters
    ----------
    scene : Scene
    vehicle : VehicleParams
        The car's footprint.
    size : (int, int)
        (width, height) of the image [px].
    px_per_m : float
        Scale [px/m]: the default shows 60 m ahead and 20 m behind.
    """
    width, height = size
    img = np.full((height, width, 3), _GRASS, np.uint8)
    c, s = math.cos(scene.yaw), math.sin(scene.yaw)
    origin = np.array([0.5 * width, 0.75 * height])

    def pixels(x, y) -> np.ndarray:
        dx, dy = np.asarray(x) - scene.x, np.asarray(y) - scene.y
        forward, left = c * dx + s * dy, -s * dx + c * dy
        return np.stack([origin[0] - left * px_per_m, origin[1] - forward * px_per_m],
                        axis=-1).round().astype(np.int32)

    road = scene.road
    reach = max(width, height) / px_per_m
    stations = np.linspace(scene.s - reach, scene.s + reach, 120)
    edges = [np.asarray(road.to_cartesian(stations, np.full_like(stations, k * road.lane_width)))
             for k in range(road.lanes + 1)]
    outline = np.concatenate([pixels(*edges[0]), pixels(*edges[-1])[::-1]])
    cv2.fillPoly(img, [outline], _ROAD)
    for k, (x, y) in enumerate(edges):
        edge = k in (0, road.lanes)
        cv2.polylines(img, [pixels(x, y)], False, _EDGE if edge else _LINE, 2 if edge else 1)
    for v in scene.vehicles:
        x, y = road.to_cartesian(v.s, v.d)
        corners = rectangle_corners(float(x), float(y), float(road.heading_at(v.s)),
                                    v.length_m, v.width_m)
        cv2.fillPoly(img, [pixels(*np.array(corners).T)], _OBSTACLE)
    offset = vehicle.footprint_offset_m
    ego = rectangle_corners(scene.x + offset * c, scene.y + offset * s, scene.yaw,
                            vehicle.length_m, vehicle.width_m)
    cv2.fillPoly(img, [pixels(*np.array(ego).T)], _EGO)
    return img
