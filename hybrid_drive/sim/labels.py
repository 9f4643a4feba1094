"""Exact labels from the scene: the paper's X per camera (eq. 1) and free-space masks.

Definitions (documented choices where the paper is silent):

- The middle camera's lane is the ego lane (the lane containing the car's centre), the left and
  right cameras' lanes are the lanes beside it; a view whose lane does not exist has ``lane``
  False and NaN labels.
- A boundary's *line* is the boundary's tangent at the station of the car's centre of gravity
  (on a straight road: the boundary itself). With it, eq. 4-5 give the distance and angle at the
  car, which is what the cognitive map describes; on a curve the painted marking bends away
  from the line by about kappa x^2 / 2 at x metres ahead (0.8 m at 20 m on a 250 m radius).
  Its intersections with rows 0 and ``height - 1`` are p_lt, p_lb (left boundary) and p_rt,
  p_rb.
- The obstacle's contact point is the ground point on the lane's centre line at the rear of the
  nearest vehicle in that lane whose front is ahead of the visible ground; when its rear is
  nearer than the visible ground (the vehicle is partly beside the car) the contact point is
  clipped to the bottom row. Vehicles wholly beside or behind that point are not seen (the
  paper's cameras look forward). No obstacle: p_o = the horizon row and ``obstacle`` False.
- The free-space mask of a view is the lane between its true (curved) boundaries from the
  bottom of the image up to the contact point, or up to ``max_range_m`` when the lane is clear
  (sec. V-A-2: "free-space in a lane is determined by two lane boundaries and obstacle
  position in the lane").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .._checks import require_positive
from ..camera import VIEW_LANE_OFFSET, VIEWS, Camera, CameraRig
from ..geometry import Percept
from .scene import Scene

_SHIFT = 4  # sub-pixel bits of cv2.fillPoly
_TANGENT_NEAR_M, _TANGENT_FAR_M = 5.0, 15.0  # where the tangent is sampled, ahead of the car
_SCALE = float(1 << _SHIFT)


@dataclass(frozen=True)
class LabelSettings:
    """How labels are taken from the scene.

    Attributes
    ----------
    max_range_m : float
        Farthest obstacle a camera reports, and the far end of a clear lane's free space [m].
    """

    max_range_m: float = 250.0

    def __post_init__(self) -> None:
        require_positive(self, ("max_range_m",), "labels ")


def camera_station(scene: Scene, camera: Camera) -> float:
    """Arc length of the point below a camera [m] (first order in the heading)."""
    e = camera.extrinsics
    return scene.s + e.x_m * math.cos(scene.heading) - e.y_m * math.sin(scene.heading)


def view_lanes(scene: Scene) -> tuple[int, int, int]:
    """Lane index each view looks at (left, middle, right); may lie outside the road."""
    road = scene.road
    ego = min(max(int(math.floor(scene.d / road.lane_width)), 0), road.lanes - 1)
    return tuple(ego + VIEW_LANE_OFFSET[v] for v in VIEWS)


def exact_labels(scene: Scene, rig: CameraRig, settings: LabelSettings | None = None) -> Percept:
    """The paper's X for the three views, exact from the scene.

    Parameters
    ----------
    scene : Scene
    rig : CameraRig
    settings : LabelSettings, optional

    Returns
    -------
    Percept
    """
    settings = settings or LabelSettings()
    road = scene.road
    w = road.lane_width
    lanes = view_lanes(scene)
    x = np.full((3, 5), np.nan)
    has_lane = np.zeros(3, dtype=bool)
    has_obstacle = np.zeros(3, dtype=bool)
    bottom = rig.image_size[1] - 1.0
    # the tangent at the car's station in the vehicle frame: direction (cos th, -sin th), a
    # boundary at lateral position d_b passes through (d_b - d) * (sin th, cos th)
    ct, st = math.cos(scene.heading), math.sin(scene.heading)
    contacts = []
    for i, (camera, lane) in enumerate(zip(rig.cameras, lanes)):
        if not 0 <= lane < road.lanes:
            continue
        has_lane[i] = True
        p = camera.projection_rows
        pixels = []
        for d_b in ((lane + 1) * w, lane * w):
            off = d_b - scene.d
            for a in (_TANGENT_NEAR_M, _TANGENT_FAR_M):
                px, py = off * st + a * ct, off * ct - a * st
                depth = p[2][0] * px + p[2][1] * py + p[2][3]
                if depth <= 0.05:
                    break
                pixels.append(((p[0][0] * px + p[0][1] * py + p[0][3]) / depth,
                               (p[1][0] * px + p[1][1] * py + p[1][3]) / depth))
        if len(pixels) < 4 or abs(pixels[1][1] - pixels[0][1]) < 1e-6 or abs(
                pixels[3][1] - pixels[2][1]) < 1e-6:
            continue  # the lane exists but is not in front of this camera: no reading
        for j, ((u0, v0), (u1, v1)) in enumerate((pixels[0:2], pixels[2:4])):
            x[i, 2 * j] = u0 + (u1 - u0) * (0.0 - v0) / (v1 - v0)
            x[i, 2 * j + 1] = u0 + (u1 - u0) * (bottom - v0) / (v1 - v0)
        x[i, 4] = camera.horizon_row
        contact = _contact_station(scene, lane, camera_station(scene, camera),
                                   camera.near_ground_m, settings.max_range_m)
        if contact is not None:
            contacts.append((i, contact))
    if contacts:
        cp = scene.frenet_to_vehicle(np.array([c for _, c in contacts]),
                                     np.array([road.lane_centre_d(lanes[i]) for i, _ in contacts]))
        for (i, _), point in zip(contacts, cp):
            _, row, depth = rig.cameras[i].project(point)
            x[i, 4] = min(float(row), bottom) if depth > 0 else bottom
            has_obstacle[i] = True
    return Percept(x, has_lane, has_obstacle)


def _contact_station(scene: Scene, lane: int, s_cam: float, near: float,
                     max_range: float) -> float | None:
    """Arc length of the nearest visible obstacle's contact point in ``lane`` (None: clear)."""
    best = None
    visible_from = s_cam + near
    for veh in scene.vehicles:
        if veh.lane != lane:
            continue
        rear, front = veh.s - 0.5 * veh.length_m, veh.s + 0.5 * veh.length_m
        if front <= visible_from or rear > s_cam + max_range:
            continue
        contact = max(rear, visible_from)
        if best is None or contact < best:
            best = contact
    return best


def free_space_masks(scene: Scene, rig: CameraRig,
                     settings: LabelSettings | None = None) -> np.ndarray:
    """Per-pixel free space of each view's lane, (3, height, width) uint8 (1 = free).

    Parameters
    ----------
    scene : Scene
    rig : CameraRig
    settings : LabelSettings, optional
    """
    settings = settings or LabelSettings()
    width, height = rig.image_size
    masks = np.zeros((3, height, width), dtype=np.uint8)
    road = scene.road
    w = road.lane_width
    for i, (camera, lane) in enumerate(zip(rig.cameras, view_lanes(scene))):
        if not 0 <= lane < road.lanes:
            continue
        s_cam = camera_station(scene, camera)
        contact = _contact_station(scene, lane, s_cam, camera.near_ground_m, settings.max_range_m)
        end = contact if contact is not None else s_cam + settings.max_range_m
        if end <= s_cam:
            continue
        polygon = ground_polygon(scene, camera, s_cam, end, lane * w, (lane + 1) * w)
        if polygon is not None:
            cv2.fillPoly(masks[i], [polygon], 1, lineType=cv2.LINE_8, shift=_SHIFT)
    return masks


def ground_stations(start: float, end: float) -> np.ndarray:
    """Stations from ``start`` to ``end`` [m], dense near the camera (every ~4 % of distance)."""
    span = max(end - start, 1e-3)
    n = int(np.clip(8 + 25 * math.log10(1.0 + span), 8, 80))
    return start + np.geomspace(0.2, span + 0.2, n) - 0.2


def ground_polygon(scene: Scene, camera: Camera, start: float, end: float, d_right: float,
                   d_left: float) -> np.ndarray | None:
    """Image polygon (fixed point, :data:`_SHIFT` bits) of the road band between two laterals.

    The band runs from station ``start`` to ``end``; points closer than 0.3 m to the camera
    plane are dropped (they lie far below the image), so the polygon is the projection of a
    ground polygon in front of the camera.
    """
    s = ground_stations(start, end)
    pts = scene.frenet_to_vehicle(np.concatenate([s, s[::-1]]),
                                  np.concatenate([np.full(s.size, d_left),
                                                  np.full(s.size, d_right)]))
    u, v, depth = camera.project(pts)
    keep = depth > 0.3
    if keep.sum() < 3:
        return None
    return np.round(np.stack([u[keep], v[keep]], axis=-1) * _SCALE).clip(
        -2**20, 2**20).astype(np.int32)
